"""The tracking service: stereo frames in, per-frame Evidence and the Scene out (ARCHITECTURE.md section 2).

`FrameTracker` is the logic (no bus): it decodes each Frame, pairs left and right by frame index, and
runs services.vision's pipeline on each pair. The first good pair gives the scene (the object at rest,
the markers in view); every later pair adds to the demonstration and yields an Evidence. With several
objects in view (issue 16) the scene has each (Scene.objects) and the evidence is per act
(services.vision.sequence.SequenceTracker: Evidence.act, its object's colour and verdicts). TrialStart
(queryable tracking/trial) forgets scene and demonstration; a FrameAck per stereo index bounds an
unpaced twin. Bad frames never
stop it: each kind is counted in `counters` (dropped: a pair never completed because a newer index
arrived; empty: zero bytes; wrong_size: not the camera's announced size; corrupt: not a decodable image).

`main()` wires it to the bus: frames in (every message, queued), Evidence and Scene out, the scene as a
queryable, stereo calibration on request (tracking/calibration: the twin's checkerboard views). The
twin's activity comes from twin/state (latest only): frames of an execution are ignored.

Calibration at first start (`ensure_calibrated`, before the service declares itself alive, so no trial
runs on an uncalibrated rig): once both cameras' CameraInfo arrived, the calibration stored at
MF_STEREO_CALIBRATION is reused when it was made for this camera set-up (the fingerprint of the infos,
services.vision.calibration.camera_fingerprint); otherwise the twin shows its checkerboard, the rig is
calibrated from those views and stored with the fingerprint. A camera set-up that changes while running
(another fingerprint announced) is calibrated again. Triangulation always uses the calibrated rig; the
cameras' announced true parameters are used only with MF_TRACKING_TRUE_CAMERAS=1 (for tests).
Environment: MF_STEREO_CALIBRATION (default var/calibration/stereo.npz), MF_TRACKING_TRUE_CAMERAS,
MF_CAMERAS ("left,right").
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import sys
from collections import Counter
from dataclasses import dataclass

import cv2
import numpy as np

from bus.errors import BadMessage
from bus.inbox import Latest, consume, decode_item
from bus.messages import (Ack, CalibrateStereo, CameraInfo, CheckerboardShown, Evidence, Frame, FrameAck, RobotState, Scene,
                          SceneQuery, StereoCalibrated, TrialStart)
from bus.semantic import image_size
from services.vision.errors import CalibrationError, VisionError
from services.vision.pipeline import DemonstrationTracker, palette_segmenter, scene_from_frame
from services.vision.scene import Apparatus, SceneEstimate
from services.vision.sequence import SequenceTracker, objects_in_frame
from services.vision.stereo import PinholeCamera, StereoRig

log = logging.getLogger(__name__)


def decode_frame(frame: Frame) -> np.ndarray:
    """Frame -> uint8 RGB; ValueError naming the problem (empty, corrupt, wrong size). The header is read
    first: an image of another size than the Frame's is never decoded (no decompression bombs). A raw
    "rgb8" frame is its pixels (its length was checked when the message was decoded, Frame.validate): a
    writable copy of them, no decoding."""
    if not frame.data:
        raise ValueError("empty")
    if frame.encoding == "rgb8":
        if len(frame.data) != frame.width * frame.height * 3:
            raise ValueError("wrong_size")
        return np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.width, 3).copy()
    try:
        size = image_size(frame.encoding, frame.data)
    except BadMessage:
        raise ValueError("corrupt") from None
    if size != (frame.width, frame.height):
        raise ValueError("wrong_size")
    img = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError("corrupt")
    if img.shape[:2] != (frame.height, frame.width):
        raise ValueError("wrong_size")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def rig_from_infos(left: CameraInfo, right: CameraInfo) -> StereoRig:
    cams = [PinholeCamera(i.camera, i.K, i.distortion, i.pose, i.width, i.height) for i in (left, right)]
    return StereoRig(cams[0], cams[1])


def scene_message(s: SceneEstimate, t: float, objects: dict | None = None) -> Scene:
    """The estimate as the bus carries it: what the planner plans on (planner.workspace via
    services/nodes/planner.py) and cognition reads its targets from; `objects` (colour -> (centre,
    size), services.vision.sequence.objects_in_frame) every object seen (issue 16)."""
    objects = objects or {}
    return Scene(t=t, bridge_position=list(s.bridge_position), bar_height=s.bar_height, bar_top=s.bar_top,
                 targets={g: [*v.position, v.height] for g, v in s.targets.items()},
                 object_position=None if s.object_position is None else list(s.object_position),
                 object_color=s.object_color, markers_seen=s.markers_seen, deck=list(s.bridge_x),
                 pillars={side: list(p) for side, p in s.pillars.items()},
                 target_sizes={g: list(s.target_size) for g in s.targets},
                 object_size=None if s.object_size is None else list(s.object_size), bar=s.bar,
                 objects={c: list(p) for c, (p, _) in objects.items()},
                 object_sizes={c: list(z) for c, (_, z) in objects.items() if z is not None})


@dataclass(frozen=True)
class TrackingConfig:
    cameras: tuple[str, str] = ("left", "right")
    calibration: str | None = "var/calibration/stereo.npz"
    true_cameras: bool = False  # triangulate with the announced CameraInfo (tests only), no calibration

    @staticmethod
    def from_env(env=None) -> "TrackingConfig":
        env = os.environ if env is None else env
        names = tuple(env.get("MF_CAMERAS", "left,right").split(","))
        if len(names) != 2 or not all(names):
            raise ValueError(f"MF_CAMERAS: expected two camera names 'left,right', got {names!r}")
        true = env.get("MF_TRACKING_TRUE_CAMERAS", "0").strip().lower()
        if true not in ("0", "1", "true", "false", ""):
            raise ValueError(f"MF_TRACKING_TRUE_CAMERAS: expected 0 or 1, got {true!r}")
        return TrackingConfig(names, env.get("MF_STEREO_CALIBRATION") or TrackingConfig.calibration,
                              true in ("1", "true"))


class FrameTracker:
    """Pairs, decodes and tracks stereo frames; `push(frame)` returns an Evidence when a pair completes."""

    def __init__(self, rig: StereoRig | None, apparatus: Apparatus = Apparatus(),
                 cameras: tuple[str, str] = ("left", "right"), true_cameras: bool = False) -> None:
        self.rig, self.apparatus, self.cameras, self.true_cameras = rig, apparatus, cameras, true_cameras
        self.infos: dict[str, CameraInfo] = {}
        self.segmenter = palette_segmenter()
        self.counters: Counter[str] = Counter()
        self.scene: SceneEstimate | None = None
        self.demo: DemonstrationTracker | None = None
        self.objects: dict = {}  # every object seen in the first pair (issue 16), colour -> (centre, size)
        self.sequence: SequenceTracker | None = None  # with several objects: evidence per act
        self._pending: dict[str, tuple[int, float, np.ndarray]] = {}
        self.activity = "idle"
        self.capture: dict[int, tuple[np.ndarray, np.ndarray]] | None = None  # pairs kept, not tracked
        self.on_capture = None  # called after each kept pair (calibrate_from_twin waits on it)
        self.last = None  # (observation, left, right) of the last tracked pair

    def set_activity(self, activity: str) -> None:
        """The twin's activity (twin/state): frames of an execution are the robot's own act, not evidence
        of the demonstrator's, and are ignored (counted in `ignored_execution`)."""
        self.activity = activity

    def set_infos(self, infos: dict[str, CameraInfo]) -> None:
        """The cameras' announced infos; their true parameters become the rig only with `true_cameras`."""
        self.infos = dict(infos)
        if self.true_cameras and self.rig is None and all(c in infos for c in self.cameras):
            self.rig = rig_from_infos(infos[self.cameras[0]], infos[self.cameras[1]])

    def fingerprint(self) -> str | None:
        """The camera set-up's fingerprint once both cameras announced themselves, else None."""
        from services.vision.calibration import camera_fingerprint

        if not all(c in self.infos for c in self.cameras):
            return None
        return camera_fingerprint([self.infos[c] for c in self.cameras])

    def reset(self) -> None:
        """Forget the scene and the demonstration (a new trial)."""
        self.scene, self.demo, self._pending = None, None, {}
        self.objects, self.sequence = {}, None

    def _start(self, t: float, left: np.ndarray, right: np.ndarray) -> None:
        try:
            self.scene = scene_from_frame(self.rig, self.segmenter, left, right, self.apparatus, t)
            self.demo = DemonstrationTracker(self.rig, self.segmenter, self.scene, self.apparatus)
            self.objects = objects_in_frame(self.rig, self.segmenter, left, right, self.apparatus)
            if len(self.objects) > 1:
                self.sequence = SequenceTracker(self.rig, self.segmenter, self.scene, self.apparatus, self.objects)
        except VisionError as exc:
            self.counters["no_scene"] += 1
            log.debug("no scene at t = %.2f: %s", t, exc)

    def push(self, frame: Frame) -> Evidence | None:
        self.counters["received"] += 1
        if frame.camera not in self.cameras:
            self.counters["unknown_camera"] += 1
            return None
        try:
            image = decode_frame(frame)
        except ValueError as exc:
            self.counters[str(exc)] += 1
            return None
        other = self.cameras[1 - self.cameras.index(frame.camera)]
        mine = self._pending.get(frame.camera)
        if mine is not None and mine[0] != frame.index:
            self.counters["dropped"] += 1  # its partner never came
        self._pending[frame.camera] = (frame.index, frame.t, image)
        theirs = self._pending.get(other)
        if theirs is None or theirs[0] != frame.index:
            return None
        left, right = (self._pending.pop(c)[2] for c in self.cameras)
        return self._pair(frame.index, frame.t, left, right)

    def _pair(self, index: int, t: float, left: np.ndarray, right: np.ndarray) -> Evidence | None:
        if left.shape != right.shape:
            self.counters["wrong_size"] += 1
            return None
        if self.capture is not None:  # calibration views: keep them, they are not a demonstration
            self.capture[index] = (left, right)
            self.counters["calibration_pairs"] += 1
            if self.on_capture is not None:
                self.on_capture()
            return None
        h, w = left.shape[:2]
        if self.rig is not None and (w, h) != (self.rig.left.width, self.rig.left.height):
            try:  # frames at another resolution than the calibration: same cameras, binned
                self.rig = self.rig.scaled(w, h)
                self.reset()
            except VisionError:
                self.counters["wrong_size"] += 1
                return None
        if self.rig is None:
            self.counters["uncalibrated"] += 1
            return None
        if self.activity == "execution":
            self.counters["ignored_execution"] += 1
            return None
        self.counters["pairs"] += 1
        if self.scene is None:
            self._start(t, left, right)
            if self.scene is None:
                return None
        act = 0
        if self.sequence is not None:  # several objects: the verdicts of the act the hand is at (issue 16)
            view = self.sequence.add(t, left, right)
            obs, c, act = view.observation, view.classification, view.act
        else:
            obs = self.demo.add(t, left, right)
            c = self.demo.classify()
        self.last = (obs, left, right)  # for telemetry (services/telemetry/recording.py)
        hand, obj = obs.hand(), obs.position("object")
        if self.sequence is not None and view.color is None:
            obj = None  # no act has taken an object yet: a guessed object's position is no act's (issue 16:
            #             it made the via-point imitator's act 0 path start at the other object)
        return Evidence(t=t, index=index,
                        grip=c.grip.label, grip_confidence=c.grip.confidence, grip_visible=c.grip.visible,
                        transport=c.transport.label, transport_confidence=c.transport.confidence,
                        transport_visible=c.transport.visible,
                        goal=c.goal.label, goal_confidence=c.goal.confidence, goal_visible=c.goal.visible,
                        goal_pending=c.goal_pending, color=c.color.label, color_confidence=c.color.confidence,
                        act=act, demonstrator_bar=None if self.sequence is not None else self.demo.bar,
                        hand=None if hand is None else [float(v) for v in hand],
                        object=None if obj is None else [float(v) for v in obj])


async def calibrate_from_twin(bus, tracker: FrameTracker, req: CalibrateStereo, wait_s: float = 30.0):
    """Ask the twin for its checkerboard views, keep those frames, calibrate; the tracker takes the rig."""
    from bus.messages import Calibrate
    from services.vision.calibration import Board, calibrate_stereo

    tracker.capture = {}
    arrived = asyncio.Event()
    tracker.on_capture = arrived.set
    try:
        shown = await bus.request(bus.keys.twin_calibrate, Calibrate(n=req.n, seed=req.seed), CheckerboardShown,
                                  timeout=wait_s * 4)
        first, wanted = shown.first, set(range(shown.first, shown.last + 1))
        # The twin has published every view; some may still be on their way: wait until all have come
        # (each kept pair sets `arrived`), at most wait_s.
        with contextlib.suppress(asyncio.TimeoutError):
            async with asyncio.timeout(wait_s):
                while not wanted <= tracker.capture.keys():
                    await arrived.wait()
                    arrived.clear()
        views = {i: v for i, v in tracker.capture.items() if i in wanted}
    finally:
        tracker.capture, tracker.on_capture = None, None
    if first not in views:
        raise VisionError(f"the reference view (frame {first}) of the twin's checkerboard never arrived")
    order = sorted(views)
    pairs = [views[i] for i in order]
    report = await asyncio.to_thread(calibrate_stereo, pairs, Board((req.cols, req.rows), req.square),
                                     order.index(first), req.reference_corners, req.approx_left_position,
                                     tracker.cameras)
    tracker.rig = report.rig
    tracker.reset()
    log.info("calibrated from %d views: %.3f px", report.views_used, report.rms_px)
    return report


def twin_request(tracker: FrameTracker, n: int = 12) -> CalibrateStereo:
    """The CalibrateStereo the operator of the twin sends: the reference board pose's corners in the
    world (the fixture) and where the pair is mounted (services.vision.twin_calibration.twin_reference)."""
    from services.vision.twin_calibration import twin_reference
    from twin.cameras import StereoRig as TwinRig

    info = tracker.infos[tracker.cameras[0]]
    corners, eye = twin_reference(TwinRig(width=info.width, height=info.height, names=tracker.cameras))
    return CalibrateStereo(n=n, reference_corners=corners, approx_left_position=eye)


async def ensure_calibrated(bus, tracker: FrameTracker, path: str | None, wait_s: float = 120.0,
                            tries: int = 3) -> str:
    """A calibrated rig for the current camera set-up: "true cameras" (the test option), "reused" (the
    stored calibration matches the fingerprint) or "calibrated" (from the twin's checkerboard, stored
    at `path`). VisionError when the cameras never announce themselves or calibration keeps failing."""
    from bus.errors import BusError, RemoteError
    from services.vision.calibration import stored_rig, with_fingerprint

    loop = asyncio.get_running_loop()
    deadline = loop.time() + wait_s
    while (fp := tracker.fingerprint()) is None:  # noqa: ASYNC110 - the infos arrive on their own task
        if loop.time() > deadline:
            raise VisionError(f"no CameraInfo from {', '.join(tracker.cameras)} in {wait_s:.0f} s: cannot calibrate")
        await asyncio.sleep(0.1)
    if tracker.true_cameras:
        tracker.set_infos(tracker.infos)
        return "true cameras"
    rig = stored_rig(path, fp) if path else None
    if rig is not None:
        tracker.rig = rig
        tracker.reset()
        log.info("stereo calibration %s reused (camera set-up %s, %.3f px)", path, fp, rig.rms_px)
        return "reused"
    for attempt in range(1, tries + 1):
        try:
            report = await calibrate_from_twin(bus, tracker, twin_request(tracker))
            break
        except (VisionError, RemoteError, BusError) as exc:  # e.g. the twin busy: try again shortly
            if attempt == tries:
                raise VisionError(f"stereo calibration failed {tries} times: {exc}") from exc
            log.warning("stereo calibration attempt %d failed: %s", attempt, exc)
            await asyncio.sleep(2.0)
    tracker.rig = with_fingerprint(report.rig, fp)
    if path:
        tracker.rig.save(path)
    log.info("stereo calibration for camera set-up %s: %.3f px over %d views, stored at %s", fp,
             report.rms_px, report.views_used, path)
    return "calibrated"


async def serve(bus, tracker: FrameTracker, save_to: str | None = None, telemetry=None) -> None:
    """Run `tracker` on a bus (real or fake) until cancelled; a calibration is stored at `save_to`; each
    tracked pair with its blobs and verdicts goes to `telemetry` (services/telemetry/recording.py) when given."""
    keys = bus.keys

    async def scene_reply(_: SceneQuery):
        if tracker.scene is None:
            raise VisionError("no scene estimated yet (no stereo pair with the markers in view)")
        return scene_message(tracker.scene, 0.0, tracker.objects)

    async def trial_start(req: TrialStart) -> Ack:
        tracker.reset()  # the next good pair gives the new trial's scene
        return Ack(note=f"trial {req.trial}: scene and demonstration forgotten")

    async def calibrate(req: CalibrateStereo) -> StereoCalibrated:
        from services.vision.calibration import with_fingerprint

        report = await calibrate_from_twin(bus, tracker, req)
        saved = ""
        if tracker.fingerprint() is not None:
            tracker.rig = with_fingerprint(tracker.rig, tracker.fingerprint())
        if save_to:
            try:
                tracker.rig.save(save_to)  # through bus.files: temporary file, fsync, rename
                saved = save_to
            except OSError as exc:  # the rig is in use all the same; the caller sees saved == ""
                log.error("calibration not saved to %s: %s (in use until the service stops)", save_to, exc)
        return StereoCalibrated(rms_px=report.rms_px, views_used=report.views_used,
                                views_rejected=report.views_rejected, saved=saved)

    bus.serve(keys.tracking_calibration, CalibrateStereo, calibrate)
    bus.serve(keys.tracking_scene_query, SceneQuery, scene_reply)
    bus.serve(keys.tracking_trial, TrialStart, trial_start)
    infos: dict[str, CameraInfo] = {}
    # subscribe before the first await, so no frame published after serve() starts is missed. Infos and
    # frames through one subscription (every message, queued: each frame is evidence), so in the order the
    # camera sent them: with one each, a frame right behind its camera's first info could be taken first
    # and dropped as uncalibrated (seen replaying a recording, `mirrorfield replay`).
    camera_inbox = bus.subscribe(keys.camera_frames.rsplit("/", 2)[0] + "/*/*", None)  # mf/<cell>/camera/*/*
    types = {keys.camera_frames.rsplit("/", 1)[0]: Frame, keys.camera_infos.rsplit("/", 1)[0]: CameraInfo}
    state_inbox = bus.subscribe(keys.twin_state, RobotState, Latest())  # only the current activity matters

    async def on_camera(key: str, raw: tuple[bytes, str]) -> None:
        msg = decode_item(key, raw, types.get(key.rsplit("/", 1)[0]), bus.bad_input)
        if msg is None:
            return
        if isinstance(msg, CameraInfo):
            nonlocal recalibrating
            infos[msg.camera] = msg
            tracker.set_infos(infos)
            recalibrating = recalibrate_if_changed(recalibrating)
        else:
            await on_frame(msg)

    async def watch_activity() -> None:  # consume(): a message the tracker cannot take never ends the service
        await consume(state_inbox, lambda state: tracker.set_activity(state.activity))

    published = None  # the scene last published (a new one after each TrialStart)
    recalibrating: asyncio.Task | None = None  # a calibration for a changed camera set-up

    def recalibrate_if_changed(task: asyncio.Task | None) -> asyncio.Task | None:
        """Another camera set-up announced than the rig was calibrated for: calibrate again."""
        fp, rig = tracker.fingerprint(), tracker.rig
        stale = fp is not None and rig is not None and rig.meta.get("fingerprint") not in (None, fp)
        if stale and not tracker.true_cameras and (task is None or task.done()):
            log.info("the camera set-up changed (%s -> %s): recalibrating", rig.meta.get("fingerprint"), fp)
            tracker.rig = None
            return asyncio.create_task(ensure_calibrated(bus, tracker, save_to))
        return task

    async def track() -> None:
        await consume(camera_inbox, on_camera, items=True)

    async def on_frame(frame: Frame) -> None:
        nonlocal published
        evidence = tracker.push(frame)
        if tracker.counters["received"] % 100 == 0:
            log.info("frames: %s", dict(tracker.counters))
        if tracker.scene is not None and tracker.scene is not published:
            published = tracker.scene
            await bus.publish(keys.tracking_scene, scene_message(tracker.scene, frame.t, tracker.objects))
        if evidence is not None:
            await bus.publish(keys.tracking_evidence, evidence)
            if telemetry is not None and tracker.last is not None:
                from services.telemetry import recording

                obs, left, right = tracker.last
                for side, (name, rgb) in enumerate(zip(tracker.cameras, (left, right))):
                    recording.log_camera_image(telemetry, name, evidence.t, rgb, obs, side)
                recording.log_verdicts(telemetry, evidence)
        if frame.camera == tracker.cameras[-1]:  # both of this index seen: an unpaced twin may go on
            await bus.publish(keys.frame_ack("tracking"), FrameAck(t=frame.t, consumer="tracking",
                                                                   index=frame.index))

    async with asyncio.TaskGroup() as tg:
        tg.create_task(watch_activity())
        tg.create_task(track())


def load_calibration(path: str | None) -> StereoRig | None:
    """The stored stereo calibration, or None (the cameras' CameraInfo) when there is none or it cannot be
    read: a truncated or empty file is reported once with its path, and the next tracking/calibration
    replaces it, instead of a crash loop at every start."""
    if not path:
        return None
    if not os.path.exists(path):
        log.info("no calibration at %s yet: the cameras' CameraInfo until tracking/calibration stores one", path)
        return None
    try:
        return StereoRig.load(path)
    except CalibrationError as exc:
        log.warning("%s; using the cameras' CameraInfo until tracking/calibration stores a new one", exc)
        return None


async def main() -> None:
    from bus.session import open_bus

    from services.telemetry.sink import Telemetry

    config = TrackingConfig.from_env()
    tracker = FrameTracker(None, cameras=config.cameras, true_cameras=config.true_cameras)
    with Telemetry.from_env("tracking") as telemetry:
        async with open_bus(service="tracking", alive=False) as bus:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(serve(bus, tracker, save_to=config.calibration, telemetry=telemetry))
                how = await ensure_calibrated(bus, tracker, config.calibration)
                log.info("stereo rig: %s", how)
                token = bus.declare_alive()  # only now: no trial may run on an uncalibrated rig
                log.debug("alive: %s", token)


if __name__ == "__main__":
    from bus.process import run

    sys.exit(run(main))
