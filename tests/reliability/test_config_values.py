"""Issue 14: a pipeline config value that would break or silently degrade a run is refused when
the config is loaded, with one line naming the file, the section and the key."""

from __future__ import annotations

import time

import pytest

from eyesky.config import MAX_YAML_NODES, PipelineConfig, load_config, load_yaml
from eyesky.errors import ConfigError

# (YAML override, the words the one-line error must hold)
BAD_VALUES = [
    ("estimator: {sigma_baro: -1}", "estimator: sigma_baro must be > 0"),
    ("estimator: {gps_sigma_horizontal: -2.5}", "gps_sigma_horizontal must be > 0"),
    ("estimator: {sigma_yaw_deg: .nan}", "sigma_yaw_deg must be a finite number"),
    ("estimator: {sigma_tilt_deg: 0}", "sigma_tilt_deg must be > 0"),
    ("estimator: {footpoint_sigma_px: .inf}", "footpoint_sigma_px must be a finite number"),
    ("estimator: {lag_s: -3}", "lag_s must be > 0"),
    ("estimator: {lag_s: 0.05}", "lag_s (0.05) must be >= keyframe_interval_s"),
    ("estimator: {relinearize_skip: 0}", "relinearize_skip must be >= 1"),
    ("estimator: {max_link_gap_s: -1}", "max_link_gap_s must be >= 0"),
    ("estimator: {ground_max_tilt_deg: 120}", "ground_max_tilt_deg must be in [0, 90]"),
    ("output: {summary_every: 0}", "output: summary_every must be >= 1"),
    ("frontend: {ground: {every: 0}}", "frontend.ground: every must be >= 1"),
    ("frontend: {ground: {offsets: []}}", "offsets must be a non-empty list"),
    ("frontend: {ground: {offsets: [6, 0]}}", "offsets must be a non-empty list of frames >= 1"),
    ("frontend: {ground: {grid: [0, 6]}}", "grid must be two counts >= 1"),
    ("frontend: {ground: {cell_m: 0}}", "cell_m must be > 0"),
    ("frontend: {ground: {max_tilt_deg: -1}}", "max_tilt_deg must be in [0, 90]"),
    ("frontend: {ground: {depth: {depth_max: 1}}}", "depth_max (1.0) must be > depth_min"),
    ("frontend: {ground: {depth: {zncc_min: 2}}}", "zncc_min must be in [-1, 1]"),
    ("frontend: {vo: {lk_window: 1}}", "frontend.vo: lk_window must be >= 3"),
    ("frontend: {vo: {pyramid_levels: 0}}", "pyramid_levels must be in [1, 12]"),
    ("frontend: {vo: {align_min_level: 5}}", "align_min_level (5) must be <= align_max_level"),
    ("frontend: {vo: {px_sigma: -1}}", "px_sigma must be > 0"),
    ("frontend: {vo: {scale_gain: 1.5}}", "scale_gain must be in [0, 1]"),
    ("tracker: {iou_threshold: 1.2}", "tracker: iou_threshold must be in [0, 1]"),
    ("tracker: {min_hits: 0}", "min_hits must be >= 1"),
    ("tnt: {cluster: {max_gap: -5}}", "tnt.cluster: max_gap must be >= 1"),
    ("tnt: {cluster: {p0: 1.0}}", "p0 must be in (0, 1)"),
    ("tnt: {cluster: {gate_base: 0, gate_rate: 0}}", "cannot both be 0"),
    ("tnt: {cluster: {lam: -1}}", "lam must be >= 0"),
    ("tnt: {tracklets: {iou_threshold: -0.1}}", "tnt.tracklets: iou_threshold must be in"),
    ("tnt: {min_length: 0}", "tnt: min_length must be >= 1"),
    ("tnt: {fps: 0}", "fps must be > 0"),
    ("tnt: {smooth_k: 0}", "smooth_k must be >= 1"),
    ("tnt: {weights: ''}", "weights must be a file path or null"),
    ("localizer: {max_range: -1}", "localizer: max_range must be > 0"),
    ("localizer: {min_depression_deg: 95}", "min_depression_deg must be in [0, 89]"),
    ("localizer: {ground_height: .nan}", "ground_height must be a finite number"),
]


@pytest.mark.parametrize("override, message", BAD_VALUES, ids=[b[0] for b in BAD_VALUES])
def test_bad_value_is_one_line_naming_file_section_and_key(tmp_path, override, message):
    p = tmp_path / "bad.yaml"
    p.write_text(override + "\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert message in msg and msg.startswith(str(p)) and "\n" not in msg


def test_the_default_config_and_its_edges_pass(tmp_path):
    assert load_config() == PipelineConfig()
    p = tmp_path / "edge.yaml"
    p.write_text(
        "estimator: {keyframe_interval_s: 0, marginalize_every_s: 0, covariance_every_s: 0}\n"
        "tnt: {cluster: {max_per_tracklet: 0, max_passes: 0}, lag: 0}\n"
        "frontend: {vo: {scale_gain: 0}}\n"
    )
    cfg = load_config(p)
    assert cfg.estimator.keyframe_interval_s == 0 and cfg.tnt.lag == 0


def test_alias_bomb_is_refused_fast_and_in_one_short_line(tmp_path):
    # 9 levels of 9 aliases: 9**9 (387 million) leaves from a 600-byte file
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, 10):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
    lines.append("estimator: {sigma_baro: *a9}")
    p = tmp_path / "bomb.yaml"
    p.write_text("\n".join(lines) + "\n")
    tic = time.perf_counter()
    with pytest.raises(ConfigError, match=f"more than {MAX_YAML_NODES} values") as e:
        load_config(p)
    assert time.perf_counter() - tic < 2.0
    assert len(str(e.value)) < 300 and "\n" not in str(e.value)


def test_a_self_referencing_alias_is_refused(tmp_path):
    p = tmp_path / "loop.yaml"
    p.write_text("a: &a [1, *a]\n")
    with pytest.raises(ConfigError, match="alias bomb"):
        load_yaml(p)


def test_a_small_shared_anchor_is_still_fine(tmp_path):
    p = tmp_path / "anchor.yaml"
    p.write_text("estimator: {sigma_baro: &s 0.5, sigma_baro_bias: *s}\n")
    assert load_config(p).estimator.sigma_baro == 0.5


def test_a_long_bad_value_is_cut_in_the_message(tmp_path):
    p = tmp_path / "long.yaml"
    p.write_text("estimator: {sigma_baro: [" + ", ".join(["1"] * 5000) + "]}\n")
    with pytest.raises(ConfigError, match="expected a number") as e:
        load_config(p)
    assert len(str(e.value)) < 300


@pytest.mark.parametrize(
    "content, message",
    [
        (b"estimator: {sigma_baro: 0.2}\n\xff\xfe: 1\n", "line 2: not UTF-8 text"),
        (b"a: \x00\n", "not valid YAML"),
        (b"a: [" * 3000 + b"]" * 3000 + b"\n", "not valid YAML"),
        (b"t: 2001-13-45\n", "not valid YAML"),
        (b"estimator: {sigma_baro: " + b"9" * 5000 + b"}\n", "not valid YAML"),
        (b"estimator: {sigma_baro: " + b"9" * 400 + b"}\n", "expected a number"),
    ],
    ids=["non-utf8", "nul", "deep", "bad-date", "5000-digits", "1e400"],
)
def test_unreadable_yaml_is_one_line(tmp_path, content, message):
    p = tmp_path / "c.yaml"
    p.write_bytes(content)
    with pytest.raises(ConfigError, match=message) as e:
        load_config(p)
    assert "\n" not in str(e.value) and len(str(e.value)) < 400
