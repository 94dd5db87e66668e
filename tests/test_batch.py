"""``eyesky batch`` on a local Ray instance: three small flights, one failing, resumed."""

from __future__ import annotations

import csv
import json
import logging
import sys

import pytest

from eyesky.batch import run_names
from eyesky.cli.main import main
from eyesky.sim import simulate_flight


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    root = tmp_path_factory.mktemp("batch")
    out = []
    for seed in (1, 2, 3):
        f = root / f"flight{seed}"
        simulate_flight(f, scene="grass", seed=seed, frames=12, width=320, height=180)
        out.append(f)
    (root / "flat.yaml").write_text("localizer: {method: flat}\n")  # fast: 2-D + flat 3D
    return root, out


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance for the module's batches (``run_batch`` uses a running one and
    leaves it running): starting Ray and its workers, which import eyesky, took ~100 s of
    each batch call on the 2-core CI machine."""
    import ray

    ray.init(
        num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING
    )
    yield ray
    ray.shutdown()


def _table(path):
    with open(path, encoding="utf-8") as f:
        return {r["flight"].rsplit("/", 1)[-1]: r for r in csv.DictReader(f)}


def test_batch_runs_resumes_and_survives_a_failing_flight(flights, ray_instance, tmp_path, capsys):
    root, fl = flights
    out = tmp_path / "B"
    cfg = ["--config", str(root / "flat.yaml"), "--workers", "2"]
    assert main(["batch", *map(str, fl), "--out", str(out), *cfg]) == 0
    rows = _table(out / "batch.csv")
    assert [r["status"] for r in rows.values()] == ["complete"] * 3
    for f in fl:
        s = json.loads((out / f.name / "summary.json").read_text())
        assert s["status"] == "complete" and s["flight"] == str(f.resolve())
        assert rows[f.name]["frames_done"] == "12" and int(rows[f.name]["tracks"]) > 0
        assert (out / "logs" / f"{f.name}.log").is_file()
    assert "| complete |" in capsys.readouterr().out

    # resumed: flight1 and flight2 are complete and skipped, flight3's run is marked failed
    # (as a killed run leaves it) and is run again; a flight without flight.yaml fails alone
    kept = {f.name: (out / f.name / "summary.json").stat().st_mtime_ns for f in fl}
    s3 = out / fl[2].name / "summary.json"
    s3.write_text(s3.read_text().replace('"status": "complete"', '"status": "failed"'))
    bad = root / "broken"
    bad.mkdir(exist_ok=True)
    code = main(["batch", *map(str, fl), str(bad), "--out", str(out), *cfg])
    captured = capsys.readouterr()
    assert code == 1
    err = captured.err.strip().splitlines()[-1]
    assert err == f"eyesky: error: {out / 'batch.csv'}: 1 of 4 flights failed"
    rows = _table(out / "batch.csv")
    assert [rows[f.name]["status"] for f in fl] == ["skipped", "skipped", "complete"]
    assert rows["broken"]["status"] == "failed" and "manifest not found" in rows["broken"]["error"]
    for f in fl[:2]:
        assert (out / f.name / "summary.json").stat().st_mtime_ns == kept[f.name]
    assert json.loads(s3.read_text())["status"] == "complete"
    assert "[4/4]" in captured.out or "[3/4]" in captured.out


def test_run_names_are_unique_and_stable(tmp_path):
    names = run_names([tmp_path / "a" / "flight", tmp_path / "b" / "flight", tmp_path / "c"])
    assert names == ["flight", "flight-2", "c"]


def test_without_ray_one_line_names_the_extra(flights, tmp_path, capsys, monkeypatch):
    root, fl = flights
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as if not installed
    code = main(["batch", str(fl[0]), "--out", str(tmp_path / "B")])
    err = capsys.readouterr().err.strip()
    assert code == 1 and "\n" not in err
    assert (
        err == "eyesky: error: batch needs ray, which is not installed: pip install 'eyesky[ray]'"
    )
