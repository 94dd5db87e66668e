"""Issue 14, property-based: random bytes or values through every reader give an EyeskyError (one
line) or a valid result, never another exception.  ``pytest -s`` prints the inputs tried."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eyesky.config import PipelineConfig, load_config
from eyesky.errors import EyeskyError
from eyesky.io.detections import read_detections, read_ground_truth
from eyesky.io.flight import Manifest, load_manifest
from eyesky.io.outputs import read_measurements
from eyesky.records import FrameMeasurements

TRIED: Counter[str] = Counter()
#: inputs per property; EYESKY_PROPERTY_EXAMPLES=2000 for a longer search
EXAMPLES = int(os.environ.get("EYESKY_PROPERTY_EXAMPLES", "150"))
SETTINGS = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    database=None,
)

json_scalars = st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12)
json_values = st.recursive(
    json_scalars,
    lambda kids: (
        st.lists(kids, max_size=5) | st.dictionaries(st.text(max_size=6), kids, max_size=4)
    ),
    max_leaves=12,
)


def _check(call: Any) -> Any:
    """``call()``'s result, or None where it raised a clean one-line EyeskyError."""
    try:
        return call()
    except EyeskyError as e:
        assert "\n" not in str(e) and len(str(e)) < 1000, str(e)
        return None


def _tmp() -> Path:
    return Path(tempfile.mkdtemp(prefix="eyesky-prop-"))


# --- flight.yaml -----------------------------------------------------------------------------

MANIFEST = {
    "video": "frames/",
    "fps": 30.0,
    "telemetry": "t.tlog",
    "first_frame_time": 1.0,
    "detections": {"path": "d.txt", "format": "mot"},
    "camera": {"fx": 500.0, "width": 64, "height": 48},
    "mount": {"mode": "gimbal", "pitch_deg": -45.0},
    "baro": {"reference": "first"},
}
MANIFEST_KEYS = [
    ("fps",),
    ("first_frame_time",),
    ("video",),
    ("detections", "format"),
    ("detections",),
    ("camera", "fx"),
    ("camera", "fy"),
    ("camera", "cx"),
    ("camera", "width"),
    ("camera", "hfov_deg"),
    ("camera", "distortion"),
    ("mount", "pitch_deg"),
    ("mount", "mode"),
    ("baro", "reference"),
    ("camera",),
]


def _set(d: dict, path: tuple[str, ...], value: Any) -> dict:
    d = json.loads(json.dumps(d))
    node = d
    for k in path[:-1]:
        if not isinstance(node.get(k), dict):
            node[k] = {}
        node = node[k]
    node[path[-1]] = value
    return d


@SETTINGS
@given(st.binary(max_size=400))
def test_flight_yaml_random_bytes(raw):
    TRIED["flight.yaml bytes"] += 1
    root = _tmp()
    (root / "flight.yaml").write_bytes(raw)
    m = _check(lambda: load_manifest(root))
    assert m is None or isinstance(m, Manifest)


@SETTINGS
@given(st.lists(st.tuples(st.sampled_from(MANIFEST_KEYS), json_values), min_size=1, max_size=3))
def test_flight_yaml_random_values(changes):
    TRIED["flight.yaml values"] += 1
    d = MANIFEST
    for path, value in changes:
        d = _set(d, path, value)
    root = _tmp()
    (root / "flight.yaml").write_text(yaml.safe_dump(d))
    m = _check(lambda: load_manifest(root))
    if m is not None:
        assert m.camera.fx is None or (math.isfinite(m.camera.fx) and m.camera.fx > 0)
        assert abs(m.mount.pitch_deg) <= 360


# --- configs/*.yaml --------------------------------------------------------------------------


def _leaves(cls: type, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for f in dataclasses.fields(cls):
        tp = f.default_factory if f.default_factory is not dataclasses.MISSING else None
        if tp is not None and dataclasses.is_dataclass(tp):
            out += _leaves(tp, (*prefix, f.name))
        else:
            out.append((*prefix, f.name))
    return out


CONFIG_LEAVES = _leaves(PipelineConfig)
numbers = st.integers(-(10**6), 10**6) | st.floats() | st.sampled_from([0, -1, 1, 0.5, 10**400])


@SETTINGS
@given(
    st.lists(
        st.tuples(st.sampled_from(CONFIG_LEAVES), numbers | json_values), min_size=1, max_size=4
    )
)
def test_config_random_values(changes):
    TRIED["config values"] += 1
    d: dict = {}
    for path, value in changes:
        node = d
        for k in path[:-1]:
            node = node.setdefault(k, {})
        node[path[-1]] = value
    p = _tmp() / "c.yaml"
    p.write_text(yaml.safe_dump(d))
    cfg = _check(lambda: load_config(p))
    assert cfg is None or isinstance(cfg, PipelineConfig)


@SETTINGS
@given(st.binary(max_size=400))
def test_config_random_bytes(raw):
    TRIED["config bytes"] += 1
    p = _tmp() / "c.yaml"
    p.write_bytes(raw)
    cfg = _check(lambda: load_config(p))
    assert cfg is None or isinstance(cfg, PipelineConfig)


# --- detection files -------------------------------------------------------------------------

cells = st.one_of(
    st.integers(-5, 2000).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "nan", "-1", "1e400", "0x10", " ", "a"]),
)
rows = st.lists(st.lists(cells, min_size=1, max_size=12).map(",".join), max_size=12)


@SETTINGS
@given(rows, st.sampled_from(["mot", "visdrone"]))
def test_detections_random_rows(lines, fmt):
    TRIED["detection rows"] += 1
    p = _tmp() / "d.txt"
    p.write_text("\n".join(lines) + "\n")
    b = _check(lambda: read_detections(p, fmt, allow_empty=True))
    if b is not None and len(b):
        assert np.all(b.frame >= 1) and np.all(np.isfinite(b.ltwh)) and np.all(b.ltwh[:, 2:] > 0)
    _check(lambda: read_ground_truth(p))


@SETTINGS
@given(st.binary(max_size=400))
def test_detections_random_bytes(raw):
    TRIED["detection bytes"] += 1
    p = _tmp() / "d.txt"
    p.write_bytes(raw)
    _check(lambda: read_detections(p, "visdrone", allow_empty=True))


# --- measurements.jsonl ----------------------------------------------------------------------

RECORD = {
    "frame": 1,
    "time": 0.0,
    "world_R_cam": np.eye(3).tolist(),
    "baro_alt": 30.0,
    "gps_enu": [1.0, 2.0, 3.0],
    "tracks": [[3, "car", 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 0.9, 0]],
    "vo": {"prev_T_cur": np.eye(4).tolist(), "covariance": np.eye(6).tolist()},
    "ground": [{"region": 0, "cam_n": [0, -1, 0], "height": 30.0, "covariance": None}],
}
RECORD_KEYS = [(k,) for k in RECORD] + [
    ("tracks", 0),
    ("vo", "prev_T_cur"),
    ("vo", "covariance"),
    ("ground", 0),
    ("ground", 0, "cam_n"),
]


@SETTINGS
@given(
    st.lists(
        st.tuples(st.integers(0, 3), st.sampled_from(RECORD_KEYS), json_values),
        max_size=4,
    ),
    st.permutations([1, 2, 3, 4]),
)
def test_measurements_random_records(changes, order):
    TRIED["measurement records"] += 1
    records = [dict(json.loads(json.dumps(RECORD)), frame=k, time=k / 30.0) for k in order]
    for which, path, value in changes:
        node: Any = records[which]
        try:
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue
    p = _tmp() / "m.jsonl"
    p.write_text("".join(json.dumps(r) + "\n" for r in records))
    out = _check(lambda: [FrameMeasurements.from_json(d) for d in read_measurements(p)])
    if out:
        frames = [m.frame for m in out]
        assert frames == sorted(set(frames))


@SETTINGS
@given(st.binary(max_size=400))
def test_measurements_random_bytes(raw):
    TRIED["measurement bytes"] += 1
    p = _tmp() / "m.jsonl"
    p.write_bytes(raw)
    _check(lambda: [FrameMeasurements.from_json(d) for d in read_measurements(p)])


def test_zz_report_inputs_tried():
    print("\nhypothesis inputs tried:", dict(TRIED), "total", sum(TRIED.values()))
