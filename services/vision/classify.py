"""Classify a demonstration from tracked 3-D hand and object positions (the paper's vision outputs).

- grip PG / FG from the palm's orientation relative to the object: in the frames before the object
  moves, with the hand within `near` of it, PG puts the hand (palm down) above the object, FG beside it
  (palm vertical against its side). The elevation angle of the hand seen from the object's centre, over
  45 degrees for PG and under for FG, is that orientation; confidence grows with the distance from 45.
- transport AT / BT from the path relative to the bar: the object's height while it crosses the
  bridge's x range (or approaches its front within `approach`), above the bar top for AT, under the bar
  underside for BT; confidence grows with the margin, full at `margin` (m).
- goal high / low from the distance of the placed object's centre to each target's place position;
  confidence 1 - d_near / d_far.
- object colour: from the scene estimate (the object colour model with the largest blob).

Each result is a `Verdict`; `visible` False (with label None) when the cameras never saw what it needs,
e.g. behind the occluder. Numbers: `near` 0.15 m is a hand length; 45 degrees splits above from beside;
`margin` 0.04 m is half the object's height; `approach` 0.06 m is about one object width.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.vision.observe import StereoObservation
from services.vision.scene import SceneEstimate


@dataclass(frozen=True)
class Verdict:
    label: str | None
    confidence: float  # 0..1; 0 when not visible
    visible: bool
    samples: int = 0

    @staticmethod
    def unseen() -> "Verdict":
        return Verdict(None, 0.0, False, 0)


@dataclass(frozen=True)
class ClassifierParams:
    near: float = 0.15
    moved: float = 0.015  # the object has been lifted once its centre is this far from its start (m)
    margin: float = 0.04
    approach: float = 0.06
    min_samples: int = 2

    # A verdict below this confidence is "uncertain": reported, but not to be acted upon with certainty.
    uncertain_below: float = 0.5


@dataclass(frozen=True)
class Classification:
    grip: Verdict
    transport: Verdict
    goal: Verdict
    color: Verdict


def _conf(margin: float, full: float) -> float:
    return float(np.clip(abs(margin) / full, 0.0, 1.0))


def _object_start(obs: list[StereoObservation]) -> np.ndarray | None:
    pts = [o.position("object") for o in obs[:10] if o.position("object") is not None]
    return np.median(pts, axis=0) if pts else None


def lift_index(obs: list[StereoObservation], start: np.ndarray, p: ClassifierParams) -> int | None:
    """The first frame where the object is seen away from its start (it is being carried)."""
    for i, o in enumerate(obs):
        x = o.position("object")
        if x is not None and np.linalg.norm(x - start) > p.moved:
            return i
    return None


def classify_grip(obs: list[StereoObservation], start: np.ndarray, lift: int | None,
                  p: ClassifierParams) -> Verdict:
    end = len(obs) if lift is None else lift
    elev = []
    for o in obs[:end]:
        hand = o.hand()
        if hand is None:
            continue
        rel = hand - start
        if np.linalg.norm(rel) <= p.near:
            elev.append(math.degrees(math.atan2(rel[2], math.hypot(rel[0], rel[1]))))
    if len(elev) < p.min_samples:
        return Verdict.unseen()
    # the closest approach is the grasp itself: weigh the last frames before the lift
    e = float(np.median(elev[-5:]))
    return Verdict("PG" if e > 45.0 else "FG", _conf(e - 45.0, 30.0), True, len(elev))


def classify_transport(obs: list[StereoObservation], scene: SceneEstimate, lift: int | None,
                       p: ClassifierParams) -> Verdict:
    if lift is None:
        return Verdict.unseen()
    x0, x1 = scene.bridge_x
    heights = []
    for o in obs[lift:]:
        x = o.position("object")
        if x is not None and x0 - p.approach <= x[0] <= x1:
            heights.append(float(x[2]))
    if len(heights) < p.min_samples:
        return Verdict.unseen()
    # bottom of the carried object against the bar: above the top is AT, its centre under the underside BT
    z = max(heights)
    above = z - scene.bar_top
    if above > 0:
        return Verdict("AT", _conf(above, p.margin), True, len(heights))
    return Verdict("BT", _conf(scene.bar_height - z, p.margin), True, len(heights))


def classify_goal(obs: list[StereoObservation], scene: SceneEstimate, start: np.ndarray,
                  object_height: float, lift: int | None, p: ClassifierParams) -> Verdict:
    if lift is None:
        return Verdict.unseen()
    last = [o.position("object") for o in obs[lift:][-5:]]
    last = [x for x in last if x is not None]
    if len(last) < p.min_samples or not obs[-1].seen.get("object") or not obs[-1].seen["object"].visible:
        return Verdict.unseen()
    x = np.median(last, axis=0)
    d = {g: float(np.linalg.norm(x - scene.place_position(g, object_height))) for g in scene.targets}
    near, far = sorted(d, key=d.get)
    if d[near] > p.near:  # put down somewhere else: no goal
        return Verdict(None, 0.0, True, len(last))
    return Verdict(near, float(1.0 - d[near] / max(d[far], 1e-9)), True, len(last))


def classify(obs: list[StereoObservation], scene: SceneEstimate, object_height: float,
             p: ClassifierParams = ClassifierParams()) -> Classification:
    """All four verdicts for one demonstration, from its per-frame observations in time order."""
    start = _object_start(obs)
    if start is None:
        u = Verdict.unseen()
        return Classification(u, u, u, _color(scene))
    lift = lift_index(obs, start, p)
    return Classification(classify_grip(obs, start, lift, p), classify_transport(obs, scene, lift, p),
                          classify_goal(obs, scene, start, object_height, lift, p),
                          _color(scene))


def _color(scene: SceneEstimate) -> Verdict:
    if scene.object_color is None:
        return Verdict.unseen()
    return Verdict(scene.object_color, scene.object_color_confidence, True, 1)
