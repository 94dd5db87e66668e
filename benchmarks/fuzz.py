"""Bad input to every reader (issue 14): a bounded coverage-guided fuzz run, one target a reader.

``python -m benchmarks.fuzz [--seconds 60] [--targets ...] [--seed 0] [--out DIR]``
(needs atheris: ``pip install -c requirements.lock -e '.[fuzz]'``) feeds each reader of
:data:`TARGETS` the inputs atheris (libFuzzer) makes from its corpus for ``--seconds`` each:
detection files (MOT,
VisDrone-MOT, YOLO, COCO, supervision CSV / JSON), ``flight.yaml`` (:func:`load_manifest`),
a ``--config`` YAML, telemetry logs (.tlog, dataflash .bin, PX4 ULog, DJI SRT), camera
intrinsics, ``measurements.jsonl`` (what ``eyesky reoptimize`` reads) and the ground-truth
files (``gt.txt``, ``objects_3d.csv``, ``camera.tum``).

Each corpus is seeded from valid files: the real logs and annotations under
``shared/data/`` (:data:`DATA`, cut to ``--max-len`` bytes), a flight ``eyesky simulate``
writes (20 frames at 160x90, built once under ``--out``) and small files written here as the
tests write them.  Each input is written to a file of the target's name and read; the outcome
is

- ``ok``: the reader returned, and the result passes the target's check (finite boxes,
  increasing times: no silently wrong numbers);
- ``error``: it raised the :class:`~eyesky.errors.EyeskyError` family with a one-line message
  that names the file;
- ``mishandled``: any other exception, an EyeskyError of several lines or not naming the
  file, a result that fails the check, or a read longer than ``--timeout`` s.

Printed per target: inputs tried, ok, error, mishandled, and each distinct kind of mishandled
input (exception type and where it was raised) with its count; the first input of each kind
is saved as ``--out/TARGET/mishandled-K.*`` with its reason in ``mishandled.txt``, to replay
with ``--replay FILE ...`` (which reads the files through the target's reader and prints
each outcome).  Each target runs in its own process (libFuzzer runs until stopped: the
process stops itself after ``--seconds``); one that dies (a crash in C code, memory, a hang
``--timeout`` cannot stop) is reported as such, its last input saved.  A target atheris
cannot run is reported, not skipped.  ``--seed N`` is libFuzzer's ``-seed=N+1`` (0 there
picks one at random); the figures still vary with the machine's speed.

The default (60 s for each of the 18 targets) takes about 20 minutes on one free core.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

# Nothing of eyesky is imported at the top: a worker imports it under atheris'
# instrumentation (atheris.instrument_imports), which only sees modules imported after it.

ROOT = Path(__file__).resolve().parents[1]
#: the real data (shared/data/README.md), beside the repository or the main checkout's
DATA = next(
    (p for p in (ROOT.parent / "shared" / "data", Path("/work/shared/data")) if p.is_dir()),
    ROOT.parent / "shared" / "data",
)
#: [bytes] the longest input (seeds are cut to it): a few kB reach every branch of a parser
#: at thousands of inputs a second; a whole 1 MB log takes a second per input.
MAX_LEN = 16_384
#: [s] a read longer than this on an input of MAX_LEN bytes is a hang
TIMEOUT_S = 5.0
#: [characters] a longer message is no clear line (tests/reliability's limit too)
MAX_MESSAGE = 1000
#: mishandled inputs saved per target (the first of each kind)
KEEP = 10
#: the modules whose code atheris instruments for coverage (not pymavlink: instrumenting it
#: takes 45 s, and load_telemetry turns whatever it raises into a TelemetryError; not yaml:
#: instrumented, its pure-Python parser reads a config 4x slower)
INSTRUMENT = ["eyesky", "pyulog"]

Outcome = Literal["ok", "error", "mishandled"]


# --- classification: the benchmark's one rule ---------------------------------------------


class _Timeout(BaseException):
    """Raised in a reader by the per-input alarm; a BaseException, so that no reader's
    ``except Exception`` swallows it."""


@contextmanager
def _alarm(seconds: float) -> Iterator[None]:
    def fire(signum: int, frame: Any) -> None:
        raise _Timeout

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _raised_at(e: BaseException) -> str:
    """``file.py:123 in function`` of the innermost frame of ``e``'s traceback."""
    tb = traceback.extract_tb(e.__traceback__)
    if not tb:
        return "?"
    f = tb[-1]
    return f"{Path(f.filename).name}:{f.lineno} in {f.name}"


def classify(
    read: Callable[[], Any],
    where: Path,
    check: Callable[[Any], str | None] | None = None,
    timeout_s: float = TIMEOUT_S,
) -> tuple[Outcome, str]:
    """Run ``read()`` on an input at ``where`` (its file or folder) and say how it went.

    ``("ok", "")`` where it returned a result ``check`` accepts; ``("error", message)``
    where it raised an EyeskyError of one line starting with a path at or under ``where``
    ('names the file'); else ``("mishandled", reason)``, the reason starting with the kind
    (``TypeError at detections.py:81 in f``, ``timeout``, ``bad result``, ...).
    """
    from eyesky.errors import EyeskyError

    t0 = time.perf_counter()
    try:
        with _alarm(timeout_s):
            result = read()
    except _Timeout:
        return "mishandled", f"timeout: still reading after {timeout_s:g} s"
    except EyeskyError as e:
        msg = str(e)
        if "\n" in msg:
            return "mishandled", f"EyeskyError not one line: {msg[:200]!r}"
        if len(msg) > MAX_MESSAGE:
            return "mishandled", f"EyeskyError over {MAX_MESSAGE} characters: {msg[:200]!r}"
        if e.where is None or not _under(Path(e.where), where):
            return "mishandled", f"EyeskyError not naming the file: {msg[:200]!r}"
        return "error", msg
    except RecursionError as e:
        return "mishandled", f"RecursionError at {_raised_at(e)}"
    except Exception as e:
        detail = (str(e).splitlines() or [""])[0][:120]
        return "mishandled", f"{type(e).__name__} at {_raised_at(e)}: {detail}"
    if time.perf_counter() - t0 > timeout_s:  # a C loop the alarm could not interrupt
        return "mishandled", f"timeout: read took {time.perf_counter() - t0:.1f} s"
    problem = check(result) if check is not None else None
    if problem:
        return "mishandled", f"bad result: {problem}"
    return "ok", ""


def _under(p: Path, where: Path) -> bool:
    """``p`` is ``where`` or inside it (``where`` a file: also its folder, for a manifest's
    flight folder)."""
    p, where = p.resolve(), where.resolve()
    return p == where or where in p.parents or (where.is_file() and p == where.parent)


def kind_of(reason: str) -> str:
    """The kind of a mishandled reason, by which they are counted: up to the first ':'
    after the location (``TypeError at f.py:3 in g``)."""
    if reason.startswith("bad result"):
        return reason  # the checks' problems are fixed texts
    if reason.startswith("EyeskyError"):
        return reason.split(":", 1)[0]
    head, _, rest = reason.partition(" at ")
    if not rest:
        return reason.split(":", 1)[0]
    loc = rest.split(": ", 1)[0]
    return f"{head} at {loc}"


# --- result checks: no silently wrong numbers ---------------------------------------------


def _check_boxes(b: Any) -> str | None:
    import numpy as np

    if len(b) == 0:
        return None
    if not (np.all(b.frame >= 1) and np.all(np.isfinite(b.ltwh))):
        return "a frame below 1 or a box not finite"
    if not np.all(b.ltwh[:, 2:] > 0):
        return "a box without positive size"
    return None


def _check_detections(b: Any) -> str | None:
    import numpy as np

    return _check_boxes(b) or (None if np.all(np.isfinite(b.score)) else "a score not finite")


def _times_ok(t: Any) -> bool:
    import numpy as np

    t = np.asarray(t, float)
    return bool(np.all(np.isfinite(t)) and np.all(np.diff(t) > 0))


def _check_telemetry(tel: Any) -> str | None:
    import numpy as np

    for name in ("baro", "attitude", "gps", "gps_velocity", "gimbal"):
        s = getattr(tel, name)
        if s is None:
            continue
        if not _times_ok(s.t):
            return f"{name} times not finite and increasing"
        if np.any(np.isinf(s.values)):
            return f"{name} holds an infinite value"
    if tel.gps is not None:
        lat, lon = tel.gps.values[:, 3], tel.gps.values[:, 4]
        if not (np.all(np.abs(lat) <= 90) and np.all(np.abs(lon) <= 180)):
            return "a GPS fix beyond +-90 deg latitude or +-180 deg longitude"
    return None


def _check_ulog(result: Any) -> str | None:
    import numpy as np

    s, offset = result
    for name in ("baro_t", "att_t", "gps_t", "triggers"):
        if not np.all(np.isfinite(getattr(s, name))):
            return f"{name} not finite"
    return None if np.isfinite(offset) else "the clock offset is not finite"


def _check_srt(track: Any) -> str | None:
    import numpy as np

    if not _times_ok([b.t for b in track.blocks]):
        return "block times not finite and increasing"
    lat = np.array([b.lat for b in track.blocks])
    lon = np.array([b.lon for b in track.blocks])
    if not (np.all(np.abs(lat) <= 90) and np.all(np.abs(lon) <= 180)):
        return "a position beyond +-90 deg latitude or +-180 deg longitude"
    return None


def _check_manifest(m: Any) -> str | None:
    import math

    fx = m.camera.fx
    if fx is not None and not (math.isfinite(fx) and fx > 0):
        return "camera.fx not a positive number"
    if not abs(m.mount.pitch_deg) <= 360:
        return "mount.pitch_deg beyond a turn"
    return None


def _check_measurements(frames: Any) -> str | None:
    k = [m.frame for m in frames]
    t = [m.time for m in frames]
    if k != sorted(set(k)) or not _times_ok(t):
        return "frames or times not increasing"
    return None


def _check_tum(traj: Any) -> str | None:
    import numpy as np

    if not np.all(np.isfinite(traj.t)):  # unsorted is legal: evo associates by time
        return "a time not finite"
    q = np.asarray(traj.world_q_cam, float)
    if not np.all(np.isfinite(traj.world_p_cam)) or not np.all(np.isfinite(q)):
        return "a position or quaternion not finite"
    if len(q) and not np.allclose(np.linalg.norm(q, axis=1), 1.0):
        return "a quaternion not of unit length"
    return None


def _check_objects_3d(objects: Any) -> str | None:
    import numpy as np

    if not all(np.all(np.isfinite(xyz)) for _, xyz in objects.values()):
        return "a position not finite"
    return None


def _check_intrinsics(k: Any) -> str | None:
    import math

    if not all(math.isfinite(v) for v in (k.fx, k.fy, k.cx, k.cy)) or min(k.fx, k.fy) <= 0:
        return "fx, fy, cx, cy not finite, or fx, fy not positive"
    return None


# --- the targets --------------------------------------------------------------------------


def _read_mot(p: Path) -> Any:
    from eyesky.io.detections import read_detections

    return read_detections(p, "mot", allow_empty=True)


def _read_visdrone(p: Path) -> Any:
    from eyesky.io.detections import read_detections

    return read_detections(p, "visdrone", allow_empty=True)


def _read_yolo(p: Path) -> Any:
    from eyesky.io.detections import read_detections

    return read_detections(p.parent, "yolo", allow_empty=True, image_size=(960, 540))


def _read_coco(p: Path) -> Any:
    from eyesky.io.detections import read_detections

    return read_detections(p, "coco", allow_empty=True)


def _read_supervision(p: Path) -> Any:
    from eyesky.io.detections import read_detections

    return read_detections(p, "supervision", allow_empty=True)


def _read_manifest(p: Path) -> Any:
    from eyesky.io.flight import load_manifest

    return load_manifest(p.parent)


def _read_config(p: Path) -> Any:
    from eyesky.config import load_config

    return load_config(p)


def _read_telemetry(p: Path) -> Any:
    from eyesky.io.telemetry import load_telemetry

    return load_telemetry(p)


def _read_ulog(p: Path) -> Any:
    from eyesky.io.importers.ulog import read_ulog

    return read_ulog(p)


def _read_srt(p: Path) -> Any:
    from eyesky.io.importers.dji_srt import read_srt

    return read_srt(p)


def _read_intrinsics(p: Path) -> Any:
    import eyesky.io.importers.intrinsics as intrinsics

    # OpenCV's parser runs in a child killed after this (a hang is one line, within the
    # per-input limit here).
    intrinsics.OPENCV_TIMEOUT_S = 3.0
    return intrinsics.read_intrinsics(p)


def _read_measurements(p: Path) -> Any:
    from eyesky.io.outputs import read_frame_measurements

    return read_frame_measurements(p)


def _read_gt(p: Path) -> Any:
    from eyesky.io.detections import read_ground_truth

    return read_ground_truth(p)


def _read_tracks(p: Path) -> Any:
    from eyesky.io.detections import read_tracks

    return read_tracks(p)


def _read_objects_3d(p: Path) -> Any:
    from eyesky.io.outputs import read_objects_3d

    return read_objects_3d(p)


def _read_tum(p: Path) -> Any:
    from eyesky.io.outputs import read_tum

    return read_tum(p)


@dataclass(frozen=True)
class Target:
    """One reader: ``read(path)`` of an input written as ``file`` in a folder of its own;
    ``seeds``: where its corpus comes from (:func:`_seeds`); ``tokens``: a libFuzzer
    dictionary of the format's words."""

    name: str
    file: str
    read: Callable[[Path], Any]
    check: Callable[[Any], str | None] | None
    seeds: tuple[str, ...]
    tokens: tuple[str, ...] = ()
    max_len: int | None = None  # [bytes] where MAX_LEN cuts every seed short of its data


_NUMS = ("nan", "inf", "-inf", "1e400", "-1", "0", "1e-320", "0x10", "1_0", "\u2009")
_YAML = ("~", "null", "[]", "{}", "&a", "*a", "!!python/object", "<<:", ": ", "- ", "\t")
_JSON = ("null", "true", "[]", "{}", '"', "NaN", "Infinity", "-0", "1e999")
TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("mot", "d.txt", _read_mot, _check_detections, ("mot",), (",", *_NUMS)),
        Target("visdrone", "d.txt", _read_visdrone, _check_detections, ("visdrone",), _NUMS),
        Target("yolo", "video_1.txt", _read_yolo, _check_detections, ("yolo",), (" ", *_NUMS)),
        Target("coco", "d.json", _read_coco, _check_detections, ("coco",), _JSON),
        Target("sv_csv", "d.csv", _read_supervision, _check_detections, ("sv_csv",), _NUMS),
        Target("sv_json", "d.json", _read_supervision, _check_detections, ("sv_json",), _JSON),
        Target("manifest", "flight.yaml", _read_manifest, _check_manifest, ("manifest",), _YAML),
        # a YAML config is parsed at ~10 a second: 4 kB of default.yaml is enough of it
        Target("config", "c.yaml", _read_config, None, ("config",), _YAML, max_len=4096),
        Target("tlog", "t.tlog", _read_telemetry, _check_telemetry, ("tlog",)),
        Target("bin", "t.bin", _read_telemetry, _check_telemetry, ("bin",), ("\xa3\x95",)),
        # 16 kB of the PX4 sample is its header and formats only; 64 kB holds samples
        Target("ulog", "t.ulg", _read_ulog, _check_ulog, ("ulog",), max_len=65_536),
        Target("srt", "t.srt", _read_srt, _check_srt, ("srt",), ("[latitude: ", "-->", "\n\n")),
        Target("intrinsics", "k.yml", _read_intrinsics, _check_intrinsics, ("intrinsics",)),
        Target(
            "measurements", "m.jsonl", _read_measurements, _check_measurements, ("meas",), _JSON
        ),
        Target("gt", "gt.txt", _read_gt, _check_boxes, ("gt",), _NUMS),
        Target("tracks", "tracks.txt", _read_tracks, _check_boxes, ("tracks",), _NUMS),
        Target("objects_3d", "objects_3d.csv", _read_objects_3d, _check_objects_3d, ("obj3d",)),
        Target("camera_tum", "camera.tum", _read_tum, _check_tum, ("tum",), _NUMS),
    )
}


# --- seeds ----------------------------------------------------------------------------------


def _simulated(work: Path) -> Path:
    """A small flight ``eyesky simulate`` writes (kept under ``work``, built once)."""
    flight = work / "sim-flight"
    if not (flight / "gt" / "camera.tum").is_file():
        from eyesky.sim import simulate_flight

        simulate_flight(flight, frames=20, width=160, height=90)
    return flight


def _measurement_lines() -> bytes:
    import numpy as np

    from eyesky.records import (
        Category,
        FrameMeasurements,
        GroundObservation,
        RelativePose,
        TrackObservation,
    )

    out = []
    for k in (1, 2, 3):
        m = FrameMeasurements(
            frame=k,
            time=(k - 1) / 30.0,
            world_R_cam=np.eye(3),
            baro_alt=30.0,
            gps_enu=np.array([1.0, 2.0, 30.0]),
            tracks=(
                TrackObservation(
                    3, Category.CAR, np.array([10.0, 20.0]), np.array([5.0, 6, 7, 8]), 0.9, 0
                ),
            ),
            vo=RelativePose(np.eye(4), np.eye(6) * 1e-4),
            ground=(GroundObservation(0, np.array([0.0, -1.0, 0.0]), 30.0, np.eye(3) * 0.01),),
        )
        out.append(json.dumps(m.to_json()) + "\n")
    return "".join(out).encode()


_COCO_DATASET = {
    "images": [{"id": 7, "file_name": "frame_000001.jpg"}, {"id": 8, "file_name": "f_2.jpg"}],
    "annotations": [
        {"image_id": 7, "category_id": 3, "bbox": [10.5, 20, 30, 15], "score": 0.9},
        {"image_id": 8, "category_id": 1, "bbox": [100, 50, 8, 20], "iscrowd": 0},
        {"image_id": 8, "category_id": 1, "bbox": [1, 2, 3, 4], "iscrowd": 1},
    ],
    "categories": [{"id": 1, "name": "person"}, {"id": 3, "name": "car"}],
}
_COCO_RESULTS = [
    {"image_id": 1, "category_id": 3, "bbox": [10.5, 20, 30, 15], "score": 0.9},
    {"image_id": 2, "category_id": 1, "bbox": [100, 50, 8, 20], "score": 0.4},
]
_SV_CSV = (
    "x_min,y_min,x_max,y_max,class_id,confidence,tracker_id,class_name,frame_index\n"
    "10.0,20.0,40.0,35.0,2,0.91,,car,0\n"
    "100,50,108,70,0,0.4,3,person,1\n"
    "5,5,9,9,7,,,,2\n"
)
_SV_JSON = [
    {"x_min": 10, "y_min": 20, "x_max": 40, "y_max": 35, "class_id": 2, "confidence": 0.9,
     "tracker_id": None, "frame": 1},
    {"x_min": 1.5, "y_min": 2, "x_max": 8, "y_max": 9, "class_id": 0, "class_name": "person",
     "confidence": 0.3, "frame_index": 4},
]  # fmt: skip


def _seeds(source: str, work: Path) -> list[bytes]:
    """The valid files a corpus starts from (cut to MAX_LEN by the caller)."""
    d = DATA
    sim = work / "sim-flight"
    if source in {"visdrone", "manifest", "tlog", "gt", "obj3d", "tum"}:
        sim = _simulated(work)

    def files(*paths: Path) -> list[bytes]:
        return [p.read_bytes() for p in paths if p.is_file()]

    if source == "mot":
        tud = sorted((d / "motmetrics_tud_reference").rglob("*.txt"))[:4]
        return files(*tud) + [b"1,-1,10,20,30,40,0.9,-1,-1,-1\n2,-1,11,21,30,40,0.8,-1,-1,-1\n"]
    if source == "visdrone":
        return files(sim / "detections.txt")
    if source == "yolo":
        return [b"2 0.5 0.5 0.1 0.2 0.9\n0 0.1 0.1 0.05 0.05\n", b"# c cx cy w h\n5 1 1 1 1\n"]
    if source == "coco":
        return [json.dumps(_COCO_DATASET).encode(), json.dumps(_COCO_RESULTS).encode()]
    if source == "sv_csv":
        return [_SV_CSV.encode()]
    if source == "sv_json":
        return [json.dumps(_SV_JSON).encode()]
    if source == "manifest":
        return files(sim / "flight.yaml", *sorted((ROOT / "examples").rglob("flight.yaml")))
    if source == "config":
        return files(ROOT / "configs" / "default.yaml") + [b"estimator:\n  window_s: 5\n"]
    if source == "tlog":
        return files(sim / "telemetry.tlog")
    if source == "bin":
        logs = sorted((d / "ardupilot_erle_flight_logs").glob("*.[Bb][Ii][Nn]"))[:2]
        return files(d / "px4_pymavlink_log_fixtures" / "pymavlink_test.BIN", *logs)
    if source == "ulog":
        return files(d / "px4_pymavlink_log_fixtures" / "pyulog_sample_log_small.ulg")
    if source == "srt":
        return files(*sorted((d / "dji_srt_samples").glob("*.[Ss][Rr][Tt]")))
    if source == "intrinsics":
        cb = d / "opencv_samples_debian" / "chessboard"
        colmap = b"# CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n1 PINHOLE 640 480 500 500 320 240\n"
        return files(cb / "left_intrinsics.yml", cb / "calibration.yml") + [colmap]
    if source == "meas":
        return [_measurement_lines()]
    if source == "gt":
        mdmt = sorted((d / "mdmt_multidrone_mot_gt" / "gt_mot").glob("*.txt"))[:2]
        return files(sim / "gt" / "gt.txt", *mdmt)
    if source == "tracks":
        return [b"1,3,10.00,20.00,5.00,8.00,0.9000,1.000,2.000,0.000\n2,3,11,21,5,8,0.8,,,\n"]
    if source == "obj3d":
        return files(sim / "gt" / "objects_3d.csv")
    if source == "tum":
        return files(sim / "gt" / "camera.tum")
    raise ValueError(f"no seeds named {source!r}")


def _write_corpus(t: Target, work: Path, max_len: int) -> tuple[Path, int]:
    corpus = work / t.name / "corpus"
    if corpus.exists():
        shutil.rmtree(corpus)
    corpus.mkdir(parents=True)
    n = 0
    for source in t.seeds:
        for k, raw in enumerate(_seeds(source, work)):
            (corpus / f"seed-{source}-{k}").write_bytes(raw[:max_len])
            n += 1
    return corpus, n


def _write_dict(t: Target, work: Path) -> Path | None:
    """The target's tokens as a libFuzzer dictionary (``"..."`` lines, ``\\xNN`` escapes)."""
    if not t.tokens:
        return None
    p = work / t.name / "tokens.dict"

    def quoted(tok: str) -> str:
        try:
            raw = tok.encode("latin-1")  # "\xa3\x95": those two bytes
        except UnicodeEncodeError:
            raw = tok.encode("utf-8")
        return "".join(chr(b) if 32 <= b < 127 and b not in b'"\\' else f"\\x{b:02X}" for b in raw)

    p.write_text("".join(f'"{quoted(tok)}"\n' for tok in t.tokens))
    return p


# --- the worker: one target, in its own process -------------------------------------------


@dataclass
class Tally:
    """What one target's run saw; written to ``stats.json`` as it goes."""

    target: str
    tried: int = 0
    ok: int = 0
    error: int = 0
    mishandled: int = 0
    kinds: Counter[str] = field(default_factory=Counter)
    saved: list[tuple[str, str]] = field(default_factory=list)  # (file, reason)
    seconds: float = 0.0
    done: bool = False

    def add(self, outcome: Outcome, reason: str, raw: bytes, out: Path, suffix: str) -> None:
        self.tried += 1
        setattr(self, outcome, getattr(self, outcome) + 1)
        if outcome != "mishandled":
            return
        kind = kind_of(reason)
        self.kinds[kind] += 1
        if self.kinds[kind] == 1 and len(self.saved) < KEEP:
            name = f"mishandled-{len(self.saved) + 1}{suffix}"
            (out / name).write_bytes(raw)
            self.saved.append((name, reason))
            with open(out / "mishandled.txt", "a", encoding="utf-8") as f:
                f.write(f"{name}\t{reason}\n")

    def to_json(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["kinds"] = dict(self.kinds)
        return d


def _worker(name: str, out: Path, seconds: float, timeout_s: float, argv: list[str]) -> None:
    """Fuzz one target until ``seconds`` are spent, then write the tally and exit."""
    import atheris

    with atheris.instrument_imports(include=INSTRUMENT):
        import eyesky.config  # noqa: F401
        import eyesky.io.detection_formats  # noqa: F401
        import eyesky.io.detections  # noqa: F401
        import eyesky.io.flight  # noqa: F401
        import eyesky.io.importers.dji_srt  # noqa: F401
        import eyesky.io.importers.intrinsics  # noqa: F401
        import eyesky.io.importers.ulog  # noqa: F401
        import eyesky.io.outputs  # noqa: F401
        import eyesky.io.telemetry  # noqa: F401
    import logging

    logging.disable(logging.CRITICAL)  # the readers' warnings, thousands of them
    t = TARGETS[name]
    box = out / name
    folder = Path(tempfile.mkdtemp(prefix=f"eyesky-fuzz-{name}-"))
    path = folder / t.file
    (box / "mishandled.txt").write_text("")
    tally = Tally(name)
    stats = box / "stats.json"
    start = time.monotonic()
    last_write = 0.0

    def write_stats() -> None:
        tally.seconds = time.monotonic() - start
        tmp = stats.with_suffix(".tmp")
        tmp.write_text(json.dumps(tally.to_json()))
        os.replace(tmp, stats)

    def one(raw: bytes) -> None:
        nonlocal last_write
        now = time.monotonic()
        if now - start > seconds:
            tally.done = True
            write_stats()
            shutil.rmtree(folder, ignore_errors=True)
            os._exit(0)  # libFuzzer never returns; a clean stop of our own
        for p in folder.iterdir():  # a reader may have written beside its input
            if p != path:
                shutil.rmtree(p) if p.is_dir() else p.unlink()
        path.write_bytes(raw)
        shutil.copyfile(path, box / "last-input")  # what a crash or hang died on
        outcome, reason = classify(lambda: t.read(path), path, t.check, timeout_s)
        tally.add(outcome, reason, raw, box, Path(t.file).suffix)
        if now - last_write > 1.0:
            last_write = now
            write_stats()

    atheris.Setup([sys.argv[0], *argv], one)
    atheris.Fuzz()


# --- the driver ---------------------------------------------------------------------------


@dataclass
class TargetResult:
    """A target's figures as the driver prints them; ``problem``: why the run fell short."""

    name: str
    seeds: int
    tally: dict[str, Any] | None
    problem: str | None = None


def run_target(
    t: Target, out: Path, seconds: float, seed: int, timeout_s: float, max_len: int
) -> TargetResult:
    box = out / t.name
    box.mkdir(parents=True, exist_ok=True)
    max_len = t.max_len or max_len
    for p in box.glob("mishandled*"):
        p.unlink()
    (box / "stats.json").unlink(missing_ok=True)
    try:
        corpus, n_seeds = _write_corpus(t, out, max_len)
    except Exception as e:  # a seed that cannot be built: said, not skipped
        return TargetResult(t.name, 0, None, f"no corpus: {type(e).__name__}: {e}")
    if n_seeds == 0:
        return TargetResult(t.name, 0, None, f"no seed files (is {DATA} there?)")
    argv = [
        f"-seed={seed + 1}",
        f"-max_len={max_len}",
        f"-max_total_time={int(seconds) + 30}",  # a backstop: the worker stops itself
        "-timeout=0",  # the per-input limit is the worker's (classify)
        "-rss_limit_mb=4096",
        f"-artifact_prefix={box}/",
        "-print_final_stats=0",
    ]
    tokens = _write_dict(t, out)
    if tokens is not None:
        argv.append(f"-dict={tokens}")
    argv.append(str(corpus))
    cmd = [sys.executable, "-m", "benchmarks.fuzz", "--worker", t.name, "--out", str(out)]
    cmd += ["--seconds", str(seconds), "--timeout", str(timeout_s), "--", *argv]
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    log = box / "atheris.log"
    problem = None
    with open(log, "w") as f:
        try:
            rc = subprocess.run(
                cmd, cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT,
                timeout=seconds + 4 * timeout_s + 120,
            ).returncode  # fmt: skip
        except subprocess.TimeoutExpired:
            rc, problem = -1, "the worker hung past its time and was killed"
    tally = json.loads((box / "stats.json").read_text()) if (box / "stats.json").is_file() else None
    if problem is None and (rc != 0 or tally is None or not tally["done"]):
        tail = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()][-3:]
        problem = f"the worker stopped early (exit {rc}): " + " | ".join(tail)[-300:]
    if problem is not None and (box / "last-input").is_file():
        shutil.copyfile(box / "last-input", box / f"died-on{Path(t.file).suffix}")
        problem += f" (its last input: {box / ('died-on' + Path(t.file).suffix)})"
    return TargetResult(t.name, n_seeds, tally, problem)


def _report(results: list[TargetResult], out: Path) -> None:
    print(f"{'target':<13} {'seeds':>5} {'tried':>8} {'ok':>8} {'error':>8} {'mishandled':>10}")
    total = Counter[str]()
    for r in results:
        d = r.tally or {}
        row = [d.get(k, 0) for k in ("tried", "ok", "error", "mishandled")]
        total.update(dict(zip(("tried", "ok", "error", "mishandled"), row, strict=True)))
        print(f"{r.name:<13} {r.seeds:>5} {row[0]:>8} {row[1]:>8} {row[2]:>8} {row[3]:>10}")
    print(
        f"{'total':<13} {'':>5} {total['tried']:>8} {total['ok']:>8} {total['error']:>8} "
        f"{total['mishandled']:>10}"
    )
    for r in results:
        if r.problem:
            print(f"{r.name}: NOT RUN IN FULL: {r.problem}")
        d = r.tally or {}
        for kind, n in sorted(d.get("kinds", {}).items(), key=lambda kv: -kv[1]):
            print(f"{r.name}: {n} x {kind}")
        for name, reason in d.get("saved", []):
            print(f"  {out / r.name / name}: {reason}")


def replay(t: Target, files: list[Path], timeout_s: float) -> int:
    """Read each file through ``t``'s reader as the worker does; prints each outcome."""
    import logging

    logging.disable(logging.CRITICAL)
    bad = 0
    for f in files:
        folder = Path(tempfile.mkdtemp(prefix=f"eyesky-replay-{t.name}-"))
        path = folder / t.file
        shutil.copyfile(f, path)
        outcome, reason = classify(lambda p=path: t.read(p), path, t.check, timeout_s)
        bad += outcome == "mishandled"
        print(f"{f}: {outcome}{': ' + reason if reason else ''}")
        shutil.rmtree(folder, ignore_errors=True)
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.fuzz", description=__doc__.split("\n")[0]
    )
    p.add_argument("--seconds", type=float, default=60.0, help="fuzzing time per target [s]")
    p.add_argument("--targets", nargs="+", choices=list(TARGETS), default=list(TARGETS))
    p.add_argument("--seed", type=int, default=0, help="libFuzzer's seed (passed as N+1)")
    p.add_argument("--timeout", type=float, default=TIMEOUT_S, help="per-input limit [s]")
    p.add_argument("--max-len", type=int, default=MAX_LEN, help="longest input [bytes]")
    p.add_argument("--out", type=Path, default=Path("fuzz_out"), help="corpora, findings")
    p.add_argument("--replay", nargs="+", type=Path, metavar="FILE", help="read these, no fuzz")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args, rest = p.parse_known_args(argv)
    rest = [a for a in rest if a != "--"]
    if args.worker:
        _worker(args.worker, args.out.resolve(), args.seconds, args.timeout, rest)
        return
    if args.replay:
        if len(args.targets) != 1:
            p.error("--replay needs one --targets")
        raise SystemExit(replay(TARGETS[args.targets[0]], args.replay, args.timeout))
    try:
        import atheris  # noqa: F401
    except ImportError:
        print("atheris is not installed (pip install -e '.[fuzz]'): no target was run")
        raise SystemExit(1) from None
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    print(
        f"fuzz: {len(args.targets)} targets x {args.seconds:g} s, max {args.max_len} bytes, "
        f"{args.timeout:g} s per input, seed {args.seed}, out {out}",
        flush=True,
    )
    results = []
    for name in args.targets:
        r = run_target(TARGETS[name], out, args.seconds, args.seed, args.timeout, args.max_len)
        d = r.tally or {}
        print(
            f"  {name}: {d.get('tried', 0)} tried, {d.get('mishandled', 0)} mishandled"
            + (f" ({r.problem})" if r.problem else ""),
            flush=True,
        )
        results.append(r)
    _report(results, out)


if __name__ == "__main__":
    main(sys.argv[1:])
