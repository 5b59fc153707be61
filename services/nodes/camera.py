"""The camera service: frames of the twin's stereo pair, or of a real source, as Frame messages.

A source yields synchronised images by camera name and knows each camera's CameraInfo. Sources:
`TwinSource` (renders twin.cameras.StereoCameras in a staged twin.world, playing the scenario's
demonstration in sim time), `CaptureSource` (an OpenCV device index or a video file, one camera; its
CameraInfo is nominal until calibrated). Every image goes out as a PNG Frame with its camera name and
index on `camera/frame/<name>`; the infos on `camera/info/<name>`, again every second for late joiners.

Source "bus" relays the twin service's frames (twin/frame/<name>, rendered in its sim time) as this
camera's: how the stack of deploy/compose.yaml runs (twin -> camera -> tracking).

Environment: MF_CAMERA_SOURCE ("bus", "twin" (default), a device index such as "0", or a video path),
MF_CAMERA_FPS (frames per second of sim or wall time, default 10), MF_SCENARIO (a scenario file).
"""

from __future__ import annotations

import asyncio
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from bus.inbox import Latest, Queue, consume
from bus.messages import CameraInfo, Frame


def encode_frame(camera: str, index: int, t: float, rgb: np.ndarray) -> Frame:
    """One uint8 RGB image as a PNG Frame (lossless: chroma segmentation sees exactly what was rendered),
    encoded as the twin encodes its frames (services.nodes.twin.encode_image)."""
    from services.nodes.twin import encode_image

    return encode_image(camera, index, t, rgb, "png")


class TwinSource:
    """The twin's stereo pair over a staged scenario; each `frames()` item advances sim time 1 / fps."""

    def __init__(self, scenario=None, fps: float = 10.0, width: int = 640, height: int = 480) -> None:
        from twin.cameras import StereoCameras, StereoRig, occluder_pose
        from twin.demonstrator import Demonstrator
        from twin.scenario import default
        from twin.world import World

        self.world = World(scenario or default())
        self.rig = StereoRig(width=width, height=height)
        self.cameras = StereoCameras(self.world.scene, self.rig)
        self.demonstrator = Demonstrator(self.world, occluder_pose=occluder_pose(self.rig))
        self.fps = fps

    def infos(self) -> dict[str, CameraInfo]:
        return {n: CameraInfo(t=0.0, camera=n, width=p.width, height=p.height, K=p.K,
                              distortion=np.asarray(p.distortion, float), pose=p.pose)
                for n, p in self.cameras.parameters().items()}

    def frames(self, settle_s: float = 0.5) -> Iterator[tuple[float, dict[str, np.ndarray]]]:
        """The staged scene at rest for `settle_s`, then the demonstration, then the scene again."""
        plan = self.demonstrator.start()
        steps = max(1, round(1.0 / self.fps / self.world.dt))
        t = -settle_s
        while t <= plan.duration + settle_s:
            self.demonstrator.update(max(t, 0.0))
            self.world.step(steps)
            yield t + settle_s, self.cameras.capture()
            t += 1.0 / self.fps


class CaptureSource:
    """One OpenCV capture (device index or video file) published as camera `name`."""

    def __init__(self, spec: str, name: str = "left", fps: float = 10.0) -> None:
        self.cap = cv2.VideoCapture(int(spec) if spec.isdigit() else spec)
        if not self.cap.isOpened():
            raise ValueError(f"MF_CAMERA_SOURCE: cannot open {spec!r} as a camera or video file")
        self.name, self.fps = name, fps

    def infos(self) -> dict[str, CameraInfo]:
        w, h = int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        f = float(max(w, h))  # nominal: a 53 degree horizontal view until the pair is calibrated
        K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])
        return {self.name: CameraInfo(t=0.0, camera=self.name, width=w, height=h, K=K,
                                      distortion=np.zeros(5), pose=np.eye(4))}

    def frames(self) -> Iterator[tuple[float, dict[str, np.ndarray]]]:
        k = 0
        while True:
            ok, bgr = self.cap.read()
            if not ok:
                return
            yield k / self.fps, {self.name: cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)}
            k += 1


@dataclass(frozen=True)
class CameraConfig:
    source: str = "twin"
    fps: float = 10.0
    scenario: str | None = None

    @staticmethod
    def from_env() -> "CameraConfig":
        try:
            fps = float(os.environ.get("MF_CAMERA_FPS", "10"))
        except ValueError as exc:
            raise ValueError(f"MF_CAMERA_FPS: not a number: {os.environ['MF_CAMERA_FPS']!r}") from exc
        if not 0 < fps <= 120:
            raise ValueError(f"MF_CAMERA_FPS: {fps} is outside (0, 120]")
        return CameraConfig(os.environ.get("MF_CAMERA_SOURCE", "twin"), fps, os.environ.get("MF_SCENARIO"))


async def publish(bus, source, paced: bool = False) -> int:
    """Publish every frame of `source` (and its infos) on `bus`; returns the number of stereo frames."""
    keys = bus.keys
    infos = source.infos()
    for name, info in infos.items():
        await bus.publish(keys.camera_info(name), info)
    n = 0
    for index, (t, images) in enumerate(source.frames()):
        for name, rgb in images.items():
            await bus.publish(keys.camera_frame(name), encode_frame(name, index, t, rgb), block=True)
        if index % max(1, int(source.fps)) == 0:
            for name, info in infos.items():
                await bus.publish(keys.camera_info(name), info)
        n += 1
        await asyncio.sleep(1.0 / source.fps if paced else 0)
    return n


async def relay(bus) -> None:
    """Source "bus": the twin service's rendered frames and true infos, republished as this camera's."""
    keys = bus.keys

    async def frames() -> None:  # consume(): a message that cannot be relayed never ends the service
        # a relay holds little: an unpaced twin waits for acks 2 frames ahead, a paced one sends 20 a second
        await consume(bus.subscribe(keys.twin_frames, Frame, Queue(100, max_bytes=8 * 1024 * 1024)),
                      lambda frame: bus.publish(keys.camera_frame(frame.camera), frame, block=True))

    async def infos() -> None:
        await consume(bus.subscribe(keys.twin_infos, CameraInfo, Latest()),
                      lambda info: bus.publish(keys.camera_info(info.camera), info))

    async with asyncio.TaskGroup() as tg:
        tg.create_task(frames())
        tg.create_task(infos())


async def main() -> None:
    from bus.session import open_bus

    config = CameraConfig.from_env()
    if config.source == "bus":
        async with open_bus(service="camera") as bus:
            await relay(bus)
        return
    if config.source == "twin":
        from twin.scenario import default, load

        source = TwinSource(load(config.scenario) if config.scenario else default(), fps=config.fps)
    else:
        source = CaptureSource(config.source, fps=config.fps)
    async with open_bus(service="camera") as bus:
        await publish(bus, source, paced=True)


if __name__ == "__main__":
    from bus.process import run

    sys.exit(run(main))
