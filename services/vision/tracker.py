"""Blob tracking across frames: one target colour in one camera, a constant-velocity gate, visible/lost.

Why these numbers: the demonstrator's hand moves at most about 1 m/s; at 30 frames/s and about 1000 px/m
(a 640 px image over 0.6 m of workspace) that is about 35 px per frame, so a 60 px gate around the
prediction keeps the target through fast motion while rejecting a same-coloured blob elsewhere. Three
missed frames in a row (0.1 s) mark it lost; a lost target re-acquires the largest blob of its colour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.vision.errors import BadModel
from services.vision.segmentation import Blob


@dataclass(frozen=True)
class TrackerParams:
    gate_px: float = 60.0
    max_missed: int = 3
    min_area: int = 12

    def __post_init__(self) -> None:
        if self.gate_px <= 0 or self.max_missed < 1 or self.min_area < 1:
            raise BadModel(f"TrackerParams: gate_px > 0, max_missed >= 1, min_area >= 1 needed, got {self}")


@dataclass(frozen=True)
class TrackState:
    """What the tracker knows after a frame: `visible` this frame, `lost` after max_missed misses."""

    name: str
    visible: bool
    lost: bool
    position: tuple[float, float] | None  # pixels; the last measurement while not lost
    area: int
    missed: int


class BlobTracker:
    """Follows one colour's blob: nearest to the prediction inside the gate, else largest when lost."""

    def __init__(self, name: str, params: TrackerParams = TrackerParams()) -> None:
        self.name = name
        self.params = params
        self.reset()

    def reset(self) -> None:
        self._pos: np.ndarray | None = None
        self._vel = np.zeros(2)
        self._missed = 0
        self._area = 0

    @property
    def lost(self) -> bool:
        return self._pos is None or self._missed >= self.params.max_missed

    def predict(self) -> np.ndarray | None:
        """Where the blob should be this frame (pixels), or None while lost."""
        if self.lost:
            return None
        return self._pos + self._vel * (self._missed + 1)

    def update(self, blobs: list[Blob]) -> TrackState:
        """Take this frame's blobs of the colour (any order) and return the new state."""
        candidates = [b for b in blobs if b.area >= self.params.min_area]
        guess = self.predict()
        chosen = None
        if candidates and guess is None:
            chosen = max(candidates, key=lambda b: b.area)
        elif candidates:
            dist = [float(np.hypot(*(np.asarray(b.centroid) - guess))) for b in candidates]
            i = int(np.argmin(dist))
            if dist[i] <= self.params.gate_px:
                chosen = candidates[i]
        if chosen is None:
            self._missed += 1
            if self.lost:
                self._vel = np.zeros(2)
            return self.state(visible=False)
        pos = np.asarray(chosen.centroid, float)
        if self._pos is not None and not self.lost:
            self._vel = (pos - self._pos) / (self._missed + 1)
        else:
            self._vel = np.zeros(2)
        self._pos, self._missed, self._area = pos, 0, chosen.area
        return self.state(visible=True)

    def state(self, visible: bool) -> TrackState:
        """The track now: the last measured position unless lost (a miss keeps it for max_missed frames)."""
        lost = self.lost
        pos = None if lost else (float(self._pos[0]), float(self._pos[1]))
        return TrackState(self.name, visible, lost, pos, self._area if visible else 0, self._missed)
