"""The tracker as a run stage: per frame, detections in; the frames whose tracks are final out.

``step(detections, image)`` returns ``[(frame, tracks)]`` in frame order for the frames whose
tracks became final, and ``finish()`` the rest once the video ends.

- ``iou``: every frame at once (:mod:`eyesky.tracking.iou`).
- ``tnt`` online: frame k - ``tnt.lag`` at frame k (TNT clusters a sliding window; its boxes
  are never revised; :class:`eyesky.tracking.tnt.TntTracker`).
- ``tnt`` offline: the whole flight clustered at once before the first frame (no images:
  geometry cues only; :func:`eyesky.tracking.tnt.tnt_track`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eyesky.config import PipelineConfig
from eyesky.records import Boxes
from eyesky.tracking.iou import IouTracker

__all__ = ["FinalTracks", "Tracker"]

#: frames whose tracks are final, in frame order: [(frame, tracks)]
FinalTracks = list[tuple[int, Boxes]]


class Tracker:
    """``step(detections, image) -> FinalTracks``, ``finish() -> FinalTracks`` (once; a second
    call returns nothing, so a failed run's clean-up cannot finalise frames twice)."""

    def __init__(
        self, config: PipelineConfig, detections: Boxes, offline: bool, fps: float
    ) -> None:
        self.name = self.name_for(config, offline)
        self._k = 0
        self._finished = False
        self._iou: IouTracker | None = None
        self._tnt = None
        self._done: dict[int, Boxes] | None = None
        if self.name == "iou":
            self._iou = IouTracker(config.tracker)
            return
        # torch is imported only when TNT runs: the IoU tracker and the CLI start without it.
        from eyesky.tracking.tnt import TntTracker, tnt_track

        cfg = dataclasses.replace(config.tnt, fps=fps)
        if offline:
            self._done = tnt_track(detections, None, cfg).by_frame()
        else:
            self._tnt = TntTracker(cfg)

    @staticmethod
    def name_for(config: PipelineConfig, offline: bool) -> str:
        """The tracker's ``name`` for a run (``iou``, ``tnt``, ``tnt-offline``), built or not."""
        if config.tracker.method == "tnt" and offline:
            return "tnt-offline"
        return config.tracker.method

    @staticmethod
    def uses_images_for(name: str) -> bool:
        """Whether :meth:`step` reads its image (TNT online: appearance and camera motion);
        the others may be given None."""
        return name == "tnt"

    def step(self, dets: Boxes, image: np.ndarray | None) -> FinalTracks:
        self._k += 1
        if self._iou is not None:
            return [(self._k, self._iou.update(dets))]
        if self._done is not None:
            return [(self._k, self._done.get(self._k, Boxes.empty()))]
        assert self._tnt is not None
        out = self._tnt.update(dets, image)
        e = self._k - self._tnt.config.lag
        return [(e, out)] if e >= 1 else []

    def finish(self) -> FinalTracks:
        if self._tnt is None or self._finished:
            return []
        self._finished = True
        start = max(1, self._k - self._tnt.config.lag + 1)
        rest = self._tnt.flush().by_frame()
        return [(j, rest.get(j, Boxes.empty())) for j in range(start, self._k + 1)]
