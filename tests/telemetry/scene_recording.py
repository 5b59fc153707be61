"""A small recording with every kind of entity the services log, written by services/telemetry/recording.py
itself (no stack): the staged scene, the URDF with moving joints, the object, vision's estimates, camera
images, every field, R(t), the planner's network and text, tracking's verdicts and the protocol's events."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bus.messages import Decision, Evidence, FieldSnapshot, PlanTelemetry, Reinforcement, RobotState
from cognition.layout import FIELDS
from services.telemetry import recording
from services.telemetry.sink import Telemetry, TelemetryConfig
from twin.scenario import default

STATES = 40  # robot states, 0.1 s of sim time apart (recording.ROBOT_PERIOD)


def write(path: Path, run_id: str = "scene", join_frames: bool = True) -> Path:
    """Write the recording to `path`; `join_frames=False` leaves the URDF's frames apart from the world's
    (what every recording looked like before the join: the 3-D view could not draw the world entities)."""
    scenario = default()
    tele = Telemetry(TelemetryConfig(mode="file", save_path=str(path), run_id=run_id), "scene")
    if join_frames:
        recording.log_robot_model(tele)
    else:
        tele._rec.log_file_from_path(recording.URDF, entity_path_prefix="world/robot", static=True)
    recording.log_scene(tele, scenario)
    ramp = np.linspace(0.0, 1.0, STATES)
    for i, s in enumerate(ramp):
        t = 0.1 * i
        q = np.zeros(22)
        q[:6] = s * np.array([0.4, -0.3, 0.5, 0.0, 0.6, 0.0])
        obj = [scenario.object.position[0], scenario.object.position[1] + 0.2 * s, 0.04]
        recording.log_robot_state(tele, RobotState(t=t, q=q, qd=np.zeros(22), object_position=np.array(obj),
                                                   activity="demonstration"))
        rgb = np.zeros((120, 160, 3), np.uint8)
        rgb[:, :, 0] = np.linspace(0, 255, 160, dtype=np.uint8)
        for camera in ("left", "right"):
            recording.log_camera_image(tele, camera, t, rgb, scale=1.0)
        recording.log_verdicts(tele, Evidence(
            t=t, index=i, grip="FG", grip_confidence=float(s), grip_visible=True, transport=None,
            transport_confidence=0.0, transport_visible=False, goal=None, goal_confidence=0.0, goal_visible=False,
            color="red", color_confidence=1.0, hand=[0.5, -0.2 + 0.2 * s, 0.1], object=obj))
        u = np.stack([np.sin(np.linspace(0, np.pi, 20)) * s - 1.0 for _ in FIELDS]).astype(np.float32)
        recording.log_fields(tele, FieldSnapshot(t=t, fields=list(FIELDS), u=u, pfc_heights=[0.0, 0.12]))
    nodes = np.column_stack([np.linspace(0.3, 0.7, 50), np.linspace(-0.3, 0.3, 50), np.full(50, 0.3)])
    recording.log_plan(tele, 0.0, nodes_xyz=nodes, static=True)
    recording.log_decision(tele, Decision(t=2.0, goal="low", grip="FG", transport="BT", chain="FG-BT",
                                          t_goal=1.5, t_grip=1.2, t_transport=1.6, t_chain=1.4, complete=True))
    recording.log_reinforcement(tele, Reinforcement(t=2.1, r=1.0, goal="low", note="reached"))
    recording.log_plan_telemetry(tele, PlanTelemetry(t=2.1, grip="FG", transport="AT", goal="high", ok=False,
                                                     reason="wrist hits bar", network_size=50, wavefront_reach=31))
    tele.event("trial/events", "[train #1] decision: low FG+BT", t=2.0)
    tele.close()
    return Path(path)
