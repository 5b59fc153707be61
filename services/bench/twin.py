"""`mirrorfield bench twin`: physics real-time factor, stereo render cost, the twin service's sustained stream.

Figures (lavapipe on the CPU, this machine, all in one run):
  physics_*            twin.physics_bench (full robot holding the object; its dt and solver stated)
  stereo_ms_WxH        one rendered stereo pair of the full twin (workspace, robot, glove), minimal shader,
                       mean over repeated captures after the first (shader compilation excluded)
  stereo_pairs_per_s_320x240  1000 / stereo_ms_320x240 (target >= 30)
  camera_fps_sustained stereo pairs per wall second that a subscriber in another process, on a real
                       zenoh session, receives, decodes (PNG) and acknowledges while the unpaced twin
                       (max lag 2 pairs) plays the demonstration at 30 frames per sim second: physics,
                       rendering, encoding, transport and the ack round trip together
  anchor_stereo_ms_320x240_default_shader  the same pair with SAPIEN's default shader (what PLATFORM.md's
                       11-13 ms per frame refers to), measured in a fresh scene in this run (not with --quick)
"""

from __future__ import annotations

import asyncio
import socket
import time



def _staged(width: int, height: int):
    """The full twin (workspace, robot, glove at the object: everything in view) with its stereo pair."""
    from twin.cameras import StereoRig
    from twin.scenario import default
    from twin.sim import TwinSim

    sim = TwinSim(default(), StereoRig(width=width, height=height))
    sim.demonstrator.start()
    sim.demonstrator.update(sim.demonstrator.plan.grasp_time)
    return sim


def _mean_ms(capture, repeats: int) -> float:
    capture()  # the first picture compiles shaders
    t0 = time.perf_counter()
    for _ in range(repeats):
        capture()
    return (time.perf_counter() - t0) / repeats * 1e3


def _stereo_ms(width: int, height: int, repeats: int) -> float:
    return _mean_ms(_staged(width, height).capture, repeats)


def _default_shader_ms(repeats: int) -> float:
    """The same scene and pair with SAPIEN's default shader, float read-back and 4x MSAA."""
    from twin import cameras

    sim = _staged(320, 240)
    try:
        anchor = cameras.StereoCameras(sim.world.scene, sim.rig, shader="default", fast_readback=False)
        return _mean_ms(anchor.capture, repeats)
    finally:
        cameras.StereoCameras(sim.world.scene, sim.rig)  # restore the twin's settings


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _consume(endpoint: str, lead_in: float) -> dict:
    """The subscriber (its own process): ask for the demonstration, decode and acknowledge every pair."""
    from bus.config import BusConfig
    from bus.messages import DemoDone, Frame, FrameAck, PlayDemo
    from bus.session import open_bus
    from services.nodes.tracking import decode_frame

    async with open_bus(BusConfig(mode="peer", connect=(endpoint,)), service="bench") as bus:
        keys, arrivals = bus.keys, []

        async def consume() -> None:
            async for frame in bus.subscribe(keys.twin_frames, Frame):
                decode_frame(frame)  # PNG, JPEG or raw rgb8 (the twin's MF_TWIN_ENCODING), as tracking decodes
                if frame.camera == "right":
                    arrivals.append(time.perf_counter())
                    await bus.publish(keys.frame_ack("bench"), FrameAck(t=frame.t, consumer="bench", index=frame.index))

        consumer = asyncio.create_task(consume())
        await asyncio.sleep(1.0)  # peer discovery
        done = await bus.request(keys.twin_demo, PlayDemo(lead_in=lead_in), DemoDone, timeout=300.0)
        await asyncio.sleep(0.2)
        consumer.cancel()
    span = arrivals[-1] - arrivals[0] if len(arrivals) > 1 else float("nan")
    return {"pairs": len(arrivals), "span": span, "sim_s": done.duration}


async def _sustained_fps(quick: bool) -> dict:
    """The twin service in this process, the subscriber in another (as deployed), over real zenoh."""
    import json
    import sys

    from bus.config import BusConfig
    from bus.session import open_bus
    from services.nodes.twin import TwinConfig, TwinService, build_sim

    cfg = TwinConfig(fps=30.0, state_hz=30.0, paced=False, ack_from=("bench",), max_lag=2)
    sim = build_sim(cfg)
    sim.capture()  # shader compilation is not part of the stream
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    async with open_bus(BusConfig(mode="peer", listen=(endpoint,)), service="twin") as twin_bus:
        server = asyncio.create_task(TwinService(twin_bus, sim, cfg).run())
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "services.bench.twin", "--consumer", endpoint, "0" if quick else "1",
            stdout=asyncio.subprocess.PIPE)
        try:
            out, _ = await asyncio.wait_for(proc.communicate(), 400.0)
        finally:
            if proc.returncode is None:
                proc.kill()
            server.cancel()
            try:
                await server
            except asyncio.CancelledError:
                pass
    if proc.returncode != 0:
        raise RuntimeError(f"bench twin: the consumer process failed (exit {proc.returncode})")
    r = json.loads(out.decode().strip().splitlines()[-1])
    return {"camera_fps_sustained": round((r["pairs"] - 1) / r["span"], 1),
            "camera_stream_pairs": r["pairs"], "camera_stream_sim_fps": cfg.fps,
            "camera_stream_sim_s": round(r["sim_s"], 2),
            "camera_stream_rtf": round(r["pairs"] / cfg.fps / r["span"], 2)}


def measure(quick: bool) -> dict:
    figures: dict = {}
    try:
        from twin.physics_bench import measure_physics_rtf
    except ImportError:
        figures["physics_rtf"] = None
    else:
        figures.update(measure_physics_rtf(quick))
    repeats = 10 if quick else 40
    figures["stereo_ms_320x240"] = round(_stereo_ms(320, 240, repeats), 2)
    figures["stereo_pairs_per_s_320x240"] = round(1e3 / figures["stereo_ms_320x240"], 1)
    figures["stereo_ms_640x480"] = round(_stereo_ms(640, 480, max(3, repeats // 3)), 2)
    figures.update(asyncio.run(_sustained_fps(quick)))
    if not quick:
        figures["anchor_stereo_ms_320x240_default_shader"] = round(_default_shader_ms(repeats), 2)
    figures["renderer"] = "lavapipe (CPU), minimal shader"
    return figures


if __name__ == "__main__":
    import json
    import sys

    if sys.argv[1:2] == ["--consumer"]:
        print(json.dumps(asyncio.run(_consume(sys.argv[2], float(sys.argv[3])))))
    else:
        print(measure(quick=True))
