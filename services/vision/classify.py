"""Classify a demonstration from tracked 3-D hand and object positions (the paper's vision outputs).

- grip PG / FG from the palm's orientation relative to the object, at the grasp (the frames before the
  lift where the hand is nearest the object's start). Two cues of that orientation, each a signed score
  in [-1, 1] (positive for FG): which glove side faces the cameras (the magenta palm share of the glove's
  pixels: a palm turned down over the object, PG, is never seen from cameras above the table, a palm
  against the object's side, FG, is), split at `palm_share` = 0.3, full at 0.25 away; and where the
  hand is (its elevation seen from the object's centre: above for PG, beside for FG), split at 45 deg,
  full at 25 deg away. The verdict is the sign of their mean, its confidence the mean's magnitude, so
  cues that disagree give an uncertain verdict rather than a confident wrong one.
- transport AT / BT from the path relative to the bar: the carried object's highest centre while it is
  over the bridge's x range (widened by `approach`): its bottom above the bar top is AT, its top under
  the bar underside BT; confidence is the clearance over `margin`, 0 for a path through the bar.
- goal high / low from the distance of the set-down object's centre to each target's place position;
  confidence 1 - d_near / d_far.
- object colour: from the scene estimate (the object colour model with the largest blob).

Each result is a `Verdict`; `visible` False (with label None) when the cameras never saw what it needs,
e.g. behind the occluder. Numbers: `near` 0.2 m is a hand length and a half; the lift is a move of
`moved` 0.025 m up or towards the bridge (more than a hand's occlusion shifts the object's centroid,
about 0.02 m, which moves it towards the cameras and never towards the bridge); `margin` 0.03 m.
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
    near: float = 0.2
    moved: float = 0.025
    margin: float = 0.03
    approach: float = 0.06
    palm_share: float = 0.3
    min_samples: int = 2
    # A verdict below this confidence is "uncertain": reported, but not to be acted upon as certain.
    uncertain_below: float = 0.5


@dataclass(frozen=True)
class Classification:
    grip: Verdict
    transport: Verdict
    goal: Verdict
    color: Verdict


def _conf(margin: float, full: float) -> float:
    return float(np.clip(abs(margin) / full, 0.0, 1.0))


def _object_start(obs: list[StereoObservation], p: ClassifierParams) -> np.ndarray | None:
    """Where the object stood: the median of its first sightings (up to 5) near the very first one."""
    pts = [x for o in obs if (x := o.position("object")) is not None]
    if not pts:
        return None
    first = pts[0]
    near = [x for x in pts[:5] if np.linalg.norm(x - first) <= p.moved]
    return np.median(near, axis=0)


def lift_index(obs: list[StereoObservation], start: np.ndarray, towards: np.ndarray,
               p: ClassifierParams) -> int | None:
    """The first of two consecutive frames with the object moved up or towards the bridge (`towards`)."""
    run = 0
    for i, o in enumerate(obs):
        x = o.position("object")
        moved = x is not None and max(x[2] - start[2], float((x - start)[:2] @ towards)) > p.moved
        run = run + 1 if moved else 0
        if run == 2:
            return i - 1
    return None


def classify_grip(obs: list[StereoObservation], start: np.ndarray, lift: int | None,
                  p: ClassifierParams) -> Verdict:
    end = len(obs) if lift is None else lift
    frames = []
    for o in obs[:end]:
        hand = o.hand()
        if hand is not None and np.linalg.norm(hand - start) <= p.near:
            palm, back = sum(o.seen["palm"].area), sum(o.seen["back"].area)
            frames.append((float(np.linalg.norm(hand - start)), hand - start, palm / max(palm + back, 1)))
    if len(frames) < p.min_samples:
        return Verdict.unseen()
    nearest = min(f[0] for f in frames)
    grasp = [f for f in frames if f[0] <= nearest + 0.015]
    elev = float(np.median([math.degrees(math.atan2(r[2], math.hypot(r[0], r[1]))) for _, r, _ in grasp]))
    share = float(np.median([s for _, _, s in grasp]))
    score = (np.clip((share - p.palm_share) / 0.25, -1, 1) + np.clip((45.0 - elev) / 25.0, -1, 1)) / 2
    return Verdict("FG" if score > 0 else "PG", float(abs(score)), True, len(grasp))


def classify_transport(obs: list[StereoObservation], scene: SceneEstimate, lift: int | None,
                       object_height: float, p: ClassifierParams) -> Verdict:
    if lift is None:
        return Verdict.unseen()
    x0, x1 = scene.bridge_x
    heights = [float(x[2]) for o in obs[lift:] if (x := o.position("object")) is not None
               and x0 - p.approach <= x[0] <= x1 + p.approach / 2]
    if len(heights) < p.min_samples:
        return Verdict.unseen()
    z, half = max(heights), object_height / 2
    if z > (scene.bar_top + scene.bar_height) / 2:
        return Verdict("AT", _conf(max(0.0, z - half - scene.bar_top), p.margin), True, len(heights))
    return Verdict("BT", _conf(max(0.0, scene.bar_height - z - half), p.margin), True, len(heights))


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
    if not d:
        return Verdict(None, 0.0, True, len(last))
    ranked = sorted(d, key=d.get)
    near = ranked[0]
    if d[near] > p.near / 4:  # put down elsewhere (or on a target the scene lacks): no goal
        return Verdict(None, 0.0, True, len(last))
    far = d[ranked[1]] if len(ranked) > 1 else p.near
    return Verdict(near, float(np.clip(1.0 - d[near] / max(far, 1e-9), 0.0, 1.0)), True, len(last))


def classify(obs: list[StereoObservation], scene: SceneEstimate, object_height: float,
             p: ClassifierParams = ClassifierParams()) -> Classification:
    """All four verdicts for one demonstration, from its per-frame observations in time order."""
    start = _object_start(obs, p)
    if start is None:
        u = Verdict.unseen()
        return Classification(u, u, u, _color(scene))
    towards = np.asarray(scene.bridge_position) - start[:2]
    towards /= max(float(np.linalg.norm(towards)), 1e-9)
    lift = lift_index(obs, start, towards, p)
    return Classification(classify_grip(obs, start, lift, p),
                          classify_transport(obs, scene, lift, object_height, p),
                          classify_goal(obs, scene, start, object_height, lift, p),
                          _color(scene))


def _color(scene: SceneEstimate) -> Verdict:
    if scene.object_color is None:
        return Verdict.unseen()
    return Verdict(scene.object_color, scene.object_color_confidence, True, 1)
