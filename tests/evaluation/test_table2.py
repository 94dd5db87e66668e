"""The paper's Table 2 on a small simulated flight: every method, pooled, written, plotted."""

from __future__ import annotations

import numpy as np
import pytest

from eyesky.cli.main import main
from eyesky.evaluation.table2 import METHODS, Table2, flight_table, pool
from eyesky.sim import simulate_flight


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    root = tmp_path_factory.mktemp("t2")
    simulate_flight(root / "grass", scene="grass", seed=1, frames=40, width=480, height=270)
    return root / "grass"


def test_every_method_on_one_flight(flight, tmp_path):
    rows = flight_table(flight, tmp_path / "run", ground="oracle", seed=1)
    assert tuple(rows) == METHODS
    for name, r in rows.items():
        assert r.coverage[0] > 0.5, name
        assert np.isfinite(r.absolute.overall.mean), name
    # On the sloped grass scene the estimated ground beats the flat-ground assumption
    # (relative to the camera, where the GPS error is taken out) — the paper's first step.
    flat = rows["Det+Flat_Ground_Asmp"].relative.overall.mean
    ours = rows["Det+Our_Ground_Est"].relative.overall.mean
    assert ours < flat
    table = Table2({"grass": {m: pool([r]) for m, r in rows.items()}}, (1,), "oracle")
    text = table.to_markdown()
    assert all(m in text for m in METHODS) and "Joint online / Det+Trk+Our_Ground_Est" in text
    png = table.plot(tmp_path / "t2.png")
    assert png.stat().st_size > 10_000


def test_cli_bench_localization(tmp_path, capsys):
    code = main(
        [
            "-q",
            "bench",
            "localization",
            "--scenes",
            "basketball",
            "--seeds",
            "0",
            "--frames",
            "20",
            "--work",
            str(tmp_path / "work"),
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert code == 0, capsys.readouterr().err
    assert "## basketball: absolute" in (tmp_path / "out" / "table2.md").read_text()
    assert (tmp_path / "out" / "table2.png").stat().st_size > 10_000
