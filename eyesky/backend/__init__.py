"""The backend: one frame's measurements in, final frame estimates out.

In: :class:`~eyesky.records.FrameMeasurements` per frame (telemetry, the VO step, ground-plane
observations, the tracked footpoints).  Out: :class:`~eyesky.records.FrameEstimate` — the
camera pose, each object's ground point with its covariance, the ground planes — when a frame
is final (:mod:`~eyesky.backend.localizers`: flat back-projection, the online sliding-window
iSAM2 smoother or the batch solve over the whole flight).

The joint estimator (:mod:`~eyesky.backend.estimator`) builds one GTSAM factor graph over the
camera, the ground regions and the objects from the factors in :mod:`factors`; keys in
:mod:`~eyesky.backend.keys`, keyframes and interpolation in :mod:`~eyesky.backend.keyframes`.
Settings: :mod:`~eyesky.backend.config` (``estimator`` in ``configs/default.yaml``).
"""
