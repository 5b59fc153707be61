"""`mirrorfield bench soak` / `python -m services.bench.soak --minutes M`: repeated trials on the real stack.

Not a CI test: it runs for as long as it is given (MF_SOAK_MINUTES or --minutes, default 60; --quick: two
trials). It brings the stack up in its own run directory (free ports, unpaced twin), runs `train` once and
then copy-means / infer-goal / goal-override in turn until the time is up, and meanwhile samples every
SAMPLE_S wall seconds:
- the RSS of every service's whole process group (rerun: the wrapper and the hub binary), from the
  launcher's state file;
- the saved recording's size (it must only grow) and the log files (they must rotate: the soak sets
  MF_LOG_MAX_BYTES small so rotation happens within minutes);
- the Rerun hub runs with `--server-memory-limit` (MF_RERUN_MEMORY_LIMIT, set here to SOAK_HUB_LIMIT).
At the end it checks that the learned links still load, that no trial failed, and reports per service the
RSS after warm-up (the first WARMUP_TRIALS trials) as min / max / last and the drift (max / min - 1),
which the issue wants within 10%. The curve goes to `<out>/soak.csv`, the summary to `<out>/soak.json`.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import os
import sys
import time
from pathlib import Path

SAMPLE_S = 10.0
WARMUP_TRIALS = 3  # train's two trials and the first experiment: caches, shaders, allocator pools
# Small, so that both show within a soak of minutes: the stack logs ~1-2 kB per trial, and the hub's
# buffer reaches 64 MB after about 4 experiments (the recording grows ~14 MB per experiment); measured
# alone, a hub given 50 MB and sent 264 MiB of images stayed at 110-164 MiB RSS (the same with --save)
# while its .rrd kept all 278 MB.
SOAK_LOG_BYTES = 2048
SOAK_HUB_LIMIT = "64MB"
ROTATION = ("copy-means", "infer-goal", "goal-override")


def service_rss(state: dict) -> dict[str, float]:
    """MiB of resident memory per service: its whole process group (as the launcher recorded it)."""
    import psutil

    from deploy.launcher.state import group_members

    out = {}
    for name, svc in state.get("services", {}).items():
        if not svc.get("pgid"):
            continue
        total = 0
        for pid in group_members(svc["pgid"], svc.get("create_time")):
            try:
                total += psutil.Process(pid).memory_info().rss
            except psutil.Error:
                pass
        out[name] = round(total / 2**20, 1)
    return out


def summarise(samples: list[dict], warm_after: float | None) -> dict[str, dict]:
    """Per service: RSS (MiB) min / max / last after warm-up (wall time `warm_after`) and the drift."""
    later = [s for s in samples if warm_after is not None and s["wall"] >= warm_after] or samples[-1:]
    names = sorted({k for s in later for k in s["rss"]})
    out = {}
    for name in names:
        values = [s["rss"][name] for s in later if name in s["rss"]]
        if values:
            lo, hi = min(values), max(values)
            out[name] = {"min": lo, "max": hi, "last": values[-1],
                         "drift": round(hi / lo - 1.0, 3) if lo > 0 else None}
    return out


async def soak(minutes: float, out: Path, quick: bool = False, say=print) -> dict:
    from bus.session import open_bus
    from cognition.model import Model
    from deploy.launcher.state import read
    from services.commands import demo
    from services.protocol import experiments
    from services.protocol.trial import Trial

    run_dir = out / "run"
    run_dir.mkdir(parents=True, exist_ok=True)
    env = demo.stack_env(run_dir, paced=False)
    env.update(MF_LOG_MAX_BYTES=str(SOAK_LOG_BYTES), MF_LOG_BACKUPS="2", MF_RERUN_MEMORY_LIMIT=SOAK_HUB_LIMIT)
    saved_env = dict(os.environ)
    os.environ.update(env)
    state_path = run_dir / "launcher" / "mirrorfield.json"
    rrd = run_dir / "run.rrd"
    samples: list[dict] = []
    trials: list[dict] = []
    t0 = time.monotonic()
    stop = asyncio.Event()

    async def sample() -> None:
        while not stop.is_set():
            state = read(state_path) or {}
            logs = sorted(p.name for p in (run_dir / "logs").glob("*.log.*"))
            samples.append({"wall": round(time.monotonic() - t0, 1), "rss": service_rss(state),
                            "rrd_bytes": rrd.stat().st_size if rrd.exists() else 0, "rotated": len(logs),
                            "trials": len(trials)})
            try:
                await asyncio.wait_for(stop.wait(), SAMPLE_S)
            except asyncio.TimeoutError:
                pass

    say(f"soak: bringing the stack up in {run_dir}")
    await asyncio.to_thread(demo.up, run_dir, env)
    sampler = asyncio.create_task(sample())
    warm_after = None
    try:
        async with open_bus(service="soak", alive=False) as bus:
            trial = Trial(bus)
            await trial.ready(120.0)
            deadline = t0 + 60.0 * minutes
            plan = ["train"] + [ROTATION[i % len(ROTATION)] for i in range(10**6)]
            for name in plan:
                if (quick and len(trials) >= 2) or (not quick and time.monotonic() > deadline and trials):
                    break
                wall = time.perf_counter()
                try:
                    records = await experiments.run_experiment(trial, name, experiments.scenario_from(None, None),
                                                               say=say)
                    report, error = records[-1].report(), None
                except Exception as exc:  # noqa: BLE001 - a soak counts failures and goes on
                    report, error = None, f"{type(exc).__name__}: {exc}"
                trials.append({"experiment": name, "wall_s": round(time.perf_counter() - wall, 1),
                               "success": bool(report and report["outcome"]["success"]), "error": error})
                say(f"soak: {len(trials)} {name}: {'ok' if trials[-1]['success'] else error or 'no success'} "
                    f"({trials[-1]['wall_s']} s); rss {samples[-1]['rss'] if samples else {}}")
                if len(trials) == WARMUP_TRIALS:
                    warm_after = time.monotonic() - t0
    finally:
        stop.set()
        await sampler
        links = run_dir / "cognition" / "links.npz"
        try:
            Model().load(links)
            links_ok = True
        except Exception:  # noqa: BLE001 - reported, not raised
            links_ok = False
        await asyncio.to_thread(demo.down, env)
        os.environ.clear()
        os.environ.update(saved_env)
    sizes = [s["rrd_bytes"] for s in samples]
    summary = {
        "minutes": round((time.monotonic() - t0) / 60.0, 1), "trials": len(trials),
        "failed": sum(not t["success"] for t in trials), "errors": [t["error"] for t in trials if t["error"]],
        "rss_mib_after_warmup": summarise(samples, warm_after),
        "rss_mib_first": samples[0]["rss"] if samples else {},
        "recording_bytes": sizes[-1] if sizes else 0,
        "recording_only_grew": all(b >= a for a, b in zip(sizes, sizes[1:])),
        "logs_rotated": len(list((run_dir / "logs").glob("*.log.*"))),  # counted after down: its last lines too
        "links_load": links_ok, "hub_memory_limit": SOAK_HUB_LIMIT, "run_dir": str(run_dir),
    }
    write_curve(out, samples, summary, trials)
    return summary


def write_curve(out: Path, samples: list[dict], summary: dict, trials: list[dict]) -> None:
    """The RSS curve as CSV (one row per sample, one column per service) and the summary as JSON."""
    with open(out / "soak.csv", "w", newline="") as fh:
        names = sorted({k for s in samples for k in s["rss"]})
        writer = csv.writer(fh)
        writer.writerow(["wall_s", "trials", "rrd_bytes", "rotated", *[f"{n}_mib" for n in names]])
        for s in samples:
            writer.writerow([s["wall"], s["trials"], s["rrd_bytes"], s["rotated"], *[s["rss"].get(n, "") for n in names]])
    (out / "soak.json").write_text(json.dumps({"summary": summary, "trials": trials}, indent=1))


def measure(quick: bool = False) -> dict:
    """`mirrorfield bench soak`: MF_SOAK_MINUTES (default 60) of trials; --quick: two trials."""
    out = Path(os.environ.get("MF_SOAK_OUT") or Path("var") / "soak" / time.strftime("%Y%m%d-%H%M%S"))
    minutes = float(os.environ.get("MF_SOAK_MINUTES", "60"))
    return asyncio.run(soak(minutes, out.resolve(), quick, say=lambda text: print(text, file=sys.stderr)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.bench.soak", description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=float(os.environ.get("MF_SOAK_MINUTES", "60")))
    parser.add_argument("--out", type=Path, default=Path("var") / "soak" / time.strftime("%Y%m%d-%H%M%S"))
    parser.add_argument("--quick", action="store_true", help="two trials only")
    args = parser.parse_args(argv)
    summary = asyncio.run(soak(args.minutes, args.out.resolve(), args.quick,
                               say=lambda text: print(text, file=sys.stderr, flush=True)))
    print(json.dumps(summary))
    return 0 if summary["failed"] == 0 and summary["links_load"] and summary["recording_only_grew"] else 1


if __name__ == "__main__":
    sys.exit(main())
