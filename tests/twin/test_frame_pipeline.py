"""The twin's frame pipeline (issue 15): a pair submitted to the renderer, physics stepping on, the pair
collected later has the pixels of the moment it was submitted; the PNG it is sent as is lossless."""

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from services.nodes.twin import PNG_PARAMS, encode_image  # noqa: E402
from twin import scenario as S  # noqa: E402
from twin.cameras import StereoRig, _rgb  # noqa: E402
from twin.sim import TwinSim, add_noise  # noqa: E402

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def sim():
    return TwinSim(S.default(), StereoRig(width=320, height=240))


def test_a_pair_rendered_while_physics_steps_has_the_pixels_of_its_sim_time(sim):
    sim.reset()
    sim.start_demonstration()
    try:
        changed = 0
        before = sim.capture()
        while not sim.activity().done:  # the whole demonstration: reach, grasp, carry, release
            capture = sim.begin_capture()
            sim.advance(0.1)  # the glove, the held object and the physics move on while lavapipe renders
            late = capture.images()
            now = sim.capture()  # the scene after the step, rendered at once
            changed += any((now[n] != late[n]).any() for n in now)
            for name in before:
                np.testing.assert_array_equal(late[name], before[name], err_msg=f"{name} at t = {sim.t:.1f}")
            before = now
        assert changed >= 0.9 * sim.demonstrator.plan.duration / 0.1  # the scene did move between frames
    finally:
        sim.finish()


def test_a_capture_carries_the_noise_of_its_own_frame(sim):
    from dataclasses import replace

    noisy = replace(S.default(), render=replace(S.default().render, noise=3.0))
    sim.stage(noisy)
    try:
        got = sim.begin_capture().images()  # frame 0 since staging
        again = sim.begin_capture().images()  # frame 1: the same scene, another draw
        clean = sim.cameras.capture()  # the same scene without noise
        for name in got:
            np.testing.assert_array_equal(got[name], add_noise(clean, 3.0, noisy.seed, 0)[name])
            np.testing.assert_array_equal(again[name], add_noise(clean, 3.0, noisy.seed, 1)[name])
            assert (got[name] != again[name]).any()
    finally:
        sim.stage(S.default())


def test_the_rgb_of_a_picture_is_its_first_three_channels():
    rgba = np.random.default_rng(1).integers(0, 256, (48, 64, 4), dtype=np.uint8)
    rgb = _rgb(rgba)
    assert rgb.flags.c_contiguous and rgb.shape == (48, 64, 3)
    np.testing.assert_array_equal(rgb, rgba[..., :3])
    np.testing.assert_array_equal(_rgb(rgba[:, ::2]), rgba[:, ::2, :3])  # a strided view too


@pytest.mark.parametrize("noise", [0.0, 4.0], ids=["render", "noisy"])
def test_a_png_frame_decodes_to_the_rendered_pixels(sim, noise):
    images = add_noise(sim.capture(), noise, 7, 0)
    for name, rgb in images.items():
        frame = encode_image(name, 3, 0.3, rgb, "png")
        back = cv2.cvtColor(cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(back, rgb)
        assert (frame.width, frame.height, frame.index, frame.encoding) == (320, 240, 3, "png")
    params = dict(zip(PNG_PARAMS[::2], PNG_PARAMS[1::2]))
    assert params[cv2.IMWRITE_PNG_COMPRESSION] == 1 and params[cv2.IMWRITE_PNG_FILTER] == cv2.IMWRITE_PNG_FILTER_UP


@pytest.mark.parametrize("demo", ["", '[demonstration]\ngrip = "FG"\ntransport = "BT"\ngoal = "low"\n'],
                         ids=["default-PG", "FG-BT-low"])
def test_the_hand_pose_made_once_per_segment_is_the_pose_made_afresh(demo):
    """The demonstrator poses the hand every physics step; the per-segment Slerp and the inverse grasp
    are made once, and the poses are bit for bit those of interpolating afresh (physics sees the same)."""
    from scipy.spatial.transform import Rotation, Slerp

    from twin.demo_plan import min_jerk
    from twin.demonstrator import playable

    plan = playable(S.loads(demo) if demo else S.default()).plans[0]
    for t in np.arange(-0.1, plan.duration + 0.1, 0.01):
        s = plan.segment_at(t)
        u = float(min_jerk((t - s.t0) / max(s.t1 - s.t0, 1e-9)))
        if np.allclose(s.a[:3, :3], s.b[:3, :3]):
            R = s.b[:3, :3]
        else:
            R = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([s.a[:3, :3], s.b[:3, :3]])))(u).as_matrix()
        T = plan.hand_pose(t)
        np.testing.assert_array_equal(T[:3, :3], R)
        np.testing.assert_array_equal(plan.object_pose(t), T @ np.linalg.inv(plan.grasp))
    if demo:
        assert any(s.turn is not None for s in plan.segments)  # from the rest pose the hand turns to FG
