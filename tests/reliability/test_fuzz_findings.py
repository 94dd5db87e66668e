"""Issue 14: the inputs ``python -m benchmarks.fuzz`` found mishandled, each now one line naming
the file (or read right), and the benchmark's own rule for handled and mishandled."""

from __future__ import annotations

import json
import logging
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from eyesky.config import load_config
from eyesky.errors import DetectionsError, EyeskyError, FlightError, TelemetryError
from eyesky.io.detections import read_detections
from eyesky.io.importers.dji_srt import read_srt
from eyesky.io.importers.intrinsics import read_intrinsics
from eyesky.io.importers.ulog import read_ulog
from eyesky.io.outputs import read_objects_3d, read_tum


def _one_line(e: pytest.ExceptionInfo[EyeskyError], path: Path) -> str:
    msg = str(e.value)
    assert "\n" not in msg and len(msg) < 1000 and msg.startswith(str(path)), msg
    return msg


# --- COCO: an image id that is a list or an object (TypeError: unhashable type) -------------


def test_coco_image_id_an_object(tmp_path):
    p = tmp_path / "d.json"
    images = [{"id": {"a": 1}, "file_name": "f_1.jpg"}]
    p.write_text(json.dumps({"images": images, "annotations": []}))
    with pytest.raises(DetectionsError, match="image 1: 'id' must be a number or a string") as e:
        read_detections(p, "coco", allow_empty=True)
    _one_line(e, p)


def test_coco_annotation_image_id_a_list(tmp_path):
    p = tmp_path / "d.json"
    images = [{"id": 1, "file_name": "f_1.jpg"}]
    anns = [{"image_id": [1], "bbox": [1, 2, 3, 4], "category_id": 1}]
    p.write_text(json.dumps({"images": images, "annotations": anns}))
    with pytest.raises(DetectionsError, match="annotation 1: 'image_id' must be a number") as e:
        read_detections(p, "coco")
    _one_line(e, p)


# --- config: an unknown estimator key listed all 68 keys, a 1.2 kB line ---------------------


def test_unknown_key_message_short(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump({"estimator": {"window_s": 5}}))
    with pytest.raises(EyeskyError, match="unknown key 'estimator.window_s'") as e:
        load_config(p)
    assert len(_one_line(e, p)) < 300


def test_unknown_key_suggests_the_closest(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump({"estimator": {"drone_max_sped": 5}}))
    with pytest.raises(EyeskyError, match="closest: drone_max_speed"):
        load_config(p)


def test_few_known_keys_still_listed(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump({"tnt": {"cluster": {"link_p0": 1}}}))
    with pytest.raises(EyeskyError, match=r"\(known: .*p0"):
        load_config(p)


# --- DJI SRT: a position off the globe (a lost decimal point) was returned as read ----------

SRT_BLOCK = """{k}
00:00:0{s},000 --> 00:00:0{e},000
F/5.6, SS 400, ISO 100, EV 0, GPS ({lon}, -34.237922, 15), HOME (-58.847509, -34.232707, \
-57.98m), D 698.70m, H 85.80m, H.S 0.00m/s, V.S 0.00m/s, F.PRY (2.7°, -7.0°, 110.1°), \
G.PRY (-24.4°, 0.0°, 110.4°)
"""


def test_srt_position_off_the_globe_skipped(tmp_path, caplog):
    p = tmp_path / "t.srt"
    lons = ["-58.851745", "-5859816.6", "-58.851723", "-58.851700"]
    p.write_text(
        "\n".join(SRT_BLOCK.format(k=k + 1, s=k, e=k + 1, lon=x) for k, x in enumerate(lons))
    )
    with caplog.at_level(logging.WARNING):
        track = read_srt(p)
    assert [b.index for b in track.blocks] == [1, 3, 4]
    assert all(abs(b.lon) <= 180 and abs(b.lat) <= 90 for b in track.blocks)
    assert "1 blocks without a GPS position skipped" in caplog.text


# --- intrinsics: an empty .yml made cv2.FileStorage raise a SystemError ---------------------


def test_intrinsics_empty_yml(tmp_path):
    p = tmp_path / "k.yml"
    p.write_bytes(b"")
    with pytest.raises(FlightError, match="not an OpenCV calibration") as e:
        read_intrinsics(p)
    _one_line(e, p)


def test_intrinsics_yaml_root_a_list(tmp_path):
    p = tmp_path / "k.yml"
    p.write_text("%YAML:1.0\n---\n- 1\n- 2\n")  # cv2.error: isMap() asserted
    with pytest.raises(FlightError, match="not an OpenCV calibration") as e:
        read_intrinsics(p)
    _one_line(e, p)


def test_intrinsics_nul_bytes_refused_before_cv2_hangs(tmp_path):
    # cv2.FileStorage loops in C on this header (no signal stops it): a subprocess, so the
    # old hang fails the test instead of hanging it.
    p = tmp_path / "k.yml"
    p.write_bytes(
        b"%YAML:\x00\x001.0\nimages:\n  -!lLeft00left\x00\x0003.jpg\n  -\x00\x00l06fet.j\n"
        b"pg  - left14.jpg\n"
    )  # what benchmarks.fuzz made of the chessboard calibration.yml
    code = (
        "import sys; from eyesky.io.importers.intrinsics import read_intrinsics\n"
        "try: read_intrinsics(sys.argv[1])\n"
        "except Exception as e: print(type(e).__name__, e)"
    )
    try:
        r = subprocess.run(
            [sys.executable, "-c", code, str(p)], capture_output=True, text=True, timeout=60
        )
    except subprocess.TimeoutExpired:
        pytest.fail("read_intrinsics still reading after 60 s: a hang")
    assert r.stdout.startswith(f"FlightError {p}: holds NUL bytes"), r.stdout + r.stderr


# --- ULog: pyulog looped forever on a message running past the end of the file ------------


def test_ulog_message_past_the_end_is_an_error_not_a_hang(tmp_path):
    # The header, then a message of 20000 bytes (corrupt: over 10000) with one byte too few
    # after it: pyulog reads 19999, seeks back 20002 and lands on the same header again.
    p = tmp_path / "t.ulg"
    p.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8) + struct.pack("<HB", 20000, 0) + bytes(19999))

    def hung(signum, frame):
        raise AssertionError("read_ulog still reading after 30 s: a hang")

    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(30)  # turns the old hang into a failure, no more
    try:
        with pytest.raises(TelemetryError, match="cannot parse as a PX4 ULog .*loops") as e:
            read_ulog(p)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    _one_line(e, p)


# --- objects_3d.csv: bytes that are not UTF-8 (UnicodeDecodeError) --------------------------


def test_objects_3d_not_utf8(tmp_path):
    p = tmp_path / "objects_3d.csv"
    p.write_bytes(b"frame,id,class,east,north,up\n1,3,car,1.0,2.0,\xd0\x003.0\n")
    with pytest.raises(EyeskyError, match="not UTF-8 text") as e:
        read_objects_3d(p)
    _one_line(e, p)


def test_objects_3d_still_read(tmp_path):
    p = tmp_path / "objects_3d.csv"
    p.write_text("frame,id,class,east,north,up\r\n1,3,car,1.0,2.0,3.0\r\n")
    assert read_objects_3d(p)[(1, 3)][0] == "car"


# --- camera.tum: a quaternion of zero length became NaN -------------------------------------


def test_tum_zero_quaternion(tmp_path):
    p = tmp_path / "camera.tum"
    p.write_text("# t x y z qx qy qz qw\n0 1 2 3 0 0 0 1\n0.1 1 2 3 0 0 0 0\n")
    with pytest.raises(EyeskyError, match="pose 2: quaternion qx qy qz qw of zero length") as e:
        read_tum(p)
    _one_line(e, p)


# --- the benchmark's classification ---------------------------------------------------------


def test_classify(fuzz, tmp_path):
    p = tmp_path / "d.txt"
    p.write_text("x")

    def raises(e: BaseException):
        def read():
            raise e

        return read

    assert fuzz.classify(lambda: 1, p) == ("ok", "")
    assert fuzz.classify(raises(DetectionsError(p, "bad")), p) == ("error", f"{p}: bad")
    assert fuzz.classify(raises(DetectionsError(tmp_path, "bad")), p)[0] == "error"  # its folder
    outcome, reason = fuzz.classify(raises(DetectionsError("/elsewhere", "bad")), p)
    assert outcome == "mishandled" and "not naming the file" in reason
    outcome, reason = fuzz.classify(raises(DetectionsError(p, "two\nlines")), p)
    assert outcome == "mishandled" and "not one line" in reason
    outcome, reason = fuzz.classify(raises(DetectionsError(p, "x" * 2000)), p)
    assert outcome == "mishandled" and "over 1000 characters" in reason
    outcome, reason = fuzz.classify(raises(KeyError("k")), p)
    assert outcome == "mishandled" and reason.startswith("KeyError at test_fuzz_findings.py:")
    assert fuzz.kind_of(reason) == reason.split(": ", 1)[0]
    outcome, reason = fuzz.classify(lambda: np.nan, p, check=lambda v: "nan" if v != v else None)
    assert (outcome, reason) == ("mishandled", "bad result: nan")
    outcome, reason = fuzz.classify(lambda: time.sleep(5), p, timeout_s=0.05)
    assert outcome == "mishandled" and reason.startswith("timeout")


def test_an_opencv_file_its_parser_loops_on_is_stopped(tmp_path, monkeypatch):
    """benchmarks.fuzz: cv2.FileStorage loops forever in C on this one (a damaged list after
    "%Y%YAML:1.5"); it is parsed in a child process that is killed after the time limit."""
    import eyesky.io.importers.intrinsics as intrinsics

    monkeypatch.setattr(intrinsics, "OPENCV_TIMEOUT_S", 5.0)
    p = tmp_path / "calib.yml"
    p.write_bytes(
        b"%Y%YAML:1.5\n  - \xffeft08.g\n  - left09g  \n.pj- left1\n"
        b"  - le\xb1tRA_ID, MODHOLE 280 4640 \xcc\xcf\xcc\xd1\xca\xd1\x95\x8fgjpg"
    )
    t0 = time.monotonic()
    with pytest.raises(FlightError, match="OpenCV's parser did not finish in 5 s") as e:
        read_intrinsics(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)
    assert time.monotonic() - t0 < 30.0
