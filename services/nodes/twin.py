"""The twin service: the SAPIEN twin (twin.sim) on the bus; it owns simulation time.

Requests (queryables; one at a time, in arrival order):
    twin/stage    Stage -> Ack          build a scenario (TOML text, empty = default); bad key -> RemoteError
    twin/reset    Reset -> Ack          object at its start, robot at HOME
    twin/stop     Stop -> Ack           end the running activity; the robot holds where it is
    twin/demo     PlayDemo -> DemoDone  lead-in of still scene, the demonstration, settle; placed_at
    twin/execute  Trajectory -> Outcome execute with the PD drives until the object rests
    twin/calibrate Calibrate -> CheckerboardShown   the checkerboard in n poses, one stereo frame each
                                        (sim time still); the reply names the first and last frame index
Preemption: a stage, reset or stop preempts the activity running when it arrives, and every activity
requested before it (a newer command supersedes older ones): the sim-time loop checks between physics
chunks (at most 1/MF_TWIN_STATE_HZ of sim time, a few ms of wall time) and ends the activity there. A
preempted execution replies with an Outcome marked `preempted` (where the object is then); a preempted
demonstration, or an activity preempted before it began, fails with error kind "preempted". So a reset
is answered within one physics chunk (plus one frame's rendering), not after the whole trajectory.
Streams: twin/clock (Clock), twin/state (RobotState), twin/progress (Progress), twin/outcome (Outcome),
twin/frame/<camera> (Frame: PNG or JPEG, stereo index shared by both cameras), twin/info/<camera>
(CameraInfo, the true parameters; again every second for late joiners).

Time: while an activity runs, physics advances and frames are rendered every 1/fps s of *sim* time.
Paced (MF_TWIN_PACED=1, default) it sleeps so sim time follows wall time (RTF 1, for watching).
Unpaced it runs as fast as it can but never more than MF_TWIN_MAX_LAG stereo frames ahead of each
consumer named in MF_TWIN_ACK_FROM (they publish FrameAck on <consumer>/frame_ack); a consumer silent
for MF_TWIN_ACK_TIMEOUT wall seconds is logged and no longer waited for in that activity. Between
activities sim time stands still; clock, state and infos are repeated once a wall second. With
MF_TWIN_PIPELINE=1 a frame's pair is rendered while the physics up to the next frame time steps and
published then (`_play`: the frame pipeline; same pixels, indices and order). Each demonstration logs
where its wall time went per frame (FrameCosts: physics, render, encode, publish, ack wait).

Environment (read once, TwinConfig): MF_TWIN_FPS (10), MF_TWIN_STATE_HZ (25), MF_TWIN_SIZE (320x240),
MF_TWIN_ENCODING (rgb8|png|jpeg), MF_TWIN_PACED (1|0), MF_TWIN_ACK_FROM (comma-separated), MF_TWIN_MAX_LAG
(2), MF_TWIN_ACK_TIMEOUT (10), MF_TWIN_PIPELINE (0|1: each pair at once, or the frame pipeline),
MF_TWIN_EXEC_FPS (frames per sim second while the robot executes; default MF_TWIN_FPS: vision needs
the demonstration's frames, an execution's are for watching), MF_SCENARIO (a scenario file; default:
the embedded one).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from bus.messages import (Ack, Calibrate, CameraInfo, CheckerboardShown, Clock, DemoDone, Frame, FrameAck, ObjectRest,
                          Outcome, PlayDemo, Progress, Reset, RobotState, Stage, Stop, Trajectory)

log = logging.getLogger(__name__)


ACTIVITY_QUEUE = 4  # demonstrations / executions in the twin at once (one runs, the others wait their turn)


@dataclass
class FrameCosts:
    """Where an activity's wall time went, summed over its frames (logged at INFO when a demonstration ends):
    physics (sim.advance), render (sim.capture: both cameras, lavapipe), encode (PNG/JPEG of both),
    publish (handing both to the bus), ack_wait (an unpaced twin held at MAX_LAG frames ahead of a
    consumer: `_wait_for_consumers`). What it answers: whether the twin renders or waits."""

    frames: int = 0
    physics_s: float = 0.0
    render_s: float = 0.0
    encode_s: float = 0.0
    publish_s: float = 0.0
    ack_wait_s: float = 0.0

    def line(self, what: str, wall_s: float) -> str:
        per = 1e3 / max(self.frames, 1)
        return (f"{what}: {self.frames} frames in {wall_s:.2f} s wall; per frame ms: physics {self.physics_s * per:.1f}, "
                f"render {self.render_s * per:.1f}, encode {self.encode_s * per:.1f}, "
                f"publish {self.publish_s * per:.1f}, ack wait {self.ack_wait_s * per:.1f}")


class Preempted(RuntimeError):
    """An activity ended (or never began) because a stage, reset or stop arrived; crosses the bus as
    error kind "preempted" (bus.errors.ErrorKind.PREEMPTED)."""

    error_kind = "preempted"


ENCODINGS = ("rgb8", "png", "jpeg")  # MF_TWIN_ENCODING; see encode_image


@dataclass(frozen=True)
class TwinConfig:
    fps: float = 10.0
    execution_fps: float | None = None  # frame rate while the robot executes (None: fps)
    state_hz: float = 25.0
    width: int = 320
    height: int = 240
    encoding: str = "rgb8"  # one host: raw pixels through shared memory; PNG where frames cross hosts
    paced: bool = True
    ack_from: tuple[str, ...] = ()
    max_lag: int = 2
    ack_timeout: float = 10.0
    scenario: str | None = None
    pipeline: bool = False  # the frame pipeline (`_play`, off by default: no wall gain measured yet); False: each
    #                         pair rendered, encoded, published at once

    def __post_init__(self) -> None:
        if not 0 < self.fps <= 120:
            raise ValueError(f"MF_TWIN_FPS: {self.fps} is outside (0, 120]")
        if not 0 < self.state_hz <= 500:
            raise ValueError(f"MF_TWIN_STATE_HZ: {self.state_hz} is outside (0, 500]")
        if self.execution_fps is not None and not 0 < self.execution_fps <= 120:
            raise ValueError(f"MF_TWIN_EXEC_FPS: {self.execution_fps} is outside (0, 120]")
        if self.encoding not in ENCODINGS:
            raise ValueError(f"MF_TWIN_ENCODING: expected {', '.join(ENCODINGS)}, got {self.encoding!r}")
        if self.encoding == "rgb8" and self.width * self.height * 3 + 1024 > Frame.MAX_BYTES:
            raise ValueError(f"MF_TWIN_ENCODING: rgb8 frames of MF_TWIN_SIZE {self.width}x{self.height} exceed a "
                             f"Frame's {Frame.MAX_BYTES >> 20} MiB cap; use png")
        if self.max_lag < 0:
            raise ValueError(f"MF_TWIN_MAX_LAG: must be >= 0, got {self.max_lag}")

    @staticmethod
    def from_env(env: Mapping[str, str] = os.environ) -> "TwinConfig":
        def number(key: str, default: str, kind=float):
            try:
                return kind(env.get(key, default))
            except ValueError:
                raise ValueError(f"{key}: not a number: {env[key]!r}") from None

        size = env.get("MF_TWIN_SIZE", "320x240")
        try:
            width, height = (int(v) for v in size.lower().split("x"))
        except ValueError:
            raise ValueError(f"MF_TWIN_SIZE: expected WIDTHxHEIGHT, got {size!r}") from None
        paced, pipeline = env.get("MF_TWIN_PACED", "1"), env.get("MF_TWIN_PIPELINE", "0")
        if paced not in ("0", "1"):
            raise ValueError(f"MF_TWIN_PACED: expected 0 or 1, got {paced!r}")
        if pipeline not in ("0", "1"):
            raise ValueError(f"MF_TWIN_PIPELINE: expected 0 or 1, got {pipeline!r}")
        return TwinConfig(
            fps=number("MF_TWIN_FPS", "10"),
            execution_fps=number("MF_TWIN_EXEC_FPS", "0") or None, state_hz=number("MF_TWIN_STATE_HZ", "25"), width=width,
            height=height, encoding=env.get("MF_TWIN_ENCODING", "rgb8"), paced=paced == "1",
            ack_from=tuple(s for s in env.get("MF_TWIN_ACK_FROM", "").split(",") if s),
            max_lag=number("MF_TWIN_MAX_LAG", "2", int), ack_timeout=number("MF_TWIN_ACK_TIMEOUT", "10"),
            scenario=env.get("MF_SCENARIO") or None, pipeline=pipeline == "1")


PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE,
              cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]  # encode_image


def encode_image(camera: str, index: int, t: float, rgb: np.ndarray, encoding: str = "png") -> Frame:
    """A uint8 RGB image as a Frame: "rgb8" (the pixels as they are), "png" (lossless) or "jpeg" (lossy).

    Lossless (rgb8, png) is what chroma segmentation must see: the same pixels as rendered, so the same
    decisions. "rgb8" is the twin's default (TwinConfig.encoding, MF_TWIN_ENCODING): on one host the
    frames go through zenoh shared memory (bus/shm.py), where 921,600 bytes of a 640 x 480 image cost a
    memcpy while a PNG costs deflate on the twin and inflate in tracking. Measured per stereo pair at
    640 x 480 with the campaign's noise (sigma 3; CPU ms in one process, this function and tracking's
    decode_frame, load 1-min 5.8): PNG encode 17.8 + decode 11.5 -> rgb8 encode 0.15 + decode 0.13.
    Across hosts the 2 x 0.9 MB a pair would cross the network: set "png" there (~460 KB a noisy frame,
    ~10 KB a clean one).

    PNG at zlib level 1 with the run-length strategy (PNG_PARAMS): the same pixels as the default
    strategy, cheaper and smaller where the campaign's image noise (twin.scenario.RenderSpec.noise) leaves
    deflate's string matching little to find. Measured on a rendered 640 x 480 campaign frame (one core,
    cv2 CPU time per image, load 11): noise 0: 5.6 -> 5.4 ms, 10 -> 8 KB; sigma 3: 18.7 -> 16.2 ms, 497 ->
    420 KB; sigma 6: 23.1 -> 16.6 ms, 584 -> 519 KB; decoding no slower.
    And the "up" row filter alone instead of PNG's adaptive choice per row (issue 15): measured on a
    640 x 480 render of the demonstration (CPU ms to encode / decode one image, median of 15, load 2),
    RLE with the adaptive filter -> RLE with "up": noise 0: 4.9 / 1.7 -> 2.1 / 1.3 ms, 19.1 -> 18.8 KB;
    sigma 3: 15.0 / 5.8 -> 8.4 / 5.3 ms, 439 -> 467 KB; sigma 6: 15.0 / 5.9 -> 8.5 / 5.5 ms, 538 -> 574 KB
    (no filter at all: 1.7 ms clean but 12-15 ms noisy). Lossless either way."""
    h, w = rgb.shape[:2]
    if encoding == "rgb8":
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"camera {camera}: frame {index} is {rgb.dtype} {rgb.shape}, not uint8 H x W x 3")
        return Frame(t=t, camera=camera, index=index, encoding="rgb8", data=rgb.tobytes(), width=w, height=h)
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if encoding == "png":
        ok, data = cv2.imencode(".png", bgr, PNG_PARAMS)
    else:
        ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 92])
    if not ok:
        raise ValueError(f"camera {camera}: could not encode frame {index} as {encoding}")
    return Frame(t=t, camera=camera, index=index, encoding=encoding, data=data.tobytes(), width=w, height=h)


class TwinService:
    """A TwinSim behind the twin's keys. `serve()` declares the queryables; `run()` serves until cancelled."""

    def __init__(self, bus, sim, cfg: TwinConfig = TwinConfig(), telemetry=None):
        self.bus, self.sim, self.cfg, self.keys = bus, sim, cfg, bus.keys
        self.telemetry = telemetry  # services.telemetry.sink.Telemetry: scene, robot model and joints (recording.py)
        self.index = 0  # next stereo frame index (never reused, across activities)
        self.acked: dict[str, int] = {}
        self._ack_changed = asyncio.Event()
        self._lock = asyncio.Lock()
        self._next_frame = self._next_state = 0.0  # sim times of the next frame and state publication
        self._epoch = 0  # bumped by every preempting request when it arrives (stage, reset, stop)
        self._preempted_by = ""  # what bumped it last
        self._kick = asyncio.Event()  # set (and replaced) on preemption: wakes paced sleeps and ack waits
        self.costs = FrameCosts()  # the current activity's (reset when one begins; logged when it ends)
        self._pending = None  # (twin.sim.Capture, index, t): the pair being rendered, published at the next frame time

    # ------------------------------------------------------------ preemption
    def _preempt(self, by: str) -> None:
        """A newer command arrived: the running activity, and any queued before now, stop at the next check."""
        self._epoch += 1
        self._preempted_by = by
        self._kick.set()
        self._kick = asyncio.Event()
        self._ack_changed.set()

    def _preempted(self, epoch: int) -> bool:
        return self._epoch != epoch

    # ------------------------------------------------------------ requests
    async def stage(self, req: Stage) -> Ack:
        from twin.scenario import default, loads

        scenario = loads(req.scenario) if req.scenario.strip() else default()  # ScenarioError names the key
        self._preempt("stage")  # only a scenario that builds supersedes what runs
        async with self._lock:
            self.sim.stage(scenario)
            await self.publish_infos()
            if self.telemetry is not None:
                from services.telemetry import recording

                recording.log_scene(self.telemetry, scenario, self.sim.t)
        return Ack(t=self.sim.t, note=f"staged seed {scenario.seed}")

    async def reset(self, req: Reset) -> Ack:
        self._preempt("reset")
        async with self._lock:
            self.sim.reset()
            await self.publish_state()
        return Ack(t=self.sim.t)

    async def stop(self, req: Stop) -> Ack:
        self._preempt("stop")
        async with self._lock:  # the preempted activity has ended (its reply is on its way) once we hold it
            await self.publish_state()
        return Ack(t=self.sim.t)

    def _check_not_preempted(self, epoch: int, what: str) -> None:
        if self._preempted(epoch):
            raise Preempted(f"{what} preempted by a {self._preempted_by} before it began")

    async def demo(self, req: PlayDemo) -> DemoDone:
        epoch = self._epoch
        async with self._lock:
            self._check_not_preempted(epoch, "the demonstration")
            self.sim.check_demonstration()  # DemonstrationError (e.g. through the bar) before anything moves
            first, wall, self.costs = self.index, time.perf_counter(), FrameCosts()
            preempted = await self._play(lambda: None, req.lead_in, epoch=epoch)
            duration = 0.0
            if not preempted:
                try:
                    duration = self.sim.start_demonstration()
                    preempted = await self._play(lambda: self.sim.activity().done, epoch=epoch)
                finally:
                    self.sim.finish()  # also when cancelled: the twin is idle again for the next request
            if not preempted:
                preempted = await self._play(lambda: None, 0.3, epoch=epoch)  # the released object settles on camera
            log.info("%s", self.costs.line("demonstration", time.perf_counter() - wall))
            if preempted:
                raise Preempted(f"the demonstration was preempted by a {self._preempted_by} at t = {self.sim.t:.3f} s")
            return DemoDone(t=self.sim.t, duration=duration, placed_at=self.sim.placed_at(), frames=self.index - first,
                            objects=_rests(self.sim.world.rests(), self.sim.t))

    async def execute(self, req: Trajectory) -> Outcome:
        from twin import execution

        epoch = self._epoch
        traj = execution.Trajectory(times=req.times, q=req.q, grip=req.grip, t_close=req.t_close, t_open=req.t_open,
                                    close_s=req.close_s, open_s=req.open_s, interpolation=req.interpolation)
        execution.validate(traj, self.sim.robot)  # ExecutionError (caps included) before waiting for the twin
        async with self._lock:
            self._check_not_preempted(epoch, "the execution")
            self.sim.start_execution(traj, req.object, req.resume)  # ExecutionError names what is wrong
            preempted = False
            try:
                preempted = await self._play(lambda: self.sim.activity().done, fps=self.cfg.execution_fps, epoch=epoch)
            finally:
                self.sim.finish(self._preempted_by if preempted else None)
            o = self.sim.last_outcome
            outcome = Outcome(t=self.sim.t, placed_at=o.placed_at, object_position=np.array(o.object_position),
                              upright=o.upright, collisions=o.collisions, contacts=list(o.contacts),
                              duration=o.duration, max_tracking_error=o.max_tracking_error,
                              preempted=o.preempted, preempted_by=o.preempted_by or "",
                              objects=_rests(o.objects, self.sim.t))
            if o.preempted:
                log.info("execution preempted by a %s at t = %.3f s", o.preempted_by, self.sim.t)
            await self.bus.publish(self.keys.twin_outcome, outcome, block=True)
            return outcome

    async def calibrate(self, req: Calibrate) -> CheckerboardShown:
        async with self._lock:
            first = self.index
            for _, images in self.sim.calibration_images(req.n, req.seed):
                await self.publish_frames(images)
                await asyncio.sleep(0)
            await self.publish_infos()
            return CheckerboardShown(t=self.sim.t, first=first, last=self.index - 1)

    # ------------------------------------------------------------ the sim-time loop
    async def _play(self, done, seconds: float | None = None, fps: float | None = None,
                    epoch: int | None = None) -> bool:
        """Advance sim time (for `seconds`, or until `done()`), publishing frames (at `fps`, default the
        configured rate) and state on schedule; True when a preempting request (newer than `epoch`)
        ended it early.

        The frame pipeline: a stereo pair is submitted to the renderer at its sim time and published at
        the next frame time, after the physics between the two (or before a paced sleep, before waiting
        for a consumer that is behind, and when the phase ends): lavapipe's threads render it while this
        thread steps physics and encodes and publishes the pair before it. The pixels are those of the sim time they carry
        (StereoCameras.submit); the frames, their indices and their order are the same as rendering and
        publishing each at once, so the bound on frames ahead of the consumers is the same too."""
        self._pending = None
        try:
            preempted = await self._play_loop(done, seconds, fps, epoch)
        except BaseException:
            if self._pending is not None:  # collect it unpublished: the renderer is free for the next capture
                self._pending[0].images()
                self._pending = None
            raise
        await self._flush_frame()
        return preempted

    async def _play_loop(self, done, seconds: float | None, fps: float | None, epoch: int | None) -> bool:
        sim, cfg = self.sim, self.cfg
        t0, wall0 = sim.t, time.perf_counter()
        end = None if seconds is None else t0 + seconds
        frame_dt, state_dt = 1.0 / (fps or cfg.fps), 1.0 / cfg.state_hz
        # one schedule across calls: consecutive phases of a request neither repeat nor skip a frame
        self._next_frame = max(self._next_frame, t0) if self._next_frame <= t0 + frame_dt else t0
        self._next_state = max(self._next_state, t0) if self._next_state <= t0 + state_dt else t0
        epoch = self._epoch if epoch is None else epoch
        waited_on: set[str] = set(cfg.ack_from)
        while True:
            if self._preempted(epoch):
                return True
            if sim.t >= self._next_state - 1e-9:
                await self.publish_state(progress=True)
                self._next_state += state_dt
            if sim.t >= self._next_frame - 1e-9:
                if self._pending is not None and self._must_wait(waited_on):
                    await self._flush_frame()  # a consumer is behind: let it have the rendered pair before waiting
                waited_on = await self._wait_for_consumers(waited_on, epoch)
                if self._preempted(epoch):
                    return True
                await self._next_capture()
                self._next_frame += frame_dt
            if done() or (end is not None and sim.t >= end - 1e-9):
                return False
            target = min(self._next_frame, self._next_state)
            target = target if end is None else min(target, end)
            w = time.perf_counter()
            sim.advance(target - sim.t)
            self.costs.physics_s += time.perf_counter() - w
            delay = max(0.0, wall0 + (sim.t - t0) - time.perf_counter()) if cfg.paced else 0.0
            if delay > 0:  # paced: sleep until wall time catches up, unless a preempting request comes
                await self._flush_frame()  # a watcher sees each frame when its time comes, not a frame later
                delay = max(0.0, wall0 + (sim.t - t0) - time.perf_counter())
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self._kick.wait(), delay)
            else:
                await asyncio.sleep(0)

    async def _next_capture(self) -> None:
        """At a frame time: take the pair being rendered, submit this one, then publish the taken one
        (its encoding overlaps this one's rendering). Without the pipeline: render and publish it now."""
        if not self.cfg.pipeline:
            await self.publish_frames()
            return
        costs, w = self.costs, time.perf_counter()
        pending = self._pending
        images = None if pending is None else pending[0].images()
        self._pending = (self.sim.begin_capture(), self.index, self.sim.t)
        self.index += 1
        costs.render_s += time.perf_counter() - w
        if pending is not None:
            await self._publish_images(images, pending[1], pending[2])

    async def _flush_frame(self) -> None:
        """Publish the pair being rendered, if any (waits for its pictures)."""
        pending, self._pending = self._pending, None
        if pending is not None:
            w = time.perf_counter()
            images = pending[0].images()
            self.costs.render_s += time.perf_counter() - w
            await self._publish_images(images, pending[1], pending[2])

    async def _wait_for_consumers(self, waiting: set[str], epoch: int | None = None) -> set[str]:
        """Hold frame `index` until every consumer has acknowledged `index - max_lag - 1`; drop the silent.
        A preempting request ends the wait at once."""
        if self.cfg.paced or not waiting:
            return waiting
        wall = time.perf_counter()
        try:
            return await self._wait_for_acks(waiting, epoch)
        finally:
            self.costs.ack_wait_s += time.perf_counter() - wall

    def _must_wait(self, waiting: set[str]) -> bool:
        """Whether frame `index` would wait for a consumer's ack now (with max lag 0: the ack of the pair
        still being rendered, which must go out first)."""
        need = self.index - self.cfg.max_lag - 1
        return not self.cfg.paced and any(self.acked.get(c, -1) < need for c in waiting)

    async def _wait_for_acks(self, waiting: set[str], epoch: int | None) -> set[str]:
        need = self.index - self.cfg.max_lag - 1
        deadline = time.perf_counter() + self.cfg.ack_timeout
        while True:
            if epoch is not None and self._preempted(epoch):
                return waiting
            behind = {c for c in waiting if self.acked.get(c, -1) < need}
            if not behind:
                return waiting
            left = deadline - time.perf_counter()
            if left <= 0:
                log.warning("twin: no frame ack from %s for %.1f s; not waiting for them this activity",
                            ", ".join(sorted(behind)), self.cfg.ack_timeout)
                return waiting - behind
            self._ack_changed.clear()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._ack_changed.wait(), left)

    async def _collect_acks(self) -> None:
        async for ack in self.bus.subscribe(self.keys.frame_acks, FrameAck):
            if ack.consumer not in self.cfg.ack_from:
                continue  # only the consumers it waits for: a peer's invented names never grow `acked`
            if ack.index > self.acked.get(ack.consumer, -1):
                self.acked[ack.consumer] = ack.index
                self._ack_changed.set()

    # ------------------------------------------------------------ publishing
    async def publish_frames(self, images=None) -> None:
        """Render the pair now (or take `images`) and publish it as the next index at the current sim time."""
        w = time.perf_counter()
        images = self.sim.capture() if images is None else images
        self.costs.render_s += time.perf_counter() - w
        self.index += 1
        await self._publish_images(images, self.index - 1, self.sim.t)

    async def _publish_images(self, images: dict, index: int, t: float) -> None:
        costs, w1 = self.costs, time.perf_counter()
        for name, rgb in images.items():  # left goes out while right is encoded: tracking decodes it meanwhile
            frame = encode_image(name, index, t, rgb, self.cfg.encoding)
            w2 = time.perf_counter()
            costs.encode_s += w2 - w1
            await self.bus.publish(self.keys.twin_frame(name), frame, block=True)
            w1 = time.perf_counter()
            costs.publish_s += w1 - w2
        costs.frames += 1

    async def publish_state(self, progress: bool = False) -> None:
        sim = self.sim
        await self.bus.publish(self.keys.twin_clock, Clock(t=sim.t, step=sim.steps, dt=sim.dt))
        act = sim.activity()
        state = RobotState(t=sim.t, q=np.asarray(sim.robot.q, float), qd=np.asarray(sim.robot.qd, float),
                           object_position=sim.world.object_position(), activity=act.kind)
        await self.bus.publish(self.keys.twin_state, state)
        if self.telemetry is not None and progress:
            from services.telemetry import recording

            recording.log_robot_state(self.telemetry, state)
        if progress and act.kind != "idle":
            await self.bus.publish(self.keys.twin_progress, Progress(
                t=sim.t, activity=act.kind, progress=act.progress, phase=act.phase))

    async def publish_infos(self) -> None:
        for name, p in self.sim.cameras.parameters().items():
            await self.bus.publish(self.keys.twin_info(name), CameraInfo(
                t=self.sim.t, camera=name, width=p.width, height=p.height, K=p.K, distortion=p.distortion,
                pose=p.pose))

    # ------------------------------------------------------------ lifetime
    def serve(self) -> None:
        k = self.keys
        self.bus.serve(k.twin_stage, Stage, self.stage)
        self.bus.serve(k.twin_reset, Reset, self.reset)
        self.bus.serve(k.twin_stop, Stop, self.stop)
        # Activities queue on the twin's own lock, not in the server: a handler starts when its request
        # arrives, so it knows which preempting commands came after it (ACTIVITY_QUEUE waiting at most).
        self.bus.serve(k.twin_demo, PlayDemo, self.demo, concurrency=ACTIVITY_QUEUE)
        self.bus.serve(k.twin_execute, Trajectory, self.execute, concurrency=ACTIVITY_QUEUE)
        self.bus.serve(k.twin_calibrate, Calibrate, self.calibrate)

    async def run(self) -> None:
        """Serve requests and repeat clock, state and infos once a wall second, until cancelled."""
        self.serve()
        acks = asyncio.create_task(self._collect_acks())
        try:
            while True:
                if not self._lock.locked():
                    await self.publish_state()
                    await self.publish_infos()
                await asyncio.sleep(1.0)
        finally:
            acks.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await acks


def build_sim(cfg: TwinConfig):
    from twin.cameras import StereoRig
    from twin.scenario import default, load
    from twin.sim import TwinSim

    scenario = load(cfg.scenario) if cfg.scenario else default()
    return TwinSim(scenario, StereoRig(width=cfg.width, height=cfg.height))


async def main() -> int:
    from bus.session import open_bus

    from services.telemetry import recording
    from services.telemetry.sink import Telemetry

    cfg = TwinConfig.from_env()
    sim = build_sim(cfg)
    sim.cameras.capture()  # compile the shaders now (seconds on lavapipe), not during the first demonstration
    with Telemetry.from_env("twin") as telemetry:
        recording.log_robot_model(telemetry)
        recording.log_scene(telemetry, sim.scenario)
        async with open_bus(service="twin", alive=False) as bus:
            service = TwinService(bus, sim, cfg, telemetry)
            bus.declare_alive()
            await service.run()
    return 0


if __name__ == "__main__":
    from bus.process import run

    sys.exit(run(main))


def _rests(rests: dict, t: float) -> dict[str, ObjectRest]:
    """twin.execution.Rest per colour as the bus's ObjectRest (issue 16: where every object rests)."""
    return {c: ObjectRest(t=t, placed_at=r.placed_at, position=list(r.position), upright=r.upright)
            for c, r in rests.items()}
