"""The stereo pair: true parameters, what it sees, and a checkerboard OpenCV can find where K says."""

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from twin import layout  # noqa: E402
from twin import scenario as S  # noqa: E402
from twin.cameras import (  # noqa: E402
    CameraError, Checkerboard, StagedCheckerboard, StereoCameras, StereoRig, calibration_poses,
    camera_poses, intrinsics, occluder_pose, project,
)

pytestmark = pytest.mark.render


def workspace_points(sc):
    """Everything vision must see: object corners, bridge and target corners."""
    pts = []
    for box in [layout.object_box(sc), *layout.bridge(sc), *layout.targets(sc)]:
        lo, hi = box.lower, box.upper
        pts += [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    return np.array(pts)


@pytest.fixture(scope="module")
def world():
    from twin.world import World

    return World(S.default())


@pytest.fixture(scope="module")
def cams(world):
    return StereoCameras(world.scene, StereoRig(width=320, height=240))


@pytest.mark.parametrize("size", [(320, 240), (640, 480)], ids=["320x240", "640x480"])
def test_every_workspace_corner_projects_inside_both_images(size):
    sc = S.default()
    rig = StereoRig(width=size[0], height=size[1])
    K = intrinsics(rig)
    for name, pose in camera_poses(rig).items():
        uv = project(K, pose, workspace_points(sc))
        assert np.all((uv >= 0) & (uv < size)), name


def test_reported_parameters_are_the_rigs_pinhole_with_the_baseline(cams):
    params = cams.parameters()
    rig = cams.rig
    assert set(params) == {"left", "right"}
    for name, p in params.items():
        np.testing.assert_allclose(p.K, intrinsics(rig), atol=1e-4)
        np.testing.assert_allclose(p.pose, camera_poses(rig)[name], atol=1e-5)
        assert not p.distortion.any()
    left, right = params["left"].pose, params["right"].pose
    # parallel cameras, the right one `baseline` m along the left camera's x axis
    np.testing.assert_allclose(left[:3, :3], right[:3, :3], atol=1e-6)
    np.testing.assert_allclose(np.linalg.inv(left)[:3] @ np.r_[right[:3, 3], 1.0], [rig.baseline, 0, 0], atol=1e-6)


def test_the_object_appears_where_the_true_parameters_project_it(world, cams):
    images = cams.capture()
    centre = layout.object_start(world.scenario)
    for name, p in cams.parameters().items():
        img = images[name].astype(int)
        red = (img[..., 0] > 120) & (img[..., 1] < 90) & (img[..., 2] < 90)
        assert red.sum() > 30, name
        ys, xs = np.nonzero(red)
        uv = project(p.K, p.pose, [centre])[0]
        # the visible faces' centroid lies within a few pixels of the projected centre
        assert np.hypot(xs.mean() - uv[0], ys.mean() - uv[1]) < 6.0, name


def test_a_staged_checkerboard_is_found_at_its_projected_corners(world):
    rig = StereoRig(width=640, height=480)
    cams = StereoCameras(world.scene, rig)
    board = StagedCheckerboard(world.scene, Checkerboard())
    try:
        corners = board.stage(calibration_poses(rig, n=1, seed=3)[0])
        images = cams.capture()
        for name, p in cams.parameters().items():
            gray = cv2.cvtColor(images[name], cv2.COLOR_RGB2GRAY)
            found, detected = cv2.findChessboardCorners(gray, (board.board.cols, board.board.rows))
            assert found, name
            detected = cv2.cornerSubPix(gray, detected, (5, 5), (-1, -1),
                                        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01))
            expected = project(p.K, p.pose, corners)
            got = detected.reshape(-1, 2)
            if np.linalg.norm(got[0] - expected[0]) > np.linalg.norm(got[0] - expected[-1]):
                got = got[::-1]  # OpenCV may start from either end
            assert np.abs(got - expected).max() < 1.5, name
    finally:
        board.park()


def test_calibration_poses_are_deterministic_varied_and_fully_visible():
    rig = StereoRig()
    a, b = calibration_poses(rig, 6, seed=1), calibration_poses(rig, 6, seed=1)
    assert all(np.array_equal(p, q) for p, q in zip(a, b))
    assert not np.allclose(a[0], calibration_poses(rig, 6, seed=2)[0])
    assert all(np.isclose(np.linalg.det(p[:3, :3]), 1.0) for p in a)  # proper rotations
    normals = np.array([p[:3, 0] for p in a])
    assert np.ptp(normals, axis=0).max() > 0.2  # tilted differently
    board = Checkerboard()
    K = intrinsics(rig)
    for pose in a:
        corners = (pose @ np.c_[board.corners(), np.ones(len(board.corners()))].T)[:3].T
        for cam in camera_poses(rig).values():
            uv = project(K, cam, corners)
            assert np.all((uv > 5) & (uv < (rig.width - 5, rig.height - 5)))


def test_the_occluder_fills_both_views(world, cams):
    assert np.isclose(np.linalg.det(occluder_pose(cams.rig)[:3, :3]), 1.0)
    world.show_occluder(__import__("sapien").Pose(occluder_pose(cams.rig)))
    try:
        images = cams.capture()
    finally:
        world.hide_occluder()
    for name, img in images.items():
        grey = np.abs(img.astype(int) - img.mean(axis=(0, 1))).max(axis=2) < 12
        assert grey.mean() > 0.99, name


@pytest.mark.parametrize("kwargs, key", [
    ({"width": 8}, "width"), ({"baseline": 0.0}, "baseline"), ({"fovy_deg": 170.0}, "fovy_deg"),
    ({"look_at": (-0.15, -0.45, 0.95)}, "look_at"),
], ids=["tiny", "no-baseline", "fisheye", "look-at-eye"])
def test_a_bad_rig_is_refused_naming_the_field(kwargs, key):
    if key == "look_at":
        kwargs = {"eye": (0.0, 0.0, 1.0), "look_at": (0.0, 0.0, 1.05)}
    with pytest.raises(CameraError, match=key):
        StereoRig(**kwargs)
