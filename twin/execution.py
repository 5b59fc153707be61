"""Execution: follow a joint trajectory with the PD drives, close and open the hand, report the outcome.

The object is carried by friction only: the hand closes along its grip synergy (twin.hand) and the
physics decides whether the object comes along, slips or falls. The outcome is what the physics says:
where the object came to rest (which target, by the layout's footprints and surface heights, or none),
which robot links touched the bridge or the targets (and whether the carried object hit the bridge or
the robot's own arm: ARM_LINKS, e.g. "object/link_1" when a transport swung it into the base column),
the simulated duration and the worst PD tracking error.

`Execution` advances step by step (the twin service publishes progress and frames in between);
`execute` runs one to the end. Nothing here is random: the same scene, trajectory and configuration
give the same outcome bit for bit (PhysX CPU with enhanced determinism, twin.physics).

The scene is found by name: the obstacles are the entities named after the layout boxes
("pillar_left", "pillar_right", "bar", "target_high", "target_low"), as twin/world.py and twin/rig.py
name them. A bar parked away from the workspace simply never touches anything.

Bounds: a trajectory lasts at most MAX_DURATION_S and has at most MAX_SAMPLES waypoints (ExecutionError
beyond); the PD reference is evaluated in blocks of REFERENCE_BLOCK physics steps as the execution goes,
so memory stays a few hundred kB whatever the duration. `Execution.outcome(preempted_by=...)` reports an
execution ended early (a reset, stage or stop): the object where it is then, `preempted` set.

Errors: `ExecutionError` (a ValueError) for a malformed trajectory, naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import sapien
from scipy.interpolate import PchipInterpolator

from bus.messages import Trajectory as BusTrajectory
from twin import hand, layout
from twin.robot import Robot
from twin.scenario import Scenario


INTERPOLATIONS = ("pchip", "min-jerk")
ARM_LINKS = ("base_link", "link_1", "link_2", "link_3", "link_4", "link_5")  # not the flange nor the hand
MIN_JERK_PEAK = 1.875  # peak / mean speed of a minimum-jerk segment
# The caps every receiver of a Trajectory shares (bus.messages.Trajectory: 60 s, 2048 waypoints; the
# planner's trajectories last 5-15 s through tens of via postures), enforced here too for trajectories
# built in-process, so one request can never hold the twin for long nor ask for GBs.
MAX_DURATION_S = float(BusTrajectory.MAX_DURATION_S)
MAX_SAMPLES = int(BusTrajectory.MAX_SAMPLES)
REFERENCE_BLOCK = 500  # physics steps of reference evaluated at once (1 s at dt 1/500: 48 kB)


class ExecutionError(ValueError):
    """A trajectory that cannot be executed; the message names the field."""


@dataclass(frozen=True)
class Trajectory:
    """Arm waypoints `q` (N x 6, rad) at `times` (N, s, from 0), and hand events.

    The hand closes along `grip`'s synergy from `t_close` over `close_s` and opens from `t_open` over
    `open_s` (either may be None). Between waypoints the path is `interpolation`: "pchip", a
    shape-preserving cubic through all waypoints (never overshoots one), or "min-jerk", a rest-to-rest
    minimum-jerk move per segment (what planner/ produces: its `close_at`/`open_at` are t_close/t_open).
    """

    times: np.ndarray
    q: np.ndarray
    grip: str | None = None
    t_close: float | None = None
    t_open: float | None = None
    close_s: float = 0.8
    open_s: float = 0.4
    interpolation: str = "pchip"

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def validate(traj: Trajectory, robot: Robot, speed_margin: float = 1.05) -> Trajectory:
    """Check shapes, time order, joint limits and joint speeds; return a copy with float arrays."""
    times = np.asarray(traj.times, dtype=float)
    q = np.asarray(traj.q, dtype=float)
    if times.ndim != 1 or len(times) < 2:
        raise ExecutionError(f"times: expected at least 2 sample times, got shape {times.shape}")
    if len(times) > MAX_SAMPLES:
        raise ExecutionError(f"times: {len(times)} samples, at most {MAX_SAMPLES} are accepted")
    if q.shape != (len(times), 6):
        raise ExecutionError(f"q: expected shape ({len(times)}, 6), got {q.shape}")
    if not (np.isfinite(times).all() and np.isfinite(q).all()):
        raise ExecutionError("times, q: values must be finite")
    if abs(times[0]) > 1e-9 or np.any(np.diff(times) <= 0):
        raise ExecutionError("times: must start at 0 and increase strictly")
    if times[-1] > MAX_DURATION_S:
        raise ExecutionError(f"times: the trajectory lasts {times[-1]:.6g} s, at most {MAX_DURATION_S:g} s "
                             "are accepted")
    lo, hi = robot.lower[:6] - 1e-6, robot.upper[:6] + 1e-6
    bad = np.argwhere((q < lo) | (q > hi))
    if len(bad):
        i, j = bad[0]
        raise ExecutionError(f"q[{i}][{j}]: {q[i, j]:.3f} rad is outside the limits of joint A{j + 1} "
                             f"[{lo[j]:.3f}, {hi[j]:.3f}]")
    if traj.interpolation not in INTERPOLATIONS:
        raise ExecutionError(f"interpolation: expected one of {', '.join(INTERPOLATIONS)}, got {traj.interpolation!r}")
    peak = MIN_JERK_PEAK if traj.interpolation == "min-jerk" else 1.0
    speed = peak * np.abs(np.diff(q, axis=0)) / np.diff(times)[:, None]
    over = np.argwhere(speed > robot.max_velocity[:6] * speed_margin)
    if len(over):
        i, j = over[0]
        raise ExecutionError(f"q[{i + 1}][{j}]: joint A{j + 1} would move at {speed[i, j]:.2f} rad/s, "
                             f"over its {robot.max_velocity[j]:.2f} rad/s")
    if traj.grip is not None and traj.grip not in hand.GRIPS:
        raise ExecutionError(f"grip: expected one of {', '.join(hand.GRIPS)} or None, got {traj.grip!r}")
    if (traj.t_close is not None or traj.t_open is not None) and traj.grip is None:
        raise ExecutionError("grip: hand events need a grip")
    for name in ("t_close", "t_open"):
        t = getattr(traj, name)
        if t is not None and not 0.0 <= t <= times[-1]:
            raise ExecutionError(f"{name}: {t} s lies outside the trajectory [0, {times[-1]}] s")
    if traj.t_close is not None and traj.t_open is not None and traj.t_open < traj.t_close + traj.close_s:
        raise ExecutionError("t_open: the hand must finish closing (t_close + close_s) before it opens")
    if traj.close_s <= 0 or traj.open_s <= 0:
        raise ExecutionError("close_s, open_s: must be positive")
    return Trajectory(times, q, traj.grip, traj.t_close, traj.t_open, traj.close_s, traj.open_s, traj.interpolation)


def min_jerk(times: np.ndarray, q: np.ndarray):
    """Reference (q, qd) at times t (array, s) along rest-to-rest minimum-jerk segments between waypoints."""

    def at(t):
        t = np.atleast_1d(np.asarray(t, float))
        k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
        dur = times[k + 1] - times[k]
        u = np.clip((t - times[k]) / dur, 0.0, 1.0)[:, None]
        delta = q[k + 1] - q[k]
        pos = q[k] + delta * u**3 * (10 - 15 * u + 6 * u**2)
        vel = delta * 30 * u**2 * (1 - u) ** 2 / dur[:, None]
        return pos, vel

    return at


def pchip(times: np.ndarray, q: np.ndarray):
    """Reference (q, qd) at times t (array, s) along a shape-preserving cubic through the waypoints."""
    path = PchipInterpolator(times, q, axis=0)
    speed = path.derivative()

    def at(t):
        t = np.atleast_1d(np.clip(np.asarray(t, float), times[0], times[-1]))
        return path(t), speed(t)

    return at


TILT_MAX_DEG = 10.0
"""Most an object may be tilted (its z axis from the vertical, degrees) and still count as placed.

Why 10: a box standing on its bottom face settles within about 1 degree of vertical (the contact offset,
1 mm over a 5 cm face); one resting on an edge, leaning on the bar, a pillar or a target's rim, or lying
on its side, is tilted by several degrees to 90. Ten leaves room for settling and catches every one of
those: an object on the target but tipped over is not placed (issue 11: FG + BT placements that ended
`upright: False` used to count)."""


@dataclass(frozen=True)
class ExecutionConfig:
    settle_s: float = 1.0  # at most this long after the last waypoint for the object to come to rest (s)
    rest_speed: float = 0.005  # the object rests below this speed (m/s) ...
    rest_hold_s: float = 0.1  # ... for this long (s)
    place_tolerance: float = 0.01  # object bottom to target surface (m)
    upright_cos: float = float(np.cos(np.deg2rad(TILT_MAX_DEG)))  # object z axis within TILT_MAX_DEG of vertical


@dataclass(frozen=True)
class Outcome:
    placed_at: str | None  # "high" | "low" | None
    object_position: tuple[float, float, float]
    upright: bool
    collisions: int  # distinct robot-link/obstacle pairs in contact, plus carried-object/bridge and /arm pairs
    contacts: tuple[str, ...]  # those pairs, "link/obstacle", sorted
    duration: float  # simulated seconds from the first waypoint until the object rested
    max_tracking_error: float  # worst |q - q_ref| of an arm joint along the trajectory (rad)
    preempted_by: str | None = None  # the request that ended it early ("reset", "stage", "stop"), or None
    objects: dict = field(default_factory=dict)  # colour -> Rest: where every object of the world is (issue 16)

    @property
    def preempted(self) -> bool:
        return self.preempted_by is not None


def hand_target(traj: Trajectory, t: float, released_from=None) -> np.ndarray | None:
    """The hand's drive targets at time t, or None before any hand event (leave the hand as it is).

    `released_from` is the hand's posture at `t_open` (the opening starts from where the hand is).
    """
    if traj.grip is None:
        return None
    if traj.t_open is not None and t >= traj.t_open:
        return hand.opening(released_from, min((t - traj.t_open) / traj.open_s, 1.0))
    if traj.t_close is not None and t >= traj.t_close:
        return hand.posture(traj.grip, min((t - traj.t_close) / traj.close_s, 1.0))
    return None


def tilt_deg(pose: sapien.Pose) -> float:
    """How far the object's z axis is from the vertical (degrees)."""
    z = pose.to_transformation_matrix()[2, 2]
    return float(np.degrees(np.arccos(np.clip(z, -1.0, 1.0))))


@dataclass(frozen=True)
class Rest:
    """Where one object is: the target it rests on (or None), its centre (m) and whether it stands upright."""

    placed_at: str | None
    position: tuple[float, float, float]
    upright: bool


def rest_of(scenario: Scenario, pose: sapien.Pose, size=None, cfg: "ExecutionConfig | None" = None) -> Rest:
    """The judge's view of one object at `pose` (extents `size`, default the scenario's object's)."""
    cfg = cfg or ExecutionConfig()
    z_axis = pose.to_transformation_matrix()[:3, 2]
    return Rest(target_at(scenario, pose, cfg.place_tolerance, size=size), tuple(float(v) for v in pose.p),
                bool(z_axis[2] >= cfg.upright_cos))


def target_at(scenario: Scenario, pose: sapien.Pose, tolerance: float, tilt_max: float = TILT_MAX_DEG,
              size=None) -> str | None:
    """The target the object rests on, standing: its centre over the footprint, its lowest corner on the
    surface (within `tolerance` m) and tilted by at most `tilt_max` degrees (TILT_MAX_DEG); else None.
    `size`: the object's extents (default the scenario's object's; another object of a sequence)."""
    if tilt_deg(pose) > tilt_max:
        return None
    half = np.asarray(scenario.object.size if size is None else size) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    rot = pose.to_transformation_matrix()[:3, :3]
    bottom = pose.p[2] + (corners @ rot.T)[:, 2].min()
    for name, t in scenario.targets.items():
        (tx, ty), (sx, sy) = t.position, t.size
        if abs(pose.p[0] - tx) <= sx / 2 and abs(pose.p[1] - ty) <= sy / 2:
            if abs(bottom - layout.surface_height(scenario, name)) <= tolerance:
                return name
    return None


def _bridge_names(scenario: Scenario) -> set[str]:
    return {b.name for b in layout.bridge(scenario, bar=True)}


def _obstacle_names(scenario: Scenario) -> set[str]:
    return _bridge_names(scenario) | {b.name for b in layout.targets(scenario)}


@dataclass
class Execution:
    """One trajectory being executed in `scene` by `robot`, carrying `obj`; call `step` until done."""

    scene: sapien.Scene
    robot: Robot
    obj: sapien.Entity
    scenario: Scenario
    traj: Trajectory
    cfg: ExecutionConfig = field(default_factory=ExecutionConfig)
    others: tuple = ()  # the other objects of a sequence (entities): touching one is a collision
    size: tuple | None = None  # extents of `obj` (default the scenario's object's)

    def __post_init__(self) -> None:
        self.traj = validate(self.traj, self.robot)
        self.dt = self.scene.get_timestep()
        self.t = 0.0
        self._reference = (min_jerk if self.traj.interpolation == "min-jerk" else pchip)(self.traj.times, self.traj.q)
        self._last_step = int(np.ceil(self.traj.duration / self.dt))  # the reference holds the end from here
        self._block = -1  # index of the block of reference steps in _q_ref / _qd_ref
        self._k = 0
        self._hand_set: np.ndarray | None = None
        self._robot_entities = self.robot.entities
        names = _obstacle_names(self.scenario)
        self._obstacles = {e for e in self.scene.entities if e.name in names} | set(self.others)
        self._bridge = {e for e in self._obstacles if e.name in _bridge_names(self.scenario)}
        self._arm = {e for e in self._robot_entities if e.name in ARM_LINKS}
        self._body = self.obj.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        self._pairs: set[str] = set()
        self._max_error = 0.0
        self._rest_since: float | None = None
        self._released_from: np.ndarray | None = None
        self.done = False

    @property
    def progress(self) -> float:
        return min(self.t / self.traj.duration, 1.0)

    def step(self, n: int = 1) -> bool:
        """Advance n physics steps (fewer if it finishes); True once the outcome is ready."""
        for _ in range(n):
            if self.done:
                break
            self._one_step()
        return self.done

    def _reference_at(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(q_ref, qd_ref) at physics step k, evaluated REFERENCE_BLOCK steps at a time (one interpolation
        call per block: per-step calls cost more than PhysX; a whole-trajectory table could be GBs)."""
        k = min(k, self._last_step)
        block, i = divmod(k, REFERENCE_BLOCK)
        if block != self._block:
            steps = (block * REFERENCE_BLOCK + np.arange(REFERENCE_BLOCK)) * self.dt
            self._q_ref, self._qd_ref = self._reference(np.minimum(steps, self.traj.duration))
            self._qd_ref[steps >= self.traj.duration] = 0.0
            self._block = block
        return self._q_ref[i], self._qd_ref[i]

    def _one_step(self) -> None:
        traj, t = self.traj, self.t
        q_ref, qd_ref = self._reference_at(self._k)
        if t < traj.duration:
            self._max_error = max(self._max_error, float(np.abs(self.robot.arm_q - q_ref).max()))
        self.robot.track(q_ref, qd_ref)
        if traj.t_open is not None and t >= traj.t_open and self._released_from is None:
            self._released_from = self.robot.hand_q
        h = hand_target(traj, t, self._released_from)
        if h is not None and (self._hand_set is None or not np.array_equal(h, self._hand_set)):
            self.robot.set_hand_target(h)
            self._hand_set = h
        self.robot.compensate_gravity()
        self.scene.step()
        self._k += 1
        self.t = self._k * self.dt
        self._record_contacts()
        if self.t >= traj.duration:
            self._check_rest()

    def _record_contacts(self) -> None:
        for contact in self.scene.get_contacts():
            a, b = contact.bodies[0].entity, contact.bodies[1].entity
            for mover, other in ((a, b), (b, a)):
                hit = (mover in self._robot_entities and other in self._obstacles) or (
                    mover is self.obj and (other in self._bridge or other in self._arm))
                if hit and any(np.any(p.impulse != 0) for p in contact.points):
                    self._pairs.add(f"{mover.name}/{other.name}")

    def _check_rest(self) -> None:
        speed = float(np.linalg.norm(self._body.get_linear_velocity()))
        if speed < self.cfg.rest_speed:
            self._rest_since = self.t if self._rest_since is None else self._rest_since
        else:
            self._rest_since = None
        rested = self._rest_since is not None and self.t - self._rest_since >= self.cfg.rest_hold_s
        if rested or self.t >= self.traj.duration + self.cfg.settle_s:
            self.done = True

    def outcome(self, preempted_by: str | None = None) -> Outcome:
        """What the physics says now; `preempted_by` names the request that ended the execution early."""
        rest = rest_of(self.scenario, self.obj.get_pose(), self.size, self.cfg)
        return Outcome(
            placed_at=rest.placed_at,
            object_position=rest.position,
            upright=rest.upright,
            collisions=len(self._pairs),
            contacts=tuple(sorted(self._pairs)),
            duration=round(self.t, 9),
            max_tracking_error=self._max_error,
            preempted_by=preempted_by,
        )


def execute(scene: sapien.Scene, robot: Robot, obj: sapien.Entity, scenario: Scenario, traj: Trajectory,
            cfg: ExecutionConfig = ExecutionConfig()) -> Outcome:
    """Run a trajectory to the end and return its outcome."""
    run = Execution(scene, robot, obj, scenario, traj, cfg)
    while not run.step(100):
        pass
    return run.outcome()
