"""Regenerate tests/e2e/data/demo_pg_at_high.mcap, the recorded demonstration the replay test runs on.

    .venv/bin/python -m tests.e2e.make_replay_fixture [--out FILE] [--size 640x480] [--encoding jpeg]

What it does: brings up router, rerun, twin, camera, tracking and cognition of deploy/compose.yaml (the
twin unpaced, bounded by tracking's frame acks, its frames JPEG as MF_TWIN_ENCODING=jpeg publishes them:
about a tenth of PNG's size); records (services/commands/record.py) the camera's frames and infos, the
twin's state, clock and progress, tracking's outputs (scene, evidence, frame acks) and cognition's
decisions; then as the trial protocol does: stage the embedded default scenario (its demonstration: PG +
AT to the high target, bar on, no occlusion), reset, TrialStart with naive links to tracking and
cognition, play the demonstration; waits until tracking has acknowledged the last frame and cognition's
decision is quiet; stops the recorder and the stack. Wall time: about a minute on the 2-core machine.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import sys
import time
from pathlib import Path

from bus.config import BusConfig
from bus.inbox import Queue
from bus.messages import Ack, Decision, DemoDone, FrameAck, PlayDemo, Reset, Stage, TrialStart, TrialStarted
from bus.session import open_bus
from services.commands import demo
from services.commands.record import record

HERE = Path(__file__).resolve().parent
FIXTURE = HERE / "data" / "demo_pg_at_high.mcap"
KEYS = ["camera/**", "twin/state", "twin/clock", "twin/progress", "tracking/**", "cognition/decision"]
STACK = ("router", "rerun", "twin", "camera", "tracking", "cognition")


async def demonstrate(out: Path) -> None:
    config = BusConfig.from_env()
    exprs = [f"mf/{config.cell}/{k}" for k in KEYS]
    ready, stop = asyncio.Event(), asyncio.Event()
    recorder = asyncio.create_task(record(config, exprs, out, ready=ready, stop=stop))
    await asyncio.wait_for(ready.wait(), 30)
    async with open_bus(config, service="fixture", alive=False) as bus:
        k = bus.keys
        acks = bus.subscribe(k.frame_ack("tracking"), FrameAck, Queue(100_000))
        decisions = bus.subscribe(k.cognition_decision, Decision, Queue(10_000))
        await bus.request(k.twin_stage, Stage(), Ack, timeout=120)
        await bus.request(k.twin_reset, Reset(), Ack, timeout=60)
        start = TrialStart(trial=1, experiment="fixture", weights="naive")
        await bus.request(k.tracking_trial, start, Ack, timeout=10)
        await bus.request(k.cognition_trial, start, TrialStarted, timeout=10)
        done = await bus.request(k.twin_demo, PlayDemo(), DemoDone, timeout=300)
        first = (await acks.recv(timeout=60)).index  # the demonstration's first stereo frame
        newest = first
        while newest < first + done.frames - 1:  # tracking has taken in every frame of the demonstration
            newest = max(newest, (await acks.recv(timeout=60)).index)
        while True:  # cognition's decision no longer changes (it integrates each evidence in ~1 ms)
            try:
                d = await decisions.recv(timeout=2.0)
                print(f"decision: {d.goal} {d.grip}+{d.transport} complete={d.complete} t={d.t:.2f}", file=sys.stderr)
            except asyncio.TimeoutError:
                break
    stop.set()
    count, size = await recorder
    print(f"{count} messages, {size / 1e6:.2f} MB of payload", file=sys.stderr)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=FIXTURE)
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--encoding", default="jpeg", choices=("png", "jpeg", "rgb8"))
    args = parser.parse_args()
    run_dir = Path(os.environ.get("TMPDIR", "/tmp")) / f"mf-fixture-{time.strftime('%Y%m%d-%H%M%S')}"
    run_dir.mkdir(parents=True)
    env = demo.stack_env(run_dir, paced=False)
    # the replay test's tracking has no twin to calibrate from and triangulates with the recorded cameras'
    # parameters (MF_TRACKING_TRUE_CAMERAS): record with the same rig, or every position differs by ~1 mm
    env["MF_TRACKING_TRUE_CAMERAS"] = "1"
    env.update(MF_TWIN_SIZE=args.size, MF_TWIN_ENCODING=args.encoding, MF_CELL="fixture")
    saved = dict(os.environ)
    os.environ.update(env)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    try:
        demo.up(run_dir, env, only=STACK)
        asyncio.run(demonstrate(args.out))
    finally:
        with contextlib.suppress(Exception):
            demo.down(env)
        os.environ.clear()
        os.environ.update(saved)
    print(f"wrote {args.out} (logs in {run_dir})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
