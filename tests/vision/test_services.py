"""The camera and tracking services on the in-memory bus: frames in, Evidence and Scene out, bad frames counted."""

import asyncio

import numpy as np
import pytest

from bus.fake import FakeNetwork, open_fake_bus
from bus.messages import Evidence, Frame, Scene, SceneQuery
from services.nodes import camera, tracking
from services.nodes.tracking import FrameTracker
from services.vision.scene import Apparatus
from twin.scenario import default


class Frames:
    """A camera source over cached twin frames (the scene at rest, then one demonstration)."""

    fps = 8.0

    def __init__(self, twin_frames, demo_id, infos):
        t, left, right = twin_frames.demo(demo_id)
        self.items = [(0.0, {"left": twin_frames["scene_left"], "right": twin_frames["scene_right"]})]
        self.items += [(0.5 + float(tt), {"left": a, "right": b}) for tt, a, b in zip(t, left, right)]
        self._infos = infos

    def infos(self):
        return self._infos

    def frames(self):
        yield from self.items


def test_frames_round_trip_through_png(twin_frames):
    img = twin_frames["scene_left"]
    frame = camera.encode_frame("left", 3, 0.25, img)
    assert (frame.width, frame.height, frame.index) == (640, 480, 3)
    assert np.array_equal(tracking.decode_frame(frame), img)


def test_bad_frames_are_counted_and_never_stop_the_tracker(rig, twin_frames):
    tr = FrameTracker(rig, Apparatus.of(default()))
    good = camera.encode_frame("left", 0, 0.0, twin_frames["scene_left"])
    bad = [Frame(t=0.0, camera="left", index=1, encoding="png", data=b"", width=640, height=480),
           Frame(t=0.0, camera="left", index=2, encoding="png", data=b"\x89PNG garbage", width=640, height=480),
           Frame(t=0.0, camera="left", index=3, encoding="png", data=good.data, width=320, height=240)]
    for f in bad:
        assert tr.push(f) is None
    assert tr.push(camera.encode_frame("left", 4, 0.0, twin_frames["scene_left"])) is None
    assert tr.push(camera.encode_frame("left", 5, 0.0, twin_frames["scene_left"])) is None  # 4 never paired
    ev = tr.push(camera.encode_frame("right", 5, 0.0, twin_frames["scene_right"]))
    assert isinstance(ev, Evidence)
    assert {k: tr.counters[k] for k in ("empty", "corrupt", "wrong_size", "dropped", "pairs")} == \
        {"empty": 1, "corrupt": 1, "wrong_size": 1, "dropped": 1, "pairs": 1}
    assert tr.scene is not None and tr.scene.object_color == "red"


def test_without_markers_in_view_there_is_no_scene_yet(rig):
    tr = FrameTracker(rig)
    grey = np.full((480, 640, 3), 100, np.uint8)
    tr.push(camera.encode_frame("left", 0, 0.0, grey))
    assert tr.push(camera.encode_frame("right", 0, 0.0, grey)) is None
    assert tr.counters["no_scene"] == 1 and tr.scene is None


@pytest.mark.asyncio
async def test_tracking_publishes_evidence_and_serves_the_scene(rig, twin_frames):
    net = FakeNetwork()
    async with open_fake_bus(net, service="camera") as cam, open_fake_bus(net, service="tracking") as trk, \
            open_fake_bus(net, service="cognition") as cog:
        evidence = cog.subscribe(cog.keys.tracking_evidence, Evidence)
        scenes = cog.subscribe(cog.keys.tracking_scene, Scene)
        tr = FrameTracker(rig, Apparatus.of(default()))
        service = asyncio.create_task(tracking.serve(trk, tr))
        await asyncio.sleep(0)  # serve() subscribes in its first step
        source = Frames(twin_frames, "FG-BT-low", {})
        sent = await camera.publish(cam, source)
        got = []
        while len(got) < sent:
            try:
                got.append(await asyncio.wait_for(evidence.__anext__(), 20))
            except TimeoutError:
                raise AssertionError(f"{len(got)} of {sent} evidences; {tr.counters} {service.done()} "
                                     f"{service.exception() if service.done() else ''}") from None
        scene = await asyncio.wait_for(scenes.__anext__(), 5)
        reply = await cog.request(cog.keys.tracking_scene_query, SceneQuery(), Scene)
        service.cancel()
    assert [e.index for e in got] == list(range(sent))
    last = got[-1]
    assert (last.grip, last.transport, last.goal) == ("FG", "BT", "low")
    assert last.color == "red" and last.object is not None
    assert scene.object_color == "red" and "low" in scene.targets
    assert reply.bridge_position == pytest.approx(scene.bridge_position)


def test_a_video_file_is_a_camera_source(tmp_path):
    import cv2

    path = str(tmp_path / "clip.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    for k in range(3):
        writer.write(np.full((48, 64, 3), 40 * k, np.uint8))
    writer.release()
    source = camera.CaptureSource(path, name="left")
    info = source.infos()["left"]
    frames = list(source.frames())
    assert (info.width, info.height) == (64, 48)
    assert len(frames) == 3 and frames[1][1]["left"].shape == (48, 64, 3)
    assert frames[2][0] == pytest.approx(0.2)


def test_an_unopenable_source_and_bad_settings_are_named(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="MF_CAMERA_SOURCE"):
        camera.CaptureSource(str(tmp_path / "missing.avi"))
    monkeypatch.setenv("MF_CAMERA_FPS", "fast")
    with pytest.raises(ValueError, match="MF_CAMERA_FPS"):
        camera.CameraConfig.from_env()
    monkeypatch.setenv("MF_CAMERAS", "left")
    with pytest.raises(ValueError, match="MF_CAMERAS"):
        tracking.TrackingConfig.from_env()


def test_frames_of_the_robots_execution_are_not_evidence(rig, twin_frames):
    tr = FrameTracker(rig, Apparatus.of(default()))
    tr.set_activity("execution")
    tr.push(camera.encode_frame("left", 0, 0.0, twin_frames["scene_left"]))
    assert tr.push(camera.encode_frame("right", 0, 0.0, twin_frames["scene_right"])) is None
    assert tr.counters["ignored_execution"] == 1 and tr.scene is None
    tr.set_activity("idle")
    tr.push(camera.encode_frame("left", 1, 0.1, twin_frames["scene_left"]))
    assert isinstance(tr.push(camera.encode_frame("right", 1, 0.1, twin_frames["scene_right"])), Evidence)


def test_the_twin_source_renders_the_stereo_pair_with_its_true_parameters(twin_frames):
    source = camera.TwinSource(fps=2.0, width=320, height=240)
    infos = source.infos()
    assert set(infos) == {"left", "right"}
    assert infos["left"].K.shape == (3, 3) and infos["left"].width == 320
    frames = source.frames()
    t0, first = next(frames)
    t1, second = next(frames)
    assert t1 - t0 == pytest.approx(0.5)
    assert first["left"].shape == (240, 320, 3) and first["left"].dtype == np.uint8


def test_frames_at_half_the_calibrated_resolution_use_the_binned_cameras(rig, twin_frames):
    import cv2

    tr = FrameTracker(rig, Apparatus.of(default()))
    small = {c: cv2.resize(twin_frames[f"scene_{c}"], (320, 240), interpolation=cv2.INTER_AREA)
             for c in ("left", "right")}
    tr.push(camera.encode_frame("left", 0, 0.0, small["left"]))
    assert isinstance(tr.push(camera.encode_frame("right", 0, 0.0, small["right"])), Evidence)
    assert tr.rig.left.width == 320
    assert np.linalg.norm(np.subtract(tr.scene.bridge_position, default().bridge.position)) < 0.01


@pytest.mark.asyncio
async def test_calibration_on_request_uses_the_twins_checkerboard_views(twin_frames, tmp_path):
    from bus.messages import Calibrate, CalibrateStereo, CheckerboardShown, StereoCalibrated
    from services.vision.stereo import StereoRig
    from services.vision.twin_calibration import twin_reference
    from twin.cameras import StereoRig as TwinRig

    net = FakeNetwork()
    async with open_fake_bus(net, service="twin") as twin, open_fake_bus(net, service="tracking") as trk, \
            open_fake_bus(net, service="trial") as trial:
        async def show_board(req: Calibrate) -> CheckerboardShown:  # what services/nodes/twin.py does, from cache
            for k, (a, b) in enumerate(zip(twin_frames["calib_left"][:req.n], twin_frames["calib_right"][:req.n])):
                await twin.publish(twin.keys.camera_frame("left"), camera.encode_frame("left", 100 + k, 0.0, a))
                await twin.publish(twin.keys.camera_frame("right"), camera.encode_frame("right", 100 + k, 0.0, b))
            return CheckerboardShown(first=100, last=100 + req.n - 1)

        twin.serve(twin.keys.twin_calibrate, Calibrate, show_board)
        tr = FrameTracker(None, Apparatus.of(default()))
        service = asyncio.create_task(tracking.serve(trk, tr, save_to=str(tmp_path / "stereo.npz")))
        await asyncio.sleep(0)
        corners, eye = twin_reference(TwinRig(width=640, height=480))
        reply = await trial.request(trial.keys.tracking_calibration,
                                    CalibrateStereo(n=12, reference_corners=corners, approx_left_position=eye),
                                    StereoCalibrated, timeout=120)
        service.cancel()
    assert reply.rms_px < 1.0 and reply.views_used == 12
    assert tr.rig is not None and tr.counters["calibration_pairs"] == 12 and tr.counters["pairs"] == 0
    stored = StereoRig.load(reply.saved)
    assert np.linalg.norm(stored.left.world_from_cam[:3, 3] - twin_frames["true_pose_left"][:3, 3]) < 0.01


def test_raw_frames_round_trip_and_a_bad_one_is_counted_by_kind(rig, twin_frames):
    """rgb8 (the twin's default on one host): decoded to exactly the pixels sent, without a codec; raw
    frames whose pixels are not their declared size are refused at the boundary (Frame.validate), and one
    that somehow got past it (an unchecked construction) is counted wrong_size by the tracker."""
    import dataclasses

    from services.nodes.twin import encode_image

    img = twin_frames["scene_left"]
    frame = encode_image("left", 3, 0.25, img, "rgb8")
    assert (frame.width, frame.height, frame.encoding, len(frame.data)) == (640, 480, "rgb8", 640 * 480 * 3)
    back = tracking.decode_frame(frame)
    assert np.array_equal(back, img) and back.flags.writeable
    tr = FrameTracker(rig, Apparatus.of(default()))
    short = object.__new__(Frame)  # past the constructor's check: what a decoder must still refuse
    for k, v in dataclasses.asdict(frame).items():
        object.__setattr__(short, k, v)
    object.__setattr__(short, "data", frame.data[:-3])
    assert tr.push(short) is None and tr.counters["wrong_size"] == 1


@pytest.mark.asyncio
async def test_the_tracking_service_refuses_bad_raw_frames_and_keeps_going(rig, twin_frames, caplog):
    """Wrong length and wrong dimensions on the frame key: bad messages (counted per key, logged naming the
    byte counts), then a good raw stereo pair still gives the scene."""
    import msgpack

    from services.nodes.twin import encode_image

    net = FakeNetwork()
    async with open_fake_bus(net, service="camera") as cam, open_fake_bus(net, service="tracking") as trk, \
            open_fake_bus(net, service="cognition") as cog:
        scenes = cog.subscribe(cog.keys.tracking_scene, Scene)
        tr = FrameTracker(rig, Apparatus.of(default()))
        service = asyncio.create_task(tracking.serve(trk, tr))
        await asyncio.sleep(0)  # serve() subscribes in its first step
        key = cam.keys.camera_frame("left")
        good = {n: encode_image(n, 0, 0.0, twin_frames[f"scene_{n}"], "rgb8") for n in ("left", "right")}
        data = good["left"].data
        for payload_data, w, h in [(data[:-1], 640, 480), (data, 480, 640 + 1), (data[: 320 * 240 * 2], 320, 240)]:
            cam.put_raw(key, msgpack.packb({"v": 1, "t": 0.0, "camera": "left", "index": 0, "encoding": "rgb8",
                                            "data": payload_data, "width": w, "height": h}, use_bin_type=True))
        for name, f in good.items():
            await cam.publish(cam.keys.camera_frame(name), f, block=True)
        scene = await asyncio.wait_for(scenes.__anext__(), 20)
        service.cancel()
    assert trk.bad_counts == {key: 3}
    assert any("rgb8 frame of 640 x 480 pixels has 921600 bytes" in r.getMessage() for r in caplog.records)
    assert scene.object_color == "red" and tr.counters["pairs"] == 1
