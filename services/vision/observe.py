"""From one stereo pair of frames to 3-D observations: segment, track per camera, triangulate.

Tracked targets (the demonstrator's glove, palm and back, and the object) keep a `BlobTracker` per
camera; a target is seen in 3-D when both trackers see it and the triangulated point reprojects within
`max_reprojection_px` in both views (else the two blobs are not the same thing). Markers are not tracked:
every marker blob is matched across the views by the assignment of least total reprojection error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from services.vision.segmentation import Blob, Segmenter
from services.vision.stereo import StereoRig
from services.vision.tracker import BlobTracker, TrackerParams, TrackState

HAND = ("palm", "back")


@dataclass(frozen=True)
class Seen:
    """One target in one stereo frame: its world position (m) or None, and its pixel area per view."""

    name: str
    position: np.ndarray | None
    area: tuple[int, int]
    reprojection_px: float = float("nan")

    @property
    def visible(self) -> bool:
        return self.position is not None


@dataclass(frozen=True)
class StereoObservation:
    """Everything one stereo frame showed: tracked targets by name and matched marker points."""

    t: float
    seen: dict[str, Seen]
    markers: np.ndarray  # M x 3 world points (m)
    tracks: dict[str, tuple[TrackState, TrackState]]
    blobs_left: dict[str, list[Blob]]
    blobs_right: dict[str, list[Blob]]

    def position(self, name: str) -> np.ndarray | None:
        s = self.seen.get(name)
        return None if s is None else s.position

    def hand(self) -> np.ndarray | None:
        """The hand's position: the area-weighted mean of the visible glove sides (m), or None."""
        pts = [(s.position, sum(s.area)) for n in HAND if (s := self.seen.get(n)) is not None and s.visible]
        if not pts:
            return None
        w = np.array([a for _, a in pts], float)
        return np.average(np.array([p for p, _ in pts]), axis=0, weights=w)


class StereoObserver:
    """Segmenter + per-camera trackers + the calibrated rig; `observe(t, left, right)` per frame pair."""

    def __init__(self, rig: StereoRig, segmenter: Segmenter, targets: dict[str, str],
                 marker: str | None = "marker", params: TrackerParams = TrackerParams(),
                 max_reprojection_px: float = 4.0) -> None:
        self.rig, self.segmenter, self.marker = rig, segmenter, marker
        self.targets = dict(targets)  # target name -> colour model name, e.g. {"object": "red"}
        self.trackers = {n: (BlobTracker(n, params), BlobTracker(n, params)) for n in self.targets}
        self.max_reprojection_px = max_reprojection_px

    def reset(self) -> None:
        for a, b in self.trackers.values():
            a.reset()
            b.reset()

    def observe(self, t: float, left: np.ndarray, right: np.ndarray) -> StereoObservation:
        bl, br = self.segmenter.blobs(left), self.segmenter.blobs(right)
        seen, tracks = {}, {}
        for name in self.targets:
            tl, tr = self.trackers[name]
            model = self.targets[name]
            sl, sr = tl.update(bl.get(model, [])), tr.update(br.get(model, []))
            tracks[name] = (sl, sr)
            seen[name] = self._triangulate(name, sl, sr)
        markers = self.match(bl.get(self.marker, []), br.get(self.marker, [])) if self.marker else np.zeros((0, 3))
        return StereoObservation(t, seen, markers, tracks, bl, br)

    def _triangulate(self, name: str, sl: TrackState, sr: TrackState) -> Seen:
        if not (sl.visible and sr.visible):
            return Seen(name, None, (sl.area, sr.area))
        X = self.rig.triangulate(np.array([sl.position]), np.array([sr.position]))
        err = float(self.rig.reprojection_px(X, [sl.position], [sr.position])[0])
        if err > self.max_reprojection_px:
            return Seen(name, None, (sl.area, sr.area), err)
        return Seen(name, X[0], (sl.area, sr.area), err)

    def match(self, left: list[Blob], right: list[Blob]) -> np.ndarray:
        """Stereo matching of same-coloured blobs: the assignment of least total reprojection error
        (scipy's linear_sum_assignment) among pairs that triangulate in front of both cameras, above
        the table (z > -0.05 m) and within `max_reprojection_px`; M x 3 world points.

        Greedy nearest-first matching is not enough: markers at one height lie on one epipolar line of
        a parallel pair, and a wrong pairing also reprojects exactly, to a point far off the table.
        """
        if not left or not right:
            return np.zeros((0, 3))
        pl = np.array([b.centroid for b in left])
        pr = np.array([b.centroid for b in right])
        i, j = np.meshgrid(np.arange(len(pl)), np.arange(len(pr)), indexing="ij")
        X = self.rig.triangulate(pl[i.ravel()], pr[j.ravel()])
        err = self.rig.reprojection_px(X, pl[i.ravel()], pr[j.ravel()])
        valid = ((self.rig.left.depth(X) > 0) & (self.rig.right.depth(X) > 0) & (X[:, 2] > -0.05)
                 & (err <= self.max_reprojection_px))
        cost = np.where(valid, err, 1e6).reshape(len(pl), len(pr))
        rows, cols = linear_sum_assignment(cost)
        keep = [(r, c) for r, c in zip(rows, cols) if cost[r, c] < 1e6]
        return np.array([X[r * len(pr) + c] for r, c in keep]).reshape(-1, 3)
