"""Files in, typed records out, and the run folder's files back (FORMATS.md, docs/FORMATS.md).

In: a flight folder — ``flight.yaml`` (:mod:`~eyesky.io.flight`: the manifest, and the telemetry
sampled at every video frame, :func:`~eyesky.io.flight.frame_telemetry`), the frames or video
(:mod:`~eyesky.io.video`), the ``.tlog`` / ``.bin`` log (:mod:`~eyesky.io.telemetry`, geodetic
turned into ENU metres here and nowhere later) and the detections (:mod:`~eyesky.io.detections`).
Out: :class:`~eyesky.io.flight.Flight`, :class:`~eyesky.records.Telemetry`,
:class:`~eyesky.records.Boxes`.

Run folders (:mod:`~eyesky.io.outputs`): one writer and one reader per file — ``tracks.txt``,
``objects.csv``, ``camera.tum``, ``measurements.jsonl``, ``ground.json``, ``summary.json``.
"""
