"""The README's step-by-step walkthrough, command by command, as a new user would type it.

Every command runs; the ``eval`` commands run as real subprocesses of ``.venv/bin/eyesky`` (the
installed entry point, as the README types it), the others in-process (one process start
each would add minutes).  Then every file the README promises is checked for being there and
well-formed, and the printed tables are read back: each figure within a band about the value
measured on this flight (grass, seed 1, 90 frames; measured values in the comments).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from eyesky.cli.main import main
from eyesky.io.outputs import read_json

sys.path.insert(0, str(Path(__file__).parent))
from readme import readme_commands  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FRAMES = 90  # the walkthrough's --frames
TABLE2_METHODS = (
    "Det+Flat_Ground_Asmp",
    "Det+Our_Ground_Est",
    "Det+Trk+Our_Ground_Est",
    "Joint online",
    "Joint offline",
)


def walkthrough() -> list[list[str]]:
    return readme_commands("walkthrough")


# ---- reading the printed tables ----------------------------------------------------------------


def tables(text: str) -> dict[str, list[dict[str, str]]]:
    """Markdown text -> {heading: rows}, each row {column header: cell text}."""
    out: dict[str, list[dict[str, str]]] = {}
    heading = None
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        if line.startswith("#"):
            heading = line.lstrip("#").strip()
        elif line.startswith("|") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            header = [c.strip() for c in line.strip("|").split("|")]
            rows = []
            i += 2
            while i < len(lines) and lines[i].startswith("|"):
                cells = [c.strip() for c in lines[i].strip().strip("|").split("|")]
                assert len(cells) == len(header), f"ragged table row under {heading}: {lines[i]}"
                rows.append(dict(zip(header, cells, strict=True)))
                i += 1
            assert heading is not None and heading not in out, (
                f"table without its own heading: {line}"
            )
            out[heading] = rows
            continue
        i += 1
    return out


def mean_std(cell: str) -> tuple[float, float]:
    """``"2.52 (0.59)"`` -> (2.52, 0.59)."""
    m = re.fullmatch(r"([-\d.]+) \(([-\d.]+)\)", cell)
    assert m, f"not a 'mean (std)' cell: {cell!r}"
    return float(m.group(1)), float(m.group(2))


def percent(cell: str) -> float:
    m = re.fullmatch(r"([\d.]+) %", cell)
    assert m, f"not a percentage: {cell!r}"
    return float(m.group(1))


def row(rows: list[dict[str, str]], first: str) -> dict[str, str]:
    """The row whose first column is ``first``."""
    found = [r for r in rows if next(iter(r.values())) == first]
    assert len(found) == 1, f"no single row {first!r} in {[next(iter(r.values())) for r in rows]}"
    return found[0]


def check_eval(text: str, run: str) -> dict[str, float]:
    """The three tables ``eyesky eval`` prints for ``run``; returns the headline figures."""
    t = tables(text)
    loc = t[f"{run}: 3D localisation error [m]"]
    mot = t[f"{run}: MOT metrics"]
    cam = t[f"{run}: camera trajectory error [m]"]
    assert list(loc[0]) == ["", "overall", "≤10 m", "≤25 m", ">25 m", "level", "raised"]

    err, err_std = mean_std(row(loc, "error [m]")["overall"])
    rel, _ = mean_std(row(loc, "error rel. camera [m]")["overall"])
    # Measured: 2.52 (0.59) online, 2.62 (0.65) batch; relative 1.20 / 1.29.  A flat
    # back-projection gets 2.38 here, so this band pins scale and sanity, not the method.
    assert 1.5 < err < 3.8 and 0.2 < err_std < 1.2, err
    assert 0.5 < rel < 2.0 and rel < err, rel
    assert percent(row(loc, "coverage")["overall"]) > 95.0  # measured 99.4 %
    n_est, n_gt = (int(x) for x in row(loc, "estimated / GT")["overall"].split(" / "))
    assert 1400 < n_gt < 1700 and 0.95 * n_gt <= n_est <= n_gt  # measured 1529 / 1538
    # The bins partition the overall count.
    bins = [row(loc, "estimated / GT")[b].split(" / ") for b in ("≤10 m", "≤25 m", ">25 m")]
    assert sum(int(g) for _, g in bins) == n_gt
    # So do level and raised true ground (grass: a slope and a raised area in view).
    ground = [row(loc, "estimated / GT")[b].split(" / ") for b in ("level", "raised")]
    assert sum(int(g) for _, g in ground) == n_gt and all(int(g) > 0 for _, g in ground)

    (m,) = mot
    ints = {k: int(m[k]) for k in ("IDSW", "Frag", "MT", "PT", "ML", "FP", "FN", "GT ids")}
    ints["pred ids"] = int(m["pred ids"])
    # Measured: HOTA 78.9, MOTA 81.1, IDF1 91.3, Rcll 99.4, IDSW 0, 18 GT ids, 21 tracks.
    assert 70.0 < float(m["HOTA"]) < 90.0
    assert 70.0 < float(m["MOTA"]) < 99.5  # 98.1 since TNT reports by track confidence
    assert 80.0 < float(m["IDF1"]) <= 100.0
    assert 95.0 < float(m["Rcll"]) <= 100.0
    assert ints["IDSW"] <= 3 and ints["GT ids"] == ints["MT"] + ints["PT"] + ints["ML"]
    assert 15 <= ints["GT ids"] <= 25 and ints["GT ids"] <= ints["pred ids"] <= 30

    none, se3 = row(cam, "none"), row(cam, "se3")
    assert int(none["poses"]) == int(se3["poses"]) == FRAMES
    # Measured: RMSE 1.63 m without alignment (the compass yaw bias), 0.05 m after SE(3).
    assert 0.3 < float(none["RMSE"]) < 2.5
    assert float(se3["RMSE"]) < 0.15 and float(se3["RMSE"]) < float(none["RMSE"])
    assert float(none["rot. RMSE [deg]"]) < 2.0  # measured 0.96
    assert float(none["max"]) >= float(none["RMSE"]) >= 0.0
    return {"error": err, "rel": rel, "idf1": float(m["IDF1"]), "pred_ids": ints["pred ids"]}


# ---- the files the README promises -------------------------------------------------------------


def check_run_folder(out: Path, n_tracks: int) -> None:
    """tracks.txt, objects.csv, camera.tum, ground.json, measurements.jsonl, summary.json."""
    tracks = np.loadtxt(out / "tracks.txt", delimiter=",", ndmin=2)
    assert tracks.shape[1] == 10 and len(tracks) > 1000  # MOTChallenge + world east/north/up
    frames, ids = tracks[:, 0], tracks[:, 1]
    assert frames.min() >= 1 and frames.max() <= FRAMES and (ids > 0).all()
    assert len(np.unique(ids)) == n_tracks
    assert (tracks[:, 4:6] > 0).all() and np.isfinite(tracks[:, 2:7]).all()

    header = (out / "objects.csv").read_text().splitlines()[0].split(",")
    assert header[:7] == ["frame", "time", "id", "class", "east", "north", "up"]
    objs = np.genfromtxt(out / "objects.csv", delimiter=",", skip_header=1, dtype=float)
    assert objs.shape[1] == len(header) and len(objs) > 1000
    enu = objs[:, 4:7]
    assert np.isfinite(enu).all() and np.abs(enu).max() < 500.0
    assert set(np.unique(objs[:, 2])) <= set(np.unique(ids))
    sigma = objs[:, header.index("sigma_east") : header.index("sigma_up") + 1]
    assert np.nanmin(sigma) > 0.0  # the joint estimator reports a σ

    cam = np.loadtxt(out / "camera.tum", ndmin=2)
    assert cam.shape == (FRAMES, 8)
    assert (np.diff(cam[:, 0]) > 0).all()
    np.testing.assert_allclose(np.linalg.norm(cam[:, 4:8], axis=1), 1.0, atol=1e-6)
    assert 5.0 < np.median(cam[:, 3]) < 100.0  # flying, above the ground

    ground = json.loads((out / "ground.json").read_text())
    assert ground["model"] in ("flat", "local_planes") and ground["planes"]
    for p in ground["planes"]:
        n = np.asarray(p["normal"], dtype=float)
        assert abs(np.linalg.norm(n) - 1.0) < 1e-6 and n[2] > 0.9  # ground, not a wall

    lines = (out / "measurements.jsonl").read_text().splitlines()
    assert len(lines) == FRAMES and all(isinstance(json.loads(x), dict) for x in lines)

    s = read_json(out / "summary.json")
    assert s["status"] == "complete"
    assert s["frames_done"] == s["frames_total"] == FRAMES and s["tracks"] == n_tracks


def check_image(path: Path, shape: tuple[int, int] | None = None) -> np.ndarray:
    img = cv2.imread(str(path))
    assert img is not None, f"{path} is not an image"
    if shape is not None:
        assert img.shape[:2] == shape, img.shape
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50, f"{path}: a blank picture"
    return img


def check_video(path: Path) -> None:
    cap = cv2.VideoCapture(str(path))
    try:
        assert cap.isOpened(), f"{path} does not open"
        n, first = 0, None
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            first = frame if first is None else first
            n += 1
    finally:
        cap.release()
    assert n == FRAMES and first is not None and first.shape == (540, 960, 3)


def eyesky_subprocess(argv: list[str], cwd: Path) -> str:
    """``.venv/bin/eyesky ARGV`` as the README types it; its stdout."""
    exe = ROOT / ".venv" / "bin" / "eyesky"
    if not exe.is_file():
        pytest.fail(f"{exe} missing: the README's commands need the installed entry point")
    p = subprocess.run(
        [str(exe), *argv], cwd=cwd, capture_output=True, text=True, timeout=600, check=False
    )
    assert p.returncode == 0, f"eyesky {' '.join(argv)} exited {p.returncode}: {p.stderr[-2000:]}"
    return p.stdout


def test_readme_walkthrough_runs_end_to_end(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    cmds = walkthrough()
    assert [c[0] for c in cmds] == [
        "simulate",
        "run",
        "eval",
        "overlay",
        "view",
        "reoptimize",
        "eval",
        "bench",
    ]
    printed: dict[str, str] = {}
    for argv in cmds:
        if argv[0] == "eval":
            printed[argv[1]] = eyesky_subprocess(argv, tmp_path)
            continue
        code = main(["-q", *argv])
        assert code == 0, f"eyesky {' '.join(argv)}: {capsys.readouterr().err}"

    # simulate: "a flight with gt/"
    flight = tmp_path / "flight"
    assert (flight / "flight.yaml").is_file() and (flight / "telemetry.tlog").stat().st_size > 0
    assert len(list((flight / "frames").iterdir())) == FRAMES
    gt = np.loadtxt(flight / "gt" / "gt.txt", delimiter=",", ndmin=2)
    assert gt.shape[1] >= 6 and gt[:, 0].max() == FRAMES

    online = check_eval(printed["out"], "out")
    batch = check_eval(printed["out_batch"], "out_batch")
    # reoptimize re-solves the localisation only: the tracks and their scores are the same.
    assert batch["idf1"] == online["idf1"] and batch["pred_ids"] == online["pred_ids"]
    assert abs(batch["error"] - online["error"]) < 0.5  # measured 2.62 against 2.52

    check_run_folder(tmp_path / "out", online["pred_ids"])
    check_run_folder(tmp_path / "out_batch", online["pred_ids"])
    s = read_json(tmp_path / "out_batch" / "summary.json")
    assert Path(s["source_run"]).resolve() == (tmp_path / "out").resolve()
    check_video(tmp_path / "out" / "overlay.mp4")
    check_image(tmp_path / "out" / "map.png", (720, 1280))

    # bench localization: table2.md with the paper's rows and ours, and table2.png.
    t2 = tables((tmp_path / "table2" / "table2.md").read_text())
    absolute = t2["grass: absolute"]
    assert [next(iter(r.values())) for r in absolute] == list(TABLE2_METHODS)
    assert list(absolute[0])[1:] == ["overall", "≤10 m", "≤25 m", ">25 m", "level", "raised",
                                     "coverage"]  # fmt: skip
    for r in absolute:
        mean, _ = mean_std(r["overall"])
        # Measured 2.26-2.62 m for the five methods, coverage 96.6-99.4 %.
        assert 1.5 < mean < 3.8, r
        assert percent(r["coverage"]) > 90.0, r
    # The bench simulates and runs the same flight with the same settings as the walkthrough:
    # its joint rows are the eval's figures.
    assert mean_std(row(absolute, "Joint online")["overall"])[0] == pytest.approx(
        online["error"], abs=0.05
    )
    assert mean_std(row(absolute, "Joint offline")["overall"])[0] == pytest.approx(
        batch["error"], abs=0.05
    )
    relative = t2["grass: relative to the camera"]
    for name in TABLE2_METHODS:
        assert (
            mean_std(row(relative, name)["overall"])[0]
            < mean_std(row(absolute, name)["overall"])[0]
        )
    check_image(tmp_path / "table2" / "table2.png")
