"""The object's box measured from its silhouettes (services.vision.scene.fit_box), on exact synthetic
views: two calibrated cameras, the box's silhouette rasterized as a camera would (a pixel is the box's
when its centre is inside), no twin."""

import cv2
import numpy as np
import pytest

from services.vision.errors import VisionError
from services.vision.scene import _inside_distance, box_corners, fit_box
from services.vision.stereo import PinholeCamera

K = np.array([[560.0, 0.0, 319.5], [0.0, 560.0, 239.5], [0.0, 0.0, 1.0]])


def look_at(eye, at, name: str) -> PinholeCamera:
    eye, at = np.asarray(eye, float), np.asarray(at, float)
    z = (at - eye) / np.linalg.norm(at - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return PinholeCamera(name, K, np.zeros(5), T, 640, 480)


CAMS = [look_at([-0.35, 0.45, 0.55], [0.35, 0.0, 0.05], "left"), look_at([-0.35, 0.30, 0.55], [0.35, 0.0, 0.05], "right")]


def outline(cam: PinholeCamera, box) -> np.ndarray:
    """The boundary pixels of the box's silhouette in `cam` (pixel centres inside the projected outline)."""
    uv = cam.project(box_corners(np.asarray(box, float))).astype(np.float32)
    hull = cv2.convexHull(uv).reshape(-1, 2).astype(float)
    (u0, v0), (u1, v1) = np.floor(hull.min(axis=0)).astype(int) - 2, np.ceil(hull.max(axis=0)).astype(int) + 2
    v, u = np.mgrid[v0:v1, u0:u1]
    centres = np.c_[u.ravel(), v.ravel()].astype(float)
    mask = (_inside_distance(centres, hull) > 0).reshape(v.shape).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return max(contours, key=len).reshape(-1, 2).astype(float) + [u0, v0]


@pytest.mark.parametrize("box", [(0.30, 0.02, 0.05, 0.05, 0.08), (0.33, -0.04, 0.046, 0.055, 0.075),
                                 (0.27, 0.05, 0.055, 0.045, 0.085), (0.31, 0.0, 0.04, 0.06, 0.12)])
def test_the_box_is_measured_from_two_silhouettes_to_a_millimetre(box):
    guess = np.add(box[:2], (0.01, -0.01))  # the triangulated blob's centre is a few mm off; 1 cm here
    fit = fit_box(CAMS, [outline(c, box) for c in CAMS], centre_guess=guess, size_guess=(0.05, 0.05, 0.08))
    assert np.abs(np.subtract(fit.centre, box[:2])).max() < 0.001
    assert np.abs(np.subtract(fit.size, box[2:])).max() < 0.001, fit
    assert fit.rms_px < 0.6


def test_a_deeper_box_is_not_mistaken_for_a_taller_one():
    """Same bounding box rows, other shape: the silhouette's corners tell depth from height."""
    deep, tall = (0.30, 0.0, 0.07, 0.05, 0.07), (0.30, 0.0, 0.05, 0.05, 0.09)
    a = fit_box(CAMS, [outline(c, deep) for c in CAMS], (0.30, 0.0), (0.05, 0.05, 0.08))
    b = fit_box(CAMS, [outline(c, tall) for c in CAMS], (0.30, 0.0), (0.05, 0.05, 0.08))
    assert a.size[0] == pytest.approx(0.07, abs=0.001) and a.size[2] == pytest.approx(0.07, abs=0.001)
    assert b.size[0] == pytest.approx(0.05, abs=0.001) and b.size[2] == pytest.approx(0.09, abs=0.001)


def test_a_silhouette_that_is_no_box_is_refused():
    centre = CAMS[0].project(np.array([[0.30, 0.0, 0.04]]))[0]
    angles = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    blob = centre + np.c_[40 * np.cos(angles), 12 * np.sin(angles)]  # a flat ellipse
    with pytest.raises(VisionError, match="no box fits"):
        fit_box(CAMS, [blob, blob], (0.30, 0.0), (0.05, 0.05, 0.08))


def test_too_few_boundary_pixels_are_refused():
    with pytest.raises(VisionError, match="too few boundary pixels"):
        fit_box(CAMS, [np.zeros((3, 2)), np.zeros((40, 2))], (0.30, 0.0), (0.05, 0.05, 0.08))
