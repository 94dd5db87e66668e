"""Multi-object tracking: per-frame detections (and optionally the images) in, tracks out.

In: :class:`~eyesky.records.Boxes` per frame.  Out: the same boxes with track ids (and
interpolated through misses), as ``[(frame, tracks)]`` once a frame's tracks are final
(:class:`~eyesky.tracking.stage.Tracker`).

The TrackletNet Tracker (paper Sec. 3.1, :mod:`~eyesky.tracking.tnt`): tracklets
(:mod:`~eyesky.tracking.tracklets`) -> TrackletNet connectivity (:mod:`~eyesky.tracking.
trackletnet`, torch) -> clustering (:mod:`~eyesky.tracking.clustering`); the first version's
IoU tracker (:mod:`~eyesky.tracking.iou`) as a baseline; training on MDMT
(:mod:`~eyesky.tracking.train`) with detector faults (:mod:`~eyesky.tracking.faults`).
Settings: :mod:`~eyesky.tracking.config` (``tracker``, ``tnt.tracklets``, ``tnt.cluster`` in
``configs/default.yaml``).
"""
