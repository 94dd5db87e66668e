"""``eyesky import``: DJI SRT, PX4 ULog, ArduPilot .bin / .tlog and calibration files, each
read from real files (../shared/data) and written as a flight folder eyesky loads back."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from eyesky.cli.main import main
from eyesky.errors import FlightError, TelemetryError
from eyesky.io.flight import frame_telemetry, load_flight
from eyesky.io.importers import ImportOptions, import_flight, read_intrinsics, read_srt
from eyesky.io.telemetry import load_telemetry
from eyesky.io.tlog_writer import TlogWriter, pressure_at_altitude

# file: (blocks, one block per frame, first block's lat, lon, height above take-off)
DJI = {
    "MAVIC3.srt": (12318, True, 3.41531, -3.37440, -2.4),
    "air2s.srt": (17, True, 41.424724, 2.234156, math.nan),
    "mavic_air2.srt": (25, True, 41.420684, 2.162162, math.nan),
    "mavic_2pro_new.SRT": (8952, True, -35.080155, -60.286702, math.nan),
    "mavic_2_style.SRT": (463, False, -20.2533, 149.0251, math.nan),
    "matrice_300.srt": (381, False, 36.6146, -6.1120, 0.3),
    "mavic_mini.SRT": (117, False, 48.0771, -121.7458, 200.70),
    "p4_rtk.SRT": (55, False, -34.237922, -58.851745, 85.80),
    "mavic_pro.SRT": (468, False, -20.2533, 149.0251, 1.9),
    "old_format.SRT": (468, False, -20.2533, 149.0251, 1.9),
}


@pytest.fixture(scope="session")
def srt_dir(shared_data: Path) -> Path:
    return shared_data / "dji_srt_samples"


T0_TLOG = 1_700_000_000.0  # the hover logs' first sample [s, Unix]


def hover_tlog(path: Path, samples: int, trigger_at: int | None = None) -> Path:
    """A ``.tlog`` of ``samples`` 10 Hz rows hovering 10 m up from ``T0_TLOG``, with one
    CAMERA_TRIGGER at row ``trigger_at`` (None: none)."""
    with TlogWriter(path) as w:
        for i in range(samples):
            t = T0_TLOG + 0.1 * i
            w.baro(t, pressure_at_altitude(10.0, 1013.25))
            w.attitude(t, 0.0, 0.0, 0.5)
            w.gps(t, 47.0, 8.0, 500.0, 10.0)
            if i == trigger_at:
                w.camera_trigger(t, 1)
    return path


def make_video(path: Path, frames: int, fps: float, size=(160, 96)) -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert w.isOpened()
    for k in range(frames):
        img = np.full((size[1], size[0], 3), 80, np.uint8)
        cv2.circle(img, (10 + 3 * k % size[0], size[1] // 2), 6, (255, 255, 255), -1)
        w.write(img)
    w.release()
    return path


@pytest.mark.parametrize("name", sorted(DJI))
def test_every_dji_model_reads(srt_dir, name):
    n, per_frame, lat, lon, height = DJI[name]
    track = read_srt(srt_dir / name)
    assert len(track) == n and track.per_frame == per_frame
    b = track.blocks[0]
    assert (b.lat, b.lon) == pytest.approx((lat, lon), abs=1e-9)
    if math.isnan(height):
        assert math.isnan(b.rel_alt)
    else:
        assert b.rel_alt == pytest.approx(height)
    t = track.t
    assert np.all(np.diff(t) > 0) and np.all(np.isfinite(t))
    # Frame-to-time sync: one block per frame at the video's frame interval, else ~1 s.
    assert track.interval == pytest.approx(
        {"MAVIC3.srt": 0.02, "air2s.srt": 0.033, "mavic_air2.srt": 0.017}.get(
            name, 0.04 if name == "mavic_2pro_new.SRT" else 1.0
        ),
        abs=0.002,
    )


def test_dji_fields_by_layout(srt_dir):
    m3 = read_srt(srt_dir / "MAVIC3.srt").blocks[0]
    assert (
        m3.abs_alt == pytest.approx(0.401) and m3.wall.isoformat() == "2021-12-25T12:27:52.373000"
    )
    assert read_srt(srt_dir / "air2s.srt").blocks[0].abs_alt == 117.0
    p4 = read_srt(srt_dir / "p4_rtk.SRT").blocks[1]
    assert p4.gimbal == (-24.4, 0.0, 110.5) and p4.aircraft == (3.0, -19.9, 110.3)
    assert p4.home == (-34.232707, -58.847509, -57.98) and p4.satellites == 15
    pro = read_srt(srt_dir / "mavic_pro.SRT").blocks[0]
    assert pro.home == pytest.approx((-20.2532, 149.0251, math.nan), nan_ok=True)
    assert pro.t == 1.0  # its first block covers 00:00:01 -> 00:00:02
    m300 = read_srt(srt_dir / "matrice_300.srt").blocks[6]
    assert m300.rel_alt == 13.7 and m300.abs_alt == 0.0  # GPS(lat,lon,altM) BAROMETER:13.7M
    assert read_srt(srt_dir / "old_format.SRT").blocks[0].rel_alt == 1.9  # Hb:1.9


def test_damaged_dji_files_give_one_clear_line(srt_dir, tmp_path, capsys, caplog):
    video = make_video(tmp_path / "v.mp4", 20, 1.0)
    code = main(
        [
            "import",
            "dji",
            str(video),
            str(srt_dir / "broken_empty.SRT"),
            "--out",
            str(tmp_path / "f1"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and "broken_empty.SRT: empty SRT file" in err
    with caplog.at_level(logging.WARNING, logger="eyesky"):
        track = read_srt(srt_dir / "broken_incomplete.SRT")
    assert len(track) == 19  # the intact blocks; the cut 20th is dropped
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 1 and "broken_incomplete.SRT: the last block is cut short" in msgs[0]
    with pytest.raises(TelemetryError, match="no block with a GPS position"):
        bad = tmp_path / "x.srt"
        bad.write_text("1\n00:00:00,000 --> 00:00:01,000\nhello\n")
        read_srt(bad)


def test_dji_import_gives_the_srt_at_each_frame(srt_dir, tmp_path):
    """p4_rtk: 55 one-second blocks; a 1 fps video of 55 frames; gimbal angles per frame."""
    video = make_video(tmp_path / "v.mp4", 55, 1.0)
    r = import_flight(
        "dji", video, srt_dir / "p4_rtk.SRT", tmp_path / "f", ImportOptions(hfov_deg=84)
    )
    assert r.frames == 55 and r.notes[-1].startswith("attitude: the gimbal")
    flight = load_flight(tmp_path / "f")
    assert flight.manifest.mount.mode == "fixed" and flight.manifest.baro.reference == 1013.25
    ft = frame_telemetry(flight, 55, 1.0)
    blocks = read_srt(srt_dir / "p4_rtk.SRT").blocks
    for k in (0, 10, 54):
        b = blocks[k]
        assert ft.baro_alt[k] == pytest.approx(b.rel_alt, abs=0.02)  # H, through a pressure
        pitch, roll, yaw = b.gimbal
        cam = ft.state(k).world_R_cam[:, 2]  # the optical axis in ENU
        assert math.degrees(math.asin(cam[2])) == pytest.approx(pitch, abs=0.05)
        heading = math.degrees(math.atan2(cam[0], cam[1])) % 360.0
        assert heading == pytest.approx(yaw % 360.0, abs=0.05)
    gps = flight.telemetry.gps
    lat = gps.values[:, gps.columns.index("lat")]
    lon = gps.values[:, gps.columns.index("lon")]
    assert lat[10] == pytest.approx(blocks[10].lat, abs=1e-7)
    assert lon[10] == pytest.approx(blocks[10].lon, abs=1e-7)
    assert flight.telemetry.home.lat == -34.232707  # the SRT's HOME
    assert flight.telemetry.gps_velocity is None  # the SRT gives none; none is made up


def test_dji_per_frame_srt_checks_the_frame_count(srt_dir, tmp_path, caplog):
    ok = import_flight(
        "dji",
        make_video(tmp_path / "a.mp4", 17, 30.0),
        srt_dir / "air2s.srt",
        tmp_path / "a",
        ImportOptions(ground_alt=100.0),
    )
    assert not any("frame blocks" in n for n in ok.notes)
    tel = load_flight(tmp_path / "a").telemetry
    assert tel.baro.values[0, 0] == pytest.approx(17.0, abs=0.02)  # 117 m - ground 100 m
    assert tel.home.alt == 100.0
    bad = import_flight(
        "dji",
        make_video(tmp_path / "b.mp4", 25, 30.0),
        srt_dir / "air2s.srt",
        tmp_path / "b",
        ImportOptions(),
    )
    assert "the SRT has 17 frame blocks but the video 25 frames" in bad.notes


def test_ulog_import(shared_data, tmp_path):
    from pyulog import ULog

    path = shared_data / "px4_pymavlink_log_fixtures" / "pyulog_sample_log_small.ulg"
    video = make_video(tmp_path / "v.mp4", 10, 5.0)
    code = main(["import", "ulog", str(video), str(path), "--out", str(tmp_path / "x")])
    assert code == 1  # no camera trigger in this log: --first-frame-time is needed
    r = import_flight("ulog", video, path, tmp_path / "f", ImportOptions(first_frame_time=22.0))
    ulog = ULog(str(path))
    gps = ulog.get_dataset("vehicle_gps_position").data
    offset = np.median(gps["time_utc_usec"] * 1e-6 - gps["timestamp"] * 1e-6)
    assert r.first_frame_time == pytest.approx(22.0 + offset, abs=1e-6)  # on the unix clock
    tel = load_flight(tmp_path / "f").telemetry
    air = ulog.get_dataset("vehicle_air_data").data
    assert len(tel.baro) == len(air["timestamp"]) == 120
    assert tel.baro.values[:, 1] == pytest.approx(air["baro_pressure_pa"] / 100.0, abs=1e-3)
    assert len(tel.gps) == 32 and len(tel.attitude) == 1298
    assert tel.home.lat == pytest.approx(63.4170, abs=1e-3)  # Trondheim (the log's README)
    assert tel.home.lon == pytest.approx(10.4082, abs=1e-3)
    # Attitude: the quaternion's yaw, as ZYX Euler.
    att = ulog.get_dataset("vehicle_attitude").data
    w, x, y, z = (att[f"q[{i}]"][0] for i in range(4))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    assert tel.attitude.values[0, 2] == pytest.approx(yaw, abs=1e-6)


def test_bin_import_on_real_ardupilot_logs(shared_data, tmp_path, capsys):
    video = make_video(tmp_path / "v.mp4", 10, 5.0)
    logs = sorted((shared_data / "ardupilot_erle_flight_logs").glob("*.[bB][iI][nN]"))
    assert len(logs) == 6
    for k, log in enumerate(logs):
        code = main(["import", "bin", str(video), str(log), "--out", str(tmp_path / f"n{k}")])
        err = capsys.readouterr().err
        assert code == 1 and "no camera trigger" in err and err.count("\n") == 1
        out = tmp_path / f"f{k}"
        t1 = load_telemetry(log).start + 1.0  # inside the log: no overlap is an error
        r = import_flight("bin", video, log, out, ImportOptions(first_frame_time=t1))
        assert r.first_frame_time == t1
        assert (out / "telemetry.bin").read_bytes() == log.read_bytes()
        flight = load_flight(out)
        assert flight.telemetry.baro is not None and flight.telemetry.attitude is not None


def test_tlog_import_syncs_on_the_camera_trigger(tmp_path):
    log = hover_tlog(tmp_path / "in.tlog", 50, trigger_at=12)
    video = make_video(tmp_path / "v.mp4", 10, 10.0)
    r = import_flight("tlog", video, log, tmp_path / "f", ImportOptions(hfov_deg=70))
    assert r.sync == "first camera trigger"
    assert r.first_frame_time == pytest.approx(load_telemetry(log).camera_triggers[0])
    assert r.first_frame_time == pytest.approx(T0_TLOG + 1.2, abs=1e-5)
    assert main(["import", "tlog", str(video), str(log), "--out", str(tmp_path / "f")]) == 1


def test_intrinsics_files(tmp_path):
    k = np.array([[800.0, 0, 639.5], [0, 805.0, 359.5], [0, 0, 1]])
    d = np.array([[-0.1, 0.01, 0.001, -0.002, 0.0]])
    fs = cv2.FileStorage(str(tmp_path / "cv.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1280)
    fs.write("image_height", 720)
    fs.write("camera_matrix", k)
    fs.write("distortion_coefficients", d)
    fs.release()
    cv = read_intrinsics(tmp_path / "cv.yaml")
    assert (cv.width, cv.height, cv.fx, cv.fy, cv.cx, cv.cy) == (1280, 720, 800, 805, 639.5, 359.5)
    assert cv.distortion == pytest.approx(tuple(d.ravel()))
    (tmp_path / "ros.yaml").write_text(
        "image_width: 640\nimage_height: 480\ncamera_name: narrow_stereo\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [500.0, 0.0, 319.5, 0.0, 501.0, 239.5, 0, 0, 1]\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.1, -0.2, 0.0, 0.0, 0.05]\n"
    )
    ros = read_intrinsics(tmp_path / "ros.yaml")
    assert (ros.width, ros.fx, ros.fy, ros.cx, ros.cy) == (640, 500, 501, 319.5, 239.5)
    assert ros.distortion == (0.1, -0.2, 0.0, 0.0, 0.05)
    (tmp_path / "cameras.txt").write_text(
        "# Camera list with one line of data per camera:\n"
        "1 OPENCV 1920 1080 1500 1501 960 540 -0.05 0.02 0.001 0.0005\n"
    )
    col = read_intrinsics(tmp_path / "cameras.txt")
    assert (col.width, col.fx, col.fy) == (1920, 1500, 1501)
    assert (col.cx, col.cy) == (959.5, 539.5)  # COLMAP's pixel centres are at +0.5
    assert col.distortion == (-0.05, 0.02, 0.001, 0.0005, 0.0)
    (tmp_path / "bad.txt").write_text("1 FISHEYE 10 10 1 2 3\n")
    with pytest.raises(FlightError, match="FISHEYE is not supported"):
        read_intrinsics(tmp_path / "bad.txt")


def test_import_with_intrinsics_and_detections(srt_dir, tmp_path, capsys):
    video = make_video(tmp_path / "v.mp4", 55, 1.0)
    (tmp_path / "cameras.txt").write_text("1 PINHOLE 160 96 150 150 80 48\n")
    dets = tmp_path / "d.txt"
    dets.write_text("1,-1,10,20,30,40,0.9,4,0,0\n2,-1,12,20,30,40,0.8,4,0,0\n")
    args = ["import", "dji", str(video), str(srt_dir / "p4_rtk.SRT"), "--out", str(tmp_path / "f")]
    extra = [
        "--intrinsics",
        str(tmp_path / "cameras.txt"),
        "--detections",
        str(dets),
        "--detections-format",
        "visdrone",
    ]
    assert main(["-q", *args, *extra]) == 0
    flight = load_flight(tmp_path / "f")
    assert (flight.camera.fx, flight.camera.cx, flight.camera.cy) == (150, 79.5, 47.5)
    assert len(flight.detections) == 2 and flight.manifest.detections.format == "visdrone"
    # The same folder again: refused without --force.
    capsys.readouterr()
    assert main([*args, *extra]) == 1 and "--force" in capsys.readouterr().err
    (tmp_path / "big.txt").write_text("1 PINHOLE 1920 1080 1500 1500 960 540\n")
    code = main([*args, "--force", "--intrinsics", str(tmp_path / "big.txt")])
    assert (
        code == 1 and "calibrated for 1920x1080 but the video is 160x96" in capsys.readouterr().err
    )


def test_import_with_yolo_coco_and_supervision_detections(srt_dir, tmp_path, capsys):
    """The same two boxes given as YOLO labels (with a names file), a COCO results list and a
    supervision CSV: each import copies them in, flight.yaml names the format, and the flight
    loads the boxes the VisDrone-MOT file gives."""
    video = make_video(tmp_path / "v.mp4", 55, 1.0)
    (tmp_path / "d.txt").write_text("1,-1,10,20,32,40,0.9,4,0,0\n3,-1,12,24,16,8,0.8,1,0,0\n")
    labels = tmp_path / "predict" / "labels"
    labels.mkdir(parents=True)
    (labels / "v_1.txt").write_text(f"0 {26 / 160} {40 / 96} {32 / 160} {40 / 96} 0.9\n")
    (labels / "v_3.txt").write_text(f"1 {20 / 160} {28 / 96} {16 / 160} {8 / 96} 0.8\n")
    (tmp_path / "data.yaml").write_text("names: {0: car, 1: person}\n")
    (tmp_path / "r.json").write_text(
        '[{"image_id": 1, "category_id": 3, "bbox": [10, 20, 32, 40], "score": 0.9},'
        ' {"image_id": 3, "category_id": 1, "bbox": [12, 24, 16, 8], "score": 0.8}]'
    )
    (tmp_path / "sv.csv").write_text(
        "x_min,y_min,x_max,y_max,class_id,confidence,tracker_id,frame_index\n"
        "10,20,42,60,2,0.9,,0\n12,24,28,32,0,0.8,,2\n"
    )
    base = ["-q", "import", "dji", str(video), str(srt_dir / "p4_rtk.SRT")]
    want = None
    cases = [
        ("visdrone", tmp_path / "d.txt", [], "detections.txt"),
        ("yolo", tmp_path / "predict", ["--detections-classes", str(tmp_path / "data.yaml")],
         "labels/"),
        ("coco", tmp_path / "r.json", [], "detections.json"),
        ("supervision", tmp_path / "sv.csv", [], "detections.csv"),
    ]  # fmt: skip
    for fmt, path, extra, name in cases:
        out = tmp_path / fmt
        args = ["--out", str(out), "--detections", str(path), "--detections-format", fmt]
        assert main([*base, *args, *extra]) == 0, capsys.readouterr().err
        flight = load_flight(out)
        assert flight.manifest.detections.format == fmt
        assert flight.manifest.detections.path == name and (out / name).exists()
        d = flight.detections
        if want is None:
            want = d
        np.testing.assert_array_equal(d.frame, want.frame)
        np.testing.assert_allclose(d.ltwh, want.ltwh, atol=1e-9)
        np.testing.assert_array_equal(d.score, want.score)
        np.testing.assert_array_equal(d.category, want.category)
    assert (tmp_path / "yolo" / "classes.yaml").is_file()  # the names file travels along
    # A bad box is one line naming the file, and no flight is left half written.
    (labels / "v_4.txt").write_text("0 0.5 0.5 0.1\n")
    args = ["--out", str(tmp_path / "bad"), "--detections", str(tmp_path / "predict")]
    assert main([*base, *args, "--detections-format", "yolo"]) == 1
    err = capsys.readouterr().err.strip()
    assert "v_4.txt: line 1: expected 'class cx cy w h [conf]'" in err and "\n" not in err
    args = ["--out", str(tmp_path / "bad2"), "--detections", str(tmp_path / "d.txt")]
    assert main([*base, *args, "--detections-classes", "coco"]) == 1
    assert "--detections-classes: is for yolo, coco and supervision" in capsys.readouterr().err


def test_yolo_labels_of_a_frames_folder_go_by_image_name(tmp_path):
    """Images counted from 0 (000000.png is frame 1): their labels (000000.txt) are that frame,
    through import and through flight.yaml."""
    log = hover_tlog(tmp_path / "in.tlog", 30)
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(6):
        cv2.imwrite(str(frames / f"{k:06d}.png"), np.full((48, 64, 3), 40 * k, np.uint8))
    labels = tmp_path / "labels"
    labels.mkdir()
    (labels / "000000.txt").write_text("2 0.5 0.5 0.25 0.5 0.7\n")
    (labels / "000004.txt").write_text("0 0.25 0.25 0.125 0.25 0.6\n")
    opts = ImportOptions(
        fps=10.0, first_frame_time=T0_TLOG, detections=labels, detections_format="yolo"
    )
    import_flight("tlog", frames, log, tmp_path / "f", opts)
    d = load_flight(tmp_path / "f").detections
    assert list(d.frame) == [1, 5] and list(d.category) == [4, 1]  # car, pedestrian
    np.testing.assert_allclose(d.ltwh, [[24, 12, 16, 24], [12, 6, 8, 12]])
