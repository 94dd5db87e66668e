"""The top-level API: every name in ``eyesky.__all__`` resolves, and the estimator runs from it."""

from __future__ import annotations

import sys
from pathlib import Path

import eyesky

sys.path.insert(0, str(Path(__file__).parent / "backend"))
from synthetic import CAMERA, world  # noqa: E402


def test_every_public_name_resolves():
    for name in eyesky.__all__:
        assert getattr(eyesky, name) is not None, name


def test_estimator_from_the_top_level(rng):
    meas, truth = world(rng, frames=30)
    est = eyesky.Estimator(CAMERA)
    out = [f for m in meas for f in est.add_frame(m)] + est.finish()
    assert [f.frame for f in out] == list(range(1, 31))
    assert set(est.smoothed_tracks()) == {i for f in out for i in (o.id for o in f.objects)}
    assert len(est.camera_trajectory()) == 30
    batch = eyesky.batch_estimate(CAMERA, meas)
    assert isinstance(meas[0], eyesky.FrameMeasurements) and len(batch) == 30
