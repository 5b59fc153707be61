"""`mirrorfield bench vision`: segmentation + tracking per frame against a bare OpenCV anchor, and the
tracking service's stereo throughput over the (in-memory) bus.

Frames: rendered by the twin once (the staged default scene with the demonstrator's glove over the
object) at 640 x 480, and that frame downscaled (INTER_AREA) to 320 x 240. Per frame: `Segmenter.blobs` for the six palette colours plus the
three trackers. Anchor, same frame, same run: one `cv2.cvtColor` to YUV, one `cv2.inRange`, one
`cv2.moments` (a single-colour centroid, the least any chroma tracker does). `stream_fps`: stereo pairs
per second through services.nodes.tracking's FrameTracker fed PNG Frames over bus.fake (decode included).
`vision_cost_ratio_1000_vs_10`: the tracker's whole per-frame work (segment both views, track, triangulate,
classify the demonstration so far) at frame 1,000 of one stream over its cost at frame 10 (medians of 21
frames around each); the anchor `batch_cost_ratio_1000_vs_10` re-classifies every frame so far each time,
as the pipeline did before (issue 15: the target is <= 1.2 for the stream).
"""

from __future__ import annotations

import asyncio
import time

import cv2
import numpy as np


def _frames(width: int, height: int) -> tuple[np.ndarray, np.ndarray, dict]:
    from twin.cameras import StereoCameras, StereoRig
    from twin.demonstrator import Demonstrator
    from twin.scenario import default
    from twin.world import World

    world = World(default())
    rig = StereoRig(width=width, height=height)
    cams = StereoCameras(world.scene, rig)
    demo = Demonstrator(world)
    p = demo.start()
    demo.update(p.grasp_time - 0.2)  # the hand near the object: every colour in view
    im = cams.capture()
    return im["left"], im["right"], cams.parameters()


def _best_ms(fn, reps: int) -> float:
    fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def _per_frame(image: np.ndarray, reps: int) -> float:
    from services.vision.pipeline import palette_segmenter
    from services.vision.tracker import BlobTracker

    seg = palette_segmenter()
    trackers = [BlobTracker(n) for n in ("palm", "back", "red")]

    def step():
        blobs = seg.blobs(image)
        for tr in trackers:
            tr.update(blobs[tr.name])

    return _best_ms(step, reps)


def _baseline(image: np.ndarray, reps: int) -> float:
    def step():
        yuv = cv2.cvtColor(image, cv2.COLOR_RGB2YUV)
        mask = cv2.inRange(yuv, (20, 0, 150), (255, 120, 255))
        cv2.moments(mask, binaryImage=True)

    return _best_ms(step, reps)


def _stream_fps(left: np.ndarray, right: np.ndarray, params: dict, pairs: int) -> float:
    from bus.fake import FakeNetwork, open_fake_bus
    from bus.messages import Evidence
    from services.nodes import camera, tracking
    from services.vision.stereo import PinholeCamera, StereoRig

    cams = [PinholeCamera(n, p.K, p.distortion, p.pose, p.width, p.height) for n, p in params.items()]
    frames = [(camera.encode_frame("left", i, i / 10, left), camera.encode_frame("right", i, i / 10, right))
              for i in range(pairs)]

    async def go() -> float:
        net = FakeNetwork()
        async with open_fake_bus(net, service="camera") as cam, open_fake_bus(net, service="tracking") as trk:
            out = cam.subscribe(cam.keys.tracking_evidence, Evidence)
            task = asyncio.create_task(tracking.serve(trk, tracking.FrameTracker(StereoRig(*cams))))
            await asyncio.sleep(0)
            t0 = time.perf_counter()
            for a, b in frames:
                await cam.publish(cam.keys.camera_frame("left"), a)
                await cam.publish(cam.keys.camera_frame("right"), b)
            for _ in range(pairs):
                await asyncio.wait_for(out.__anext__(), 30)
            dt = time.perf_counter() - t0
            task.cancel()
            return pairs / dt

    return asyncio.run(go())


def _cost_ratios(left: np.ndarray, right: np.ndarray, params: dict, n: int = 1011) -> tuple[float, float]:
    """(stream, batch): per-frame cost around frame n-11 over the cost around frame 10."""
    from services.vision.classify import classify
    from services.vision.pipeline import DemonstrationTracker, palette_segmenter, scene_from_frame
    from services.vision.scene import Apparatus
    from services.vision.stereo import PinholeCamera, StereoRig
    from twin.scenario import default

    rig = StereoRig(*[PinholeCamera(k, p.K, p.distortion, p.pose, p.width, p.height) for k, p in params.items()])
    seg, apparatus = palette_segmenter(), Apparatus.of(default())
    scene = scene_from_frame(rig, seg, left, right, apparatus)
    # Two passes over the same frames: interleaving the anchor, whose kept list grows, made the stream's
    # late frames pay for the anchor's garbage and cache traffic (1.42 interleaved vs 1.05 alone, CPU).
    tracker = DemonstrationTracker(rig, seg, scene, apparatus)
    stream = []
    for i in range(n):
        t0 = time.perf_counter()
        tracker.add(i / 30, left, right)
        tracker.classify()
        stream.append(time.perf_counter() - t0)
    tracker = DemonstrationTracker(rig, seg, scene, apparatus)
    kept, batch = [], []
    for i in range(n):
        t0 = time.perf_counter()
        kept.append(tracker.add(i / 30, left, right))
        tracker.classify()
        classify(kept, scene, apparatus.object_size[2])
        batch.append(time.perf_counter() - t0)
    early, late = slice(0, 21), slice(n - 21, n)
    return (float(np.median(stream[late]) / np.median(stream[early])),
            float(np.median(batch[late]) / np.median(batch[early])))


def measure(quick: bool = False) -> dict:
    reps = 30 if quick else 200
    big_l, big_r, params = _frames(640, 480)
    small = cv2.resize(big_l, (320, 240), interpolation=cv2.INTER_AREA)
    ms_big = _per_frame(big_l, reps)
    base = _baseline(big_l, reps)
    stream_ratio, batch_ratio = _cost_ratios(big_l, big_r, params, 211 if quick else 1011)
    return {
        "ms_per_frame_640x480": round(ms_big, 3),
        "ms_per_frame_320x240": round(_per_frame(small, reps), 3),
        "baseline_ms_640x480": round(base, 3),
        "ratio_vs_baseline": round(ms_big / base, 2),
        "stream_fps": round(_stream_fps(big_l, big_r, params, 20 if quick else 60), 1),
        "vision_cost_ratio_1000_vs_10": round(stream_ratio, 3),
        "batch_cost_ratio_1000_vs_10": round(batch_ratio, 3),
        "frame": "640x480 twin render (glove, object, markers in view); median of %d" % reps,
    }
