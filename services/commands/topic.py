"""`mirrorfield topic list | echo KEY | hz KEY | pub KEY --json OBJ`: the streams of a cell (through the router).

KEY is a full key (`mf/cell0/twin/clock`) or one relative to the cell (`twin/clock`); wildcards allowed
for echo and hz (`camera/frame/*`, `**`). `echo` decodes each message as the type bus/registry.py says its
key carries (a payload that does not validate is shown as such, with the reason); `--json` prints one
JSON object per message (bus/schema.py's JSON form). `pub` builds the key's message type from `--json`
(bus.schema.from_json), validates it before anything is sent (exit 2 naming the bad field), then publishes
it `--count` times at `--rate` Hz. Connects like any service (MF_* variables); with no endpoint configured it
connects as a client to this host's router, MF_BUS_PROTO/MF_ROUTER_HOST:MF_ROUTER_PORT (default
tcp/127.0.0.1:7447), as the services do; with credentials (MF_BUS_CERTS) it logs in as "observer" (`pub`:
as the service that publishes the key, the only one an access-controlled router lets publish it).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import sys
import time
from collections import defaultdict
from typing import Any

import numpy as np

from bus import codec, registry
from bus.config import BusConfig
from bus.errors import BadMessage, BusConfigError, BusError
from bus.inbox import Queue
from bus.keys import check_expr
from bus.messages import Message, decode
from bus.schema import from_json, to_json
from bus.session import open_bus


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    listing = sub.add_parser("list", help="keys seen, with rates, and the services alive")
    listing.add_argument("--duration", type=float, default=2.0, help="seconds to listen (default 2)")
    echo = sub.add_parser("echo", help="print decoded messages on KEY")
    echo.add_argument("key")
    echo.add_argument("--count", type=int, default=0, help="stop after N messages (default: run until Ctrl-C)")
    echo.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")
    echo.add_argument("--json", action="store_true", help="one JSON object per message")
    echo.add_argument("--raw", action="store_true", help="do not decode by the key's type (msgpack as is)")
    pub = sub.add_parser("pub", help="publish one message (validated first) on KEY")
    pub.add_argument("key")
    pub.add_argument("--json", dest="data", default="{}", metavar="OBJ",
                     help="the message's fields as a JSON object (the type comes from the key; default {})")
    pub.add_argument("--type", help="message type for a key the registry does not know")
    pub.add_argument("--count", type=int, default=1, help="publish N times (default 1)")
    pub.add_argument("--rate", type=float, default=10.0, help="Hz between repeated publications (default 10)")
    hz = sub.add_parser("hz", help="print message rates on KEY each window")
    hz.add_argument("key")
    hz.add_argument("--window", type=float, default=1.0, help="seconds per report (default 1)")
    hz.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")


def run(args: argparse.Namespace) -> int:
    try:
        if args.action == "pub":
            key, msg = pub_message(args.key, BusConfig.from_env().cell, args.data, args.type)  # before connecting
            config = tool_config(BusConfig.from_env(), user=key.split("/")[2])  # keys are named by publisher
            return asyncio.run(_pub(config, key, msg, args))
        config = tool_config(BusConfig.from_env(), user="observer")
        action = {"list": _list, "echo": _echo, "hz": _hz}[args.action]
        return asyncio.run(action(config, args))
    except (BadMessage, BusConfigError) as exc:
        print(f"mirrorfield topic {args.action}: invalid: {exc}", file=sys.stderr)
        return 2
    except BusError as exc:
        print(f"mirrorfield topic {args.action}: {exc}", file=sys.stderr)
        return 1


def tool_config(config: BusConfig, user: str = "trial") -> BusConfig:
    """Without endpoints, a tool connects as a client to this host's router (bus.config's
    `client_of_router`); `user`: its identity where credentials are in use, unless MF_BUS_USER names one
    ("trial" runs the protocol, "observer" only reads)."""
    return config.client_of_router(user)


def full_key(key: str, cell: str) -> str:
    return check_expr(key if key.startswith("mf/") else f"mf/{cell}/{key.lstrip('/')}")


def message_type(key: str, override: str | None = None) -> type[Message] | None:
    """The type a concrete key carries (bus/registry.py), or the type named by `override`."""
    if override:
        from bus.messages import REGISTRY

        if override not in REGISTRY:
            raise BusConfigError(f"--type: no message type {override!r} (see `mirrorfield msg list`)")
        return REGISTRY[override]
    try:
        topic = registry.lookup(key)
    except BusConfigError:  # not of the form mf/<cell>/<service>/<topic>: no service uses it
        return None
    return None if topic is None else topic.message


def parse_json(text: str, what: str = "--json") -> dict:
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise BadMessage(f"{what}: not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise BadMessage(f"{what}: expected a JSON object, got {type(data).__name__}")
    return data


def pub_message(key: str, cell: str, text: str, type_name: str | None) -> tuple[str, Message]:
    """(full key, validated message) for `topic pub`; BadMessage / BusConfigError naming what is wrong."""
    key = full_key(key, cell)
    if "*" in key:
        raise BusConfigError(f"{key}: publish on a concrete key, not a wildcard")
    topic = registry.lookup(key)
    if topic is not None and topic.kind == registry.QUERYABLE and not type_name:
        raise BusConfigError(f"{key} is a queryable ({topic.message.__name__} -> {topic.reply.__name__}): "
                             f"use `mirrorfield call {key} --json ...`")
    cls = message_type(key, type_name)
    if cls is None:
        raise BusConfigError(f"{key}: no message type is registered for this key (bus/registry.py); "
                             "name one with --type")
    return key, from_json(cls, parse_json(text))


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


def decoded(key: str, payload: bytes, raw: bool = False) -> tuple[str, Message | None, str | None]:
    """(type name, message, problem) of one payload decoded as its key's type; problem names why not."""
    cls = None if raw else message_type(key)
    if cls is None:
        return "", None, None
    try:
        return cls.__name__, decode(cls, payload), None
    except BadMessage as exc:
        return cls.__name__, None, str(exc)


def show_message(key: str, source: str, payload: bytes, as_json: bool, raw: bool = False) -> str:
    """One echo line: `key [source] Type {fields}` (or its JSON object)."""
    name, msg, problem = decoded(key, payload, raw)
    if as_json:
        body = {"key": key, "source": source, "type": name or None}
        if msg is not None:
            body["message"] = to_json(msg)
        elif problem is not None:
            body["error"] = {"kind": "BadMessage", "message": problem}
        else:
            try:
                body["message"] = to_json(codec.unpack(payload))
            except BadMessage as exc:
                body["error"] = {"kind": "BadMessage", "message": str(exc)}
        return json.dumps(body)
    if msg is not None:
        return f"{key} [{source}] {name} {render(dict(msg.__dict__))}"
    if problem is not None:
        return f"{key} [{source}] <not a valid {name}: {problem}>"
    return f"{key} [{source}] {render_payload(payload)}"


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
    print(f"{'KEY':<{width}}  {'TYPE':<16}  {'MSGS':>6}  {'HZ':>8}  {'AVG BYTES':>10}")
    for key in sorted(counts):
        n = counts[key]
        cls = message_type(key) if key.startswith("mf/") and key.count("/") >= 3 else None
        print(f"{key:<{width}}  {cls.__name__ if cls else '-':<16}  {n:>6}  {n / args.duration:>8.1f}  "
              f"{sizes[key] // n:>10}")
    return 0


async def _echo(config: BusConfig, args: argparse.Namespace) -> int:
    key = full_key(args.key, config.cell)
    async with open_bus(config, service="topic-echo", alive=False) as bus:
        sub = bus.subscribe(key, None, Queue(10_000))

        async def show() -> None:
            # one iteration of the subscription for the whole run: a timeout around each item would
            # cancel (and so close) the async generator at the first quiet second
            shown = 0
            async for got_key, (payload, source) in sub.items():
                print(show_message(str(got_key), source, payload, args.json, args.raw), flush=True)
                shown += 1
                if 0 < args.count <= shown:
                    return

        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(show(), args.duration if args.duration > 0 else None)
    return 0


async def _pub(config: BusConfig, key: str, msg: Message, args: argparse.Namespace) -> int:
    async with open_bus(config, service="topic-pub", alive=False) as bus:
        for i in range(max(1, args.count)):
            if i:
                await asyncio.sleep(1.0 / args.rate)
            await bus.publish(key, msg, block=True)
        await asyncio.sleep(0.2)  # let zenoh flush the last put before the session closes
    print(f"published {max(1, args.count)} {type(msg).__name__} on {key}")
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
