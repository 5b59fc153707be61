"""What each service logs reads back from a saved recording under the blueprint's entity paths."""

import numpy as np
import rerun.chunk

from bus.messages import Decision, Evidence, FieldSnapshot, Frame, PlanTelemetry, Reinforcement, RobotState
from cognition.layout import FIELDS
from services.telemetry import blueprint, recording
from services.telemetry.sink import Telemetry, TelemetryConfig
from twin.robot import HOME
from twin.scenario import default


def _paths(path):
    return {chunk.entity_path for chunk in rerun.chunk.RrdReader(path).stream()}


def test_every_kind_of_telemetry_lands_under_its_entity(tmp_path):
    path = tmp_path / "run.rrd"
    tel = Telemetry(TelemetryConfig(mode="file", save_path=str(path), run_id="e2e"), "test")
    blueprint.send(tel)
    recording.log_scene(tel, default())
    recording.log_robot_model(tel)
    recording.log_robot_state(tel, RobotState(t=0.1, q=np.r_[HOME, np.zeros(16)], qd=np.zeros(22),
                                              object_position=np.array([0.36, 0.0, 0.04]), activity="execution"))
    recording.log_fields(tel, FieldSnapshot(t=0.2, fields=list(FIELDS), u=np.zeros((len(FIELDS), 9), np.float32),
                                            pfc_heights=[0.0, 0.2]))
    recording.log_decision(tel, Decision(t=0.3, goal="low", grip="FG", transport="BT", chain="FG-BT", t_goal=0.3,
                                         t_grip=0.2, t_transport=0.25, t_chain=0.2, complete=True))
    recording.log_reinforcement(tel, Reinforcement(t=0.4, r=1.0, goal="low", note="ok"))
    png = bytes.fromhex("89504e470d0a1a0a")  # any bytes: the viewer decodes, logging does not
    recording.log_camera(tel, Frame(t=0.5, camera="left", index=3, encoding="png", data=png, width=4, height=3))
    recording.log_verdicts(tel, Evidence(t=0.5, index=3, grip="FG", grip_confidence=0.9, grip_visible=True,
                                         transport=None, transport_confidence=0.0, transport_visible=False,
                                         goal=None, goal_confidence=0.0, goal_visible=False, color="red",
                                         color_confidence=1.0, hand=[0.4, 0.0, 0.1], object=None))
    recording.log_plan(tel, 0.6, path_xyz=recording.hand_path(np.stack([HOME, HOME * 0.5])),
                       nodes_xyz=np.random.default_rng(0).random((20, 3)), wave=np.linspace(0, 1, 20))
    recording.log_plan_telemetry(tel, PlanTelemetry(t=0.6, grip="PG", transport="AT", goal="high", ok=True,
                                                    reason="ok", network_size=20, wavefront_reach=12,
                                                    plan_ms=40.0, path=np.stack([HOME, HOME * 0.9])))
    recording.log_plan(tel, 0.0, nodes_xyz=np.random.default_rng(1).random((30, 3)), static=True)
    tel.close()
    paths = _paths(path)
    expected = {"/world/scene", "/world/object", "/world/robot/joints/A1", "/world/robot/joints/thumb_j3",
                "/cognition/decision", "/planner/R", "/camera/left/image", "/tracking/verdict/grip",
                "/world/vision/hand", "/world/plan/path", "/world/plan/wavefront",
                "/world/plan/network", "/world/plan/transport", "/planner/plan"}
    expected |= {f"/cognition/fields/{f}" for f in FIELDS} | {f"/cognition/peak/{f}" for f in FIELDS}
    assert expected <= paths, sorted(expected - paths)
    assert any(p.startswith("/world/robot/") and "joints" not in p for p in paths), "the URDF's links"


def test_telemetry_off_logs_nothing_and_raises_nothing():
    tel = Telemetry(TelemetryConfig(), "test")
    recording.log_scene(tel, default())
    recording.log_robot_model(tel)
    blueprint.send(tel)
    assert not tel.enabled


def test_a_decoded_camera_image_goes_in_as_a_small_jpeg_with_its_overlay(tmp_path):
    path = tmp_path / "cam.rrd"
    tel = Telemetry(TelemetryConfig(mode="file", save_path=str(path), run_id="e2e"), "test")
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[100:140, 200:260] = (220, 30, 200)
    recording.log_camera_image(tel, "right", 0.7, rgb)
    tel.close()
    (image,) = [c for c in rerun.chunk.RrdReader(path).stream() if c.entity_path == "/camera/right/image"]
    blob = image.to_record_batch().column("EncodedImage:blob").to_pylist()[0][0]
    assert bytes(blob[:3]) == b"\xff\xd8\xff" and len(blob) < 60_000  # a JPEG (the file also holds the layout)


def test_robot_states_are_logged_at_most_every_tenth_of_a_second_of_sim_time(tmp_path):
    path = tmp_path / "robot.rrd"
    tel = Telemetry(TelemetryConfig(mode="file", save_path=str(path), run_id="e2e"), "test")
    for k in range(10):  # 0.4 s at the twin's 25 Hz
        recording.log_robot_state(tel, RobotState(t=0.04 * k, q=np.r_[HOME, np.zeros(16)], qd=np.zeros(22),
                                                  object_position=np.zeros(3), activity="execution"))
    tel.close()
    rows = sum(chunk.num_rows for chunk in rerun.chunk.RrdReader(path).stream() if chunk.entity_path == "/world/object")
    assert rows == 4  # t = 0, 0.12, 0.24, 0.36


def test_a_raw_frame_is_recorded_as_a_lossless_png(tmp_path):
    """rgb8 frames (the twin's default on one host) have no media type of their own: the recorder PNG-encodes
    them, and only then; the recorded image is the frame's pixels exactly."""
    import cv2

    path = tmp_path / "raw.rrd"
    tel = Telemetry(TelemetryConfig(mode="file", save_path=str(path), run_id="e2e"), "test")
    rgb = np.random.default_rng(3).integers(0, 256, (3, 4, 3), dtype=np.uint8)
    recording.log_camera(tel, Frame(t=0.5, camera="left", index=3, encoding="rgb8", data=rgb.tobytes(), width=4,
                                    height=3))
    tel.close()
    (image,) = [c for c in rerun.chunk.RrdReader(path).stream() if c.entity_path == "/camera/left/image"]
    batch = image.to_record_batch()
    blob = bytes(batch.column("EncodedImage:blob").to_pylist()[0][0])
    assert batch.column("EncodedImage:media_type").to_pylist()[0][0] == "image/png"
    back = cv2.cvtColor(cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, rgb)
