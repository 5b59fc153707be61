"""The robot in the twin: the URDF articulation added to a scene, PD drives with gravity compensation.

`build_robot(scene)` expects a scene made by `twin.physics.create_scene` (its PhysX configs must be set
before the scene exists); it adds the KUKA + hand with its root fixed at the world origin (the table top
is z = 0 in the world frame, ARCHITECTURE.md section 7), so the caller builds the table and the rest of
the workspace around it. The robot does not collide with itself (fingers may touch each other while
closing without locking the hand); it collides with everything else.

Joint order used everywhere in twin/ (and by the planner): the six arm joints A1..A6, then the hand's 16
joints finger by finger (index, middle, ring, thumb), each j0 (abduction) .. j3. SAPIEN's own order
(breadth-first) is translated here once.

Drive gains (PhysX implicit PD in force mode, stable with stiff gains at the twin's time step): the
arm's gains are stiff and overdamped for its links' inertias (a few kg m^2), with the trajectory's
velocity as the drive's velocity target, so a smooth trajectory is tracked within a fraction of a
degree (tests/twin/test_execution.py); the force limits are the URDF efforts. The fingers get
4 N m/rad and 0.7 N m limits (Allegro's joint torque): a closed finger presses with a few newtons, what
friction needs to hold a 0.14 kg object (PLATFORM.md: moderate finger force limits). The thumb is
limited to 0.3 N m: on a 0.05 m object only the middle finger meets it in a PG pinch (the index and ring
pass beside), and a full-strength thumb, on its shorter lever, pushed the object 3 cm along the fingers
during the planner's fast transports until it fell out; at 0.3 N m both pinch forces balance and the
planner's PG + AT act places the object on the high target.

Errors: `RobotError` (a ValueError) for a wrong-sized or non-finite joint vector.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sapien

from twin import physics
from twin.assets import make_urdf

URDF = Path(__file__).with_name("assets") / "robot.urdf"
ARM_JOINTS = tuple(j[0] for j in make_urdf.ARM_JOINTS)
FINGERS = ("index", "middle", "ring", "thumb")
HAND_JOINTS = tuple(f"{f}_j{k}" for f in FINGERS for k in range(4))
JOINTS = ARM_JOINTS + HAND_JOINTS
TIP_LINKS = tuple(f"{f}_distal" for f in FINGERS)
HOME = np.deg2rad([0.0, -90.0, 90.0, 0.0, 45.0, 0.0])  # upright arm, palm tilted towards the table
NO_SELF_COLLISION = 1 << 30  # collision group-2 bit shared by every robot shape


class RobotError(ValueError):
    """A joint vector or robot setting that cannot be applied; the message says which."""


@dataclass(frozen=True)
class DriveGains:
    arm_stiffness: tuple[float, ...] = (2.0e4, 2.0e4, 1.0e4, 2.0e3, 2.0e3, 1.0e3)  # N m / rad
    arm_damping: tuple[float, ...] = (2.0e3, 2.0e3, 1.0e3, 1.0e2, 1.0e2, 5.0e1)  # N m s / rad
    hand_stiffness: float = 4.0  # N m / rad
    hand_damping: float = 0.1  # N m s / rad
    hand_force_limit: float = make_urdf.FINGER_EFFORT  # N m
    thumb_force_limit: float = 0.3  # N m: one finger opposes it in a PG pinch (see the module docstring)


def _vector(q, n: int, what: str) -> np.ndarray:
    a = np.asarray(q, dtype=float)
    if a.shape != (n,):
        raise RobotError(f"{what}: expected {n} joint values, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise RobotError(f"{what}: joint values must be finite, got {a}")
    return a


class Robot:
    """The articulation with named joints, PD drive targets and gravity compensation."""

    def __init__(self, articulation: sapien.physx.PhysxArticulation, gains: DriveGains):
        self.articulation = articulation
        joints = {j.name: j for j in articulation.get_active_joints()}
        missing = [n for n in JOINTS if n not in joints]
        if missing:
            raise RobotError(f"URDF lacks joints {missing}")
        self.joints = [joints[n] for n in JOINTS]
        self._arm_joints = self.joints[:6]
        order = [j.name for j in articulation.get_active_joints()]
        self.index = np.array([order.index(n) for n in JOINTS])  # ours -> SAPIEN's
        self.links = {link.name: link for link in articulation.get_links()}
        limits = np.array([j.get_limits()[0] for j in self.joints])
        self.lower, self.upper = limits[:, 0], limits[:, 1]
        self.max_velocity = np.full(len(JOINTS), make_urdf.FINGER_SPEED)  # rad/s
        self.max_velocity[:6] = np.deg2rad([j[6] for j in make_urdf.ARM_JOINTS])
        self._pinocchio = None
        self.set_gains(gains)

    def set_gains(self, gains: DriveGains) -> None:
        """Apply drive stiffness, damping and force limits to every joint."""
        self.gains = g = gains
        for i, joint in enumerate(self.joints):
            if i < 6:
                effort = make_urdf.ARM_JOINTS[i][7]
                joint.set_drive_property(g.arm_stiffness[i], g.arm_damping[i], effort)
            else:
                limit = g.thumb_force_limit if JOINTS[i].startswith("thumb") else g.hand_force_limit
                joint.set_drive_property(g.hand_stiffness, g.hand_damping, limit)

    # ------------------------------------------------------------ state
    def ours(self, v: np.ndarray) -> np.ndarray:
        """A SAPIEN-ordered joint vector in our order."""
        return np.asarray(v, dtype=float)[self.index]

    def theirs(self, v: np.ndarray) -> np.ndarray:
        """Our joint vector in SAPIEN's order."""
        out = np.zeros(len(JOINTS))
        out[self.index] = v
        return out

    @property
    def q(self) -> np.ndarray:
        """Joint positions (rad), our order: A1..A6 then the 16 hand joints."""
        return self.ours(self.articulation.get_qpos())

    @property
    def qd(self) -> np.ndarray:
        """Joint velocities (rad/s), our order."""
        return self.ours(self.articulation.get_qvel())

    @property
    def arm_q(self) -> np.ndarray:
        return self.q[:6]

    @property
    def hand_q(self) -> np.ndarray:
        return self.q[6:]

    def reset(self, arm_q, hand_q) -> None:
        """Teleport to a posture at rest (only between trials) and hold it."""
        q = np.concatenate([_vector(arm_q, 6, "arm_q"), _vector(hand_q, 16, "hand_q")])
        outside = np.flatnonzero((q < self.lower - 1e-6) | (q > self.upper + 1e-6))
        if len(outside):
            i = outside[0]
            raise RobotError(f"reset: {JOINTS[i]} = {q[i]:.3f} rad is outside [{self.lower[i]:.3f}, {self.upper[i]:.3f}]")
        q = np.clip(q, self.lower, self.upper)
        self.articulation.set_qpos(self.theirs(q))
        self.articulation.set_qvel(np.zeros(len(JOINTS)))
        self.set_arm_target(q[:6])
        self.set_hand_target(q[6:])

    # ------------------------------------------------------------ drives
    def set_arm_target(self, q, qd=None) -> None:
        """PD targets for A1..A6 (rad, rad/s); positions are clipped to the joint limits."""
        q = np.clip(_vector(q, 6, "arm target"), self.lower[:6], self.upper[:6])
        qd = np.zeros(6) if qd is None else _vector(qd, 6, "arm velocity target")
        for joint, qi, vi in zip(self.joints[:6], q, qd):
            joint.set_drive_target(float(qi))
            joint.set_drive_velocity_target(float(vi))

    def track(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Arm PD targets without checks, for the execution loop (its trajectory is validated once)."""
        for joint, qi, vi in zip(self._arm_joints, q.tolist(), qd.tolist()):
            joint.set_drive_target(qi)
            joint.set_drive_velocity_target(vi)

    def set_hand_target(self, q) -> None:
        """PD targets for the 16 hand joints (rad), our order; clipped to the joint limits."""
        q = np.clip(_vector(q, 16, "hand target"), self.lower[6:], self.upper[6:])
        for joint, qi in zip(self.joints[6:], q):
            joint.set_drive_target(float(qi))

    def arm_target(self) -> np.ndarray:
        return np.array([j.get_drive_target()[0] for j in self.joints[:6]])

    def compensate_gravity(self) -> None:
        """Feed forward the passive forces (gravity, Coriolis); call before every scene step."""
        self.articulation.set_qf(self.articulation.compute_passive_force(gravity=True, coriolis_and_centrifugal=True))

    # ------------------------------------------------------------ geometry
    def link_pose(self, name: str) -> np.ndarray:
        """World pose of a link or frame (e.g. `grasp_pg`) as a 4x4 matrix."""
        if name not in self.links:
            raise RobotError(f"no link named {name!r}")
        return self.links[name].entity_pose.to_transformation_matrix()

    def pinocchio(self):
        """SAPIEN's Pinocchio model of this articulation (built once; SAPIEN's joint order)."""
        if self._pinocchio is None:
            self._pinocchio = self.articulation.create_pinocchio_model()
        return self._pinocchio

    @property
    def entities(self) -> set[sapien.Entity]:
        return {link.entity for link in self.articulation.get_links()}


def build_robot(scene: sapien.Scene, gains: DriveGains = DriveGains(), cfg: physics.PhysicsConfig = physics.PhysicsConfig(),
                arm_q=HOME, hand_q=None, urdf: Path = URDF) -> Robot:
    """Load the URDF into `scene` (root fixed at the world origin) and hold `arm_q` / `hand_q`.

    `hand_q` defaults to the open hand (twin.hand.OPEN). Fingertip links get the finger friction and
    a torsional patch radius; the rest of the robot the finger material too (rubber-covered hand, the
    arm only touches things by accident).
    """
    from twin import hand  # local: hand imports robot's joint names

    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    f = cfg.finger
    loader.set_material(f.static, f.dynamic, f.restitution)
    for link in TIP_LINKS:
        loader.set_link_patch_radius(link, cfg.fingertip_patch_radius)
        loader.set_link_min_patch_radius(link, cfg.fingertip_patch_radius / 2)
    articulation = loader.load(str(urdf))
    articulation.name = "robot"
    articulation.set_root_pose(sapien.Pose())
    for link in articulation.get_links():
        for shape in link.collision_shapes:
            g = shape.get_collision_groups()
            shape.set_collision_groups([g[0], g[1], g[2] | NO_SELF_COLLISION, g[3]])
    robot = Robot(articulation, gains)
    robot.reset(arm_q, hand.OPEN if hand_q is None else hand_q)
    return robot
