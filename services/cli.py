"""The `mirrorfield` command line (docs/cli.md): parses arguments and dispatches.

Each command lives in its own module and exposes `add_arguments(parser, command)` and `run(args) -> int`
(exit status); this file only wires them, so adding a command never touches another's code.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# command -> (module, one-line help).
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("services.commands.demo", "launch the stack, run train and the three experiments, print a table"),
    "up": ("deploy.launcher.cli", "start deploy/compose.yaml as local processes"),
    "down": ("deploy.launcher.cli", "stop the running local stack"),
    "ps": ("deploy.launcher.cli", "show which services of the stack are alive (also: status)"),
    "status": ("deploy.launcher.cli", "show which services of the stack are alive (as ps)"),
    "stop": ("deploy.launcher.cli", "stop services of the running stack"),
    "start": ("deploy.launcher.cli", "start stopped services of the running stack"),
    "restart": ("deploy.launcher.cli", "restart services of the running stack"),
    "logs": ("services.commands.logs", "show (-f: follow) the services' logs, prefixed like compose"),
    "experiment": ("services.commands.experiment", "run one experiment (train, copy-means, infer-goal, infer-goal-pg, goal-override)"),
    "trial": ("services.commands.trial", "play a scenario's own demonstration (--links naive|trained|keep)"),
    "campaign": ("services.commands.campaign", "randomized worlds, both robots, success with Wilson intervals, resumable"),
    "bench": ("services.commands.bench", "run a benchmark (bus, cognition, planner, vision, twin, e2e)"),
    "topic": ("services.commands.topic", "the bus's streams: list | echo KEY | hz KEY | pub KEY --json OBJ"),
    "msg": ("services.commands.msg", "message types: list | show TYPE (fields, units, version, keys)"),
    "call": ("services.commands.call", "send a request to a queryable: call KEY --json OBJ"),
    "record": ("services.commands.record", "record bus messages into an MCAP file"),
    "replay": ("services.commands.replay", "republish a recorded MCAP file in sim-time order"),
    "scenario": ("services.commands.scenario", "show or check a scenario file"),
    "viewer": ("services.commands.viewer", "serve the Rerun web viewer on the live recording"),
    "figures": ("services.commands.figures", "render the field evolution of each experiment as PNG figures"),
    "certs": ("services.commands.certs", "make the development CA, certificates and credentials of a deployment"),
    "sweep": ("services.commands.sweep", "batched field sweeps: where the paper's experiments pass in parameter space"),
    "serve": ("services.commands.serve", "run one service process (used by deploy/compose.yaml)"),
}


def version() -> str:
    """The installed distribution's version (its metadata, i.e. pyproject.toml at install time)."""
    from importlib import metadata

    try:
        return metadata.version("mirrorfield")
    except metadata.PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


def _top_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mirrorfield", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mirrorfield {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Import only the chosen command's module (some import SAPIEN or zenoh, which take time)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        _top_parser().parse_args(argv)  # --version (exits 0), else usage or the unknown-command error (exits 2)
        return 2
    name = argv[0]
    module_name, help_text = COMMANDS[name]
    parser = argparse.ArgumentParser(prog=f"mirrorfield {name}", description=help_text)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is None or not module_name.startswith(exc.name):
            raise
        print(f"mirrorfield {name}: not built yet", file=sys.stderr)
        return 2
    module.add_arguments(parser, name)
    args = parser.parse_args(argv[1:])
    args.command = name
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
