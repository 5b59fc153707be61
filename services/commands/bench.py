"""`mirrorfield bench NAME [--json]`: dispatch to services/bench/<NAME>.py.

Each benchmark module exposes `measure() -> dict` (figures measured side by side with their anchor in the
same run, ARCHITECTURE.md section 6) and optionally `add_options(parser)`.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

NAMES = ("bus", "cognition", "planner", "vision", "twin", "e2e", "soak", "sequence")


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("name", choices=NAMES, help="which benchmark")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (for smoke tests)")


def run(args: argparse.Namespace) -> int:
    try:
        module = importlib.import_module(f"services.bench.{args.name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"services.bench.{args.name}":
            raise
        print(f"mirrorfield bench {args.name}: not built yet", file=sys.stderr)
        return 2
    figures = module.measure(quick=args.quick)
    if args.json:
        print(json.dumps(figures, sort_keys=False))
    else:
        width = max(len(k) for k in figures)
        for key, value in figures.items():
            print(f"{key:<{width}}  {value}")
    return 0
