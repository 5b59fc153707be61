"""`mirrorfield campaign --worlds N --seed S [--out DIR] [--json]`: randomized worlds, both robots, resumable.

Draws N worlds (services/protocol/campaign.py documents the distribution; world i depends only on S and
i), and in each: `train` from a naive model, then copy-means, infer-goal, infer-goal-pg and goal-override
for the goal-directed robot, each followed by the via-point imitator on the same observation. The worlds
are spread over every cell alive on the bus (each cell's own trial service, trial/run; one world at a time
per cell, its train right before its experiments on that cell, so a world's results do not depend on which
cell ran it); with no cell alive it starts a local stack (like `mirrorfield demo`, in DIR/stack, the twin
unpaced) and takes it down after (also on SIGTERM or Ctrl-C; a stack left by a killed campaign is taken down
when it resumes). `--local-cells N` starts N such cells on this machine instead of one: cell0 with the router
in DIR/stack, cell1..cellN-1 joining it (`up --no-deps`, each its own cell name, run directory, launcher
state and links file in DIR/stack1...), all taken down after; on 2 cores two cells run a world's rows in
about half the wall time of one (the twin, single-threaded in physics, is a cell's bottleneck).
When the goal-directed robot fails a trial, the planner's goal-posture sets on the true scene
(planner.act.prepare_act, full knowledge) say whether the robot can do that goal in that world at all
(logged once per world and goal); rows of a world it cannot do are reported as infeasible, not as failures.
(Where the robot succeeded, the world evidently allows the goal: no oracle is asked.)

Output in DIR (default var/campaigns/seed-S): trials.jsonl (one JSON line per trial as it ends, plus one
line per world; a stopped campaign resumes where it stopped: run the same command again), summary.json
(the table with 95 % Wilson intervals, failures by class, scene error per world), failures.json (each
failure's class and reason) and summary.png. A progress bar with an ETA goes to stderr. With --json the
last line of stdout is one JSON object: per experiment and robot `success`, `trials`, `wilson_low` (and
`rate`, `wilson_high`, `failures`, `infeasible`), plus `scene_error_cm_p95`.
Exit 0 when every world ran (whatever the robots did), 1 with a one-line error otherwise.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import sys
import time
from pathlib import Path

from services.protocol import campaign as cmp


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("--worlds", type=int, required=True, help="how many worlds to draw")
    parser.add_argument("--seed", type=int, required=True, help="the campaign's seed")
    parser.add_argument("--out", type=Path, help="output directory (default var/campaigns/seed-S)")
    parser.add_argument("--json", action="store_true", help="one JSON summary as the last line of stdout")
    parser.add_argument("--experiments", default=",".join(cmp.EXPERIMENTS),
                        help=f"comma-separated subset of {','.join(cmp.EXPERIMENTS)} (default: all)")
    parser.add_argument("--cells", help="comma-separated cells to use (default: every cell with a trial service)")
    parser.add_argument("--no-stack", action="store_true", help="never start a local stack; fail without cells")
    parser.add_argument("--local-cells", type=int, default=1, metavar="N",
                        help="with no cell on the bus, start N local cells (default 1)")
    parser.add_argument("--trial-timeout", type=float, default=900.0, help="seconds per experiment request")


def oracle(world, goal: str) -> dict:
    """Full knowledge: does the act that reaches `goal` (PG + AT high, FG + BT low) have goal postures on
    the true scene with the robot's bar? {"ok", "reason"}."""
    from planner import robot
    from planner.act import prepare_act
    from twin.layout import workspace_of

    grip, transport = cmp.GOAL_ACT[goal]
    p = prepare_act(robot.load_or_default(), workspace_of(world), grip, transport, goal)  # the truth, no margins
    return {"ok": bool(p.ok), "reason": "" if p.ok else f"no goal posture with full knowledge: {p.reason}"}


class Progress:
    """tqdm on stderr over the (world, experiment) units left, with their ETA."""

    def __init__(self, total: int, quiet: bool = False):
        from tqdm import tqdm

        self.bar = tqdm(total=total, file=sys.stderr, unit="exp", dynamic_ncols=True, disable=quiet or total == 0,
                        desc="campaign")

    def step(self, text: str) -> None:
        self.bar.set_postfix_str(text, refresh=False)
        self.bar.update(1)

    def say(self, text: str) -> None:
        self.bar.write(text, file=sys.stderr)

    def close(self) -> None:
        self.bar.close()


async def _world(bus, cell: str, index: int, args, log: cmp.Log, trained: dict, progress: Progress) -> None:
    """Every experiment of world `index` not yet in the log, on `cell`."""
    from bus.keys import Keys
    from bus.messages import ExperimentReport, RunExperiment
    from twin.scenario import dumps

    done = log.done()
    todo = [e for e in args.experiment_list if (index, e) not in done]
    if not todo:
        return
    world = await asyncio.to_thread(cmp.draw_world, args.seed, index)
    if not any(r.get("kind") == "world" and r["world"] == index for r in log.lines):
        log.add([{"kind": "world", "world": index, "scenario": dumps(world)}])

    async def feasible(facts: dict) -> dict:
        goal = facts["demonstration"]["goal"]
        if facts["success"]:
            return {goal: {"ok": True, "reason": ""}}
        line = next((r for r in log.lines if r.get("kind") == "oracle" and r["world"] == index
                     and r["goal"] == goal), None)
        if line is None:
            line = {"kind": "oracle", "world": index, "goal": goal, **await asyncio.to_thread(oracle, world, goal)}
            log.add([line])
        return {goal: line}

    key = Keys(cell).trial_run
    text = dumps(world)

    async def run(name: str) -> ExperimentReport:
        req = RunExperiment(experiment=name, scenario=text, viapoint=name != "train")
        return await bus.request(key, req, ExperimentReport, timeout=args.trial_timeout)

    from services.protocol.experiments import EXPERIMENTS

    needs_links = any(EXPERIMENTS[e].weights == "links" for e in todo)
    if needs_links and trained.get(cell) != index:
        rep = await run("train")
        trained[cell] = index
        if (index, "train") not in done:
            log.add([{**row, "trial": k} for k, facts in enumerate(rep.facts)
                     for row in cmp.rows(index, facts, await feasible(facts), cell)])
        progress.step(f"world {index} train on {cell}")
    for name in todo:
        rep = await run(name)
        log.add(cmp.rows(index, rep.facts[-1], await feasible(rep.facts[-1]), cell))
        ok = "/".join("ok" if r["success"] else (r["class"] or "no") for r in log.lines[-2:])
        progress.step(f"world {index} {name} on {cell}: {ok}")


async def _campaign(args, log: cmp.Log, progress: Progress) -> list[int]:
    """Run the worlds left over the cells; the worlds that could not run."""
    from bus.config import BusConfig
    from bus.errors import BusError, RemoteError
    from bus.session import open_bus
    from services.commands.topic import tool_config
    from twin.scenario import ScenarioError

    failed: list[int] = []
    async with open_bus(tool_config(BusConfig.from_env()), service="campaign", alive=False) as bus:
        cells = sorted(args.cells.split(",")) if args.cells else []
        deadline = time.monotonic() + args.wait
        while not cells and time.monotonic() < deadline:
            cells = sorted(await bus.cells("trial", 1.0))
        if not cells:
            raise RuntimeError("no cell with a trial service is alive on the bus")
        progress.say(f"campaign: {len(cells)} cell(s): {', '.join(cells)}")
        queue: asyncio.Queue[int] = asyncio.Queue()
        for i in range(args.worlds):
            queue.put_nowait(i)
        trained: dict[str, int] = {}

        async def worker(cell: str) -> None:
            while not queue.empty():
                index = queue.get_nowait()
                try:
                    await _world(bus, cell, index, args, log, trained, progress)
                except (RemoteError, BusError, ScenarioError) as exc:
                    trained.pop(cell, None)
                    failed.append(index)
                    progress.say(f"campaign: world {index} on {cell} could not run: {exc}")

        async with asyncio.TaskGroup() as tg:
            for cell in cells:
                tg.create_task(worker(cell))
    return sorted(failed)


def plot(summary: dict, lines: list[dict], path: Path) -> None:
    """summary.png: success rate with Wilson 95 % intervals per experiment and robot, failures by class,
    and the scene error per world."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    table = summary["table"]
    exps = [e for e in cmp.EXPERIMENTS if e in table]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    ax = axes[0]
    width = 0.38
    for k, robot in enumerate(cmp.ROBOTS):
        xs, ys, lo, hi = [], [], [], []
        for i, e in enumerate(exps):
            c = table[e].get(robot)
            if c is None or not c["trials"]:
                continue
            xs.append(i + (k - 0.5) * width)
            ys.append(c["rate"])
            lo.append(c["rate"] - c["wilson_low"])
            hi.append(c["wilson_high"] - c["rate"])
        ax.bar(xs, ys, width, yerr=[lo, hi], capsize=4, label=robot)
    ax.set_xticks(range(len(exps)), exps, rotation=15)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (95 % Wilson)")
    ax.set_title(f"{summary['worlds']} worlds, {summary['trials']} trial rows")
    ax.legend()
    ax = axes[1]
    labels, bottoms = [], None
    for e in exps:
        for robot in cmp.ROBOTS:
            if robot in table[e]:
                labels.append(f"{e}\n{robot}")
    bottoms = np.zeros(len(labels))
    for cls in (*cmp.CLASSES, "infeasible"):
        counts = [table[e][r]["failures"].get(cls, 0) if cls != "infeasible" else table[e][r]["infeasible"]
                  for e in exps for r in cmp.ROBOTS if r in table[e]]
        ax.bar(range(len(labels)), counts, bottom=bottoms, label=cls)
        bottoms += counts
    ax.set_xticks(range(len(labels)), labels, rotation=60, fontsize=7)
    ax.set_ylabel("trials")
    ax.set_title("failures by class")
    ax.legend(fontsize=8)
    ax = axes[2]
    per_world: dict[int, float] = {}
    for r in lines:
        if r.get("scene_error_cm") is not None:
            per_world[r["world"]] = max(per_world.get(r["world"], 0.0), r["scene_error_cm"])
    ax.bar(list(per_world), list(per_world.values()), width=0.8)
    if len(per_world) <= 30:
        ax.set_xticks(list(per_world))
    ax.axhline(cmp.SCENE_TOLERANCE_CM, color="k", linestyle="--", linewidth=1, label="perception tolerance")
    ax.set_xlabel("world")
    ax.set_ylabel("vision vs truth, max (cm)")
    ax.set_title("scene error per world")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def format_table(summary: dict) -> str:
    head = f"{'experiment':<15} {'robot':<14} {'success':>9} {'rate':>6} {'95% Wilson':>14}  failures (perception/decision/plan/physics), infeasible"
    out = [head, "-" * len(head)]
    for e, robots in summary["table"].items():
        for robot, c in robots.items():
            f = c["failures"]
            ci = "-" if c["wilson_low"] is None else f"[{c['wilson_low']:.2f}, {c['wilson_high']:.2f}]"
            rate = "-" if c["rate"] is None else f"{c['rate']:.2f}"
            out.append(f"{e:<15} {robot:<14} {c['success']:>4}/{c['trials']:<4} {rate:>6} {ci:>14}  "
                       f"{f['perception']}/{f['decision']}/{f['plan']}/{f['physics']}, {c['infeasible']}")
    s = summary["scene_error_cm"]
    if s.get("worlds"):
        out.append(f"scene error (vision vs truth, max per world): p50 {s['p50']} cm, p95 {s['p95']} cm, max {s['max']} cm")
    return "\n".join(out)


def run(args: argparse.Namespace) -> int:
    from services.commands import demo

    if args.worlds < 1:
        print("mirrorfield campaign: --worlds must be at least 1", file=sys.stderr)
        return 2
    bad = [e for e in args.experiments.split(",") if e not in cmp.EXPERIMENTS]
    if bad:
        print(f"mirrorfield campaign: --experiments: unknown {', '.join(bad)} "
              f"(expected some of {', '.join(cmp.EXPERIMENTS)})", file=sys.stderr)
        return 2
    if args.local_cells < 1:
        print(f"mirrorfield campaign: --local-cells {args.local_cells}: at least 1", file=sys.stderr)
        return 2
    args.experiment_list = [e for e in cmp.EXPERIMENTS if e in args.experiments.split(",")]
    out = (args.out or Path("var/campaigns") / f"seed-{args.seed}").resolve()
    wall = time.perf_counter()
    try:
        log = cmp.Log(out / "trials.jsonl", args.seed)
    except (OSError, ValueError) as exc:
        print(f"mirrorfield campaign: {exc}", file=sys.stderr)
        return 1
    done = log.done()
    left = sum((i, e) not in done for i in range(args.worlds) for e in args.experiment_list)
    from services.protocol.experiments import EXPERIMENTS

    trains = sum(any((i, e) not in done and EXPERIMENTS[e].weights == "links" for e in args.experiment_list)
                 for i in range(args.worlds))
    progress = Progress(left + trains)  # + one train per world whose experiments need its links
    envs: list[dict] = []
    failed: list[int] = []
    signal.signal(signal.SIGTERM, _interrupt)  # a terminated campaign still takes its local stack down
    try:
        if left:
            args.wait = 3.0  # s to find the cells on the bus
            if not args.cells and not args.no_stack:
                envs = _cells_or_stack(out, progress, args.local_cells)
                if envs:
                    args.wait = 120.0
            failed = asyncio.run(_campaign(args, log, progress))
    except Exception as exc:  # noqa: BLE001 - one line for the user; the log keeps what was done
        while isinstance(exc, ExceptionGroup) and len(exc.exceptions) == 1:
            exc = exc.exceptions[0]
        progress.close()
        print(f"mirrorfield campaign: {type(exc).__name__}: {exc} (resume: run it again; done so far in {out})",
              file=sys.stderr)
        return 1
    finally:
        progress.close()
        for env in reversed(envs):  # the joining cells first, the router's last
            demo.down(env)
    lines = [r for r in log.trial_lines() if r["world"] < args.worlds and r["experiment"] in args.experiment_list]
    lines = cmp.attribute_training(lines, log.lines)  # a failure on unlearned links: classified at its train
    summary = cmp.summarize(lines)
    summary.update(seed=args.seed, out=str(out), wall_s=round(time.perf_counter() - wall, 1),
                   scene_error_cm_p95=summary["scene_error_cm"].get("p95"), not_run=failed)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "failures.json").write_text(json.dumps(cmp.failures(lines), indent=1))
    plot(summary, lines, out / "summary.png")
    if args.json:
        print(json.dumps(summary))
    else:
        print(format_table(summary))
        fails = cmp.failures(lines)
        if fails:
            print("\nfailures:")
            for f in fails:
                print(f"  world {f['world']:>3} {f['experiment']:<14} {f['robot']:<14} {f['class']:<11} {f['reason']}")
        print(f"\n{summary['worlds']} worlds, {summary['trials']} trial rows in {out} (summary.png, failures.json)")
    if failed:
        print(f"mirrorfield campaign: worlds {failed} could not run (run it again to resume)", file=sys.stderr)
        return 1
    return 0


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _cells_or_stack(out: Path, progress: Progress, cells: int = 1) -> list[dict]:
    """[] when a trial service is alive on the bus already; else start `cells` local cells (their envs,
    the router's cell first; this process takes the first's, a client of its router)."""
    from services.commands import demo

    async def any_cell() -> bool:
        from bus.config import BusConfig
        from bus.session import open_bus
        from services.commands.topic import tool_config

        try:
            async with open_bus(tool_config(BusConfig.from_env()), service="campaign", alive=False) as bus:
                return bool(await bus.cells("trial", 2.0))
        except Exception:  # noqa: BLE001 - no router to join means no cell
            return False

    if asyncio.run(any_cell()):
        return []
    for k in reversed(range(cells)):  # cells a killed campaign left behind in this directory (no-op when none)
        demo.down(local_cell_env(out, k, demo.stack_env(out / "stack", paced=False)))
    base = demo.stack_env(out / "stack", paced=False)  # after the downs: their router's port is free again
    envs = [local_cell_env(out, k, base) for k in range(cells)]
    progress.say(f"campaign: no cell on the bus; starting {cells} local cell(s) (router "
                 f":{envs[0]['MF_ROUTER_PORT']}) in {out / 'stack'}")
    started: list[dict] = []
    try:
        for k, env in enumerate(envs):
            Path(env["MF_RUN_DIR"]).mkdir(parents=True, exist_ok=True)
            if k == 0:
                demo.up(Path(env["MF_RUN_DIR"]), env, only=(*demo.STACK, "trial"))
            else:
                demo.up(Path(env["MF_RUN_DIR"]), env, only=CELL_SERVICES, no_deps=True)
            started.append(env)
    except BaseException:
        for env in reversed(started):
            demo.down(env)
        raise
    os.environ.update(envs[0])
    return envs


CELL_SERVICES = ("twin", "camera", "tracking", "cognition", "planner", "trial")
"""What a joining local cell runs: everything of a cell but the router and the viewer, which it shares."""


def local_cell_env(out: Path, k: int, env: dict[str, str]) -> dict[str, str]:
    """Local cell k's environment: cell 0 is the stack's `env` (DIR/stack, cell0); cell k > 0 joins its
    router with its own cell name, run directory, launcher state and links file (DIR/stack<k>), so the
    cells share nothing but the bus."""
    if k == 0:
        return dict(env, MF_CELL=env.get("MF_CELL") or "cell0")
    run_dir = out / f"stack{k}"
    return dict(env, MF_CELL=f"cell{k}", MF_RUN_ID=run_dir.name, MF_RUN_DIR=str(run_dir),
                MF_STATE_DIR=str(run_dir / "launcher"), MF_COGNITION_WEIGHTS=str(run_dir / "cognition" / "links.npz"))
