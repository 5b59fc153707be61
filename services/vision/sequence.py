"""Vision of a demonstrated sequence (issue 16): every object tracked by its colour, evidence per act.

Two pieces, both plain functions and classes over images (services/nodes/tracking.py runs them):

`objects_in_frame`: every object colour of the palette (twin.scenario.COLORS, which cognition's CUE
field shares) seen in both images of the first pair: colour -> (centre, size). The centre and the
size are measured from each object's silhouettes (fit_box), its z half its height (it stands on the
table), as for the one object of services/vision/pipeline.scene_from_frame; size None where no box
fits. What tracking publishes as Scene.objects / .object_sizes (an unmeasured size left out).

`SequenceTracker`: one services.vision.pipeline.DemonstrationTracker per object seen, each with the scene
as that object's (its colour and start), observing every frame, so each object's grip, transport and
goal are classified by the same rules as a single act's (the rules measure the hand against that
object). The acts are opened by the hand: act k + 1 begins when the hand comes within GRASP_M of an
object no act has taken yet (the first act's object likewise); before the first grasp the act-0
verdicts are those of the object nearest the hand, and no object is named (ActView.color None, the
Evidence's colour unseen): which object the first act takes is what the hand shows at its grasp, and
which of the learned order's objects comes first is for the fields to decide, not vision's guess
(measured on the stack: naming the nearest object, blue in sequence-infer's layout, as act 0's cue made
the trained CUE -> goal links decide act 0 as blue low FG + BT before the hand reached red). An object's rules start afresh when its act opens,
fed the frames of the hand's approach (since the hand was last seen farther than the rules' `near` from
it): an earlier act's hand passing in front of it (measured: act 0's PG hand hiding part of the blue
object made its rules see a lift at t = 2.3 s, and no grip for act 1) never counts. The Evidence of act
k is its object's verdicts, so occlusion is per act: an act hidden after its grasp has a grip and no
transport or goal.

Why GRASP_M = 0.10 m from the object's centre: the glove's centre sits 0.07 m above the object's centre
in PG (palm on top of a 0.08 m box: half its height plus palm and finger thickness, twin.demo_plan)
and 0.04-0.05 m beside it in FG; while it carries one object over the bar (AT, 0.25 m up) or slides
it (BT) the other objects in the presets stand 0.14 m or more from the hand's path, and at rest
between acts the hand is 0.3 m away.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from services.vision.classify import Classification, StreamClassifier, Verdict
from services.vision.observe import StereoObservation, StereoObserver
from services.vision.pipeline import OBJECT_COLORS, DemonstrationTracker, measure_object
from services.vision.scene import Apparatus, SceneEstimate
from services.vision.segmentation import Segmenter
from services.vision.stereo import StereoRig

GRASP_M = 0.10  # m from an object's centre: the hand at it (see the module docstring)
APPROACH_FRAMES = 256  # at most this many approach frames kept per object (25 s at the twin's 10 fps)


def objects_in_frame(rig: StereoRig, segmenter: Segmenter, left: np.ndarray, right: np.ndarray,
                     apparatus: Apparatus, colors: tuple[str, ...] = OBJECT_COLORS) -> dict[str, tuple]:
    """Every object colour seen in both images at rest: colour -> (centre (x, y, z), size) in metres,
    each measured from its own silhouettes like the single object's (pipeline.measure_object: fit_box
    from the triangulated blob and the apparatus's nominal size). An object whose box does not fit is
    reported at its triangulated centre, z half the nominal height, with size None (not measured)."""
    bl, br = segmenter.blobs(left), segmenter.blobs(right)
    obs = StereoObserver(rig, segmenter, {c: c for c in colors}, marker=None).observe(0.0, left, right)
    nominal = tuple(float(v) for v in apparatus.object_size)
    out = {}
    for c in colors:
        p = obs.position(c)
        if p is None:
            continue
        centre, size = measure_object(rig, segmenter, (left, right), (bl, br), c, p, nominal)
        if size is None:
            out[c] = ((float(centre[0]), float(centre[1]), nominal[2] / 2), None)
        else:
            out[c] = (tuple(float(v) for v in centre), tuple(float(v) for v in size))
    return out


@dataclass
class ActView:
    """What vision says about one act now: its index, its object, and its tracker's verdicts."""

    act: int
    color: str | None  # None before the first grasp: no act has taken an object yet
    classification: Classification
    observation: StereoObservation


@dataclass
class SequenceTracker:
    """One DemonstrationTracker per object of `objects` (colour -> (centre, size)); `add` per stereo
    pair returns the current act's view (see the module docstring)."""

    rig: StereoRig
    segmenter: Segmenter
    scene: SceneEstimate
    apparatus: Apparatus
    objects: dict[str, tuple]
    order: list[str] = field(default_factory=list)  # the objects the acts took, act 0 first

    def __post_init__(self) -> None:
        if not self.objects:
            raise ValueError("objects: a sequence tracker needs at least one object seen")
        self.trackers = {}
        for color, (centre, size) in self.objects.items():
            scene = replace(self.scene, object_position=tuple(centre), object_color=color,
                            object_color_confidence=1.0, object_size=None if size is None else tuple(size))
            self.trackers[color] = DemonstrationTracker(self.rig, self.segmenter, scene, self.apparatus)
        self.approach = {c: deque(maxlen=APPROACH_FRAMES) for c in self.objects}

    @property
    def act(self) -> int:
        return max(0, len(self.order) - 1)

    def add(self, t: float, left: np.ndarray, right: np.ndarray) -> ActView:
        observations = {c: tr.observer.observe(t, left, right) for c, tr in self.trackers.items()}
        hand = next((o.hand() for o in observations.values() if o.hand() is not None), None)
        for c, obs in observations.items():
            tr = self.trackers[c]
            if c in self.order:
                tr.stream.add(obs)
                continue
            if hand is not None and self._distance(hand, c) > tr.params.near:
                self.approach[c].clear()
            self.approach[c].append(obs)
            if c not in self.order and not self.order:
                tr.stream.add(obs)  # before the first grasp: act 0's verdicts so far, whichever object
        if hand is not None:
            free = [c for c in self.objects if c not in self.order]
            at = sorted((self._distance(hand, c), c) for c in free)
            at = [c for d, c in at if d < GRASP_M]
            current = self.order[-1] if self.order else None
            if at and (current is None or self._distance(hand, current) >= GRASP_M):
                self._open(at[0])
        if self.order:
            color = self.order[-1]
            return ActView(self.act, color, self.trackers[color].classify(), observations[color])
        nearest = self._nearest(hand)  # act 0's verdicts so far, its object not named until its grasp
        c = replace(self.trackers[nearest].classify(), color=Verdict.unseen())
        return ActView(self.act, None, c, observations[nearest])

    def _open(self, color: str) -> None:
        """Act len(order) takes object `color`: its rules start from the hand's approach to it."""
        tr = self.trackers[color]
        tr.stream = StreamClassifier(tr.scene, self.apparatus.object_size[2], tr.params)
        for obs in self.approach[color]:
            tr.stream.add(obs)
        self.approach[color].clear()
        self.order.append(color)

    def _distance(self, hand: np.ndarray, color: str) -> float:
        return float(np.linalg.norm(hand - np.asarray(self.objects[color][0])))

    def _nearest(self, hand: np.ndarray | None) -> str:
        if hand is None:
            return next(iter(self.objects))
        return min(self.objects, key=lambda c: self._distance(hand, c))
