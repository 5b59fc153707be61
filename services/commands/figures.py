"""`mirrorfield figures OUTDIR`: what the robot was thinking, as PNG figures like the paper's Figs 3-6.

For each experiment, the evolution of every layer (activation u over field site and model time) with the
evidence windows and the moments each decision became a self-sustained peak; the Fig. 3 panels (a PG peak
suppressing FG; the time course with and without preshaping); and a chart of the decision times. Drawn with
matplotlib (Agg, no display). Files:
    fig3_competition_preshaping.png  Fig. 3A/B
    exp1_copy_means.png              naive model observes PG + AT + high goal (Fig. 4)
    exp2_infer_goal.png              after training, only the FG grasp is seen (Fig. 5)
    exp3_goal_override.png           after training, FG seen with the object placed high (Fig. 6)
    exp3_goal_seen_late.png          the same, the placed object seen only at 1.3 s: the inference is overridden
    train_demonstrations.png         the two learning trials (PG + AT -> high, FG + BT -> low)
    decision_times.png               when goal, chain, grip and transport became peaks, per experiment
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from cognition.layout import FIELDS
from cognition.model import Goal, Model
from cognition.params import U_TH
from cognition.trials import DEFAULT_GOALS, EXPERIMENTS, Trial, TrialResult, always, run_trial, train

TITLES = {"STS_G": "STS grip", "STS_T": "STS transport", "PF": "PF chains", "F5_G": "F5 grip",
          "F5_T": "F5 transport", "PFC": "PFC goal (target height)", "CUE": "object cue (colour)"}


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("outdir", type=Path, help="folder for the PNG files (created if missing)")


def _yticks(model: Model, field: str) -> tuple[list[float], list[str]]:
    lay = model.layout
    if field == "PFC":
        return ([lay.height_to_site(g.height) for g in DEFAULT_GOALS],
                [f"{g.label} ({g.height:.2f} m)" for g in DEFAULT_GOALS])
    pops = lay.populations(field)
    return [lay.centre(field, p) for p in pops], list(pops)


def plot_trial(plt, model: Model, result: TrialResult, trial: Trial, title: str, path: Path) -> None:
    """One column of heatmaps, a row per layer: u(site, t), with evidence windows and decision times."""
    fig, axes = plt.subplots(len(FIELDS), 1, figsize=(9, 13), sharex=True)
    t = result.times
    vmax = 8.0
    tm = trial.timing
    windows = [("grasp", tm.grasp, trial.grip), ("transport", tm.transport, trial.transport),
               ("placed", (tm.grasp[0], tm.placed[1]) if trial.goal_with_grasp else tm.placed, trial.placed)]
    d = result.decision
    marks = {"PFC": d.t_goal, "PF": d.t_chain, "F5_G": d.t_grip, "F5_T": d.t_transport}
    for ax, field in zip(axes, FIELDS):
        u = result.history[:, model.layout.row(field), :].T
        im = ax.imshow(u, aspect="auto", origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax,
                       extent=(t[0], t[-1], -0.5, u.shape[0] - 0.5), interpolation="nearest")
        ticks, labels = _yticks(model, field)
        ax.set_yticks(ticks, labels, fontsize=7)
        ax.set_ylabel(TITLES[field], fontsize=8)
        for _name, (a, b), label in windows:
            if label is not None:
                ax.axvspan(a, b, color="k", alpha=0.06)
        if marks.get(field) is not None:
            ax.axvline(marks[field], color="k", lw=1.2, ls="--")
            ax.text(marks[field], u.shape[0] - 1, f" peak {marks[field]:.2f} s", fontsize=7, va="top")
        if field in ("STS_G", "STS_T", "PFC"):
            kind = {"STS_G": 0, "STS_T": 1, "PFC": 2}[field]
            name, (a, b), label = windows[kind]
            if label is not None:
                ax.text(a, 1, f" {name} seen: {label}", fontsize=7, color="k")
    if result.reinforcement > 0:
        for ax in axes:
            ax.axvspan(tm.planning, tm.planning + tm.learning, color="gold", alpha=0.15)
        axes[0].text(tm.planning, 1, " R = 1 (learning)", fontsize=7)
    axes[-1].set_xlabel("model time since trial start (s)")
    fig.colorbar(im, ax=axes, shrink=0.4, label="activation u (u_TH = 0)")
    fig.suptitle(f"{title}\ndecision: goal {d.goal}, chain {d.chain}, grip {d.grip}, transport {d.transport}",
                 fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fig3(plt, path: Path) -> None:
    """A: a PG input builds a peak while the rising inhibition suppresses FG; B: max u with/without preshape."""
    from cognition.layout import gaussian

    model = Model()
    lay, n = model.layout, model.layout.n
    ext = np.zeros((len(FIELDS), n))
    ext[0] = 2.0 * gaussian(n, lay.centre("STS_G", "FG"), 3) + 2.0 * gaussian(n, lay.centre("STS_G", "PG"), 3)
    model.engine.set_external(ext)                 # both preshaped (task) at t < 0
    model.step(0.3)
    rows, times = [], []
    ext[0] += 2.5 * gaussian(n, lay.centre("STS_G", "PG"), 3)
    ext[0] += 0.8 * gaussian(n, lay.centre("STS_G", "FG"), 3)
    model.engine.set_external(ext)                 # stimulus at t = 0: stronger for PG
    for _ in range(150):
        model.step(0.002)
        rows.append(model.snapshot()["STS_G"])
        times.append(model.t - 0.3)
    courses = {}
    for label, goals in (("with pre-activation", DEFAULT_GOALS), ("without pre-activation", None)):
        m = Model()
        m.set_task(goals if goals else [Goal("high", 0.12, 0.0)])
        m.step(0.5)
        m.set_placed("high", 0.3)          # a moderate input (+3.6), as in the paper's Fig. 3B
        site = int(round(m.layout.height_to_site(0.12)))
        ts, us = [], []
        for _ in range(40):
            m.step(0.002)
            ts.append(m.t - 0.5)
            us.append(m.snapshot()["PFC"][site])
        courses[label] = (ts, us)
    alone = Model()
    ext_alone = np.zeros((len(FIELDS), n))
    ext_alone[0] = (2.8 * gaussian(n, lay.centre("STS_G", "FG"), 3)
                    + 2.0 * gaussian(n, lay.centre("STS_G", "PG"), 3))
    alone.engine.set_external(ext_alone)           # the same FG input, PG only preshaped
    fg_alone = []
    for _ in range(150):
        alone.step(0.002)
        fg_alone.append(alone.snapshot()["STS_G"][int(lay.centre("STS_G", "FG"))])
    fig, (a, a2, b) = plt.subplots(1, 3, figsize=(15, 4))
    u = np.array(rows).T
    c_pg, c_fg = int(lay.centre("STS_G", "PG")), int(lay.centre("STS_G", "FG"))
    a2.plot(times, u[c_pg], "-", label="PG (stimulated)")
    a2.plot(times, u[c_fg], "--", label="FG, PG stimulated more strongly")
    a2.plot(times, fg_alone, ":", label="FG, the same input without the PG stimulus")
    a2.axhline(U_TH, color="grey", lw=0.8)
    a2.set_xlabel("time since stimulus onset (s)")
    a2.set_ylabel("u at the population centre")
    a2.set_title("A: the competition decides: FG ignites alone, not against PG", fontsize=9)
    a2.legend(fontsize=7)
    im = a.imshow(u, aspect="auto", origin="lower", cmap="RdBu_r", vmin=-8, vmax=8,
                  extent=(times[0], times[-1], -0.5, n - 0.5))
    a.set_yticks([lay.centre("STS_G", p) for p in ("PG", "FG")], ["PG", "FG"])
    a.set_xlabel("time since stimulus onset (s)")
    a.set_title("A: a stimulus to PG builds a self-stabilised peak (both pre-activated)", fontsize=9)
    fig.colorbar(im, ax=a, label="u")
    for label, (ts, us) in courses.items():
        b.plot(ts, us, "-" if label.startswith("with ") else "--", label=label)
    b.axhline(U_TH, color="grey", lw=0.8)
    b.set_xlabel("time since the placed object is seen (s)")
    b.set_ylabel("u at the goal's site (PFC)")
    b.set_title("B: preshaping speeds up the suprathreshold response", fontsize=9)
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_decision_times(plt, results: dict[str, TrialResult], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(8, 3.5))
    cats = ("t_chain", "t_goal", "t_grip", "t_transport")
    width = 0.2
    names = list(results)
    for k, cat in enumerate(cats):
        vals = [getattr(results[nm].decision, cat) or 0.0 for nm in names]
        ax.bar(np.arange(len(names)) + (k - 1.5) * width, vals, width, label=cat[2:])
    ax.set_xticks(range(len(names)), [f"{nm}\n{_label(results[nm])}" for nm in names], fontsize=8)
    ax.set_ylabel("model time since trial start (s)")
    ax.set_title("when each decision became a self-sustained peak", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _label(r: TrialResult) -> str:
    d = r.decision
    return f"{d.goal}/{d.grip}/{d.transport}"


def render(outdir: Path) -> list[Path]:
    """Run the experiments and write every figure; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    path = outdir / "fig3_competition_preshaping.png"
    plot_fig3(plt, path)
    written.append(path)
    results = {}
    naive = Model()
    trial = EXPERIMENTS["copy-means"]
    results["copy-means"] = run_trial(naive, trial, always(1.0))
    plot_trial(plt, naive, results["copy-means"], trial, "Experiment 1, copying the means (naive model)",
               outdir / "exp1_copy_means.png")
    written.append(outdir / "exp1_copy_means.png")
    trained = Model()
    demos = train(trained)
    fig_trials = [Trial("PG", "AT", "high"), Trial("FG", "BT", "low")]
    for i, (res, tr) in enumerate(zip(demos, fig_trials)):
        plot_trial(plt, trained, res, tr, f"Training demonstration {i + 1}: {tr.grip} + {tr.transport} -> "
                   f"{tr.placed} (R = 1)", outdir / f"train_demonstration{i + 1}.png")
        written.append(outdir / f"train_demonstration{i + 1}.png")
    for name, title, fname in (("infer-goal", "Experiment 2, inferring the goal (only the FG grasp seen)",
                                "exp2_infer_goal.png"),
                               ("goal-override", "Experiment 3, goal-directed imitation (FG seen, object "
                                                 "placed high)", "exp3_goal_override.png"),
                               ("goal-seen-late", "Experiment 3, the placed object (high) seen only after the "
                                                  "grasp", "exp3_goal_seen_late.png")):
        trial = EXPERIMENTS.get(name) or Trial("FG", None, "high")
        results[name] = run_trial(trained, trial)
        plot_trial(plt, trained, results[name], trial, title, outdir / fname)
        written.append(outdir / fname)
    plot_decision_times(plt, results, outdir / "decision_times.png")
    written.append(outdir / "decision_times.png")
    return written


def run(args: argparse.Namespace) -> int:
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:
        print("mirrorfield figures: matplotlib is not installed (pip install matplotlib)", file=sys.stderr)
        return 2
    for path in render(args.outdir):
        print(path)
    return 0
