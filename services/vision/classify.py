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
- goal high / low, as early as it is visible (the paper's goal input, which races the means in the
  fields): while the object is carried, from its heading: the horizontal direction it has moved since the
  lift against the direction from its start to each target's place position; a verdict once it has moved
  `heading_min` 0.08 m and the best target's angle is within `heading_cone` 20 deg and beats the next by
  `heading_margin` 8 deg; confidence (margin / 25 deg, at most 1) times the fraction of the way covered,
  so below 1 until the object is there. Once the object rests (its last three sightings within `rest`
  0.005 m) the set-down rule decides: the distance of its centre to each target's place position,
  confidence 1 - d_near / d_far. Directions from the lift, not the start: the hand occluding part of the
  object shifts its centroid by up to 0.02 m for as long as it is held, the same at the lift as later.
- goal pending: the goal is still to come in view (the object is in view, not yet set down, no goal
  verdict yet): until the object is hidden for `hidden_frames` 3 frames in a row (the goal cannot be seen:
  experiment 2's occluder) or comes to rest after the lift. Cognition holds the means it has seen until
  then (services/nodes/cognition.py), so that the fields decide them under the goal's influence.
- object colour: from the scene estimate (the object colour model with the largest blob).

Each result is a `Verdict`; `visible` False (with label None) when the cameras never saw what it needs,
e.g. behind the occluder. Numbers: `near` 0.2 m is a hand length and a half; the lift is a move of
`moved` 0.025 m up or towards the bridge (more than a hand's occlusion shifts the object's centroid,
about 0.02 m, which moves it towards the cameras and never towards the bridge); `margin` 0.03 m.
"""

from __future__ import annotations

import collections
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
    heading_min: float = 0.08
    heading_cone: float = 20.0
    heading_margin: float = 8.0
    rest: float = 0.005
    hidden_frames: int = 3


@dataclass(frozen=True)
class Classification:
    grip: Verdict
    transport: Verdict
    goal: Verdict
    color: Verdict
    goal_pending: bool = False  # the goal is still to come in view (see the module docstring)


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
    return _goal_rules(last, obs[lift].position("object"), start, scene, object_height, p)


def _goal_verdict(x: np.ndarray, scene: SceneEstimate, object_height: float, samples: int,
                  p: ClassifierParams) -> Verdict:
    """The target nearest the set-down object's centre `x` (m), if it is near enough to be its goal."""
    d = {g: float(np.linalg.norm(x - scene.place_position(g, object_height))) for g in scene.targets}
    if not d:
        return Verdict(None, 0.0, True, samples)
    ranked = sorted(d, key=d.get)
    near = ranked[0]
    if d[near] > p.near / 4:  # put down elsewhere (or on a target the scene lacks): no goal
        return Verdict(None, 0.0, True, samples)
    far = d[ranked[1]] if len(ranked) > 1 else p.near
    return Verdict(near, float(np.clip(1.0 - d[near] / max(far, 1e-9), 0.0, 1.0)), True, samples)


def _at_rest(last: list[np.ndarray], p: ClassifierParams) -> bool:
    """The last three sightings within `rest` of their median: the object is set down (or not yet moved)."""
    if len(last) < 3:
        return False
    tail = np.array(last[-3:])
    return bool(np.max(np.linalg.norm(tail - np.median(tail, axis=0), axis=1)) <= p.rest)


def _goal_rules(last: list[np.ndarray], lifted: np.ndarray, start: np.ndarray, scene: SceneEstimate,
                object_height: float, p: ClassifierParams) -> Verdict:
    """After the lift, with the object in view: set down (at rest) -> where; carried -> its heading."""
    if _at_rest(last, p):
        return _goal_verdict(np.median(last, axis=0), scene, object_height, len(last), p)
    return _heading_verdict(last[-1], lifted, start, scene, object_height, len(last), p)


def _heading_verdict(x: np.ndarray, lifted: np.ndarray, start: np.ndarray, scene: SceneEstimate,
                     object_height: float, samples: int, p: ClassifierParams) -> Verdict:
    """The target the carried object is heading to: its horizontal way since the lift (`lifted`) against
    the way from its start to each target's place position; no label until it is clear (module docstring)."""
    d = np.asarray(x[:2], float) - np.asarray(lifted[:2], float)
    moved = float(np.linalg.norm(d))
    if moved < p.heading_min or not scene.targets:
        return Verdict(None, 0.0, True, samples)
    ways = {g: scene.place_position(g, object_height)[:2] - start[:2] for g in scene.targets}
    angle = {g: math.degrees(math.acos(float(np.clip(d @ w / max(moved * float(np.linalg.norm(w)), 1e-12), -1, 1))))
             for g, w in ways.items()}
    ranked = sorted(angle, key=angle.get)
    best = ranked[0]
    margin = (angle[ranked[1]] if len(ranked) > 1 else 90.0) - angle[best]
    if angle[best] > p.heading_cone or margin < p.heading_margin:
        return Verdict(None, 0.0, True, samples)
    covered = min(1.0, moved / max(float(np.linalg.norm(ways[best])), 1e-9))
    return Verdict(best, float(min(1.0, margin / 25.0) * covered), True, samples)


def goal_pending(goal: Verdict, lift: int | None, unseen_run: int, last: list[np.ndarray],
                 p: ClassifierParams) -> bool:
    """Whether the goal is still to come in view: no goal verdict yet, the object not hidden for
    `hidden_frames` frames in a row, and not come to rest after the lift."""
    if goal.label is not None or unseen_run >= p.hidden_frames:
        return False
    return not (lift is not None and _at_rest(last, p))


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
    goal = classify_goal(obs, scene, start, object_height, lift, p)
    unseen_run = 0
    for o in reversed(obs):
        if o.position("object") is not None:
            break
        unseen_run += 1
    last = [] if lift is None else [x for o in obs[lift:][-5:] if (x := o.position("object")) is not None]
    return Classification(classify_grip(obs, start, lift, p),
                          classify_transport(obs, scene, lift, object_height, p),
                          goal, _color(scene), goal_pending(goal, lift, unseen_run, last, p))


def _color(scene: SceneEstimate) -> Verdict:
    if scene.object_color is None:
        return Verdict.unseen()
    return Verdict(scene.object_color, scene.object_color_confidence, True, 1)


# ---------------------------------------------------------------------------------------------------
# The same rules one frame at a time: what the tracking service runs on a stream (constant cost per frame)


@dataclass(frozen=True)
class _Record:
    """What the rules read of one frame: the object's and the hand's position (m), the palm share."""

    object: np.ndarray | None
    hand: np.ndarray | None
    palm_share: float
    object_visible: bool

    @staticmethod
    def of(o: StereoObservation) -> "_Record":
        palm = sum(o.seen["palm"].area) if "palm" in o.seen else 0
        back = sum(o.seen["back"].area) if "back" in o.seen else 0
        seen = o.seen.get("object")
        return _Record(o.position("object"), o.hand(), palm / max(palm + back, 1),
                       bool(seen is not None and seen.visible))


class _AfterStart:
    """The rules of `classify` once the object's start is known, fed one record at a time in O(1).

    The lift is the first of two consecutive moved frames, so a record reaches the grip rule one frame
    late (`pending`: the frame that turns out to be the lift's first is no grasp frame). Grasp candidates
    keep only frames within 0.015 m of the nearest so far: a farther one can never rejoin, since the
    nearest only gets nearer. Transport keeps the running maximum over the bridge; the goal reads the last
    five records.
    """

    def __init__(self, start: np.ndarray, scene: SceneEstimate, object_height: float, p: ClassifierParams):
        self.start, self.scene, self.object_height, self.p = start, scene, object_height, p
        towards = np.asarray(scene.bridge_position) - start[:2]
        self.towards = towards / max(float(np.linalg.norm(towards)), 1e-9)
        self.n = 0
        self.run = 0
        self.lift: int | None = None
        self.pending: _Record | None = None
        self.near_frames = 0  # frames before the lift with the hand within `near` of the start
        self.nearest = math.inf
        self.grasp: list[tuple[float, np.ndarray, float]] = []  # (distance, hand - start, palm share)
        self.top = -math.inf  # the carried object's highest centre over the bridge (m)
        self.over = 0
        self.tail: collections.deque[tuple[int, _Record]] = collections.deque(maxlen=5)
        self.lifted: np.ndarray | None = None  # the object's position at the lift (headings start there)
        self.unseen_run = 0  # frames in a row without the object, up to now

    def add(self, r: _Record) -> None:
        i, self.n = self.n, self.n + 1
        self.tail.append((i, r))
        self.unseen_run = 0 if r.object is not None else self.unseen_run + 1
        if self.lift is not None:
            self._transport(r)
            return
        x = r.object
        moved = x is not None and max(x[2] - self.start[2],
                                      float((x - self.start)[:2] @ self.towards)) > self.p.moved
        self.run = self.run + 1 if moved else 0
        if self.run == 2:  # the previous frame was the lift: it and this one are transport frames
            self.lift = i - 1
            self.lifted = self.pending.object
            self._transport(self.pending)
            self._transport(r)
            self.pending = None
            return
        if self.pending is not None:
            self.near_frames, self.nearest, self.grasp = self._grasp_with(self.pending)
        self.pending = r

    def _grasp_with(self, r: _Record):
        if r.hand is None:
            return self.near_frames, self.nearest, self.grasp
        d = float(np.linalg.norm(r.hand - self.start))
        if d > self.p.near:
            return self.near_frames, self.nearest, self.grasp
        nearest = min(self.nearest, d)
        grasp = [g for g in self.grasp if g[0] <= nearest + 0.015] if d < self.nearest else list(self.grasp)
        if d <= nearest + 0.015:
            grasp.append((d, r.hand - self.start, r.palm_share))
        return self.near_frames + 1, nearest, grasp

    def _transport(self, r: _Record) -> None:
        x0, x1 = self.scene.bridge_x
        if r.object is not None and x0 - self.p.approach <= r.object[0] <= x1 + self.p.approach / 2:
            self.top = max(self.top, float(r.object[2]))
            self.over += 1

    def grip(self) -> Verdict:
        near_frames, grasp = self.near_frames, self.grasp
        if self.lift is None and self.pending is not None:  # without a lift the last frame counts too
            near_frames, _, grasp = self._grasp_with(self.pending)
        if near_frames < self.p.min_samples:
            return Verdict.unseen()
        elev = float(np.median([math.degrees(math.atan2(r[2], math.hypot(r[0], r[1]))) for _, r, _ in grasp]))
        share = float(np.median([s for _, _, s in grasp]))
        score = (np.clip((share - self.p.palm_share) / 0.25, -1, 1) + np.clip((45.0 - elev) / 25.0, -1, 1)) / 2
        return Verdict("FG" if score > 0 else "PG", float(abs(score)), True, len(grasp))

    def transport(self) -> Verdict:
        if self.lift is None or self.over < self.p.min_samples:
            return Verdict.unseen()
        s, z, half = self.scene, self.top, self.object_height / 2
        if z > (s.bar_top + s.bar_height) / 2:
            return Verdict("AT", _conf(max(0.0, z - half - s.bar_top), self.p.margin), True, self.over)
        return Verdict("BT", _conf(max(0.0, s.bar_height - z - half), self.p.margin), True, self.over)

    def _last(self) -> list[np.ndarray]:
        return [r.object for i, r in self.tail if self.lift is not None and i >= self.lift and r.object is not None]

    def goal(self) -> Verdict:
        if self.lift is None:
            return Verdict.unseen()
        last = self._last()
        if len(last) < self.p.min_samples or not self.tail[-1][1].object_visible:
            return Verdict.unseen()
        return _goal_rules(last, self.lifted, self.start, self.scene, self.object_height, self.p)

    def goal_pending(self, goal: Verdict) -> bool:
        return goal_pending(goal, self.lift, self.unseen_run, self._last(), self.p)


class StreamClassifier:
    """`classify` over a growing demonstration, one observation at a time, at a constant cost per frame.

    `classify(observations)` re-reads every frame on each call, so classifying after each new frame costs
    O(n) per frame (issue 15). This keeps the rules' state instead and gives the same verdicts after each
    `add` (tests check it against `classify` as the oracle). The only frames kept are those before the
    object's start is fixed (its first five sightings); after that, memory and work per frame are constant.
    """

    def __init__(self, scene: SceneEstimate, object_height: float, p: ClassifierParams = ClassifierParams()):
        self.scene, self.object_height, self.p = scene, object_height, p
        self.records: list[_Record] = []  # until the start is fixed
        self.sightings: list[np.ndarray] = []
        self.rules: _AfterStart | None = None
        self.fixed = False

    def add(self, obs: StereoObservation) -> None:
        r = _Record.of(obs)
        if self.fixed:
            self.rules.add(r)
            return
        self.records.append(r)
        if r.object is not None:
            self.sightings.append(r.object)
        if not self.sightings:
            return
        # The start is the median of the first (up to five) sightings near the first: replay until it is fixed.
        first = self.sightings[0]
        start = np.median([x for x in self.sightings[:5] if np.linalg.norm(x - first) <= self.p.moved], axis=0)
        self.rules = _AfterStart(start, self.scene, self.object_height, self.p)
        for rec in self.records:
            self.rules.add(rec)
        if len(self.sightings) >= 5:
            self.fixed, self.records = True, []

    @property
    def lifted(self) -> bool:
        """Whether the lift has been seen (the grasp is over; the transport has begun)."""
        return self.rules is not None and self.rules.lift is not None

    def result(self) -> Classification:
        if self.rules is None:
            u = Verdict.unseen()
            return Classification(u, u, u, _color(self.scene))
        goal = self.rules.goal()
        return Classification(self.rules.grip(), self.rules.transport(), goal, _color(self.scene),
                              self.rules.goal_pending(goal))
