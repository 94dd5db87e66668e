"""eyesky: drone monocular video + flight log + detections -> 3D tracks of objects on the ground.

Usage::

    import eyesky
    flight = eyesky.simulate_flight("flight", scene="campus", seed=0)  # or your own
    result = eyesky.run_flight("flight", "out")  # writes tracks, objects, camera
    report = eyesky.evaluate_run("out", "flight")  # against gt/
    print(report.to_markdown())

The joint estimator on its own, fed one :class:`FrameMeasurements` per frame (telemetry,
tracked boxes, optional VO and ground planes)::

    est = eyesky.Estimator(camera)  # online: iSAM2 over a sliding window
    for m in measurements:
        for frame in est.add_frame(m):  # the frames that left the window, final
            print(frame.frame, [(o.id, o.world_p, o.covariance) for o in frame.objects])
    est.finish()
    est.smoothed_tracks(), est.camera_trajectory()
    eyesky.batch_estimate(camera, measurements)  # offline: the whole flight at once
"""

from __future__ import annotations

import logging

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

from eyesky.errors import EyeskyError  # noqa: E402

__all__ = [
    "Estimator",
    "EyeskyError",
    "FrameMeasurements",
    "batch_estimate",
    "__version__",
    "evaluate_run",
    "load_flight",
    "reoptimize",
    "run_flight",
    "simulate_flight",
]


def __getattr__(name: str):  # lazy: importing eyesky stays cheap (no cv2/gtsam/torch)
    if name == "run_flight":
        from eyesky.pipeline import run_flight

        return run_flight
    if name == "load_flight":
        from eyesky.io.flight import load_flight

        return load_flight
    if name == "simulate_flight":
        from eyesky.sim import simulate_flight

        return simulate_flight
    if name == "reoptimize":
        from eyesky.reoptimize import reoptimize

        return reoptimize
    if name in ("Estimator", "batch_estimate"):
        from eyesky.backend import estimator

        return getattr(estimator, name)
    if name == "FrameMeasurements":
        from eyesky.records import FrameMeasurements

        return FrameMeasurements
    if name == "evaluate_run":
        from eyesky.evaluation.run import evaluate_run

        return evaluate_run
    raise AttributeError(f"module 'eyesky' has no attribute {name!r}")
