"""What each service logs into the shared Rerun recording (services/telemetry/sink.py decides where it goes).

One function per kind of data, each a no-op when telemetry is off; entity paths are those of
services/telemetry/blueprint.py, which lays them out. Sim time is the timeline ("sim"):

    twin       log_scene (static boxes), log_robot_model (URDF, static), log_robot_state (joint transforms,
               object)
    tracking   log_camera (each image with its blobs and tracks), log_verdicts (classification, 3-D hand)
    cognition  log_fields (every field's activation: a bar chart per field and its peak over time),
               log_decision
    planner    log_reinforcement, log_plan (the posture network), log_plan_telemetry (verdict, wavefront
               reach, the chosen transport path)
    trial      trial events (services/protocol/trial.py), the executed outcome

Frames: the world entities (world/scene, world/object, world/plan/*, world/vision/*) live in Rerun's implicit
frame tf#/world; the URDF's links are named frames (base_link, link_1, ...). log_robot_model joins the two
with a static base_link-in-world transform (the twin's robot base is the world origin, twin/robot.py), so a
view can draw both. High-rate series (joint transforms, the object, vision's estimates, scalars) go out as
columns (Telemetry.series); the rest row by row through the SDK's batcher (services/telemetry/sink.py).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

URDF = Path(__file__).resolve().parents[2] / "twin" / "assets" / "robot.urdf"
COLOURS = {"table": (150, 130, 110), "pillar": (120, 120, 130), "bar": (90, 90, 100), "target": (60, 160, 90),
           "object": (220, 40, 30), "marker": (230, 210, 20)}
BLOB_COLOURS = {"palm": (255, 0, 255), "back": (0, 255, 255), "marker": (255, 255, 0), "red": (255, 60, 60),
                "green": (60, 255, 60), "blue": (80, 120, 255)}


def log_scene(tele, scenario, t: float = 0.0) -> None:
    """The staged workspace as boxes (table, bridge with the robot's bar, targets, markers)."""
    if not tele.enabled:
        return
    from twin import layout
    from twin.world import marker_boxes

    rr = tele.rr
    boxes = [layout.table(scenario), *layout.bridge(scenario), *layout.targets(scenario), *marker_boxes(scenario)]
    tele.log("world/scene", rr.Boxes3D(centers=[b.center for b in boxes], half_sizes=[b.half_size for b in boxes],
                                       colors=[COLOURS.get(b.kind, (200, 200, 200)) for b in boxes],
                                       labels=[b.name for b in boxes]), t=t)


WORLD_FRAME = "tf#/world"  # the implicit frame of the entity `world` (Rerun's `tf#/<entity path>`)


@lru_cache(maxsize=1)
def _urdf_tree():
    import rerun.urdf as ru

    return ru.UrdfTree.from_file_path(str(URDF))


@lru_cache(maxsize=1)
def _urdf_joints():
    return {j.name: j for j in _urdf_tree().joints() if j.joint_type == "revolute"}


def log_robot_model(tele) -> None:
    """The world's axes (z up), the robot's URDF (twin/assets/robot.urdf) under world/robot and its root link
    placed at the world origin, once (static)."""
    if not tele.enabled:
        return
    rr = tele.rr
    tele.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    try:
        tele._rec.log_file_from_path(URDF, entity_path_prefix="world/robot", static=True)
        root = _urdf_tree().root_link().name
    except Exception as exc:  # noqa: BLE001 - telemetry never stops a service
        tele.event("telemetry", f"URDF not logged: {exc}", t=0.0)
        return
    # Without this the URDF's frames form a tree of their own and a view rooted at either cannot draw the other.
    tele.log("world/robot/base", rr.Transform3D(parent_frame=WORLD_FRAME, child_frame=root), static=True)


ROBOT_PERIOD = 0.1  # s of sim time between logged robot states: 10 Hz moves smoothly to the eye, and
# 22 transforms a state at the twin's 25 Hz made most of a run's recording


def log_robot_state(tele, state, period: float = ROBOT_PERIOD) -> None:
    """Joint transforms of the 22 joints (RobotState order, twin.robot.JOINTS) and the object's position,
    at most once per `period` of sim time (a state from the past, e.g. after a new scenario, always)."""
    if not tele.enabled:
        return
    last = getattr(tele, "_robot_logged_t", None)
    if last is not None and 0.0 <= state.t - last < period - 1e-9:
        return
    tele._robot_logged_t = state.t
    from twin.robot import JOINTS

    joints = _urdf_joints()
    for name, q in zip(JOINTS, state.q):
        joint = joints.get(name)
        if joint is not None:
            tele.series(f"world/robot/joints/{name}", float(q), _joint_columns(joint), t=state.t)
    _point(tele, "world/object", state.object_position, 0.025, COLOURS["object"], state.t)


@lru_cache(maxsize=None)
def _joint_columns(joint):
    return lambda qs: joint.compute_transform_columns(qs, clamp=False)


@lru_cache(maxsize=None)
def _point_columns(radius: float, colour: tuple):
    import rerun as rr

    return lambda ps: rr.Points3D.columns(positions=np.asarray(ps, float).reshape(-1, 3),
                                          radii=np.full(len(ps), radius, np.float32),
                                          colors=np.tile(np.asarray(colour, np.uint8), (len(ps), 1)))


def _point(tele, path: str, xyz, radius: float, colour: tuple, t: float) -> None:
    """One 3-D point a row (the object, vision's hand and object estimates), sent as columns."""
    tele.series(path, np.asarray(xyz, float), _point_columns(radius, tuple(colour)), t=t)


def log_camera(tele, frame, obs=None, side: int = 0) -> None:
    """One camera image as it came (its PNG/JPEG bytes) with the blobs and tracks vision found in it; a raw
    "rgb8" frame is PNG-encoded here, only when recording (lossless, as the twin's PNG frames are)."""
    if not tele.enabled:
        return
    if frame.encoding == "rgb8":
        import cv2

        rgb = np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.width, 3)
        ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            return
        blob, media = png.tobytes(), "image/png"
    else:
        blob, media = bytes(frame.data), "image/png" if frame.encoding == "png" else "image/jpeg"
    tele.series(f"camera/{frame.camera}/image", (blob, media), _image_columns, t=frame.t)
    _overlay(tele, f"camera/{frame.camera}", frame.t, obs, side, 1.0)


def log_camera_image(tele, camera: str, t: float, rgb: np.ndarray, obs=None, side: int = 0,
                     scale: float = 0.5) -> None:
    """A decoded camera image, shrunk by `scale` and sent as JPEG (a 640x480 pair as PNG would be ~1 MB a
    frame in the recording; half size JPEG is ~30 kB and still shows the glove), with vision's overlay."""
    if not tele.enabled:
        return
    import cv2

    small = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale != 1.0 else rgb
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 80])
    if ok:
        tele.series(f"camera/{camera}/image", (jpeg.tobytes(), "image/jpeg"), _image_columns, t=t)
        _overlay(tele, f"camera/{camera}", t, obs, side, scale)


def _image_columns(rows):
    import rerun as rr

    return rr.EncodedImage.columns(blob=[b for b, _ in rows], media_type=[m for _, m in rows])


def _boxes_columns(rows):
    """Rows of [(name, (x, y, w, h) px), ...] as Boxes2D columns, one partition a row (empty rows too)."""
    import rerun as rr

    items = [item for row in rows for item in row]
    xywh = np.asarray([b for _, b in items], float).reshape(-1, 4)
    return rr.Boxes2D.columns(centers=xywh[:, :2] + xywh[:, 2:] / 2, half_sizes=xywh[:, 2:] / 2,
                              colors=[BLOB_COLOURS.get(n, (255, 255, 255)) for n, _ in items],
                              labels=[n for n, _ in items]).partition([len(row) for row in rows])


def _tracks_columns(rows):
    """Rows of [(name, (x, y) px), ...] as Points2D columns, one partition a row."""
    import rerun as rr

    items = [item for row in rows for item in row]
    return rr.Points2D.columns(positions=np.asarray([p for _, p in items], float).reshape(-1, 2),
                               radii=np.full(len(items), 3.0, np.float32),
                               labels=[n for n, _ in items]).partition([len(row) for row in rows])


def _text_columns(rows):
    import rerun as rr

    return rr.TextLog.columns(text=rows)


def _overlay(tele, base: str, t: float, obs, side: int, scale: float) -> None:
    if obs is None:
        return
    blobs = obs.blobs_left if side == 0 else obs.blobs_right
    boxes = [(name, tuple(np.multiply(b.bbox, scale))) for name, found in blobs.items() for b in found]
    tele.series(f"{base}/image/blobs", boxes, _boxes_columns, t=t)
    tracks = [(n, tuple(np.multiply(s[side].position, scale))) for n, s in obs.tracks.items()
              if s[side].position is not None]
    tele.series(f"{base}/image/tracks", tracks, _tracks_columns, t=t)


def log_verdicts(tele, evidence) -> None:
    """Vision's classification of the demonstration so far, and the hand / object seen in 3-D."""
    if not tele.enabled:
        return
    t = evidence.t
    for what in ("grip", "transport", "goal"):
        label, conf = getattr(evidence, what), getattr(evidence, f"{what}_confidence")
        visible = getattr(evidence, f"{what}_visible")
        tele.series(f"tracking/verdict/{what}", f"{what}: {label or ('not visible' if not visible else '?')}"
                    f" ({conf:.2f})", _text_columns, t=t)
        tele.scalar(f"tracking/confidence/{what}", conf if label is not None else 0.0, t=t)
    if evidence.hand is not None:
        _point(tele, "world/vision/hand", evidence.hand, 0.02, (255, 0, 255), t)
    if evidence.object is not None:
        _point(tele, "world/vision/object", evidence.object, 0.02, (255, 120, 0), t)


def log_fields(tele, snapshot) -> None:
    """Every field's activation u over its sites (bar chart, scrubbable in time) and its peak over time."""
    if not tele.enabled:
        return
    rr = tele.rr
    for name, u in zip(snapshot.fields, snapshot.u):
        tele.log(f"cognition/fields/{name}", rr.BarChart(np.asarray(u, np.float32)), t=snapshot.t)
        tele.scalar(f"cognition/peak/{name}", float(np.max(u)), t=snapshot.t)


def log_decision(tele, d) -> None:
    if tele.enabled:
        act = f" act {d.act} ({d.object})" if getattr(d, "act", 0) or getattr(d, "object", None) else ""
        text = (f"decision{act}: goal {d.goal}, grip {d.grip}, transport {d.transport}, chain {d.chain}"
                + (" (complete)" if d.complete else ""))
        tele.log("cognition/decision", tele.rr.TextLog(text, level="INFO" if d.complete else "DEBUG"), t=d.t)


def log_reinforcement(tele, r) -> None:
    if tele.enabled:
        tele.scalar("planner/R", r.r, t=r.t)
        tele.log("planner/reinforcement", tele.rr.TextLog(f"R = {r.r:g} for goal {r.goal}: {r.note}"), t=r.t)


def log_plan(tele, t: float, path_xyz: np.ndarray | None = None, nodes_xyz: np.ndarray | None = None,
             wave: np.ndarray | None = None, static: bool = False) -> None:
    """The posture network's nodes (the flange of each stored posture, coloured by wavefront value where
    one is given, grey where it never reached) and a chosen path of the hand."""
    if not tele.enabled:
        return
    rr = tele.rr
    if nodes_xyz is not None and len(nodes_xyz):
        colours = np.full((len(nodes_xyz), 3), 110, np.uint8)
        if wave is not None:
            w = np.asarray(wave, float)
            reached = w > 0
            if reached.any():
                level = np.log(w[reached]) - np.log(w[reached]).min()
                level = level / max(float(level.max()), 1e-9)
                colours[reached] = np.stack([255 * level, 80 + 100 * (1 - level), 255 * (1 - level)], 1)
        tele.log("world/plan/network" if wave is None else "world/plan/wavefront",
                 rr.Points3D(nodes_xyz, radii=0.003, colors=colours), t=t, static=static)
    if path_xyz is not None and len(path_xyz):
        tele.log("world/plan/path", rr.LineStrips3D([path_xyz], colors=[(255, 200, 0)], radii=0.004), t=t)


def log_plan_telemetry(tele, msg) -> None:
    """The planner's PlanTelemetry: the verdict as an event, the wavefront's reach, the transport path."""
    if not tele.enabled:
        return
    tele.log("planner/plan", tele.rr.TextLog(f"{msg.grip}+{msg.transport} -> {msg.goal}: {msg.reason} "
                                             f"({msg.plan_ms:.0f} ms, wavefront reached {msg.wavefront_reach} "
                                             f"of {msg.network_size} nodes)",
                                             level="INFO" if msg.ok else "WARN"), t=msg.t)
    tele.scalar("planner/wavefront_reach", msg.wavefront_reach, t=msg.t)
    if len(msg.path):
        tele.log("world/plan/transport", tele.rr.LineStrips3D([hand_path(msg.path)], colors=[(0, 200, 255)],
                                                              radii=0.005), t=msg.t)


def hand_path(q: np.ndarray) -> np.ndarray:
    """The flange's positions (N x 3, m) along joint waypoints q (N x 6) by the planner's kinematics."""
    from planner import kinematics, robot

    frames = kinematics.flange(_model(robot), np.asarray(q, float))
    return frames[:, :3, 3]


@lru_cache(maxsize=1)
def _model(robot):
    return robot.load_or_default()
