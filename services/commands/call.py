"""`mirrorfield call KEY [--json OBJ] [--timeout S] [--out-json]`: one request to a queryable, its reply printed.

The request type and the reply type come from bus/registry.py (the key must be a queryable; `topic pub` is
for streams). The request is built from `--json` (bus.schema.from_json: arrays as lists, bytes as base64,
fields with defaults may be left out) and validated before anything is sent. On failure stderr says
`KEY: KIND (ERROR): message` and, with --out-json, stdout's last line is `{"error": {"kind", "error",
"message", "key"}}`: `kind` is the bus's ErrorKind (bad-request, internal, busy, cancelled, transport) or,
on this side, `timeout`; `error` the exception class that failed (remote, e.g. CognitionError, or local).

    0  the reply, validated as the registered reply type
    1  the handler failed (internal, busy, cancelled), nobody answered in time (timeout), or the reply does
       not validate (transport)
    2  the request is invalid (bad-request: here, or as the serving side judged it)

With credentials (MF_BUS_CERTS) it logs in as the first service the registry names as the key's user
(usually "trial"), the identity an access-controlled router lets ask that queryable; MF_BUS_USER overrides.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys

from bus import registry
from bus.config import BusConfig
from bus.errors import BadMessage, BusConfigError, BusError, BusTimeout, ErrorKind, RemoteError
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
    key = args.key
    try:
        key, req, topic = request_for(args.key, BusConfig.from_env().cell, args.data)
        config = tool_config(BusConfig.from_env(), user=topic.users[0] if topic.users else "trial")
        reply = asyncio.run(_call(config, key, req, topic, args.timeout))
    except BadRequest as exc:
        return _fail(args, key, ErrorKind.BAD_REQUEST, "BadRequest", str(exc))
    except RemoteError as exc:
        return _fail(args, key, exc.kind, exc.error, exc.message)
    except BusTimeout as exc:
        return _fail(args, key, "timeout", "BusTimeout", str(exc))
    except BadMessage as exc:
        return _fail(args, key, ErrorKind.TRANSPORT, "BadMessage", str(exc))
    except BusError as exc:
        return _fail(args, key, ErrorKind.TRANSPORT, type(exc).__name__, str(exc))
    if args.out_json:
        print(json.dumps({"key": key, "type": type(reply).__name__, "reply": to_json(reply)}))
    else:
        print(f"{type(reply).__name__} {render(dict(reply.__dict__))}")
    return 0


async def _call(config: BusConfig, key: str, req: Message, topic: registry.Topic, timeout: float) -> Message:
    async with open_bus(config, service="call", alive=False) as bus:
        return await bus.request(key, req, topic.reply, timeout=timeout)


def _fail(args: argparse.Namespace, key: str, kind: str, error: str, message: str) -> int:
    kind = str(kind)
    print(f"mirrorfield call: {key}: {kind}" + (f" ({error})" if error else "") + f": {message}", file=sys.stderr)
    if args.out_json:
        print(json.dumps({"error": {"kind": kind, "error": error, "message": message, "key": key}}))
    return 2 if kind == ErrorKind.BAD_REQUEST else 1
