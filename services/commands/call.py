"""`mirrorfield call KEY [--json OBJ] [--timeout S] [--out-json]`: one request to a queryable, its reply printed.

The request type and the reply type come from bus/registry.py (the key must be a queryable; `topic pub` is
for streams). The request is built from `--json` (bus.schema.from_json: arrays as lists, bytes as base64,
fields with defaults may be left out) and validated before anything is sent. Exit status and the typed
error on stderr (and, with --out-json, as `{"error": {"kind", "message", "key"}}` on stdout):

    0  the reply, validated as the registered reply type
    1  RemoteError (the handler failed: kind is its exception class, e.g. ScenarioError), BusTimeout (no
       queryable answered in time), BadMessage (the reply does not validate)
    2  the request is invalid (BadRequest: unknown key, not JSON, a field that does not validate)
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys

from bus import registry
from bus.config import BusConfig
from bus.errors import BadMessage, BusConfigError, BusError, BusTimeout, RemoteError
from bus.keys import Keys
from bus.messages import Message
from bus.schema import from_json, to_json
from bus.session import open_bus
from services.commands.topic import full_key, parse_json, render, tool_config


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("key", help="a queryable's key, full or relative to the cell (e.g. twin/reset)")
    parser.add_argument("--json", dest="data", default="{}", metavar="OBJ",
                        help="the request's fields as a JSON object (default {}: every field its default)")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the reply (default 10)")
    parser.add_argument("--out-json", action="store_true",
                        help="print the reply (or the error) as one JSON object on stdout")


class BadRequest(BusError):
    """The request cannot be sent as given (the key is no queryable, or a field does not validate)."""


def request_for(key: str, cell: str, text: str) -> tuple[str, Message, registry.Topic]:
    """(full key, validated request, its registry topic); BadRequest naming what is wrong."""
    try:
        key = full_key(key, cell)
        topic = registry.lookup(key) if "*" not in key else None
        if topic is None:
            queryables = ", ".join(t.expr(Keys(cell)) for t in registry.TOPICS if t.kind == registry.QUERYABLE)
            raise BadRequest(f"{key} is not a queryable of the registry (queryables: {queryables})")
        if topic.kind != registry.QUERYABLE:
            raise BadRequest(f"{key} is a stream of {topic.message.__name__}: use `mirrorfield topic echo` or "
                             "`topic pub`")
        return key, from_json(topic.message, parse_json(text)), topic
    except (BadMessage, BusConfigError) as exc:
        raise BadRequest(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    config = tool_config(BusConfig.from_env())
    key = args.key
    try:
        key, req, topic = request_for(args.key, config.cell, args.data)
        reply = asyncio.run(_call(config, key, req, topic, args.timeout))
    except BadRequest as exc:
        return _fail(args, key, "BadRequest", str(exc), 2)
    except RemoteError as exc:
        return _fail(args, key, exc.kind, exc.message, 1)
    except BusTimeout as exc:
        return _fail(args, key, "BusTimeout", str(exc), 1)
    except BusError as exc:
        return _fail(args, key, type(exc).__name__, str(exc), 1)
    if args.out_json:
        print(json.dumps({"key": key, "type": type(reply).__name__, "reply": to_json(reply)}))
    else:
        print(f"{type(reply).__name__} {render(dict(reply.__dict__))}")
    return 0


async def _call(config: BusConfig, key: str, req: Message, topic: registry.Topic, timeout: float) -> Message:
    async with open_bus(config, service="call", alive=False) as bus:
        return await bus.request(key, req, topic.reply, timeout=timeout)


def _fail(args: argparse.Namespace, key: str, kind: str, message: str, code: int) -> int:
    print(f"mirrorfield call: {key}: {kind}: {message}", file=sys.stderr)
    if args.out_json:
        print(json.dumps({"error": {"kind": kind, "message": message, "key": key}}))
    return code
