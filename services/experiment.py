"""`mirrorfield experiment NAME [--scenario FILE] [--seed N] [--json]` (ARCHITECTURE.md section 6).

The experiments of the paper (section 4) as demonstrations of one scenario; each sets only the scenario's
[demonstration] table and keeps the rest (positions, sizes, heights, colours, seed):

    train          PG + AT to high, then FG + BT to low, full view; starts naive, persists the links
    copy-means     PG + AT to high, full view; naive (how a link is first learned; not persisted)
    infer-goal     FG + BT to low, occluded after the grasp; the links of the last `train`
    goal-override  FG to high with the bar removed for the human (not for the robot); the links of `train`

`infer-goal` and `goal-override` run `train` first (saying so on stderr) when cognition has no links
persisted for this cell. The command talks to a running stack (`mirrorfield up -d`) as a client of its
router; exit 0 when the experiment ran, whatever the robot decided; 1 with a one-line error otherwise.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from twin.scenario import Scenario, ScenarioError, default, load, loads


@dataclass(frozen=True)
class Experiment:
    name: str
    demonstrations: tuple[dict, ...]  # DemonstrationSpec changes, one trial each
    weights: str  # the links cognition starts from: naive | links
    persist: bool  # save the links learned (only train)
    paper: str


EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment("train", (dict(grip="PG", transport="AT", goal="high", bar=True, occlusion="none"),
                         dict(grip="FG", transport="BT", goal="low", bar=True, occlusion="none")),
               "naive", True, "the demonstrations that establish the learned links"),
    Experiment("copy-means", (dict(grip="PG", transport="AT", goal="high", bar=True, occlusion="none"),),
               "naive", False, "experiment 1: copying the means (Fig. 4)"),
    Experiment("infer-goal", (dict(grip="FG", transport="BT", goal="low", bar=True, occlusion="after-grasp"),),
               "links", False, "experiment 2: discerning motor intention (Fig. 5)"),
    Experiment("goal-override", (dict(grip="FG", transport="AT", goal="high", bar=False, occlusion="none"),),
               "links", False, "experiment 3: goal-directed imitation (Fig. 6)"),
)}
PROTOCOL = ("train", "copy-means", "infer-goal", "goal-override")


def scenario_from(text_or_path: str | None, seed: int | None, *, is_path: bool = False) -> Scenario:
    """The scenario of a file (or TOML text), else the embedded default; `seed` overrides its seed."""
    from dataclasses import replace

    if not text_or_path:
        s = default()
    else:
        s = load(text_or_path) if is_path else loads(text_or_path)
    return s if seed is None else replace(s, seed=int(seed))


async def run_experiment(trial, name: str, scenario: Scenario, *, execute: bool = True, say=None) -> list:
    """Run experiment `name` with `trial` (services.trial.Trial); the TrialRecords, the experiment's last."""
    from services.trial import NoLinks

    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; expected one of {', '.join(EXPERIMENTS)}")
    say = say or (lambda text: print(text, file=sys.stderr))
    exp = EXPERIMENTS[name]
    records = []
    for i, demo in enumerate(exp.demonstrations):
        weights = exp.weights if i == 0 else "keep"
        try:
            rec = await trial.run(name, scenario.with_demonstration(**demo), weights, exp.persist, execute)
        except NoLinks:
            say(f"{name}: no links persisted by train for this cell; running train first")
            await run_experiment(trial, "train", scenario, execute=execute, say=say)
            rec = await trial.run(name, scenario.with_demonstration(**demo), weights, exp.persist, execute)
        records.append(rec)
    return records


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("name", choices=list(EXPERIMENTS), help="the experiment")
    parser.add_argument("--scenario", help="scenario file (TOML); default: the embedded scenario")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for the stack (default 30)")


def format_report(r: dict) -> str:
    o, d, out = r["observed"], r["decision"], r["outcome"]
    return (f"{r['experiment']}: observed {o['grip']}/{o['transport']}/{o['goal']}, decided "
            f"{d['goal']} {d['grip']}+{d['transport']} at t={d['t_decision']}, placed at {out['placed_at']} "
            f"({out['collisions']} collisions): {'success' if out['success'] else 'failure'} "
            f"[{r['wall_s']} s]")


def telemetry_env(env=os.environ) -> dict[str, str]:
    """Where the trial's telemetry goes: the environment's choice, else the hub and recording of the stack
    `mirrorfield up` started (its launcher state names the run directory, whose name is the run id)."""
    if env.get("MF_RERUN") or env.get("MF_RERUN_URL"):
        return dict(env)
    from deploy import launcher_state

    try:
        state = launcher_state.read(launcher_state.state_path("mirrorfield"))
    except Exception:  # noqa: BLE001 - an unreadable state only means no telemetry
        state = None
    if not state or not state.get("run_dir"):
        return dict(env)
    port = env.get("MF_RERUN_PORT", "9876")
    return {**env, "MF_RERUN_URL": f"rerun+http://127.0.0.1:{port}/proxy",
            "MF_RUN_ID": env.get("MF_RUN_ID") or Path(state["run_dir"]).name}


async def _run(args: argparse.Namespace) -> dict:
    from bus.config import BusConfig
    from bus.session import open_bus
    from services.telemetry import Telemetry, TelemetryConfig
    from services.topic import tool_config
    from services.trial import Trial

    scenario = scenario_from(args.scenario, args.seed, is_path=True)
    tele = Telemetry(TelemetryConfig.from_env(telemetry_env()), "trial")
    try:
        async with open_bus(tool_config(BusConfig.from_env()), service="experiment", alive=False) as bus:
            trial = Trial(bus, tele)
            await trial.ready(args.timeout)
            records = await run_experiment(trial, args.name, scenario)
            return records[-1].report()
    finally:
        tele.close()


def run(args: argparse.Namespace) -> int:
    from bus.errors import BusError
    from services.trial import TrialError

    try:
        report = asyncio.run(_run(args))
    except (TrialError, BusError, ScenarioError, OSError, ValueError) as exc:
        print(f"mirrorfield experiment {args.name}: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(report) if args.json else format_report(report))
    return 0
