from __future__ import annotations

import pytest

from eyesky.config import PipelineConfig, default_config_path, load_config, load_yaml, to_dict
from eyesky.errors import ConfigError


def test_default_yaml_documents_every_key():
    # configs/default.yaml must list every key with the dataclass default.
    assert load_yaml(default_config_path()) == to_dict(PipelineConfig())


def test_override_and_errors(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("tracker:\n  iou_threshold: 0.5\n")
    cfg = load_config(p)
    assert cfg.tracker.iou_threshold == 0.5 and cfg.tracker.max_age == 15
    p.write_text("tracker:\n  iou: 0.5\n")
    with pytest.raises(ConfigError, match="unknown key 'tracker.iou'"):
        load_config(p)
    p.write_text("tracker:\n  max_age: soon\n")
    with pytest.raises(ConfigError, match="key 'tracker.max_age': expected an integer"):
        load_config(p)
