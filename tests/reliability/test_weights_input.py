"""Issue 14: a bad ``tnt.weights`` fails when the tracker is built, in one line that never
advises ``weights_only=False``."""

from __future__ import annotations

import pickle

import pytest
import torch

from eyesky.errors import EyeskyError
from eyesky.records import Boxes
from eyesky.tracking.config import TntConfig
from eyesky.tracking.tnt import TntTracker, tnt_track
from eyesky.tracking.trackletnet import TrackletNet


def _bad_files(tmp_path):
    good = TrackletNet().state_dict()
    (tmp_path / "text.pt").write_text("not weights")
    (tmp_path / "empty.pt").write_bytes(b"")
    (tmp_path / "pickle.pt").write_bytes(pickle.dumps({"a": object}))
    torch.save({**good, "head.2.weight": torch.zeros(3, 32)}, tmp_path / "shape.pt")
    torch.save({k: v for k, v in good.items() if "head" not in k}, tmp_path / "missing.pt")
    torch.save([1, 2], tmp_path / "list.pt")
    nan = {k: v.clone() for k, v in good.items()}
    nan["head.2.bias"][:] = float("nan")
    torch.save(nan, tmp_path / "nan.pt")
    return {
        "missing-file": (tmp_path / "nope.pt", "weights not found"),
        "text": (tmp_path / "text.pt", "not a TrackletNet state_dict"),
        "empty": (tmp_path / "empty.pt", "not a TrackletNet state_dict"),
        "pickle": (tmp_path / "pickle.pt", "not a TrackletNet state_dict"),
        "shape": (tmp_path / "shape.pt", "wrong-shaped TrackletNet weights: head.2.weight"),
        "missing-keys": (tmp_path / "missing.pt", "tensors missing"),
        "list": (tmp_path / "list.pt", "holds a list"),
        "nan": (tmp_path / "nan.pt", "NaN or infinite"),
    }


@pytest.mark.parametrize(
    "case", ["missing-file", "text", "empty", "pickle", "shape", "missing-keys", "list", "nan"]
)
@pytest.mark.parametrize("build", ["online", "offline"])
def test_bad_weights_fail_when_the_tracker_is_built(tmp_path, case, build):
    path, message = _bad_files(tmp_path)[case]
    cfg = TntConfig(weights=str(path))
    with pytest.raises(EyeskyError) as e:
        TntTracker(cfg) if build == "online" else tnt_track(Boxes.empty(), None, cfg)
    msg = str(e.value)
    assert message in msg and str(path) in msg and "\n" not in msg
    assert "weights_only" not in msg
