"""Tracking calibrates its stereo rig at first start, stores it with the camera set-up's fingerprint,
reuses it while the cameras stay the same and calibrates again when they change; the cameras' true
parameters are used only when asked for (MF_TRACKING_TRUE_CAMERAS, tests)."""

import asyncio

import numpy as np
import pytest

from bus.fake import FakeNetwork, open_fake_bus
from bus.messages import Calibrate, CameraInfo, CheckerboardShown
from services.nodes import camera, tracking
from services.nodes.tracking import FrameTracker, TrackingConfig
from services.vision.calibration import camera_fingerprint, stored_rig, with_fingerprint
from services.vision.scene import Apparatus
from services.vision.stereo import StereoRig
from twin.scenario import default


def _infos(twin_frames, width=640, height=480):
    return {n: CameraInfo(t=0.0, camera=n, width=width, height=height, K=twin_frames[f"true_K_{n}"], distortion=np.zeros(5),
                          pose=twin_frames[f"true_pose_{n}"]) for n in ("left", "right")}


class Twin:
    """What services/nodes/twin.py does on twin/calibrate, from the cached checkerboard views."""

    def __init__(self, bus, twin_frames):
        self.bus, self.frames, self.shown = bus, twin_frames, 0
        bus.serve(bus.keys.twin_calibrate, Calibrate, self.show_board)

    async def show_board(self, req: Calibrate) -> CheckerboardShown:
        self.shown += 1
        for k, (a, b) in enumerate(zip(self.frames["calib_left"][:req.n], self.frames["calib_right"][:req.n])):
            await self.bus.publish(self.bus.keys.camera_frame("left"), camera.encode_frame("left", 100 + k, 0.0, a))
            await self.bus.publish(self.bus.keys.camera_frame("right"), camera.encode_frame("right", 100 + k, 0.0, b))
        return CheckerboardShown(first=100, last=100 + req.n - 1)


async def _start(twin_frames, path, true_cameras=False):
    net = FakeNetwork()
    async with open_fake_bus(net, service="twin") as tb, open_fake_bus(net, service="tracking") as kb:
        twin = Twin(tb, twin_frames)
        tr = FrameTracker(None, Apparatus.of(default()), true_cameras=true_cameras)
        service = asyncio.create_task(tracking.serve(kb, tr, save_to=str(path)))
        await asyncio.sleep(0)
        for info in _infos(twin_frames).values():
            await tb.publish(tb.keys.camera_info(info.camera), info)
        try:
            how = await tracking.ensure_calibrated(kb, tr, str(path), wait_s=30)
        finally:
            service.cancel()
            await asyncio.gather(service, return_exceptions=True)
        return how, tr, twin.shown


@pytest.mark.asyncio
async def test_first_start_calibrates_and_stores_then_the_next_start_reuses(twin_frames, tmp_path):
    path = tmp_path / "tracking" / "stereo.npz"
    how, tr, shown = await _start(twin_frames, path)
    assert how == "calibrated" and shown == 1 and path.exists()
    assert tr.rig.meta["fingerprint"] == camera_fingerprint(_infos(twin_frames).values())
    # the calibrated rig, not the true one: close to the truth, not equal to it
    err = np.linalg.norm(tr.rig.left.world_from_cam[:3, 3] - twin_frames["true_pose_left"][:3, 3])
    assert 0 < err < 0.01 and np.isfinite(tr.rig.rms_px)
    how, tr2, shown = await _start(twin_frames, path)
    assert how == "reused" and shown == 0
    np.testing.assert_allclose(tr2.rig.left.K, tr.rig.left.K)


def test_another_camera_set_up_is_not_reused(twin_frames, tmp_path):
    path = tmp_path / "stereo.npz"
    cams = _infos(twin_frames)
    rig = tracking.rig_from_infos(cams["left"], cams["right"])
    with_fingerprint(rig, camera_fingerprint(cams.values())).save(path)
    assert stored_rig(path, camera_fingerprint(cams.values())) is not None
    smaller = _infos(twin_frames, 320, 240)
    assert camera_fingerprint(smaller.values()) != camera_fingerprint(cams.values())
    assert stored_rig(path, camera_fingerprint(smaller.values())) is None  # another resolution: recalibrate
    path.write_bytes(b"not a calibration")
    assert stored_rig(path, camera_fingerprint(cams.values())) is None  # unreadable: recalibrate


@pytest.mark.asyncio
async def test_the_true_camera_parameters_only_when_asked_for(twin_frames, tmp_path):
    how, tr, shown = await _start(twin_frames, tmp_path / "stereo.npz", true_cameras=True)
    assert how == "true cameras" and shown == 0
    np.testing.assert_allclose(tr.rig.left.K, twin_frames["true_K_left"])
    plain = FrameTracker(None)
    plain.set_infos(_infos(twin_frames))
    assert plain.rig is None  # without the option the announced parameters are never the rig


def test_the_option_is_read_from_the_environment():
    assert TrackingConfig.from_env({"MF_TRACKING_TRUE_CAMERAS": "1"}).true_cameras
    assert not TrackingConfig.from_env({}).true_cameras
    assert TrackingConfig.from_env({}).calibration == "var/calibration/stereo.npz"
    with pytest.raises(ValueError, match="MF_TRACKING_TRUE_CAMERAS"):
        TrackingConfig.from_env({"MF_TRACKING_TRUE_CAMERAS": "maybe"})


def test_stored_rigs_keep_their_metadata(tmp_path):
    cam = dict(K=np.eye(3), distortion=np.zeros(5), world_from_cam=np.eye(4), width=10, height=10)
    from services.vision.stereo import PinholeCamera

    rig = StereoRig(PinholeCamera("left", **cam), PinholeCamera("right", **cam), 0.2, {"fingerprint": "abc"})
    rig.save(tmp_path / "r.npz")
    assert StereoRig.load(tmp_path / "r.npz").meta == {"fingerprint": "abc"}
