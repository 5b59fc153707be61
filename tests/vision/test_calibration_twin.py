"""Stereo calibration on checkerboard views rendered by the twin, checked against its true cameras."""

import numpy as np
import pytest

from services.vision.calibration import Board, calibrate_stereo, detect_corners
from services.vision.errors import CalibrationError

BOARD = Board((7, 5), 0.03)  # twin.cameras.Checkerboard's default


@pytest.fixture(scope="module")
def report(twin_frames):
    pairs = list(zip(twin_frames["calib_left"], twin_frames["calib_right"]))
    return calibrate_stereo(pairs, BOARD, 0, twin_frames["calib_corners"][0], twin_frames["eye"])


def test_reprojection_error_is_below_one_pixel(report):
    assert report.views_used >= 10
    assert report.rms_px < 1.0


def test_intrinsics_and_poses_match_the_twins_true_cameras(report, twin_frames):
    for cam in (report.rig.left, report.rig.right):
        K = twin_frames[f"true_K_{cam.name}"]
        assert cam.K[0, 0] == pytest.approx(K[0, 0], rel=0.01)
        assert cam.K[:2, 2] == pytest.approx(K[:2, 2], abs=4.0)
        pose = twin_frames[f"true_pose_{cam.name}"]
        assert np.linalg.norm(cam.world_from_cam[:3, 3] - pose[:3, 3]) < 0.01
        cos = (np.trace(cam.world_from_cam[:3, :3].T @ pose[:3, :3]) - 1) / 2
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < 0.5


def test_triangulated_corners_are_within_one_centimetre(report, twin_frames):
    errors = []
    for left, right, truth in zip(twin_frames["calib_left"], twin_frames["calib_right"],
                                  twin_frames["calib_corners"]):
        cl, cr = detect_corners(left, BOARD), detect_corners(right, BOARD)
        if cl is not None and cr is not None:
            errors.append(np.linalg.norm(report.rig.triangulate(cl, cr) - truth, axis=1))
    errors = np.concatenate(errors)
    assert len(errors) >= 10 * 35
    assert errors.max() < 0.01
    assert errors.mean() < 0.004


def test_a_stored_calibration_triangulates_the_same(report, tmp_path):
    report.rig.save(tmp_path / "stereo.npz")
    from services.vision.stereo import StereoRig

    back = StereoRig.load(tmp_path / "stereo.npz")
    px = np.array([[320.0, 240.0]])
    assert back.triangulate(px, px + [-30, 0]) == pytest.approx(report.rig.triangulate(px, px + [-30, 0]))
    assert back.rms_px == pytest.approx(report.rms_px)


def test_too_few_views_is_a_calibration_error(twin_frames):
    pairs = list(zip(twin_frames["calib_left"][:2], twin_frames["calib_right"][:2]))
    with pytest.raises(CalibrationError, match="at least"):
        calibrate_stereo(pairs, BOARD, 0, twin_frames["calib_corners"][0], twin_frames["eye"])


def test_the_scene_frame_has_no_board():
    blank = np.full((480, 640, 3), 90, np.uint8)
    assert detect_corners(blank, BOARD) is None
