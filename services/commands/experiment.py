"""`mirrorfield experiment NAME [--scenario FILE] [--seed N] [--json]` (docs/architecture.md section 6).

Runs one experiment of services/protocol/experiments.py against a running stack (`mirrorfield up -d`) as a
client of its router; exit 0 when the experiment ran, whatever the robot decided; 1 with a one-line error
otherwise. Each trial's phases, the twin's progress and an ETA go to stderr (services/commands/progress.py;
--quiet: none), the report to stdout.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import sys
from pathlib import Path

from services.protocol.experiments import EXPERIMENTS, run_experiment, scenario_from
from twin.scenario import ScenarioError


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("name", choices=list(EXPERIMENTS), help="the experiment")
    parser.add_argument("--scenario", help="scenario file (TOML); default: the embedded scenario")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for the stack (default 30)")
    parser.add_argument("--overwrite-links", action="store_true",
                        help="train: replace a links file cognition cannot read (it is kept otherwise)")
    parser.add_argument("--viapoint", action="store_true",
                        help="also run the via-point imitator on the last trial's observation (a sequence: act by act)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def format_report(r: dict) -> str:
    """One line per trial; a sequence (issue 16: `acts` in the report) adds one line per act."""
    o, d, out = r["observed"], r["decision"], r["outcome"]
    line = (f"{r['experiment']}: observed {o['grip']}/{o['transport']}/{o['goal']}, decided "
            f"{d['goal']} {d['grip']}+{d['transport']} at t={d['t_decision']}, placed at {out['placed_at']} "
            f"({out['collisions']} collisions): {'success' if out['success'] else 'failure'} "
            f"[{r['wall_s']} s]")
    for a in r.get("acts", []):
        s, dd = a["shown"], a["decision"]
        line += (f"\n  act {a['act']}: shown {s['object']} {s['grip']}+{s['transport']} to {s['goal']}"
                 f"{' (hidden after the grasp)' if s['occlusion'] != 'none' else ''}, decided {dd['object']} "
                 f"{dd['grip']}+{dd['transport']} to {dd['goal']}: {'success' if a['success'] else 'failure'}"
                 f"{': ' + a['why'] if a['why'] else ''}")
    vp = r.get("viapoint")
    for v in vp if isinstance(vp, list) else []:  # a sequence's imitator, act by act
        line += (f"\n  via-point act {v['act']}: {v['object']} copied {v['copied']['grip']} to "
                 f"{v['copied']['end']}: {'success' if v['success'] else 'failure: ' + v['why']}")
    if isinstance(vp, dict):
        line += f"\n  via-point: {'success' if vp['outcome']['success'] else 'failure: ' + vp['why']}"
    return line


def telemetry_env(env=os.environ) -> dict[str, str]:
    """Where the trial's telemetry goes: the environment's choice, else the hub and recording of the stack
    `mirrorfield up` started (its launcher state names the run directory, whose name is the run id)."""
    if env.get("MF_RERUN") or env.get("MF_RERUN_URL"):
        return dict(env)
    from deploy.launcher import state as launcher_state

    try:
        state = launcher_state.read(launcher_state.state_path("mirrorfield"))
    except Exception:  # noqa: BLE001 - an unreadable state only means no telemetry
        state = None
    if not state or not state.get("run_dir"):
        return dict(env)
    host, port = env.get("MF_RERUN_HOST") or "127.0.0.1", env.get("MF_RERUN_PORT", "9876")
    return {**env, "MF_RERUN_URL": f"rerun+http://{host}:{port}/proxy",
            "MF_RUN_ID": env.get("MF_RUN_ID") or Path(state["run_dir"]).name}


async def _run(args: argparse.Namespace) -> dict:
    from bus.config import BusConfig
    from bus.session import open_bus
    from services.commands import progress
    from services.commands.topic import tool_config
    from services.telemetry.sink import Telemetry, TelemetryConfig
    from services.protocol.trial import Trial

    scenario = scenario_from(args.scenario, args.seed, is_path=True)
    tele = Telemetry(TelemetryConfig.from_env(telemetry_env()), "trial")
    try:
        async with open_bus(tool_config(BusConfig.from_env()), service="experiment", alive=False) as bus:
            trial = Trial(bus, tele)
            await trial.ready(args.timeout)
            watcher = None if args.quiet else asyncio.create_task(progress.watch(bus, args.name))
            try:
                records = await run_experiment(trial, args.name, scenario,
                                               overwrite=getattr(args, "overwrite_links", False))
            finally:
                if watcher is not None:
                    watcher.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await watcher
            report = records[-1].report()
            if getattr(args, "viapoint", False):
                from services.protocol.sequence import imitated

                report["viapoint"] = await imitated(trial, records[-1])
            return report
    finally:
        tele.close()


def run(args: argparse.Namespace) -> int:
    from bus.errors import BusError
    from services.protocol.trial import TrialError

    try:
        report = asyncio.run(_run(args))
    except (TrialError, BusError, ScenarioError, OSError, ValueError) as exc:
        print(f"mirrorfield experiment {args.name}: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(report) if args.json else format_report(report))
    return 0
