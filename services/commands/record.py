"""`mirrorfield record [-o FILE] [--duration S] [KEYS...]`: bus messages into an MCAP file (bus/bag.py).

KEYS are key expressions, full or relative to the cell (`camera/**`, `twin/state`); none: everything of
the cell (`mf/<cell>/**`). Every message is written with its key, message type, JSON Schema and sim time,
undecoded (as it crossed the bus), so a replay republishes exactly what was seen. Runs until Ctrl-C,
SIGTERM, or --duration seconds (wall); the file is complete (summary, footer) when it ends. Default FILE:
var/recordings/<cell>-<UTC time>.mcap. Prints "recording KEYS to FILE" on stderr once its subscriptions
are declared (a script may start publishing then), and what it wrote at the end.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
import time
from pathlib import Path

import zenoh

from bus.bag import BagWriter
from bus.config import BusConfig
from bus.errors import BusError
from bus.inbox import Queue
from bus.session import open_bus
from services.commands.topic import full_key, tool_config

DEFAULT_DIR = Path(__file__).resolve().parents[2] / "var" / "recordings"
QUIET_S = 0.2  # after a stop, the recorder writes on until no message has come for this long


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("keys", nargs="*", metavar="KEYS", help="key expressions (default: all of the cell)")
    parser.add_argument("-o", "--output", type=Path, help="MCAP file (default: var/recordings/<cell>-<time>.mcap)")
    parser.add_argument("--duration", type=float, default=0.0, help="stop after S wall seconds (default: Ctrl-C)")


def run(args: argparse.Namespace) -> int:
    try:
        config = tool_config(BusConfig.from_env(), user="observer")  # a recorder only reads
        exprs = distinct([full_key(k, config.cell) for k in args.keys] or [f"mf/{config.cell}/**"])
        output = args.output or DEFAULT_DIR / f"{config.cell}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}.mcap"
        output.parent.mkdir(parents=True, exist_ok=True)
        count, size = asyncio.run(record(config, exprs, output, args.duration))
    except BusError as exc:
        print(f"mirrorfield record: {exc}", file=sys.stderr)
        return 1
    print(f"recorded {count} messages ({size / 1e6:.1f} MB of payload) to {output}", file=sys.stderr)
    return 0


def distinct(exprs: list[str]) -> list[str]:
    """The expressions less those another one includes (`camera/**` and `camera/frame/*`: one subscription,
    else each message on both would be recorded twice)."""
    keyed = [(e, zenoh.KeyExpr(e)) for e in dict.fromkeys(exprs)]
    return [e for i, (e, k) in enumerate(keyed)
            if not any(j != i and other.includes(k) and (not k.includes(other) or j < i)
                       for j, (_, other) in enumerate(keyed))]


async def record(config: BusConfig, exprs: list[str], output: Path, duration: float = 0.0,
                 ready: asyncio.Event | None = None, stop: asyncio.Event | None = None) -> tuple[int, int]:
    """Record `exprs` into `output` until `stop` is set, SIGINT/SIGTERM, or `duration` s; (messages, bytes).
    `ready` is set once the subscriptions are declared."""
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):  # not the main thread
            loop.add_signal_handler(signum, stop.set)
    async with open_bus(config, service="record", alive=False) as bus:
        # every message, queued: a recorder that skipped messages would make a replay lie
        subs = [bus.subscribe(expr, None, Queue(1_000_000, max_bytes=1 << 30)) for expr in exprs]
        with BagWriter(output, {"cell": config.cell, "keys": " ".join(exprs),
                                "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}) as bag:

            async def pump(sub) -> None:
                async for key, (payload, _source) in sub.items():
                    bag.write(str(key), payload)

            tasks = [asyncio.create_task(pump(s)) for s in subs]
            print(f"recording {' '.join(exprs)} to {output}", file=sys.stderr, flush=True)
            if ready is not None:
                ready.set()
            try:
                if duration > 0:
                    with contextlib.suppress(asyncio.TimeoutError):
                        await asyncio.wait_for(stop.wait(), duration)
                else:
                    await stop.wait()
                # what is already on its way: write on until nothing has come for a moment
                written = -1
                while written != bag.count:
                    written = bag.count
                    await asyncio.sleep(QUIET_S)
            finally:
                for task in tasks:
                    task.cancel()
                for task in tasks:
                    with contextlib.suppress(asyncio.CancelledError):
                        await task
                for signum in (signal.SIGINT, signal.SIGTERM):
                    with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                        loop.remove_signal_handler(signum)
            return bag.count, bag.bytes
