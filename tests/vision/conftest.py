"""Frames rendered by the twin, once per session, cached as .npz in pytest's cache (keyed by the twin's
sources and this file).

Rendering with lavapipe is slow (the first picture of a process costs seconds), so every vision test
module shares one `twin_frames` set: calibration views, the staged scene, and the demonstrations.
Truth (camera parameters, corner positions, marker boxes, what was demonstrated) is stored beside the
frames for the tests to compare with; the algorithms under test only ever get the images.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SIZE = (640, 480)
CALIB_VIEWS = 12
FPS = 8.0  # demonstration frames per second (enough samples per phase; rendering is the cost)
DEMOS = {  # id -> demonstration; the default scene's feasible acts, two bar-less ones, one occluded
    "PG-AT-high": dict(grip="PG", transport="AT", goal="high"),
    "FG-BT-low": dict(grip="FG", transport="BT", goal="low"),
    "FG-AT-high-nobar": dict(grip="FG", transport="AT", goal="high", bar=False),
    "PG-BT-low-nobar": dict(grip="PG", transport="BT", goal="low", bar=False),
    "FG-BT-low-occluded": dict(grip="FG", transport="BT", goal="low", occlusion="after-grasp"),
}


def _key() -> str:
    h = hashlib.sha1(repr((SIZE, CALIB_VIEWS, FPS, sorted(DEMOS.items()))).encode())
    for p in [Path(__file__), *sorted((ROOT / "twin").glob("*.py"))]:
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _occluder_pose(rig) -> np.ndarray:
    from twin import cameras

    if hasattr(cameras, "occluder_pose"):
        return np.asarray(cameras.occluder_pose(rig), float)
    # until the twin offers one: a screen across the bridge, two thirds of the way from the eye
    eye, at = np.asarray(rig.eye), np.array([0.58, 0.0, 0.10])
    x = (eye - at) / np.linalg.norm(eye - at)
    y = np.cross([0.0, 0.0, 1.0], x)
    y /= np.linalg.norm(y)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, np.cross(x, y)], axis=1)
    T[:3, 3] = at + 0.35 * (eye - at)
    return T


def _render(path: Path) -> None:
    from twin import layout
    from twin.cameras import StagedCheckerboard, StereoCameras, StereoRig, calibration_poses
    from twin.demonstrator import Demonstrator
    from twin.scenario import default
    from twin.world import World, marker_boxes

    scenario = default()
    world = World(scenario)
    rig = StereoRig(width=SIZE[0], height=SIZE[1])
    cams = StereoCameras(world.scene, rig)
    board = StagedCheckerboard(world.scene)
    out: dict[str, np.ndarray] = {}
    lefts, rights, corners = [], [], []
    for pose in calibration_poses(rig, CALIB_VIEWS):
        corners.append(board.stage(pose))
        im = cams.capture()
        lefts.append(im["left"])
        rights.append(im["right"])
    board.park()
    out |= {"calib_left": np.array(lefts), "calib_right": np.array(rights), "calib_corners": np.array(corners)}
    im = cams.capture()
    out |= {"scene_left": im["left"], "scene_right": im["right"], "eye": np.asarray(rig.eye)}
    for name, p in cams.parameters().items():
        out |= {f"true_K_{name}": p.K, f"true_pose_{name}": p.pose}
    out["markers_true"] = np.array([m.center for m in marker_boxes(scenario)])
    out["object_true"] = layout.object_start(scenario)
    actor = Demonstrator(world, occluder_pose=_occluder_pose(rig))
    steps = max(1, round(1.0 / FPS / world.dt))
    for demo_id, demo in DEMOS.items():
        world.scenario = scenario.with_demonstration(**demo)  # same world, another act
        world.reset()
        plan = actor.start()
        frames_l, frames_r, times, objects = [], [], [], []
        for t in np.arange(0.0, plan.duration + 0.5, 1.0 / FPS):
            actor.update(float(t))
            world.step(steps)
            im = cams.capture()
            frames_l.append(im["left"])
            frames_r.append(im["right"])
            times.append(t)
            objects.append(world.object_position())
        out |= {f"demo_{demo_id}_left": np.array(frames_l), f"demo_{demo_id}_right": np.array(frames_r),
                f"demo_{demo_id}_t": np.array(times), f"demo_{demo_id}_object": np.array(objects)}
    out |= _render_sim(scenario)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **out)
    tmp.replace(path)


SIM_DEMO = dict(grip="PG", transport="AT", goal="high")


def _render_sim(scenario) -> dict[str, np.ndarray]:
    """The twin as its service runs it (twin.sim: robot in view, the default 320 x 240 rig, 10 fps)."""
    from twin.sim import TwinSim

    sim = TwinSim(scenario.with_demonstration(**SIM_DEMO))
    im = sim.capture()
    out = {"sim_scene_left": im["left"], "sim_scene_right": im["right"]}
    duration = sim.start_demonstration()
    lefts, rights, times = [], [], []
    t = 0.0
    while t <= duration + 0.3:
        im = sim.capture()
        lefts.append(im["left"])
        rights.append(im["right"])
        times.append(t)
        sim.advance(0.1)
        t += 0.1
    sim.finish()
    return out | {"demo_sim_left": np.array(lefts), "demo_sim_right": np.array(rights), "demo_sim_t": np.array(times)}


@dataclass
class TwinFrames:
    data: dict[str, np.ndarray]

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]

    def demo(self, demo_id: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (self.data[f"demo_{demo_id}_t"], self.data[f"demo_{demo_id}_left"],
                self.data[f"demo_{demo_id}_right"])


@pytest.fixture(scope="session")
def twin_frames(request, tmp_path_factory) -> TwinFrames:
    pytest.importorskip("sapien")
    # pytest's cache keeps renders between runs; without it (-p no:cacheprovider) render once per session
    store = getattr(request.config, "cache", None)
    cache = Path(store.mkdir("vision_frames")) if store is not None else tmp_path_factory.mktemp("vision_frames")
    path = cache / f"frames_{_key()}.npz"
    if not path.exists():
        for old in cache.glob("frames_*.npz"):
            old.unlink()
        try:
            _render(path)
        except RuntimeError as exc:  # no Vulkan device: the render tests cannot run here
            if "rendering device" in str(exc) or "Vulkan" in str(exc):
                pytest.skip(f"the twin cannot render here: {exc}")
            raise
    with np.load(path) as z:
        return TwinFrames({k: z[k] for k in z.files})


@pytest.fixture(scope="session")
def rig(twin_frames):
    """The stereo pair as calibrated from the twin's checkerboard views (never its true parameters)."""
    from services.vision.calibration import Board, calibrate_stereo

    pairs = list(zip(twin_frames["calib_left"], twin_frames["calib_right"]))
    return calibrate_stereo(pairs, Board((7, 5), 0.03), 0, twin_frames["calib_corners"][0],
                            twin_frames["eye"]).rig


@pytest.fixture(scope="session")
def segmenter():
    from services.vision.pipeline import palette_segmenter

    return palette_segmenter()
