"""`mirrorfield trial --scenario FILE [--links naive|trained|keep] [--json]`: play a scenario's own demonstration.

The scenario's [demonstration] plays as written (services/protocol/experiments.run_demonstration) on a
running stack (`mirrorfield up -d`), as a client of its router: the robot watches, decides, plans and acts,
and the ARCHITECTURE.md section 6 report comes back (`experiment` is "trial"). `--links` says what cognition
starts from: naive, the links of the last `train` for this cell (`trained`, the default; train runs first
when there are none), or what it holds (`keep`). `--viapoint` adds the via-point imitator's copy of the same
observation (for a sequence, act by act: services/protocol/sequence.imitate). A scenario whose demonstration the demonstrator cannot play is refused before anything moves.
Exit 0 when the trial ran, whatever the robot did; 1 with a one-line error when it could not run.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys

from services.commands.experiment import format_report, telemetry_env
from services.protocol.experiments import LINKS, run_demonstration, scenario_from
from twin.scenario import ScenarioError


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("--scenario", required=True, help="scenario file (TOML) whose [demonstration] plays")
    parser.add_argument("--links", choices=list(LINKS), default="trained",
                        help="what cognition starts from (default: trained, the links of the last train)")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--viapoint", action="store_true", help="also run the via-point imitator on the observation")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for the stack (default 30)")


async def _run(args: argparse.Namespace, scenario) -> dict:
    from bus.config import BusConfig
    from bus.session import open_bus
    from services.commands.topic import tool_config
    from services.protocol import sequence
    from services.protocol.trial import Trial
    from services.telemetry.sink import Telemetry, TelemetryConfig

    tele = Telemetry(TelemetryConfig.from_env(telemetry_env()), "trial")
    try:
        async with open_bus(tool_config(BusConfig.from_env()), service="trial-cli", alive=False) as bus:
            trial = Trial(bus, tele)
            await trial.ready(args.timeout)
            rec = await run_demonstration(trial, scenario, args.links)
            report = rec.report()
            if args.viapoint:  # a sequence's act by act (issue 16)
                report["viapoint"] = await sequence.imitated(trial, rec)
            return report
    finally:
        tele.close()


def run(args: argparse.Namespace) -> int:
    from bus.errors import BusError
    from services.protocol.trial import TrialError
    from twin.scenario import check

    try:
        scenario = check(scenario_from(args.scenario, args.seed, is_path=True))
        report = asyncio.run(_run(args, scenario))
    except ScenarioError as exc:
        print(f"mirrorfield trial: scenario {args.scenario}: {exc}", file=sys.stderr)
        return 1
    except (TrialError, BusError, OSError, ValueError) as exc:
        print(f"mirrorfield trial: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(report))
    else:
        print(format_report(report))
        if isinstance(report.get("viapoint"), list):  # a sequence: one line per act
            for v in report["viapoint"]:
                print(f"via-point imitator, act {v['act']}: {'success' if v['success'] else 'failure'}"
                      f"{': ' + v['why'] if v['why'] else ''}")
        elif "viapoint" in report:
            v = report["viapoint"]
            print(f"via-point imitator: {'success' if v['outcome']['success'] else 'failure'}"
                  f"{': ' + v['why'] if v['why'] else ''}")
    return 0
