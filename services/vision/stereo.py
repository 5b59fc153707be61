"""A calibrated stereo pair: projection to pixels, triangulation to the world frame, store and load.

Conventions: OpenCV pinhole cameras (x right, y down, z forward); each camera's pose is `world_from_cam`,
a 4 x 4 rigid transform (m); the world frame is the twin's (table top z = 0, x away from the robot).
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from bus.files import save_npz
from services.vision.errors import BadModel, CalibrationError


def _as(a: np.ndarray, shape: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(a, float)
    if a.shape != shape or not np.isfinite(a).all():
        raise BadModel(f"{what}: expected a finite array of shape {shape}, got {a.shape}")
    return a


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics K (pixels), OpenCV distortion coefficients, image size, and world_from_cam (m)."""

    name: str
    K: np.ndarray
    distortion: np.ndarray
    world_from_cam: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", _as(self.K, (3, 3), f"{self.name}.K"))
        object.__setattr__(self, "world_from_cam", _as(self.world_from_cam, (4, 4), f"{self.name}.world_from_cam"))
        d = np.asarray(self.distortion, float).reshape(-1)
        if d.size not in (0, 4, 5, 8, 12, 14):
            raise BadModel(f"{self.name}.distortion: {d.size} coefficients is not an OpenCV model")
        object.__setattr__(self, "distortion", d)

    @property
    def cam_from_world(self) -> np.ndarray:
        return np.linalg.inv(self.world_from_cam)

    @property
    def P(self) -> np.ndarray:
        """3 x 4 projection from world points to undistorted pixels."""
        return self.K @ self.cam_from_world[:3]

    def project(self, points: np.ndarray) -> np.ndarray:
        """N x 3 world points (m) -> N x 2 pixels, distortion applied."""
        pts = np.asarray(points, float).reshape(-1, 3)
        cw = self.cam_from_world
        rvec, _ = cv2.Rodrigues(cw[:3, :3])
        px, _ = cv2.projectPoints(pts, rvec, cw[:3, 3], self.K, self.distortion)
        return px.reshape(-1, 2)

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """N x 2 distorted pixels -> N x 2 ideal pixels of the same K."""
        px = np.asarray(pixels, float).reshape(-1, 1, 2)
        if not self.distortion.any():
            return px.reshape(-1, 2)
        return cv2.undistortPoints(px, self.K, self.distortion, P=self.K).reshape(-1, 2)

    def scaled(self, width: int, height: int) -> "PinholeCamera":
        """The same camera binned or upsampled to width x height (K scaled; the aspect must be kept)."""
        sx, sy = width / self.width, height / self.height
        if abs(sx - sy) > 1e-6:
            raise BadModel(f"{self.name}: {width} x {height} does not keep the {self.width} x {self.height} aspect")
        K = self.K.copy()
        K[:2] *= sx
        # pixel centres: OpenCV's pixel (0, 0) is the centre of the first pixel, so offsets scale about -0.5
        K[:2, 2] += 0.5 * (sx - 1)
        return PinholeCamera(self.name, K, self.distortion, self.world_from_cam, width, height)

    def depth(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, float).reshape(-1, 3)
        cw = self.cam_from_world
        return pts @ cw[2, :3] + cw[2, 3]


@dataclass(frozen=True)
class StereoRig:
    """Two calibrated cameras; `rms_px` is the calibration's reprojection error (nan when not calibrated)."""

    left: PinholeCamera
    right: PinholeCamera
    rms_px: float = float("nan")
    meta: dict = field(default_factory=dict)

    def scaled(self, width: int, height: int) -> "StereoRig":
        """Both cameras at another resolution of the same aspect (a calibration at 640 x 480 used at 320 x 240)."""
        if (width, height) == (self.left.width, self.left.height):
            return self
        return StereoRig(self.left.scaled(width, height), self.right.scaled(width, height), self.rms_px, self.meta)

    def triangulate(self, left_px: np.ndarray, right_px: np.ndarray) -> np.ndarray:
        """Matched N x 2 pixel arrays -> N x 3 world points (m), by cv2.triangulatePoints (DLT)."""
        lp = self.left.undistort(left_px)
        rp = self.right.undistort(right_px)
        if lp.shape != rp.shape:
            raise BadModel(f"triangulate: {len(lp)} left and {len(rp)} right points do not match")
        if len(lp) == 0:
            return np.zeros((0, 3))
        X = cv2.triangulatePoints(self.left.P, self.right.P, lp.T, rp.T)
        return (X[:3] / X[3]).T

    def reprojection_px(self, points: np.ndarray, left_px: np.ndarray, right_px: np.ndarray) -> np.ndarray:
        """Per point, the larger of the two views' reprojection distances (pixels)."""
        el = np.linalg.norm(self.left.project(points) - np.asarray(left_px).reshape(-1, 2), axis=1)
        er = np.linalg.norm(self.right.project(points) - np.asarray(right_px).reshape(-1, 2), axis=1)
        return np.maximum(el, er)

    def save(self, path: str | Path) -> None:
        arrays = {}
        for side, cam in (("left", self.left), ("right", self.right)):
            arrays |= {f"{side}_K": cam.K, f"{side}_distortion": cam.distortion,
                       f"{side}_pose": cam.world_from_cam, f"{side}_size": np.array([cam.width, cam.height]),
                       f"{side}_name": np.array(cam.name)}
        arrays |= {f"meta_{k}": np.array(str(v)) for k, v in self.meta.items()}  # e.g. the cameras' fingerprint
        save_npz(path, rms_px=np.array(self.rms_px), **arrays)  # temporary file, fsync, rename (bus.files)

    @staticmethod
    def load(path: str | Path) -> "StereoRig":
        try:
            with np.load(Path(path), allow_pickle=False) as z:
                cams = [PinholeCamera(str(z[f"{s}_name"]), z[f"{s}_K"], z[f"{s}_distortion"], z[f"{s}_pose"],
                                      int(z[f"{s}_size"][0]), int(z[f"{s}_size"][1])) for s in ("left", "right")]
                meta = {k.removeprefix("meta_"): str(z[k]) for k in z.files if k.startswith("meta_")}
                return StereoRig(cams[0], cams[1], float(z["rms_px"]), meta)
        except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as exc:  # EOFError: an empty file
            raise CalibrationError(f"cannot read a stereo calibration from {path}: {exc}") from exc
