"""A calibrated stereo pair over the workspace and a checkerboard to calibrate it with.

The rig stands on the robot's side of the table, beside and above the robot (where the paper's robot
has its head cameras), looking down at the workspace: from there both cameras see the object, the
bridge, the high target over the deck and the low target under it (through the bridge opening), and the
demonstrator's hand, which comes from the far side. The two cameras are parallel, `baseline` apart along
the camera's horizontal axis, pinhole with zero distortion.

Conventions (what vision's calibration must recover): `K` in pixels; `pose` is world-from-camera, 4x4,
in the OpenCV camera frame (x right, y down, z forward), so a world point X projects to
K @ (inv(pose) @ X)[:3]. Rendering uses SAPIEN's "minimal" shader (about half the cost of the default on
lavapipe, PLATFORM.md), 8-bit colour and no MSAA (see StereoCameras). Errors: `CameraError` (a `twin.world.WorldError`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sapien

from twin.world import PARK, WorldError, _render_material

# SAPIEN's camera entity frame (x forward, y left, z up) from the OpenCV frame (x right, y down, z forward)
_SAPIEN_FROM_CV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


# When the last scene's render system is freed SAPIEN drops its Vulkan pipelines, and the next scene's first
# picture compiles the shaders again (4-20 s on lavapipe). Holding the newest render system keeps them
# across re-staging (a service stages a new World per scenario; tests build many).
_KEEPALIVE: list = [None]


class CameraError(WorldError):
    """A camera or checkerboard that cannot be set up or staged."""


@dataclass(frozen=True)
class StereoRig:
    """Where the pair stands: the midpoint `eye`, the point it looks at, the baseline, the image size.

    The default eye (-0.15, -0.45, 0.95) m sits left of and above the robot base, out of the upright
    arm's way; fovy 55 deg frames the table from the object's start to the far end of the targets.
    """

    eye: tuple[float, float, float] = (0.05, -0.62, 0.80)
    look_at: tuple[float, float, float] = (0.55, 0.0, 0.06)
    baseline: float = 0.12  # m, between the two optical centres
    width: int = 320
    height: int = 240
    fovy_deg: float = 45.0
    near: float = 0.05
    far: float = 4.0
    names: tuple[str, str] = ("left", "right")

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise CameraError(f"StereoRig.width/height: {self.width}x{self.height} is outside 16..4096 px")
        if not 0.0 < self.baseline <= 1.0:
            raise CameraError(f"StereoRig.baseline: {self.baseline} m is outside (0, 1] m")
        if not 10.0 <= self.fovy_deg <= 120.0:
            raise CameraError(f"StereoRig.fovy_deg: {self.fovy_deg} is outside [10, 120] deg")
        if np.linalg.norm(np.subtract(self.look_at, self.eye)) < 0.1:
            raise CameraError("StereoRig.look_at: must be at least 0.1 m from the eye")


def look_rotation(eye, look_at) -> np.ndarray:
    """World-from-camera rotation in the OpenCV frame: z towards `look_at`, x right, y down (world up = +z)."""
    forward = np.subtract(look_at, eye).astype(float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-6:
        raise CameraError("look_rotation: looking straight up or down leaves 'right' undefined")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=1)


def camera_poses(rig: StereoRig) -> dict[str, np.ndarray]:
    """World-from-camera 4x4 (OpenCV frame) of each camera; the left one at -baseline/2 along x_cam."""
    R = look_rotation(rig.eye, rig.look_at)
    poses = {}
    for name, side in zip(rig.names, (-0.5, 0.5)):
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = np.asarray(rig.eye) + side * rig.baseline * R[:, 0]
        poses[name] = T
    return poses


def intrinsics(rig: StereoRig) -> np.ndarray:
    """Pinhole K (pixels) for square pixels and the principal point at the image centre."""
    f = rig.height / 2 / math.tan(math.radians(rig.fovy_deg) / 2)
    return np.array([[f, 0.0, rig.width / 2], [0.0, f, rig.height / 2], [0.0, 0.0, 1.0]])


def project(K: np.ndarray, pose: np.ndarray, points) -> np.ndarray:
    """Pixel coordinates (N, 2) of world points (N, 3); NaN for points behind the camera."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    cam = (np.linalg.inv(pose) @ np.c_[pts, np.ones(len(pts))].T)[:3]
    uv = (K @ cam)[:2] / cam[2]
    uv[:, cam[2] <= 0] = np.nan
    return uv.T


@dataclass(frozen=True)
class CameraParameters:
    """The true parameters of one rendered camera (distortion is zero: SAPIEN renders a pinhole)."""

    name: str
    width: int
    height: int
    K: np.ndarray
    distortion: np.ndarray
    pose: np.ndarray  # world-from-camera, OpenCV frame


class StereoCameras:
    """The two cameras of `rig` added to `scene`; `capture()` renders one synchronised pair."""

    def __init__(self, scene: sapien.Scene, rig: StereoRig = StereoRig(), *, shader: str = "minimal",
                 fast_readback: bool = True):
        self.scene, self.rig = scene, rig
        # SAPIEN's render settings are global and read when a camera is created. Measured on lavapipe
        # (320x240 pair): 8-bit colour read-back and no MSAA cost about a quarter of float32 + 4x MSAA,
        # and unblended edges keep glove/object chroma pure for segmentation. The other settings are
        # SAPIEN's defaults (the bench's anchor).
        sapien.render.set_camera_shader_dir(shader)
        sapien.render.set_msaa(1 if fast_readback else 4)
        sapien.render.set_picture_format("Color", "r8g8b8a8unorm" if fast_readback else "r32g32b32a32sfloat")
        _KEEPALIVE[0] = scene.render_system
        self.cameras: dict[str, sapien.render.RenderCameraComponent] = {}
        for name, pose in camera_poses(rig).items():
            cam = scene.add_camera(name, rig.width, rig.height, math.radians(rig.fovy_deg), rig.near, rig.far)
            T = np.eye(4)
            T[:3, :3] = pose[:3, :3] @ _SAPIEN_FROM_CV.T
            T[:3, 3] = pose[:3, 3]
            cam.set_entity_pose(sapien.Pose(T))
            self.cameras[name] = cam

    def parameters(self) -> dict[str, CameraParameters]:
        """K and pose as SAPIEN reports them (the ground truth a calibration is checked against)."""
        out = {}
        for name, cam in self.cameras.items():
            extrinsic = np.eye(4)
            extrinsic[:3] = np.asarray(cam.get_extrinsic_matrix(), dtype=float)  # camera-from-world
            out[name] = CameraParameters(name, self.rig.width, self.rig.height,
                                         np.asarray(cam.get_intrinsic_matrix(), dtype=float),
                                         np.zeros(5), np.linalg.inv(extrinsic))
        return out

    def capture(self) -> dict[str, np.ndarray]:
        """Render both cameras at the scene's current state: name -> uint8 RGB (H, W, 3)."""
        self.submit()
        return self.collect()

    def submit(self) -> None:
        """Begin rendering both cameras at the scene's state now; `collect()` returns the pictures.

        `update_render` copies every pose into the renderer and `take_picture` hands lavapipe the work:
        from here on the pictures no longer depend on the scene, so physics may step (and the
        demonstrator move) before `collect()` while lavapipe's threads render: the same pixels as
        `capture()` then stepping (tests/twin/test_cameras.py pins it over a whole demonstration). Both
        cameras are submitted before either is read. Call `collect()` before the next `submit()`."""
        self.scene.update_render()
        for cam in self.cameras.values():
            cam.take_picture()

    def collect(self) -> dict[str, np.ndarray]:
        """The pictures of the last `submit()` (waits for lavapipe): name -> uint8 RGB (H, W, 3)."""
        images = {}
        for name, cam in self.cameras.items():
            rgba = cam.get_picture("Color")
            if rgba.dtype != np.uint8:  # another component switched the format back to float
                rgba = (np.clip(rgba, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
            images[name] = _rgb(rgba)
        return images


def _rgb(rgba: np.ndarray) -> np.ndarray:
    """The colour channels of an (H, W, 4) uint8 picture, contiguous: OpenCV's one pass over the pixels
    (the same bytes as numpy's strided copy `rgba[..., :3]`, at about a fifth of its cost at 640x480)."""
    import cv2

    if rgba.flags.c_contiguous:
        return cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB)
    return np.ascontiguousarray(rgba[..., :3])


@dataclass(frozen=True)
class Checkerboard:
    """A planar checkerboard of `cols` x `rows` inner corners and `square` m squares, white border.

    Board frame: x is the normal of the printed face (points at the cameras), y and z span the face;
    inner corners lie on the face, row-major from (-y, +z): from the cameras, rows left to right, top
    row first (as staged by `calibration_poses`, y points right in the image and z up).
    """

    cols: int = 7
    rows: int = 5
    square: float = 0.03
    border: float = 0.03

    def corners(self) -> np.ndarray:
        """Inner corners in the board frame, (rows * cols, 3), m."""
        ys = (np.arange(self.cols) - (self.cols - 1) / 2) * self.square
        zs = ((self.rows - 1) / 2 - np.arange(self.rows)) * self.square
        return np.array([(0.0, y, z) for z in zs for y in ys])


class StagedCheckerboard:
    """A checkerboard actor in a scene (visual only), parked until `stage(pose)` puts it up."""

    THICKNESS = 0.004

    def __init__(self, scene: sapien.Scene, board: Checkerboard = Checkerboard()):
        self.board = board
        n_y, n_z = board.cols + 1, board.rows + 1
        half = [self.THICKNESS / 2, n_y * board.square / 2 + board.border, n_z * board.square / 2 + board.border]
        builder = scene.create_actor_builder()
        builder.add_box_visual(sapien.Pose([-self.THICKNESS / 2, 0, 0]), half, _render_material((1.0, 1.0, 1.0)))
        black = _render_material((0.0, 0.0, 0.0))
        for i in range(n_y):
            for j in range(n_z):
                if (i + j) % 2 == 0:
                    y = ((n_y - 1) / 2 - i) * board.square
                    z = ((n_z - 1) / 2 - j) * board.square
                    builder.add_box_visual(sapien.Pose([0.0005, y, z]),
                                           [0.0005, board.square / 2, board.square / 2], black)
        self.entity = builder.build_kinematic("checkerboard")
        self.park()

    def stage(self, pose: np.ndarray) -> np.ndarray:
        """Put the board at world-from-board `pose` (4x4); returns its inner corners in the world (N, 3)."""
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise CameraError(f"StagedCheckerboard.stage: pose must be a finite 4x4 matrix, got {pose.shape}")
        self.entity.set_pose(sapien.Pose(pose))
        c = self.board.corners()
        # the printed face is 1 mm proud of the board's origin plane
        c = c + [0.001, 0.0, 0.0]
        return (pose @ np.c_[c, np.ones(len(c))].T)[:3].T

    def park(self) -> None:
        self.entity.set_pose(PARK)


def calibration_poses(rig: StereoRig, n: int = 8, seed: int = 0, distance: tuple[float, float] = (0.55, 0.8)):
    """`n` world-from-board poses in front of the rig, facing it, tilted up to 30 deg, deterministic in seed."""
    if n < 1:
        raise CameraError(f"calibration_poses: n must be >= 1, got {n}")
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    R_cam = look_rotation(rig.eye, rig.look_at)
    # board frame facing the cameras (right-handed): normal = -forward, y = right, z = up in the image
    base = np.stack([-R_cam[:, 2], R_cam[:, 0], -R_cam[:, 1]], axis=1)
    poses = []
    for _ in range(n):
        d = rng.uniform(*distance)
        offset = rng.uniform(-0.08, 0.08, size=2) * d
        tilt = Rotation.from_euler("yz", rng.uniform(-30, 30, size=2), degrees=True).as_matrix()
        T = np.eye(4)
        T[:3, :3] = base @ tilt
        T[:3, 3] = np.asarray(rig.eye) + d * R_cam[:, 2] + offset[0] * R_cam[:, 0] + offset[1] * R_cam[:, 1]
        poses.append(T)
    return poses


def occluder_pose(rig: StereoRig, distance: float = 0.30) -> np.ndarray:
    """World-from-screen 4x4 for the occluder: `distance` m in front of the rig, across its view axis.

    World's screen (0.8 x 0.6 m) then fills both cameras' views: at 0.3 m the default pair sees at most
    0.27 m to either side of the axis and 0.16 m above and below.
    """
    R = look_rotation(rig.eye, rig.look_at)
    T = np.eye(4)
    T[:3, :3] = np.stack([R[:, 2], -R[:, 0], -R[:, 1]], axis=1)  # x along the view axis, z up in the image
    T[:3, 3] = np.asarray(rig.eye) + distance * R[:, 2]
    return T
