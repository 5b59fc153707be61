"""`mirrorfield msg list | msg show TYPE [--json]`: the bus's message types, like `ros2 interface list/show`.

`list`: every message type with its schema version, the keys that carry it (bus/registry.py: as message or
as reply) and its one-line doc. `show TYPE`: its fields (type, unit, default or "required"), version, doc
and keys; `--json` prints its JSON Schema instead (bus/schema.py: the schema MCAP recordings store).
"""

from __future__ import annotations

import argparse
import json
import sys

from bus import registry
from bus.keys import Keys
from bus.messages import REGISTRY, Message
from bus.schema import fields, json_schema


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    sub.add_parser("list", help="every message type, its version and the keys that carry it")
    show = sub.add_parser("show", help="the fields of one message type")
    show.add_argument("type", metavar="TYPE", help="a message type name, e.g. Frame (see `msg list`)")
    show.add_argument("--json", action="store_true", help="its JSON Schema")


def run(args: argparse.Namespace) -> int:
    if args.action == "list":
        return _list()
    cls = find_type(args.type)
    if cls is None:
        print(f"mirrorfield msg: no message type {args.type!r} (types: {', '.join(sorted(REGISTRY))})",
              file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(json_schema(cls), indent=1))
        return 0
    print(show(cls))
    return 0


def find_type(name: str) -> type[Message] | None:
    """A message type by name, case-insensitively."""
    exact = REGISTRY.get(name)
    if exact is not None:
        return exact
    return next((cls for n, cls in REGISTRY.items() if n.lower() == name.lower()), None)


def carried_on(cls: type[Message], keys: Keys) -> list[str]:
    """`key (stream)`, `key (request)`, `key (reply)` for every key the registry says carries `cls`."""
    out = []
    for topic in registry.carrying(cls):
        role = "stream" if topic.kind == registry.STREAM else ("request" if topic.message is cls else "reply")
        out.append(f"{topic.expr(keys)} ({role})")
    return out


def _first_line(cls: type) -> str:
    return (cls.__doc__ or "").strip().split("\n")[0]


def _list() -> int:
    keys = Keys()
    rows = [(name, str(cls.VERSION), ", ".join(carried_on(cls, keys)) or "-", _first_line(cls))
            for name, cls in sorted(REGISTRY.items()) if cls is not Message]
    width = max(len(r[0]) for r in rows)
    print(f"{'TYPE':<{width}}  V  KEYS  (cell {keys.cell})")
    for name, version, carried, doc in rows:
        print(f"{name:<{width}}  {version}  {carried}\n{'':<{width}}     {doc}")
    return 0


def show(cls: type[Message]) -> str:
    keys = Keys()
    lines = [f"{cls.__name__} (version {cls.VERSION})", "", *["    " + line.strip() for line in
                                                             (cls.__doc__ or "").strip().splitlines()], ""]
    rows = [(f.name, f.type, f.unit or "-", "required" if f.required else f"= {json.dumps(f.default)}")
            for f in fields(cls)]
    widths = [max(len(r[i]) for r in rows + [("FIELD", "TYPE", "UNIT", "")]) for i in range(3)]
    lines.append(f"{'FIELD':<{widths[0]}}  {'TYPE':<{widths[1]}}  {'UNIT':<{widths[2]}}  DEFAULT")
    lines += [f"{a:<{widths[0]}}  {b:<{widths[1]}}  {c:<{widths[2]}}  {d}" for a, b, c, d in rows]
    lines += ["", "carried on: " + (", ".join(carried_on(cls, keys)) or "no key of the registry")]
    return "\n".join(lines)
