"""`mirrorfield topic list | echo KEY | hz KEY`: inspect the bus of a cell (through the router).

KEY is a full key (`mf/cell0/twin/clock`) or one relative to the cell (`twin/clock`); wildcards allowed
(`camera/frame/*`, `**`). Connects like any service (MF_* variables); with no endpoint configured it
connects as a client to this host's router, MF_BUS_PROTO/MF_ROUTER_HOST:MF_ROUTER_PORT (default
tcp/127.0.0.1:7447), as the services do; with credentials (MF_BUS_CERTS) it logs in as "observer".
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys
import time
from collections import defaultdict
from typing import Any

import numpy as np

from bus import codec
from bus.config import BusConfig
from bus.errors import BadMessage, BusError
from bus.inbox import Queue
from bus.session import open_bus


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    listing = sub.add_parser("list", help="keys seen, with rates, and the services alive")
    listing.add_argument("--duration", type=float, default=2.0, help="seconds to listen (default 2)")
    echo = sub.add_parser("echo", help="print decoded messages on KEY")
    echo.add_argument("key")
    echo.add_argument("--count", type=int, default=0, help="stop after N messages (default: run until Ctrl-C)")
    echo.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")
    hz = sub.add_parser("hz", help="print message rates on KEY each window")
    hz.add_argument("key")
    hz.add_argument("--window", type=float, default=1.0, help="seconds per report (default 1)")
    hz.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")


def run(args: argparse.Namespace) -> int:
    try:
        config = tool_config(BusConfig.from_env(), user="observer")
        action = {"list": _list, "echo": _echo, "hz": _hz}[args.action]
        return asyncio.run(action(config, args))
    except BusError as exc:
        print(f"mirrorfield topic: {exc}", file=sys.stderr)
        return 1


def tool_config(config: BusConfig, user: str = "trial") -> BusConfig:
    """Without endpoints, a tool connects as a client to this host's router (bus.config's
    `client_of_router`); `user`: its identity where credentials are in use, unless MF_BUS_USER names one
    ("trial" runs the protocol, "observer" only reads)."""
    return config.client_of_router(user)


def full_key(key: str, cell: str) -> str:
    return key if key.startswith("mf/") else f"mf/{cell}/{key.lstrip('/')}"


# ------------------------------------------------------------------------------------------ rendering

def render(value: Any, depth: int = 0) -> str:
    """A decoded payload as one readable line: arrays by dtype/shape (small ones in full), bytes by length."""
    if isinstance(value, np.ndarray):
        if value.size <= 16:
            text = np.array2string(value, precision=4, separator=", ", max_line_width=10**6)
            return f"array({' '.join(text.split())}, {value.dtype})"
        return f"array(dtype={value.dtype}, shape={value.shape})"
    if isinstance(value, (bytes, bytearray)):
        return f"<{len(value)} bytes>"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    if isinstance(value, str):
        return repr(value) if len(value) <= 80 else repr(value[:77] + "...")
    if isinstance(value, dict):
        if depth > 4:
            return "{...}"
        return "{" + ", ".join(f"{k}: {render(v, depth + 1)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        items = [render(v, depth + 1) for v in value[:8]]
        return "[" + ", ".join(items) + (f", ... ({len(value)} items)" if len(value) > 8 else "") + "]"
    return repr(value)


def render_payload(payload: bytes) -> str:
    try:
        return render(codec.unpack(payload))
    except BadMessage as exc:
        return f"<{len(payload)} bytes, not a bus message: {exc}>"


# ------------------------------------------------------------------------------------------ actions

async def _list(config: BusConfig, args: argparse.Namespace) -> int:
    async with open_bus(config, service="topic-list", alive=False) as bus:
        counts: dict[str, int] = defaultdict(int)
        sizes: dict[str, int] = defaultdict(int)
        sub = bus.subscribe(bus.keys.everything, None, Queue(100_000))

        async def collect() -> None:
            async for key, (payload, _source) in sub.items():
                counts[key] += 1
                sizes[key] += len(payload)

        task = asyncio.create_task(collect())
        await asyncio.sleep(args.duration)
        task.cancel()
        alive = sorted(await bus.alive())
    print(f"services alive in {config.cell}: {', '.join(alive) if alive else '(none)'}")
    if not counts:
        print(f"no messages in {args.duration:g} s")
        return 0
    width = max(len(k) for k in counts)
    print(f"{'KEY':<{width}}  {'MSGS':>6}  {'HZ':>8}  {'AVG BYTES':>10}")
    for key in sorted(counts):
        n = counts[key]
        print(f"{key:<{width}}  {n:>6}  {n / args.duration:>8.1f}  {sizes[key] // n:>10}")
    return 0


async def _echo(config: BusConfig, args: argparse.Namespace) -> int:
    key = full_key(args.key, config.cell)
    async with open_bus(config, service="topic-echo", alive=False) as bus:
        sub = bus.subscribe(key, None, Queue(10_000))
        deadline = time.monotonic() + args.duration if args.duration > 0 else math.inf
        shown = 0
        items = sub.items()
        # one pending __anext__ kept across quiet seconds: cancelling it (wait_for's timeout) would close
        # the iterator, and the next call would end the echo with StopAsyncIteration
        pending: asyncio.Future | None = None
        try:
            while time.monotonic() < deadline and (args.count <= 0 or shown < args.count):
                pending = pending or asyncio.ensure_future(items.__anext__())
                done, _ = await asyncio.wait({pending}, timeout=min(1.0, max(0.01, deadline - time.monotonic())))
                if not done:
                    continue
                got_key, (payload, source) = pending.result()
                pending = None
                print(f"{got_key} [{source}] {render_payload(payload)}", flush=True)
                shown += 1
        finally:
            if pending is not None:
                pending.cancel()
    return 0


async def _hz(config: BusConfig, args: argparse.Namespace) -> int:
    key = full_key(args.key, config.cell)
    async with open_bus(config, service="topic-hz", alive=False) as bus:
        counts: dict[str, int] = defaultdict(int)
        sub = bus.subscribe(key, None, Queue(100_000))

        async def collect() -> None:
            async for got_key, _ in sub.items():
                counts[got_key] += 1

        task = asyncio.create_task(collect())
        start = time.monotonic()
        try:
            while args.duration <= 0 or time.monotonic() - start < args.duration:
                await asyncio.sleep(args.window)
                window = dict(counts)
                counts.clear()
                if not window:
                    print(f"{key}: no messages", flush=True)
                for k in sorted(window):
                    print(f"{k}: {window[k] / args.window:.1f} Hz", flush=True)
        finally:
            task.cancel()
    return 0
