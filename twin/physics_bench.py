"""The `physics_rtf` figure of `mirrorfield bench twin`: simulated seconds per wall second.

Measured as the twin executes: the full robot (arm + 16-DoF hand, PD drives, gravity compensation)
holding the object by friction while the arm moves it along a slow loop, stepped by twin.execution
(contact bookkeeping included), no rendering. The anchor, in the same run, is the bare 6-DoF arm
stepped the same way (no hand, no object): PLATFORM.md measured about 19k steps/s for it.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from twin import execution, physics, rig, scripted
from twin import scenario as scn
from twin.assets import make_urdf

GRIP_YAW = np.deg2rad(90.0)  # the PG heading the scripted IK reaches from HOME in the default scenario


def _loop(robot, centre, radius: float, seconds: float, n: int = 24) -> execution.Trajectory:
    """Arm postures carrying the grasp frame once around a horizontal circle."""
    a = np.linspace(0.0, 2 * np.pi, n + 1)
    points = [centre + radius * np.array([np.cos(t) - 1.0, np.sin(t), 0.0]) for t in a]
    qs = scripted.cartesian(robot, "PG", GRIP_YAW, points, robot.arm_q)
    qs = [robot.arm_q, *qs]
    return execution.Trajectory(np.linspace(0.0, seconds, len(qs)), np.array(qs))


def _full_robot_rtf(cfg: physics.PhysicsConfig, seconds: float) -> dict:
    s = scn.default()
    r = rig.build_rig(s, cfg, bar=False)
    lift = scripted.pick_and_place(r.robot, s, "PG", None, GRIP_YAW, via=[[0.36, 0.0, 0.20]])
    execution.execute(r.scene, r.robot, r.object, s, lift)  # grasp and lift, not timed
    centre = r.robot.link_pose("grasp_pg")[:3, 3]
    run = execution.Execution(r.scene, r.robot, r.object, s, _loop(r.robot, centre, 0.05, seconds),
                              execution.ExecutionConfig(settle_s=0.0))
    steps, t0 = 0, time.perf_counter()
    while not run.step(50):
        steps += 50
    wall = time.perf_counter() - t0
    held = np.linalg.norm(r.object.pose.p - r.robot.link_pose("grasp_pg")[:3, 3]) < 0.02
    return {"rtf": run.t / wall, "steps_per_s": steps / wall, "held": bool(held)}


def _bare_arm_rtf(cfg: physics.PhysicsConfig, seconds: float) -> float:
    scene = physics.create_scene(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "arm.urdf"
        path.write_text(make_urdf.urdf(hand=False))
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        arm = loader.load(str(path))
    for joint in arm.get_active_joints():
        joint.set_drive_property(1.0e4, 1.0e3)
    n = int(seconds / cfg.dt)
    t0 = time.perf_counter()
    for k in range(n):
        for i, joint in enumerate(arm.get_active_joints()):
            joint.set_drive_target(0.3 * np.sin(2 * np.pi * k * cfg.dt / seconds + i))
        arm.set_qf(arm.compute_passive_force(gravity=True))
        scene.step()
    return seconds / (time.perf_counter() - t0)


def measure_physics_rtf(quick: bool) -> dict:
    """Simulated seconds per wall second, full robot holding the object; dt and solver stated."""
    cfg = physics.PhysicsConfig()
    seconds = 2.0 if quick else 8.0
    full = _full_robot_rtf(cfg, seconds)
    anchor = _bare_arm_rtf(cfg, seconds / 2)
    return {
        "physics_rtf": round(full["rtf"], 2),
        "physics_steps_per_s": round(full["steps_per_s"]),
        "physics_dt": cfg.dt,
        "physics_solver_position_iterations": cfg.solver_position_iterations,
        "physics_object_held": full["held"],
        "physics_anchor_bare_arm_rtf": round(anchor, 2),
    }


if __name__ == "__main__":
    print(measure_physics_rtf(quick=True))
