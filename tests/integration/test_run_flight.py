"""Whole flights: simulate -> run -> eval, with error bounds, and what a broken flight does."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from eyesky.cli.main import main
from eyesky.evaluation.run import evaluate_run
from eyesky.io.outputs import read_json, read_measurements, read_objects, read_tum
from eyesky.pipeline import run_flight
from eyesky.sim import simulate_flight


@pytest.fixture(scope="module")
def small_flight(tmp_path_factory):
    root = tmp_path_factory.mktemp("flight")
    simulate_flight(root / "grass", scene="grass", seed=3, frames=45, width=480, height=270)
    return root / "grass"


@pytest.fixture(scope="module")
def sloped_flight(tmp_path_factory):
    """150 frames of the grass scene (rolling ground): long enough for the ground stage to
    observe planes and for the joint estimator's ground to matter."""
    root = tmp_path_factory.mktemp("sloped")
    simulate_flight(root / "grass", scene="grass", seed=3, frames=150, width=480, height=270)
    return root / "grass"


def test_run_and_score_a_simulated_flight(sloped_flight, tmp_path):
    """The default run (VO, ground planes, TNT, joint estimator) against the truth, and against
    the paper's flat-ground back-projection on the same flight and tracks.

    Measured (grass seed 3, 150 frames, 480x270): joint 1.98 m absolute / 0.98 m relative to
    the camera, flat 2.48 / 1.48, joint without ground observations 2.63 / 2.19; coverage 0.976,
    MOTA 0.782, IDF1 0.894, camera RMSE 1.37 m; 54 plane observations, VO on 128 of 150
    frames.  The bounds sit at about 1.5x those figures, and the comparison with flat fails if
    the localiser is flat (ratio 1.0) or the ground observations are off (relative 2.19 m).
    Measured again at 03c17d4: joint 1.63 / 1.01 m, coverage 0.893 (0.901 before the simulator
    stopped writing boxes under 1 px: five fewer ground-truth rows change the detections, so
    the tracks); the coverage bound is 0.85, below that spread.
    """
    out = tmp_path / "run"
    progress = []
    result = run_flight(
        sloped_flight, out, progress=lambda d, n, info: progress.append((d, n, info))
    )
    assert result.complete and result.frames_done == 150 and progress[-1][:2] == (150, 150)
    info = progress[-1][2]  # the bar's postfix: objects in view, each stage's share of the time
    assert {"objects", "read", "vo", "ground", "track", "loc", "write"} <= set(info), info
    summary = read_json(out / "summary.json")
    assert summary["status"] == "complete" and summary["frames_done"] == 150
    assert summary["components"]["localizer"] == "joint" and summary["mode"] == "online"
    assert summary["fps"]["end_to_end"] > 0 and "tracking" in summary["timings_s"]
    assert summary["estimator"]["recoveries"] == 0
    assert len(read_tum(out / "camera.tum")) == 150
    measurements = list(read_measurements(out / "measurements.jsonl"))
    assert len(measurements) == 150
    # The frontend ran: VO on most frames, planes observed under the objects.
    assert sum(m["vo"] is not None for m in measurements) >= 100
    assert sum(len(m["ground"]) for m in measurements) >= 20
    assert any(t[9] != 0 for m in measurements for t in m["tracks"])  # objects off region 0
    objs = read_objects(out / "objects.csv")
    assert objs and all(o.geodetic is not None for o in objs)  # the sim logs GPS
    assert np.mean([np.isfinite(o.sigma).all() for o in objs]) > 0.8
    ground = read_json(out / "ground.json")
    assert ground["model"] == "local_planes" and len(ground["planes"]) >= 2

    report = evaluate_run(out, sloped_flight)
    loc = report.localization
    assert loc.coverage[0] > 0.85
    assert loc.absolute.overall.mean < 3.0 and loc.relative.overall.mean < 1.5
    assert report.mot.mota > 0.7 and report.mot.idf1 > 0.8
    assert report.trajectory["none"].rmse < 2.1  # the joint camera: GPS + baro + VO
    text = report.to_markdown()
    assert "overall" in text and "HOTA" in text

    flat_cfg = tmp_path / "flat.yaml"
    flat_cfg.write_text("localizer:\n  method: flat\n")
    assert (
        main(
            [
                "-q",
                "run",
                str(sloped_flight),
                "--out",
                str(tmp_path / "flat"),
                "--config",
                str(flat_cfg),
            ]
        )
        == 0
    )
    flat = evaluate_run(tmp_path / "flat", sloped_flight).localization
    assert read_json(tmp_path / "flat" / "ground.json")["model"] == "flat"
    assert flat.coverage[0] == pytest.approx(loc.coverage[0], abs=0.02)  # the same tracks
    # Joint with the ground beats flat back-projection, camera-relative (measured 0.66).
    assert loc.relative.overall.mean < 0.8 * flat.relative.overall.mean
    assert loc.absolute.overall.mean < flat.absolute.overall.mean


def test_cli_run_eval_and_a_corrupt_frame_keeps_what_was_done(small_flight, tmp_path, capsys):
    flight = tmp_path / "flight"
    shutil.copytree(small_flight, flight)
    frames = sorted((flight / "frames").iterdir())
    frames[30].write_bytes(b"broken")  # frame 31
    code = main(["-q", "run", str(flight), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 1 and err.count("\n") == 0 and frames[30].name in err
    summary = read_json(tmp_path / "run" / "summary.json")
    assert summary["status"] == "failed" and summary["frames_done"] == 30
    assert frames[30].name in summary["error"]
    # The 30 frames done before the failure are on disk.
    assert len(read_tum(tmp_path / "run" / "camera.tum")) == 30
    tracks = np.loadtxt(tmp_path / "run" / "tracks.txt", delimiter=",", usecols=0, ndmin=1)
    assert tracks.max() <= 30


def test_empty_detections_and_missing_telemetry(small_flight, tmp_path, capsys):
    flight = tmp_path / "flight"
    shutil.copytree(small_flight, flight)
    (flight / "detections.txt").write_text("")
    result = run_flight(flight, tmp_path / "run")
    assert result.complete and result.tracks == 0
    (flight / "telemetry.tlog").unlink()
    code = main(["-q", "run", str(flight), "--out", str(tmp_path / "run2")])
    err = capsys.readouterr().err
    assert code == 1 and "telemetry.tlog" in err and "Traceback" not in err


def test_reoptimize_a_recorded_run_without_its_video(small_flight, tmp_path, capsys):
    flight = tmp_path / "flight"
    shutil.copytree(small_flight, flight)
    run_flight(flight, tmp_path / "run")
    shutil.rmtree(flight / "frames")  # the video is not needed any more
    code = main(["-q", "reoptimize", str(tmp_path / "run"), "--out", str(tmp_path / "re")])
    assert code == 0, capsys.readouterr().err
    summary = read_json(tmp_path / "re" / "summary.json")
    assert summary["status"] == "complete" and summary["frames_written"] == 45
    assert summary["seconds_per_minute_of_flight"] > 0
    assert len(read_tum(tmp_path / "re" / "camera.tum")) == 45
    objs = read_objects(tmp_path / "re" / "objects.csv")
    assert objs and all(np.isfinite(o.sigma).all() for o in objs)  # batch marginals
    report = evaluate_run(tmp_path / "re", small_flight)
    # Measured: 1.52 m absolute, camera RMSE 1.05 m, coverage 0.99 (bounds ~1.5x).
    assert report.localization.coverage[0] > 0.9
    assert report.localization.absolute.overall.mean < 2.3
    assert report.trajectory["none"].rmse < 1.6
    # The same folder in and out is refused; a run without measurements is a clear error.
    assert main(["-q", "reoptimize", str(tmp_path / "re"), "--out", str(tmp_path / "re")]) == 1
    (tmp_path / "re" / "measurements.jsonl").write_text("")
    assert main(["-q", "reoptimize", str(tmp_path / "re"), "--out", str(tmp_path / "x")]) == 1
    assert "holds no measurements" in capsys.readouterr().err


def test_joint_online_and_offline_runs(small_flight, tmp_path, capsys):
    cfg = tmp_path / "joint.yaml"
    cfg.write_text("localizer:\n  method: joint\n")
    reports = {}
    for mode in ("online", "offline"):
        out = tmp_path / mode
        args = ["-q", "run", str(small_flight), "--out", str(out), "--config", str(cfg)]
        assert main(args + (["--offline"] if mode == "offline" else [])) == 0
        summary = read_json(out / "summary.json")
        assert summary["status"] == "complete" and summary["frames_written"] == 45
        assert summary["mode"] == ("offline (batch LM)" if mode == "offline" else "online")
        if mode == "online":  # the compass's yaw bias, as estimated (a few degrees at most)
            assert abs(summary["estimator"]["yaw_bias_deg"]) < 5.0
        ms = list(read_measurements(out / "measurements.jsonl"))
        assert sum(len(m["gps_velocity"]) for m in ms) >= 6  # 5 Hz fixes over 1.5 s
        assert len(read_tum(out / "camera.tum")) == 45  # every frame, keyframe or not
        objs = read_objects(out / "objects.csv")
        with_sigma = np.mean([np.isfinite(o.sigma).all() for o in objs])
        # Offline: every marginal. Online: marginals every covariance_every_s (0.5 s), so an
        # object's first keyframes may have none yet.
        assert objs and with_sigma >= (1.0 if mode == "offline" else 0.8)
        reports[mode] = evaluate_run(out, small_flight)
        assert reports[mode].localization.coverage[0] > 0.9
    on, off = (reports[m].localization.absolute.overall.mean for m in ("online", "offline"))
    assert on < 2.3 and off < 2.3  # measured 1.53 and 1.52 m
    assert off <= on * 1.1  # batch over the whole flight is not worse than the window
    assert "offline (batch LM)" in (tmp_path / "offline" / "summary.json").read_text()


def test_an_unexpected_error_mid_run_is_recorded_and_what_was_done_kept(
    small_flight, tmp_path, monkeypatch
):
    from eyesky.tracking.stage import Tracker

    step = Tracker.step

    def failing(self, dets, image):
        if self._k == 20:
            raise RuntimeError("a bug at frame 21")
        return step(self, dets, image)

    monkeypatch.setattr(Tracker, "step", failing)
    with pytest.raises(RuntimeError):
        run_flight(small_flight, tmp_path / "run")
    summary = read_json(tmp_path / "run" / "summary.json")
    assert summary["status"] == "failed" and summary["frames_done"] == 20
    assert summary["error"] == "RuntimeError: a bug at frame 21"
    # The 20 frames before it: the tracker's and the window's frames were flushed.
    assert summary["frames_written"] == 20 and len(read_tum(tmp_path / "run" / "camera.tum")) == 20
