"""`mirrorfield scenario show [FILE]` and `mirrorfield scenario check FILE` (ARCHITECTURE.md section 6).

`check` validates the file and refuses a [demonstration] the twin's demonstrator cannot play (the same
test the twin applies, twin.scenario.check), naming why.
"""

from __future__ import annotations

import argparse
import sys

from twin import scenario as scn


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("action", choices=("show", "check"))
    parser.add_argument("file", nargs="?", help="scenario TOML (show: the embedded default without it)")


def run(args: argparse.Namespace) -> int:
    if args.action == "check" and not args.file:
        print("mirrorfield scenario check: a FILE is required", file=sys.stderr)
        return 2
    try:
        scenario = scn.load(args.file) if args.file else scn.default()
        if args.action == "check":
            scn.check(scenario)
    except scn.ScenarioError as exc:
        print(f"scenario {args.file}: {exc}", file=sys.stderr)
        return 1
    if args.action == "show":
        sys.stdout.write(scn.dumps(scenario))
    else:
        print(f"{args.file}: ok")
    return 0
