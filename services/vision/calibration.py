"""Semi-automatic stereo calibration from checkerboard views: detect, calibrate, anchor in the world.

The operator stages a checkerboard in several poses in front of both cameras; one of them (the reference)
lies at a known place in the world (e.g. flat on the table against a fixture). Corners are found with
`cv2.findChessboardCornersSB` (or `cv2.findChessboardCorners` refined with `cv2.cornerSubPix`); each camera's intrinsics come from
`cv2.calibrateCamera`, their relative pose from `cv2.stereoCalibrate`; the reference view then places
the pair in the world frame. A planar grid is symmetric under a half turn, so the reference view has two
consistent world poses; `approx_left_position` (where the left camera is mounted, known to a few
decimetres) picks the right one.

The stack calibrates once and keeps the result (services/nodes/tracking.py): `camera_fingerprint` names
a camera set-up (each camera's name, resolution, nominal intrinsics and mounting pose as its CameraInfo
announces them, rounded to 0.1 px and 1 mm), `stored_rig` reuses a stored calibration only when it was
made for that fingerprint, so changing a camera (another resolution, lens or mount) recalibrates.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from services.vision.errors import BadImage, CalibrationError
from services.vision.stereo import PinholeCamera, StereoRig

log = logging.getLogger(__name__)
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 60, 1e-4)
MIN_VIEWS = 4  # below this the focal length and the principal point are poorly constrained


@dataclass(frozen=True)
class Board:
    """A checkerboard: `pattern` inner corners (columns, rows) and the square size in metres."""

    pattern: tuple[int, int]
    square: float

    def object_points(self) -> np.ndarray:
        """Corner positions in the board frame (m), row-major as OpenCV returns them."""
        cols, rows = self.pattern
        grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * self.square
        return np.hstack([grid, np.zeros((len(grid), 1))]).astype(np.float32)


def _gray(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise BadImage(f"expected a uint8 grey or RGB image, got {getattr(image, 'dtype', type(image))}")
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def detect_corners(image: np.ndarray, board: Board) -> np.ndarray | None:
    """N x 2 sub-pixel corners in canonical order (first corner nearer the image's top left), or None."""
    gray = _gray(image)
    # the sector-based detector is the more accurate (about 0.2 px here against 0.3 px); the classic
    # detector with cornerSubPix is the fallback for boards it misses
    found, corners = cv2.findChessboardCornersSB(gray, board.pattern, flags=cv2.CALIB_CB_ACCURACY)
    if found:
        corners = corners.reshape(-1, 2)
    else:
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(gray, board.pattern, flags=flags)
        if not found:
            return None
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), SUBPIX_CRITERIA).reshape(-1, 2)
    if corners[0].sum() > corners[-1].sum():
        corners = corners[::-1].copy()
    return corners


@dataclass(frozen=True)
class CalibrationReport:
    rig: StereoRig
    rms_px: float  # stereo reprojection error over every used view (pixels)
    views_used: int
    views_rejected: int


def calibrate_stereo(pairs: list[tuple[np.ndarray, np.ndarray]], board: Board, reference: int,
                     reference_corners: np.ndarray, approx_left_position: np.ndarray,
                     names: tuple[str, str] = ("left", "right")) -> CalibrationReport:
    """Calibrate a stereo pair from (left, right) image pairs of `board`.

    reference: index into `pairs` of the view whose board corners are known in the world:
    `reference_corners` (N x 3, m, row-major from the top-left corner as the cameras see it).
    """
    if not 0 <= reference < len(pairs):
        raise CalibrationError(f"reference view {reference} is not one of the {len(pairs)} pairs")
    size = pairs[0][0].shape[1::-1]
    obj, left, right, kept = [], [], [], []
    for i, (a, b) in enumerate(pairs):
        if a.shape[1::-1] != size or b.shape[1::-1] != size:
            raise BadImage(f"pair {i}: images of different sizes ({a.shape}, {b.shape}, expected {size})")
        ca, cb = detect_corners(a, board), detect_corners(b, board)
        if ca is None or cb is None:
            continue
        obj.append(board.object_points())
        left.append(ca.astype(np.float32))
        right.append(cb.astype(np.float32))
        kept.append(i)
    if reference not in kept:
        raise CalibrationError(f"the board was not found in both images of the reference view {reference}")
    if len(kept) < MIN_VIEWS:
        raise CalibrationError(f"the board was found in {len(kept)} view pairs, need at least {MIN_VIEWS}")
    flags = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
    _, K1, d1, rv1, tv1 = cv2.calibrateCamera(obj, left, size, None, None, flags=flags)
    _, K2, d2, _, _ = cv2.calibrateCamera(obj, right, size, None, None, flags=flags)
    rms, K1, d1, K2, d2, R, T, _, _ = cv2.stereoCalibrate(
        obj, left, right, K1, d1, K2, d2, size, flags=cv2.CALIB_USE_INTRINSIC_GUESS | flags,
        criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-9))
    j = kept.index(reference)
    right_from_left = _rigid(cv2.Rodrigues(R)[0], T)
    world = np.asarray(reference_corners, float).reshape(-1, 3)
    if len(world) != len(obj[j]):
        raise CalibrationError(f"reference_corners: {len(world)} points for a board of {len(obj[j])} corners")
    pose_left = _anchor(world, left[j], K1, d1, np.asarray(approx_left_position, float))
    w, h = size
    rig = StereoRig(PinholeCamera(names[0], K1, d1.ravel(), pose_left, w, h),
                    PinholeCamera(names[1], K2, d2.ravel(), pose_left @ np.linalg.inv(right_from_left), w, h),
                    rms_px=float(rms))
    return CalibrationReport(rig, float(rms), len(kept), len(pairs) - len(kept))


def _rigid(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, float))[0] if np.size(rvec) == 3 else rvec
    T[:3, 3] = np.asarray(tvec, float).ravel()
    return T


def _anchor(world: np.ndarray, px: np.ndarray, K: np.ndarray, d: np.ndarray, approx: np.ndarray) -> np.ndarray:
    """world_from_cam of the left camera from the reference view; the half-turn ambiguity by `approx`."""
    best = None
    for order in (px, px[::-1].copy()):
        ok, rvec, tvec = cv2.solvePnP(world, order.astype(np.float64), K, d, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            continue
        pose = np.linalg.inv(_rigid(rvec, tvec))
        dist = float(np.linalg.norm(pose[:3, 3] - approx))
        if best is None or dist < best[0]:
            best = (dist, pose)
    if best is None:
        raise CalibrationError("solvePnP failed on the reference view")
    return best[1]


def camera_fingerprint(infos) -> str:
    """A short digest of the camera set-up from the cameras' announced infos (anything with `camera`,
    `width`, `height`, `K`, `distortion`, `pose`), order-independent."""
    h = hashlib.sha256()
    for info in sorted(infos, key=lambda i: i.camera):
        h.update(repr((info.camera, int(info.width), int(info.height), np.round(np.asarray(info.K, float), 1).tolist(),
                       np.round(np.asarray(info.distortion, float), 4).tolist(),
                       np.round(np.asarray(info.pose, float), 3).tolist())).encode())
    return h.hexdigest()[:16]


def stored_rig(path: str | Path, fingerprint: str) -> StereoRig | None:
    """The calibration stored at `path` if it was made for the camera set-up `fingerprint`, else None
    (no file, another set-up, or an unreadable file: each logged)."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        rig = StereoRig.load(path)
    except CalibrationError as exc:
        log.warning("ignoring the stored calibration: %s", exc)
        return None
    if rig.meta.get("fingerprint") != fingerprint:
        log.info("stored calibration %s is for camera set-up %s, the cameras are now %s: recalibrating",
                 path, rig.meta.get("fingerprint"), fingerprint)
        return None
    return rig


def with_fingerprint(rig: StereoRig, fingerprint: str) -> StereoRig:
    return replace(rig, meta={**rig.meta, "fingerprint": fingerprint})
