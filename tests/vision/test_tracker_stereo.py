"""Blob tracking (gate, lost, re-acquire) and stereo triangulation on exactly projected points."""

import numpy as np
import pytest

from services.vision.errors import CalibrationError
from services.vision.segmentation import Blob
from services.vision.stereo import PinholeCamera, StereoRig
from services.vision.tracker import BlobTracker, TrackerParams


def blob(x, y, area=100):
    return Blob("red", (float(x), float(y)), area, (int(x), int(y), 1, 1))


def test_tracker_follows_the_nearest_blob_inside_the_gate():
    tr = BlobTracker("red", TrackerParams(gate_px=20))
    assert tr.update([blob(100, 100)]).position == (100, 100)
    s = tr.update([blob(110, 100), blob(300, 300, area=900)])  # the big one is outside the gate
    assert s.visible and s.position == (110, 100)
    s = tr.update([blob(122, 100)])  # prediction 120: within the gate
    assert s.position == (122, 100)


def test_tracker_is_lost_after_max_missed_and_reacquires_the_largest():
    tr = BlobTracker("red", TrackerParams(gate_px=20, max_missed=2))
    tr.update([blob(100, 100)])
    s = tr.update([blob(400, 400)])
    assert not s.visible and not s.lost and s.position == (100, 100)
    s = tr.update([])
    assert s.lost and s.position is None
    s = tr.update([blob(50, 50, 20), blob(400, 400, 200)])
    assert s.visible and s.position == (400, 400)


def test_tracker_ignores_blobs_under_min_area():
    tr = BlobTracker("red", TrackerParams(min_area=50))
    assert not tr.update([blob(1, 1, area=10)]).visible


def look(eye, at):
    f = np.subtract(at, eye) / np.linalg.norm(np.subtract(at, eye))
    r = np.cross(f, [0, 0, 1.0])
    r /= np.linalg.norm(r)
    T = np.eye(4)
    T[:3, :3] = np.stack([r, np.cross(f, r), f], 1)
    T[:3, 3] = eye
    return T


@pytest.fixture
def rig():
    K = np.array([[300.0, 0, 160], [0, 300, 120], [0, 0, 1]])
    left = PinholeCamera("left", K, np.zeros(5), look([-0.15, -0.51, 0.95], [0.54, -0.06, 0.06]), 320, 240)
    right = PinholeCamera("right", K, np.zeros(5), look([-0.15, -0.39, 0.95], [0.54, 0.06, 0.06]), 320, 240)
    return StereoRig(left, right)


def test_triangulation_inverts_projection(rig):
    X = np.array([[0.36, 0.0, 0.04], [0.56, 0.2, 0.15], [0.69, 0.07, 0.12]])
    got = rig.triangulate(rig.left.project(X), rig.right.project(X))
    assert got == pytest.approx(X, abs=1e-9)
    assert rig.reprojection_px(got, rig.left.project(X), rig.right.project(X)).max() < 1e-6


def test_a_mismatched_pair_reprojects_badly(rig):
    a, b = np.array([[0.36, 0.0, 0.04]]), np.array([[0.56, 0.2, 0.15]])
    X = rig.triangulate(rig.left.project(a), rig.right.project(b))
    assert rig.reprojection_px(X, rig.left.project(a), rig.right.project(b))[0] > 5


def test_a_rig_round_trips_through_a_file(rig, tmp_path):
    rig.save(tmp_path / "rig.npz")
    back = StereoRig.load(tmp_path / "rig.npz")
    assert back.left.K == pytest.approx(rig.left.K)
    assert back.right.world_from_cam == pytest.approx(rig.right.world_from_cam)
    assert (back.left.name, back.right.width) == ("left", 320)
    with pytest.raises(CalibrationError, match="cannot read"):
        StereoRig.load(tmp_path / "missing.npz")


def test_a_rig_scaled_to_half_resolution_triangulates_the_same_points(rig):
    X = np.array([[0.36, 0.0, 0.04], [0.69, 0.07, 0.12]])
    half = rig.scaled(160, 120)
    assert half.left.K[0, 0] == pytest.approx(rig.left.K[0, 0] / 2)
    got = half.triangulate(half.left.project(X), half.right.project(X))
    assert got == pytest.approx(X, abs=1e-9)
    # a pixel centre of the full image maps to the matching position of the half image
    full_px = rig.left.project(X)
    assert half.left.project(X) == pytest.approx((full_px + 0.5) / 2 - 0.5)
    from services.vision.errors import BadModel
    with pytest.raises(BadModel, match="aspect"):
        rig.scaled(160, 160)


def test_markers_on_one_epipolar_line_are_matched_consistently():
    """Two markers on one row of a parallel pair: the crossed pairing reprojects as well (here better,
    by 0.2 px of centroid noise) but puts one point under the table; the matching must not take it."""
    from services.vision.observe import StereoObserver
    from services.vision.pipeline import palette_segmenter

    K = np.array([[280.0, 0, 160], [0, 280, 120], [0, 0, 1]])
    base = look([0.05, -0.62, 0.80], [0.55, 0.0, 0.06])
    cams = []
    for name, side in (("left", -0.06), ("right", 0.06)):  # a parallel pair: rows are epipolar lines
        T = base.copy()
        T[:3, 3] += side * base[:3, 0]
        cams.append(PinholeCamera(name, K, np.zeros(5), T, 320, 240))
    parallel = StereoRig(*cams)
    a = np.array([0.5, -0.2, 0.15])
    X = np.array([a, a + 0.3 * base[:3, 0]])  # along the cameras' x axis: the same row in both views
    pl, pr = parallel.left.project(X), parallel.right.project(X)
    assert pl[0, 1] == pytest.approx(pl[1, 1]) and pr[0, 1] == pytest.approx(pl[0, 1])
    pl[1, 1] += 0.2
    pr[0, 1] += 0.2
    got = StereoObserver(parallel, palette_segmenter(), {}).match([blob(*p) for p in pl], [blob(*p) for p in pr])
    assert len(got) == 2
    for x in X:
        assert np.min(np.linalg.norm(got - x, axis=1)) < 0.01
