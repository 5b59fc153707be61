"""`mirrorfield bench soak` / `python -m services.bench.soak --minutes M`: repeated trials on the real stack.

Not a CI test: it runs for as long as it is given (MF_SOAK_MINUTES or --minutes, default 60; --quick: two
trials). It brings the stack up in its own run directory (free ports, unpaced twin), runs `train` once and
then copy-means / infer-goal / goal-override in turn until the time is up, and meanwhile samples every
SAMPLE_S wall seconds:
- the RSS of every service's whole process group (rerun: the wrapper and the hub binary), from the
  launcher's state file;
- the saved recording's size (it must only grow) and the log files (they must rotate: the soak sets
  MF_LOG_MAX_BYTES small so rotation happens within minutes);
- the Rerun hub (services/telemetry/hub.py) runs with MF_RERUN_MEMORY_LIMIT = SOAK_HUB_LIMIT and
  MF_RERUN_SAVER_LIMIT = SOAK_SAVER_LIMIT; its whole group must stay within hub.hub_bound_bytes of them.
At the end it checks that nothing was lost:
- the recording (every segment) only grew, and it reads back with the rerun SDK: the rows of
  cognition/decision and of every cognition/fields/<field> equal the Decision and FieldSnapshot messages the
  soak counted on the bus (cognition logs each one it publishes);
- the learned links load and equal, array for array, what `train` saved (copied right after train);
- the log files (current + rotated) hold every line the launcher wrote (its logs/lines.json); the soak
  keeps SOAK_LOG_BACKUPS files so that none is dropped and the count can be made;
and reports per service the RSS after warm-up (the first WARMUP_TRIALS trials) as min / max / last and the
drift (max / min - 1), which the issue wants within 10%. The curve goes to `<out>/soak.csv` (and
`<out>/soak.png`), the summary to `<out>/soak.json`.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import os
import shutil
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
SOAK_LOG_BACKUPS = 1000  # none dropped in an hour (~1-2 kB per trial and service), so every line is counted
SOAK_HUB_LIMIT = "64MB"
SOAK_SAVER_LIMIT = "auto"  # compose's default: 80 MiB + the hub's limit (hub.min_saver_bytes)
ROTATION = ("copy-means", "infer-goal", "goal-override")


def service_rss(state: dict) -> dict[str, float]:
    """MiB of resident memory per service: its whole process group (as the launcher recorded it) and every
    descendant of it (the hub's proxy and saver run in process groups of their own)."""
    import psutil

    from deploy.launcher.state import group_members

    out = {}
    for name, svc in state.get("services", {}).items():
        if not svc.get("pgid"):
            continue
        procs: dict[int, psutil.Process] = {}
        for pid in group_members(svc["pgid"], svc.get("create_time")):
            try:
                proc = psutil.Process(pid)
                procs[pid] = proc
                procs.update((c.pid, c) for c in proc.children(recursive=True))
            except psutil.Error:
                pass
        total = 0
        for proc in procs.values():
            try:
                total += proc.memory_info().rss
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
    from bus.messages import Decision, FieldSnapshot
    from bus.session import open_bus
    from services.telemetry import hub
    from deploy.launcher.state import read
    from services.commands import demo
    from services.protocol import experiments
    from services.protocol.trial import Trial

    run_dir = out / "run"
    run_dir.mkdir(parents=True, exist_ok=True)
    env = demo.stack_env(run_dir, paced=False)
    env.update(MF_LOG_MAX_BYTES=str(SOAK_LOG_BYTES), MF_LOG_BACKUPS=str(SOAK_LOG_BACKUPS),
               MF_RERUN_MEMORY_LIMIT=SOAK_HUB_LIMIT, MF_RERUN_SAVER_LIMIT=SOAK_SAVER_LIMIT)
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
            parts = hub.segments(rrd)
            samples.append({"wall": round(time.monotonic() - t0, 1), "rss": service_rss(state),
                            "rrd_bytes": sum(p.stat().st_size for p in parts), "segments": len(parts),
                            "rotated": len(logs), "trials": len(trials)})
            try:
                await asyncio.wait_for(stop.wait(), SAMPLE_S)
            except asyncio.TimeoutError:
                pass

    say(f"soak: bringing the stack up in {run_dir}")
    await asyncio.to_thread(demo.up, run_dir, env)
    sampler = asyncio.create_task(sample())
    warm_after = None
    published = {"decisions": 0, "snapshots": {}}
    links = run_dir / "cognition" / "links.npz"
    trained = out / "links.after-train.npz"

    async def count(inbox, tally) -> None:
        async for msg in inbox:
            tally(msg)

    def tally_snapshot(msg) -> None:
        for name in msg.fields:
            published["snapshots"][name] = published["snapshots"].get(name, 0) + 1

    counters, drops = [], None
    try:
        async with open_bus(service="soak", alive=False) as bus:
            from bus.inbox import Queue

            lossless = Queue(maxsize=100_000, max_bytes=1 << 30)  # the soak counts: it must see every one
            counters = [asyncio.create_task(count(bus.subscribe(bus.keys.cognition_decision, Decision, lossless),
                                                  lambda _m: published.__setitem__("decisions",
                                                                                   published["decisions"] + 1))),
                        asyncio.create_task(count(bus.subscribe(bus.keys.cognition_fields, FieldSnapshot, lossless),
                                                  tally_snapshot))]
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
                if name == "train" and links.exists():
                    shutil.copyfile(links, trained)
                if len(trials) == WARMUP_TRIALS:
                    warm_after = time.monotonic() - t0
            await asyncio.sleep(2.0)  # the last messages reach the counters
            drops = bus.drop_counts
    finally:
        stop.set()
        await sampler
        for task in counters:
            task.cancel()
        links_check = check_links(links, trained)
        await asyncio.to_thread(demo.down, env)
        os.environ.clear()
        os.environ.update(saved_env)
    sizes = [s["rrd_bytes"] for s in samples]
    hub_bound = hub.hub_bound_bytes(SOAK_HUB_LIMIT, SOAK_SAVER_LIMIT) / 2**20
    hub_rss = [s["rss"]["rerun"] for s in samples if "rerun" in s["rss"]]
    summary = {
        "minutes": round((time.monotonic() - t0) / 60.0, 1), "trials": len(trials),
        "failed": sum(not t["success"] for t in trials), "errors": [t["error"] for t in trials if t["error"]],
        "rss_mib_after_warmup": summarise(samples, warm_after),
        "rss_mib_first": samples[0]["rss"] if samples else {},
        "recording_bytes": sum(p.stat().st_size for p in hub.segments(rrd)),  # after down: all of it
        "recording_segments": len(hub.segments(rrd)),
        "recording_only_grew": all(b >= a for a, b in zip(sizes, sizes[1:])),
        "recording_rows": check_recording(rrd, published),
        "bus_drops_seen_by_soak": drops,
        "logs_rotated": len(list((run_dir / "logs").glob("*.log.*"))),  # counted after down: its last lines too
        "log_lines": check_log_lines(run_dir / "logs"),
        "links": links_check, "links_load": links_check.get("load", False),
        "hub_memory_limit": SOAK_HUB_LIMIT, "hub_saver_limit": SOAK_SAVER_LIMIT,
        "hub_bound_mib": round(hub_bound, 1), "hub_rss_max_mib": max(hub_rss) if hub_rss else None,
        "hub_within_bound": bool(hub_rss) and max(hub_rss) <= hub_bound, "run_dir": str(run_dir),
    }
    summary["nothing_lost"] = bool(summary["recording_only_grew"] and summary["recording_rows"]["ok"]
                                   and links_check.get("equal") and summary["log_lines"]["ok"])
    write_curve(out, samples, summary, trials)
    return summary


def check_links(links: Path, trained: Path) -> dict:
    """The links file loads (cognition.model.Model) and equals, array for array, the copy taken after train."""
    import numpy as np

    from cognition.model import Model

    out: dict = {"path": str(links)}
    try:
        Model().load(links)
        out["load"] = True
    except Exception as exc:  # noqa: BLE001 - reported, not raised
        out.update(load=False, error=f"{type(exc).__name__}: {exc}")
        return out
    if not trained.exists():
        out["equal"] = None
        return out
    with np.load(links) as now, np.load(trained) as then:
        out["arrays"] = len(then.files)
        out["equal"] = sorted(now.files) == sorted(then.files) and all(
            np.array_equal(now[k], then[k]) for k in then.files)
    return out


def check_recording(rrd: Path, published: dict) -> dict:
    """Rows of cognition/decision and cognition/fields/<field> in the recording (all segments, each chunk once)
    against the messages counted on the bus; the recording must hold every one."""
    from collections import Counter

    from services.telemetry import hub

    rows: Counter = Counter()
    try:
        for chunk in hub.read_chunks(rrd):
            path = str(chunk.entity_path)
            if path.startswith("/cognition/"):
                rows[path] += chunk.num_rows
    except Exception as exc:  # noqa: BLE001 - reported: an unreadable recording is a finding
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    expected = {"/cognition/decision": published["decisions"],
                **{f"/cognition/fields/{k}": v for k, v in published["snapshots"].items()}}
    got = {k: rows.get(k, 0) for k in expected}
    return {"ok": all(got[k] == v for k, v in expected.items()), "published": expected, "recorded": got}


def check_log_lines(log_dir: Path) -> dict:
    """Lines in every service's files (current + rotated) against what the launcher wrote (logs/lines.json)."""
    try:
        written = json.loads((log_dir / "lines.json").read_text())["lines"]
    except (OSError, ValueError, KeyError) as exc:
        return {"ok": False, "error": f"lines.json: {exc}"}
    found = {}
    for name in written:
        total = 0
        for path in log_dir.glob(f"{name}.log*"):
            with open(path, "rb") as fh:
                total += sum(1 for _ in fh)
        found[name] = total
    return {"ok": found == written, "written": written, "in_files": found}


def write_curve(out: Path, samples: list[dict], summary: dict, trials: list[dict]) -> None:
    """The RSS curve as CSV (one row per sample, one column per service) and the summary as JSON."""
    with open(out / "soak.csv", "w", newline="") as fh:
        names = sorted({k for s in samples for k in s["rss"]})
        writer = csv.writer(fh)
        writer.writerow(["wall_s", "trials", "rrd_bytes", "segments", "rotated", *[f"{n}_mib" for n in names]])
        for s in samples:
            writer.writerow([s["wall"], s["trials"], s["rrd_bytes"], s.get("segments", 1), s["rotated"],
                             *[s["rss"].get(n, "") for n in names]])
    (out / "soak.json").write_text(json.dumps({"summary": summary, "trials": trials}, indent=1))
    plot_curve(out / "soak.csv", out / "soak.png", summary)


def plot_curve(csv_path: Path, png: Path, summary: dict | None = None) -> None:
    """soak.png: each service's RSS (MiB) over wall time, the hub's bound dashed, the recording size beside."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    minutes = [float(r["wall_s"]) / 60.0 for r in rows]
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    for col in [c for c in rows[0] if c.endswith("_mib")]:
        pts = [(m, float(r[col])) for m, r in zip(minutes, rows) if r[col]]
        if pts:
            ax.plot(*zip(*pts), label=col[:-4], lw=1.2)
    if summary and summary.get("hub_bound_mib"):
        ax.axhline(summary["hub_bound_mib"], ls="--", c="grey", lw=1,
                   label=f"hub bound ({summary['hub_memory_limit']} + {summary['hub_saver_limit']} + overhead)")
    ax.set_ylabel("RSS (MiB, process group)")
    ax.legend(fontsize=7, ncol=3, loc="upper left")
    ax.grid(alpha=0.3)
    ax2.plot(minutes, [int(r["rrd_bytes"]) / 2**20 for r in rows], c="k", lw=1.2)
    ax2.set_ylabel("recording (MiB)")
    ax2.set_xlabel("wall time (min)")
    ax2.grid(alpha=0.3)
    title = "mirrorfield soak"
    if summary:
        title += f": {summary.get('trials')} trials, {summary.get('failed')} failed, {summary.get('minutes')} min"
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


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
    parser.add_argument("--replot", type=Path, metavar="DIR", help="redraw DIR/soak.png from its soak.csv/json")
    args = parser.parse_args(argv)
    if args.replot:
        summary = json.loads((args.replot / "soak.json").read_text())["summary"]
        plot_curve(args.replot / "soak.csv", args.replot / "soak.png", summary)
        return 0
    summary = asyncio.run(soak(args.minutes, args.out.resolve(), args.quick,
                               say=lambda text: print(text, file=sys.stderr, flush=True)))
    print(json.dumps(summary))
    return 0 if summary["failed"] == 0 and summary["nothing_lost"] and summary["hub_within_bound"] else 1


if __name__ == "__main__":
    sys.exit(main())
