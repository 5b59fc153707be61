"""`mirrorfield demo`: the main job. Launch the whole stack, run the paper's protocol, print a table.

1. `mirrorfield up -d` of deploy/compose.yaml through the local launcher: the router, the Rerun hub and
   each service (twin, camera, tracking, cognition, planner) in its own process, on free local ports and
   a fresh run directory (its own launcher state, so a stack you already have up is left alone);
2. as a client of that router: `train` from a naive model, then `copy-means`, `infer-goal` and
   `goal-override` (services/protocol/experiments.py), each followed by the via-point imitator on the same
   observation (services/protocol/viapoint.py), the paper's comparison;
3. the table (observed, decided, outcome, success per experiment, beside the imitator's rows), where the
   recording was saved (<run dir>/run.rrd, one Rerun recording for every process) and how to view it;
4. `mirrorfield down` (unless --keep-up).
The twin runs unpaced, bounded by tracking's frame acknowledgements, so the protocol takes what the
machine needs, not real time (--paced for real time). Exit 0 when the protocol ran, whatever the robot
did; 1 with a one-line error when it could not run.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

STACK = ("router", "rerun", "twin", "camera", "tracking", "cognition", "planner")
FRAME_SIZE = "640x480"  # vision needs >= 480 px width to see the 1.6 cm markers (services/vision/scene.py)
EXEC_FPS = "0.5"  # unpaced, the robot's own act is rendered at 0.5 frames per sim second: vision ignores those
# frames (tracking watches the twin's activity), the recording draws the arm from twin/state at 25 Hz, and each
# stereo pair costs ~60 ms of a core (2 fps made 19 pairs of a 9 s act, a tenth of the protocol's wall)


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("--scenario", help="scenario file (TOML); default: the embedded scenario")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--run-dir", type=Path, help="logs and recording (default: var/runs/mirrorfield-<time>)")
    parser.add_argument("--paced", action="store_true", help="the twin in real time (for watching live)")
    parser.add_argument("--keep-up", action="store_true", help="leave the stack running afterwards")
    parser.add_argument("--no-viapoint", action="store_true", help="skip the via-point imitator's rows")
    parser.add_argument("--json", action="store_true", help="the rows as one JSON object on stdout")


def free_port(preferred: int) -> int:
    """`preferred` when nothing listens there on 127.0.0.1, else a free port the OS picks."""
    for port in (preferred, 0):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return s.getsockname()[1]
    raise OSError("no free local port")


def stack_env(run_dir: Path, paced: bool, base: dict | None = None) -> dict[str, str]:
    """The environment of the stack and of this process (a client of the stack's router)."""
    env = dict(os.environ if base is None else base)
    router, rerun = free_port(int(env.get("MF_ROUTER_PORT", 7447))), free_port(int(env.get("MF_RERUN_PORT", 9876)))
    env.update(MF_ROUTER_PORT=str(router), MF_RERUN_PORT=str(rerun), MF_RUN_ID=run_dir.name,
               MF_RUN_DIR=str(run_dir), MF_STATE_DIR=str(run_dir / "launcher"),
               MF_TWIN_PACED="1" if paced else "0", MF_TWIN_ACK_FROM="tracking",
               MF_TWIN_SIZE=env.get("MF_TWIN_SIZE", FRAME_SIZE),
               MF_COGNITION_WEIGHTS=str(run_dir / "cognition" / "links.npz"),
               MF_ZENOH_MODE="client", MF_ZENOH_CONNECT=f"tcp/127.0.0.1:{router}",
               MF_RERUN_URL=f"rerun+http://127.0.0.1:{rerun}/proxy")
    if not paced:
        env.setdefault("MF_TWIN_EXEC_FPS", EXEC_FPS)
    env.pop("MF_ZENOH_CONFIG", None)
    env.pop("MF_ZENOH_LISTEN", None)
    return env


def up(run_dir: Path, env: dict[str, str], only=STACK, timeout: float = 240.0, no_deps: bool = False) -> None:
    """Start the stack in the background (launcher `up -d`; `no_deps`: only the services in `only`, joining
    the router and viewer of a stack already up); RuntimeError with its last words if not."""
    argv = [sys.executable, "-m", "services.cli", "up", "-d", "--run-dir", str(run_dir), "--only", ",".join(only),
            "--wait-timeout", str(timeout), *(["--no-deps"] if no_deps else [])]
    proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout + 60)
    if proc.returncode != 0:
        raise RuntimeError(f"the stack did not come up: {(proc.stderr or proc.stdout).strip()[-800:]}")


def down(env: dict[str, str]) -> None:
    subprocess.run([sys.executable, "-m", "services.cli", "down"], env=env, capture_output=True, timeout=120)


async def protocol(scenario, *, viapoint: bool = True, say=None, telemetry=None) -> list[dict]:
    """Train and the three experiments on the running stack; one row per experiment (viapoint beside)."""
    from bus.session import open_bus
    from services.protocol import experiments
    from services.telemetry import blueprint
    from services.protocol import viapoint as vp
    from services.protocol.trial import Trial

    from bus.config import BusConfig
    from services.commands.topic import tool_config

    rows = []
    async with open_bus(tool_config(BusConfig.from_env()), service="demo", alive=False) as bus:
        trial = Trial(bus, telemetry)
        await trial.ready(120.0)
        if telemetry is not None:
            blueprint.send(telemetry)
        for name in experiments.PROTOCOL:
            wall = time.perf_counter()
            records = await experiments.run_experiment(trial, name, scenario, say=say)
            row = {"robot": records[-1].report(), "records": records}
            if viapoint and name != "train":
                row["viapoint"] = (await vp.imitate(trial, records[-1])).row()
            row["wall_s"] = time.perf_counter() - wall
            rows.append(row)
            if say:
                say(f"{name}: done in {row['wall_s']:.1f} s")
    return rows


def _cell(*parts) -> str:
    return "/".join("-" if p is None else str(p) for p in parts)


def table(rows: list[dict]) -> str:
    """The demo's table: the goal-directed robot and, beside it, the via-point imitator."""
    head = (f"{'experiment':<14} {'observed':<14} {'decided':<16} {'outcome':<18} {'ok':<4}| "
            f"{'via-point path':<16} {'outcome':<12} {'ok':<4} why")
    lines = [head, "-" * len(head)]
    for row in rows:
        r = row["robot"]
        o, d, out = r["observed"], r["decision"], r["outcome"]
        decided = "-" if d["goal"] is None else f"{d['goal']} {d['grip']}+{d['transport']}"
        outcome = f"{out['placed_at'] or 'nowhere'}, {out['collisions']} coll."
        line = (f"{r['experiment']:<14} {_cell(o['grip'], o['transport'], o['goal']):<14} {decided:<16} "
                f"{outcome:<18} {'yes' if out['success'] else 'NO':<4}| ")
        v = row.get("viapoint")
        if v is not None:
            c, vo = v["copied"], v["outcome"]
            path = f"{c['grip'] or '-'}, {c['via_points']} via pts"
            line += (f"{path:<16} {vo['placed_at'] or 'nowhere':<12} "
                     f"{'yes' if vo['success'] else 'no':<4} {v['why']}")
        lines.append(line.rstrip())
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from deploy.launcher.stack import new_run_dir
    from services.protocol.experiments import scenario_from
    from services.telemetry.sink import Telemetry

    try:
        scenario = scenario_from(args.scenario, args.seed, is_path=True)
    except (OSError, ValueError) as exc:
        print(f"mirrorfield demo: {exc}", file=sys.stderr)
        return 1
    run_dir = (args.run_dir.resolve() if args.run_dir else new_run_dir("mirrorfield"))
    run_dir.mkdir(parents=True, exist_ok=True)
    env = stack_env(run_dir, args.paced)

    def say(text: str) -> None:
        print(f"[demo] {text}", file=sys.stderr, flush=True)

    say(f"starting the stack (router :{env['MF_ROUTER_PORT']}, Rerun hub :{env['MF_RERUN_PORT']}); "
        f"run directory {run_dir}")
    wall = time.perf_counter()
    try:
        up(run_dir, env)
        say(f"stack up in {time.perf_counter() - wall:.1f} s; running train and the three experiments")
        os.environ.update(env)
        with Telemetry.from_env("trial") as tele:
            rows = asyncio.run(protocol(scenario, viapoint=not args.no_viapoint, say=say, telemetry=tele))
    except Exception as exc:  # noqa: BLE001 - one line for the user, the logs have the rest
        print(f"mirrorfield demo: {type(exc).__name__}: {exc} (logs in {run_dir / 'logs'})", file=sys.stderr)
        if not args.keep_up:
            down(env)
        return 1
    if not args.keep_up:
        down(env)
    total = time.perf_counter() - wall
    recording = run_dir / "run.rrd"
    if args.json:
        print(json.dumps({"rows": [{k: v for k, v in r.items() if k != "records"} for r in rows],
                          "recording": str(recording), "wall_s": round(total, 1)}))
    else:
        print(table(rows))
        print(f"\nprotocol (train + 3 experiments) in {total:.0f} s; recording: {recording}")
        print(f"view it: rerun {recording}" + ("   (stack still up: mirrorfield viewer)" if args.keep_up else ""))
    return 0
