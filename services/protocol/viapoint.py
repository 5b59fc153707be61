"""The via-point imitator: the paper's comparison (MODEL.md section 6), a robot that reproduces the
demonstrator's tracked hand path instead of inferring the goal.

From the same observation the goal-directed robot had (tracking's per-frame Evidence and Scene of one
trial) it takes the demonstrator's 3-D hand track and the grip vision classified, and nothing else:
1. `demonstrated_path`: where the object started (first seen), when it was lifted (first seen more than
   LIFT_M from its start), the grasp (the last still hand frame before the lift), the release (the first
   still hand frame once the object is within 2 REST_M of where it ended), and the hand's positions from the
   final approach (the last APPROACH_M before the grasp) through the carry to the withdrawal (the first
   APPROACH_M after the release), smoothed (Savitzky-Golay) and thinned to SPACING_M;
2. the robot's held object follows the hand's displacement: via point c_i = object start + (hand_i -
   hand at the grasp), mapped to the robot's hand by IK with the copied grip (planner.follow);
3. of the IK solutions along the path it takes one whose postures keep its body clear of the scene
   tracking perceived (the Scene of this trial with the planner's perception margins, never the
   scenario), but the path itself is never changed; the trajectory goes to the twin as is (no planner,
   no R(t): the copy teaches cognition nothing), and the physics says what happened.
Its failures are the paper's: with the act occluded after the grasp there is no path to follow (experiment
2: "nothing to copy"); copying the FG path that the human took with the bar removed drives the robot's
side-grasping hand into its own bar (experiment 3: a collision). Thresholds: LIFT_M 3 cm is three times
the object track's frame-to-frame noise (about 1 cm when the hand covers it); REST_M 1 cm the same noise;
a hand step under STILL_M 5 mm per 0.1 s frame is a pause (the grasp's 0.3 s dwell); APPROACH_M 0.25 m
takes in the demonstrator's descent from above the bridge (it comes down from the bar top + 0.16 m): the
robot starts at HOME above the bridge too, and with 0.10 m its straight reach to the copy's first via
point swept the thumb through the bar (measured in the default scene, t = 1.06 s).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LIFT_M = 0.03
REST_M = 0.01
STILL_M = 0.005
APPROACH_M = 0.25
SPACING_M = 0.015


@dataclass
class SeenPath:
    """What the imitator extracted from one demonstration (via points of the object's centre, m)."""

    grip: str | None
    approach: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    carried: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    withdraw: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    missing: str = ""  # why there is nothing to follow ("" when the path is complete)

    @property
    def complete(self) -> bool:
        return not self.missing

    @property
    def end(self) -> list[float] | None:
        return None if len(self.carried) == 0 else [round(float(v), 4) for v in self.carried[-1]]


def _smooth(points: np.ndarray) -> np.ndarray:
    """Savitzky-Golay (window 5, order 2) on each axis, the end points kept as seen."""
    if len(points) < 5:
        return points
    from scipy.signal import savgol_filter

    out = savgol_filter(points, 5, 2, axis=0)
    out[0], out[-1] = points[0], points[-1]
    return out


def _thin(points: np.ndarray, spacing: float) -> np.ndarray:
    """Keep a via point when it is `spacing` m from the last kept one; the last point always."""
    if len(points) == 0:
        return points
    kept = [points[0]]
    for p in points[1:-1]:
        if np.linalg.norm(p - kept[-1]) >= spacing:
            kept.append(p)
    if len(points) > 1:
        kept.append(points[-1])
    return np.array(kept)


def demonstrated_path(evidence) -> SeenPath:
    """The demonstrated path of one trial's `evidence` (bus.messages.Evidence, in arrival order)."""
    grip = None
    for ev in evidence:
        if ev.grip_visible and ev.grip is not None:
            grip = ev.grip
    if grip is None:
        return SeenPath(None, missing="no grasp was seen")
    hand = [(i, np.asarray(ev.hand, float)) for i, ev in enumerate(evidence) if ev.hand is not None]
    objs = [(i, np.asarray(ev.object, float)) for i, ev in enumerate(evidence) if ev.object is not None]
    if not objs:
        return SeenPath(grip, missing="the object was never seen")
    start = objs[0][1]
    lift = next((i for i, p in objs if np.linalg.norm(p - start) > LIFT_M), None)
    t_hidden = next((round(ev.t, 2) for ev in evidence if ev.grip is not None and ev.hand is None), None)
    if lift is None:
        when = f" (hidden from t = {t_hidden} s)" if t_hidden is not None else ""
        return SeenPath(grip, missing=f"the object was never seen carried{when}: no path to follow")
    end = objs[-1][1]
    by_frame = dict(hand)
    near_end = [i for i, p in objs if i > lift and np.linalg.norm(p - end) <= 2 * REST_M]
    release = next((i for i in near_end if i in by_frame and i - 1 in by_frame
                    and np.linalg.norm(by_frame[i] - by_frame[i - 1]) < STILL_M), None)
    before = [i for i, _ in hand if i < lift]
    grasp = next((i for i in reversed(before) if i - 1 in by_frame
                  and np.linalg.norm(by_frame[i] - by_frame[i - 1]) < STILL_M), None)
    if grasp is None or release is None or release not in by_frame:
        return SeenPath(grip, missing="the hand was not seen at the grasp and the release: no path to follow")
    h0 = by_frame[grasp]
    approach = [p for i, p in hand if i < grasp and np.linalg.norm(p - h0) <= APPROACH_M
                and all(np.linalg.norm(by_frame[j] - h0) <= APPROACH_M for j in by_frame if i <= j <= grasp)]
    carried = [p for i, p in hand if grasp <= i <= release]
    h1 = by_frame[release]
    withdraw = []
    for i, p in hand:
        if i > release:
            if np.linalg.norm(p - h1) > APPROACH_M:
                break
            withdraw.append(p)
    offset = start - h0  # the object's centre from the hand's tracked position at the grasp

    def via(points) -> np.ndarray:
        pts = np.array(points, float).reshape(-1, 3) + offset
        return pts

    carried_v = _thin(_smooth(via(carried)), SPACING_M)
    return SeenPath(grip, _thin(_smooth(via(approach)), SPACING_M), carried_v, _thin(_smooth(via(withdraw)),
                                                                                    SPACING_M))


@dataclass
class ViaPointRecord:
    experiment: str
    path: SeenPath
    ik: str = ""  # why the path has no IK ("" when it has)
    outcome: object | None = None  # bus.messages.Outcome
    demonstrated_goal: str | None = None  # the judge's, after the fact: never given to the imitator
    unseen: str = ""  # why the perceived scene cannot be followed in ("" when it can)

    @property
    def success(self) -> bool:
        o = self.outcome
        return bool(o is not None and o.placed_at == self.demonstrated_goal and o.collisions == 0)

    def why(self) -> str:
        if not self.path.complete:
            return f"nothing to follow: {self.path.missing}"
        if self.unseen:
            return f"perception: {self.unseen}"
        if self.ik:
            return self.ik
        o = self.outcome
        if o is not None and o.collisions:
            return f"collided: {', '.join(o.contacts[:3])}"
        return "" if self.success else f"placed at {o.placed_at if o else None}"

    def failure_class(self) -> str | None:
        """perception (nothing seen to follow, or no usable scene estimate), plan (no IK along the path),
        physics (the twin's verdict)."""
        if self.success:
            return None
        if not self.path.complete or self.unseen:
            return "perception"
        return "plan" if self.ik else "physics"

    def row(self) -> dict:
        o, p = self.outcome, self.path
        return {"experiment": self.experiment,
                "copied": {"grip": p.grip, "via_points": int(len(p.approach) + len(p.carried) + len(p.withdraw)),
                           "end": p.end},
                "outcome": {"placed_at": o.placed_at if o else None, "collisions": o.collisions if o else 0,
                            "success": self.success},
                "why": self.why()}

    def facts(self) -> dict:
        o = self.outcome
        return {**self.row(), "success": self.success, "class": self.failure_class(),
                "contacts": list(o.contacts)[:6] if o is not None else []}


def trajectory_message(traj, t: float):
    """planner.act.Trajectory -> the twin's bus.messages.Trajectory."""
    from bus.messages import Trajectory

    return Trajectory(t=t, times=traj.times, q=traj.q, grip=traj.grip, t_close=traj.close_at, t_open=traj.open_at,
                      close_s=traj.close_s, open_s=traj.open_s, interpolation="min-jerk")


async def imitate(trial, rec) -> ViaPointRecord:
    """Follow trial record `rec`'s seen demonstration and, when there is a path with IK, execute it.

    Everything it acts on is what tracking reported in this trial: the hand path (Evidence), the object's
    measured size and the scene its own body is checked against (the Scene, as the goal-directed robot
    plans in it: planner.workspace with the perception margins). `rec.scenario` is the judge's: only
    the demonstrated goal is read from it, to judge the outcome afterwards."""
    import asyncio

    from planner import follow, robot
    from planner.collision import scene_from
    from planner.errors import PlannerInputError
    from services.nodes.planner import workspace_from_scene
    from services.protocol import plan_client

    path = demonstrated_path([ev for _, ev in rec.observation.evidence])
    vp = ViaPointRecord(rec.experiment, path, demonstrated_goal=rec.scenario.demonstration.goal)
    if path.complete:
        try:
            perceived = rec.observation.scene or await plan_client.perceived_scene(trial.bus)
            workspace = workspace_from_scene(perceived)
        except (plan_client.NoScene, PlannerInputError) as exc:
            vp.unseen = str(exc)
    if path.complete and not vp.unseen:
        model = robot.load_or_default()
        scene = scene_from(workspace, object_at=None)
        result = await asyncio.to_thread(follow.follow_act, model, path.grip, workspace.object_size, path.approach,
                                         path.carried, path.withdraw, trial.start_posture(), scene)
        if not result.ok:
            vp.ik = result.reason
        else:
            plan = _Plan(trajectory_message(result.trajectory, trial.sim_t))
            vp.outcome = await trial.execute(rec, plan, step="viapoint")
    await trial.event(rec, "result", f"via-point imitator: {vp.why() or 'success'}", viapoint=vp.row())
    return vp


@dataclass
class _Plan:
    """What Trial.execute needs of a plan: the twin's Trajectory message."""

    trajectory: object
