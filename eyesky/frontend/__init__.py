"""The image frontend: frames + telemetry in, camera motion and ground planes out.

In: each video frame, the telemetry at it (:class:`~eyesky.io.flight.FrameTelemetry`) and the
frame's detections.  Out, per frame: a :class:`~eyesky.frontend.stage.FrameContext` — the VO
step (:class:`~eyesky.records.RelativePose`, :mod:`~eyesky.frontend.vo`, paper Sec. 3.2) and
ground-plane observations (:class:`~eyesky.records.GroundObservation`,
:mod:`~eyesky.frontend.ground` over :mod:`~eyesky.frontend.depth`, Sec. 3.3) — and, once the
frame's tracks are final, its :class:`~eyesky.records.FrameMeasurements`
(:meth:`~eyesky.frontend.stage.Frontend.measure`).  :mod:`~eyesky.frontend.flatground` is the
paper's flat-ground back-projection (Sec. 3.4), the baseline every estimate is measured against.

The frontend never imports the backend: what it hands on is defined in :mod:`eyesky.records`.
Settings: :mod:`~eyesky.frontend.config` (``frontend.vo``, ``frontend.ground`` in
``configs/default.yaml``).
"""
