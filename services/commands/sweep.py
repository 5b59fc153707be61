"""`mirrorfield sweep PARAM=LO:HI[:N] ... [--samples N] [--noise S] [--out DIR] [--json]`: batched field sweeps.

Every parameter set (and noise seed) is one element of cognition.batch.BatchModel, so a sweep is a few
array programs (chunks of --batch elements); cognition.sweep.evaluate runs the paper's experiments as
checks on all of them. Parameter sets:
- PARAM=LO:HI[:N]  a grid axis of N values (default 5) from LO to HI; several axes give their product;
                   PARAM is a dotted ModelParams name or a short one (h, beta, theta1, A, sigma, w_inhib,
                   w_sts_pf, gain_pfc_pf, eta, a_task, ...);
- --samples N      N points drawn uniformly from the box of the given ranges instead of the grid;
- --around F       each operating-region parameter (cognition.sweep.OPERATING) alone at 1 - F and 1 + F
                   of its shipped value (no PARAM needed);
- --box F          with --samples N: N points from the joint box of every OPERATING parameter at +-F;
- --noise S        field noise of stationary spread S about the resting level, with --seeds K repeats;
- no PARAM         the shipped parameter set alone (with --noise S --seeds K: the noise result);
- --form printed   Eq. 1 as printed (f1-gated) in every layer instead of the shipped variant (PF and PFC in
                   the plain Amari form, ModelParams.plain_fields says why): the sweep that shows why.
Output: a table (stdout, and DIR/sweep.csv; "paper": in the regime and every check the operating region names,
cognition.sweep.PAPER_CHECKS; the "regime" column names why a set leaves the bistable regime), heat maps of where
each check passes (DIR/sweep_<check>.png, sweep_all.png and sweep_paper.png:
the first two parameters as axes, the pass fraction as colour; one axis gives a strip) and, with --json,
one JSON object as the last line of stdout: {"count", "pass": {check: fraction}, "regime": {"out_of_regime",
"experiment_failures", "pass", "paper", ...}, "files", ...}: a set outside the bistable regime (the regime
check, cognition.amari.regime_batch) is counted apart from a set in it whose experiments fail.
Exit status 0 when the sweep ran, 2 on a bad argument (naming it).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

from cognition.batch import get_param
from cognition.params import ModelParams
from cognition.sweep import (CHECKS, OPERATING, PAPER_CHECKS, evaluate, noise_for_spread, perturb, resolve, sample,
                             summarise, with_param)


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("ranges", nargs="*", metavar="PARAM=LO:HI[:N]", help="a parameter axis")
    parser.add_argument("--samples", type=int, default=0, help="random points from the box instead of a grid")
    parser.add_argument("--around", type=float, default=None, help="each OPERATING parameter alone at +-F")
    parser.add_argument("--box", type=float, default=None, help="with --samples: the joint +-F box of OPERATING")
    parser.add_argument("--noise", type=float, default=0.0, help="field noise: stationary spread S")
    parser.add_argument("--seeds", type=int, default=1, help="noise seeds per parameter set")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampler and the noise")
    parser.add_argument("--batch", type=int, default=512, help="elements per batched run")
    parser.add_argument("--form", choices=("variant", "printed"), default="variant",
                        help="printed: Eq. 1 with the f1 gate in every layer; variant: PF and PFC plain (shipped)")
    parser.add_argument("--out", type=Path, default=None, help="folder for sweep.csv and the heat maps")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def parse_range(text: str) -> tuple[str, float, float, int]:
    """'h=-3.5:-2.5:5' -> ('fields.h', -3.5, -2.5, 5); ValueError naming what is wrong."""
    name, sep, spec = text.partition("=")
    if not sep:
        raise ValueError(f"{text!r}: expected PARAM=LO:HI[:N]")
    try:
        dotted = resolve(name.strip())
    except (KeyError, AttributeError):
        raise ValueError(f"{text!r}: unknown parameter {name!r}") from None
    if not isinstance(get_param(ModelParams(), dotted), (int, float)) or isinstance(
            get_param(ModelParams(), dotted), bool):
        raise ValueError(f"{text!r}: {dotted} is not a number")
    parts = spec.split(":")
    if len(parts) not in (2, 3):
        raise ValueError(f"{text!r}: expected LO:HI or LO:HI:N")
    try:
        lo, hi = float(parts[0]), float(parts[1])
        n = int(parts[2]) if len(parts) == 3 else 5
    except ValueError:
        raise ValueError(f"{text!r}: LO and HI must be numbers, N an integer") from None
    if n < 1 or (n > 1 and not hi > lo):
        raise ValueError(f"{text!r}: need HI > LO and N >= 1")
    return dotted, lo, hi, n


def parameter_sets(args) -> tuple[list[str], list[dict[str, float]], list[ModelParams]]:
    """The swept names, each set's values, and the ModelParams (before noise seeds)."""
    base = ModelParams() if getattr(args, "form", "variant") == "variant" else ModelParams(plain_fields=())
    if args.around is not None:
        rows = perturb(base, OPERATING, args.around)
        return (list(OPERATING), [{n: float(get_param(p, n)) for n in OPERATING} for _, p in rows],
                [p for _, p in rows])
    if args.box is not None:
        if args.samples < 1:
            raise ValueError("--box needs --samples N")
        _, ps = sample(base, OPERATING, args.box, args.samples, args.seed)
        return list(OPERATING), [{n: float(get_param(p, n)) for n in OPERATING} for p in ps], ps
    axes = [parse_range(r) for r in args.ranges]
    if not axes:                                     # the shipped set alone (e.g. with --noise and --seeds)
        return ["fields.h"], [{"fields.h": base.fields.h}], [base]
    names = [a[0] for a in axes]
    if args.samples > 0:
        rng = np.random.default_rng(args.seed)
        values = [dict(zip(names, (rng.uniform(lo, hi) for _, lo, hi, _ in axes))) for _ in range(args.samples)]
    else:
        grids = [np.linspace(lo, hi, n) if n > 1 else np.array([lo]) for _, lo, hi, n in axes]
        values = [dict(zip(names, map(float, combo))) for combo in itertools.product(*grids)]
    sets = []
    for v in values:
        p = base
        for name, x in v.items():
            p = with_param(p, name, int(round(x)) if isinstance(get_param(base, name), int) else x)
        sets.append(p)
    return names, values, sets



def run_sweep(args, say=None) -> dict:
    """Evaluate every set x seed in chunks; per set the pass fraction of each check over its seeds."""
    say = say or (lambda text: print(text, file=sys.stderr))
    names, values, sets = parameter_sets(args)
    seeds = max(1, int(args.seeds))
    if args.noise > 0:
        sets = [p.with_(noise=noise_for_spread(args.noise, p.fields.tau)) for p in sets]
    elements = [p for p in sets for _ in range(seeds)]
    batch = max(1, int(args.batch))
    checks = {c: np.zeros(len(elements), bool) for c in (*CHECKS, "all", "paper")}
    why = np.full(len(elements), "", dtype=object)
    t0 = time.perf_counter()
    for start in range(0, len(elements), batch):
        chunk = elements[start:start + batch]
        res = evaluate(chunk, seed=args.seed + start)
        for c in (*CHECKS, "all"):
            checks[c][start:start + len(chunk)] = res[c]
        checks["paper"][start:start + len(chunk)] = res["bistable"] & np.logical_and.reduce(
            [res[c] for c in PAPER_CHECKS])
        why[start:start + len(chunk)] = res["regime"]
        done = start + len(chunk)
        say(f"sweep: {done}/{len(elements)} elements, {time.perf_counter() - t0:.0f} s, so far all checks pass in "
            f"{checks['all'][:done].mean():.3f} ({', '.join(f'{c} {checks[c][:done].mean():.3f}' for c in CHECKS)})")
    frac = {c: v.reshape(len(sets), seeds).mean(axis=1) for c, v in checks.items()}
    return {"names": names, "values": values, "fractions": frac, "seeds": seeds, "count": len(sets),
            "regime": list(why[::seeds]),
            "elements": len(elements), "wall_s": round(time.perf_counter() - t0, 1),
            "pass": {c: round(float(checks[c].mean()), 4) for c in checks},
            "summary": {k: round(v, 4) for k, v in summarise(checks).items()}}


def write_table(result: dict, path: Path | None, out=sys.stdout) -> None:
    names, values, frac = result["names"], result["values"], result["fractions"]
    header = [*names, *CHECKS, "all", "paper", "regime"]
    why = result.get("regime") or [""] * len(values)
    rows = [[f"{v[n]:.5g}" for n in names] + [f"{frac[c][i]:.2f}" for c in (*CHECKS, "all", "paper")] + [why[i]]
            for i, v in enumerate(values)]
    if path is not None:
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows(rows)
    short = [n.split(".")[-1] for n in names]
    if len(rows) <= 200:
        print(" ".join(f"{h:>9.9}" for h in [*short, *CHECKS, "all", "paper"]), "regime", file=out)
        for r in rows:
            print(" ".join(f"{x:>9.9}" for x in r[:-1]), r[-1] or "bistable", file=out)


def write_heatmaps(result: dict, outdir: Path) -> list[Path]:
    """One PNG per check, "all" and "paper" (in the regime and every PAPER_CHECKS check: the operating
    region's criterion): pass fraction over the first two parameters (a strip for one parameter)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names, values, frac = result["names"], result["values"], result["fractions"]
    x = np.array([v[names[0]] for v in values])
    y = np.array([v[names[1]] for v in values]) if len(names) > 1 else np.zeros(len(values))
    written = []
    for c in (*CHECKS, "all", "paper"):
        fig, ax = plt.subplots(figsize=(6, 4.5 if len(names) > 1 else 2.2))
        xs, ys = np.unique(x), np.unique(y)
        if len(xs) * len(ys) == len(values):       # a grid: an image
            grid = np.full((len(ys), len(xs)), np.nan)
            for xi, yi, f in zip(x, y, frac[c]):
                grid[np.searchsorted(ys, yi), np.searchsorted(xs, xi)] = f
            im = ax.imshow(grid, origin="lower", aspect="auto", vmin=0, vmax=1, cmap="viridis",
                           extent=(xs[0], xs[-1], ys[0], ys[-1]) if len(xs) > 1 and len(ys) > 1 else None)
            if len(xs) <= 1 or len(ys) <= 1:
                ax.set_xticks(range(len(xs)), [f"{v:.3g}" for v in xs], fontsize=7)
        else:                                        # samples: a scatter
            im = ax.scatter(x, y, c=frac[c], vmin=0, vmax=1, cmap="viridis", s=12)
        fig.colorbar(im, ax=ax, label="pass fraction")
        ax.set_xlabel(names[0])
        if len(names) > 1:
            ax.set_ylabel(names[1])
        else:
            ax.set_yticks([])
        ax.set_title(f"{c}: passes in {float(np.mean(frac[c])):.0%}", fontsize=9)
        fig.tight_layout()
        path = outdir / f"sweep_{c}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


def run(args: argparse.Namespace) -> int:
    try:
        result = run_sweep(args)
    except ValueError as exc:
        print(f"mirrorfield sweep: {exc}", file=sys.stderr)
        return 2
    files = []
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        write_table(result, args.out / "sweep.csv", out=sys.stderr if args.json else sys.stdout)
        files = [str(args.out / "sweep.csv")] + [str(p) for p in write_heatmaps(result, args.out)]
    else:
        write_table(result, None, out=sys.stderr if args.json else sys.stdout)
    summary = {"count": result["count"], "seeds": result["seeds"], "elements": result["elements"],
               "noise_spread": args.noise, "pass": result["pass"], "regime": result["summary"],
               "wall_s": result["wall_s"], "files": files}
    if args.json:
        print(json.dumps(summary))
    else:
        print("pass fractions: " + ", ".join(f"{c} {v:.3f}" for c, v in result["pass"].items()))
        s = result["summary"]
        print(f"outside the bistable regime {s['out_of_regime']:.3f}, in it but an experiment fails "
              f"{s['experiment_failures']:.3f}, every check passes {s['pass']:.3f} (the paper's checks: "
              f"{s['paper']:.3f})")
    return 0
