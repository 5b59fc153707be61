"""`mirrorfield serve NAME`: run the service process services/nodes/NAME.py (its `async def main()`).

This is the command deploy/compose.yaml gives each mirrorfield service. SIGTERM and SIGINT cancel
`main()` so its `async with open_bus(...)` unwinds and the health token is withdrawn (bus.process.run);
the exit status is main's return value, 0 after such a stop, 2 when NAME is not a service.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import re
import sys

_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("name", help="service module under services/nodes/ (twin, camera, tracking, cognition, "
                                     "planner, trial, router)")


def load_main(name: str):
    """services.nodes.NAME.main, checked to be a coroutine function; ValueError naming what is wrong."""
    if not _NAME_RE.match(name):
        raise ValueError(f"{name!r} is not a service name")
    try:
        module = importlib.import_module(f"services.nodes.{name}")
    except ModuleNotFoundError as exc:
        if exc.name == f"services.nodes.{name}":
            raise ValueError(f"no service {name!r} (services/nodes/{name}.py does not exist)") from None
        raise
    main = getattr(module, "main", None)
    if not inspect.iscoroutinefunction(main):
        raise ValueError(f"services/nodes/{name}.py has no `async def main()`")
    return main


def run(args: argparse.Namespace) -> int:
    try:
        main = load_main(args.name)
    except ValueError as exc:
        print(f"mirrorfield serve: {exc}", file=sys.stderr)
        return 2
    from bus.process import run as run_service

    return run_service(main)
