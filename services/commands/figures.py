"""`mirrorfield figures OUTDIR [--run RUN_DIR]`: what the robot was thinking, as PNG figures like the paper's Figs 3-6.

With --run, Figs. 4-6 come from a stack run: the field snapshots its cognition service wrote into the run
directory (cognition/fields.msgpack, cognition.recording), i.e. what the fields did with vision's evidence;
one figure per observed trial (run_trialNN_<experiment>.png) plus Fig. 3. Without it, the experiments are
run on the cognition package alone with the input schedules of cognition/trials.py:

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
    goal_memory.png                  decision times against the goal probabilities the task input memorized
    seq_train.png                    a sequence (issue 16): red PG + AT to high, then blue FG + BT to low (R = 1)
    seq_infer.png                    after it, act 0 seen and act 1's grasp (blue, FG): act 1 completed
    seq_order.png                    after it, act 0 seen, act 1 hidden: decided from the learned order
The sequence figures (cognition.sequence) mark where each act begins and is done (its peaks forgotten),
and each act's decision; `--sequence` writes only those. A run's sequence trial (snapshots carrying the
current act) gets the same marks.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from cognition.layout import FIELDS, gaussian
from cognition.model import Goal, Model
from cognition.params import U_TH, UNIT
from cognition.trials import DEFAULT_GOALS, EXPERIMENTS, Trial, TrialResult, always, run_trial, train

VMAX = 5 * UNIT  # colour scale of the activation maps: rest (h = -3 UNIT) to a strong peak

TITLES = {"STS_G": "STS grip", "STS_T": "STS transport", "PF": "PF chains", "F5_G": "F5 grip",
          "F5_T": "F5 transport", "PFC": "PFC goal (target height)", "CUE": "object cue (colour)"}


RUN_TITLES = {"sequence-train": "a sequence of two acts, shown in full",
              "sequence-infer": "a sequence: act 1 completed from its grasp",
              "sequence-order": "a sequence: the hidden act from the learned order",
              "copy-means": "Fig. 4, experiment 1: copying the means",
              "infer-goal": "Fig. 5, experiment 2: discerning motor intention",
              "goal-override": "Fig. 6, experiment 3: goal-directed imitation",
              "train": "training demonstration", "cue-inference": "the object cue decides"}


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("outdir", type=Path, help="folder for the PNG files (created if missing)")
    parser.add_argument("--run", type=Path, default=None,
                        help="a stack run's directory (or its cognition/fields.msgpack): draw what its fields did")
    parser.add_argument("--sequence", action="store_true",
                        help="only the sequence figures (two acts: forgetting and learned order), from the model")


def _intervals(times: np.ndarray, labels: list) -> list[tuple[float, float, str]]:
    """Runs of equal non-None labels over time: (start, end, label)."""
    out, start, cur = [], None, None
    for t, lab in zip(times, labels):
        if lab != cur:
            if cur is not None:
                out.append((start, t, cur))
            start, cur = t, lab
    if cur is not None:
        out.append((start, times[-1], cur))
    return out


def plot_run_trial(plt, records, path: Path, pfc_heights=(-0.06, 0.26)) -> None:
    """One trial of a stack run: u(site, sim time) of every layer from the cognition service's snapshots,
    the evidence vision gave (shaded, labelled) and when each decision became a self-sustained peak."""
    from cognition.layout import Layout
    from cognition.params import ModelParams

    fields = records[0].fields
    t0 = records[0].t
    t = np.array([r.t - t0 for r in records])
    u = np.stack([r.u for r in records])                      # (samples, fields, n)
    lay = Layout.from_params(ModelParams())
    fig, axes = plt.subplots(len(fields), 1, figsize=(9, 13), sharex=True)
    last = records[-1].decision
    marks = {}
    for field_name, cat in (("PFC", "goal"), ("PF", "chain"), ("F5_G", "grip"), ("F5_T", "transport")):
        # from the decision stream itself: the first snapshot since which the final label has held
        held = None
        for r in records:
            held = (held if held is not None else r.t) if r.decision.get(cat) == last.get(cat) else None
        if last.get(cat) is not None and held is not None:
            marks[field_name] = held
    seen = {"STS_G": "grip", "STS_T": "transport", "PFC": "placed", "CUE": "cue"}
    for ax, (i, field) in zip(axes, enumerate(fields)):
        im = ax.imshow(u[:, i].T, aspect="auto", origin="lower", cmap="RdBu_r", vmin=-VMAX, vmax=VMAX,
                       extent=(t[0], t[-1] if len(t) > 1 else 1.0, -0.5, u.shape[2] - 0.5), interpolation="nearest")
        if field == "PFC":
            ax.set_yticks([lay.height_to_site(h) for h in (0.12, 0.0)], ["high", "low"], fontsize=7)
        elif field in FIELDS:
            pops = lay.populations(field)
            ax.set_yticks([lay.centre(field, p) for p in pops], list(pops), fontsize=7)
        ax.set_ylabel(TITLES.get(field, field), fontsize=8)
        if field in seen:
            for a, b, label in _intervals(t, [r.inputs.get(seen[field]) for r in records]):
                ax.axvspan(a, b, color="k", alpha=0.08)
                ax.text(a, 1, f" seen: {label}", fontsize=7)
        if marks.get(field) is not None:
            tm = marks[field] - t0
            ax.axvline(tm, color="k", lw=1.2, ls="--")
            ax.text(tm, u.shape[2] - 1, f" peak {tm:.2f} s", fontsize=7, va="top")
    axes[-1].set_xlabel("sim time since the trial's first snapshot (s)")
    fig.colorbar(im, ax=axes, shrink=0.4, label="activation u (u_TH = 0)")
    name = records[0].label.split("#")[0]
    summary = (f"decision: goal {last.get('goal')}, chain {last.get('chain')}, grip {last.get('grip')}, "
               f"transport {last.get('transport')}")
    if "acts" in last:                                   # a sequence: where each act began, every act's decision
        _mark_acts(axes, t, [r.decision.get("act", 0) for r in records])
        summary = "\n".join(_act_summary(a) for a in last["acts"])
    fig.suptitle(f"{RUN_TITLES.get(name, name or 'observation')} (stack run, trial {records[0].trial})\n"
                 f"{summary}", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_run(run: Path, outdir: Path) -> list[Path]:
    """Figs. 4-6 (and every other trial) of a stack run, from its snapshot file (cognition.recording)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cognition.recording import read_records

    path = run if run.is_file() else run / "cognition" / "fields.msgpack"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no field snapshots (was the run's cognition service started with "
                                f"MF_RUN_DIR or MF_COGNITION_SNAPSHOTS set?)")
    records = read_records(path)
    if not records:
        raise ValueError(f"{path}: holds no complete snapshot")
    outdir.mkdir(parents=True, exist_ok=True)
    trials: dict[int, list] = {}
    for r in records:
        trials.setdefault(r.trial, []).append(r)
    written = []
    for trial, recs in sorted(trials.items()):
        if len(recs) < 2:
            continue
        name = (recs[0].label.split("#")[0] or "observation").replace("/", "_")
        out = outdir / f"run_trial{trial:02d}_{name}.png"
        plot_run_trial(plt, recs, out)
        written.append(out)
    return written


def _mark_acts(axes, t: np.ndarray, acts) -> None:
    """A dotted line where the current act changes (the act before is done: its peaks are forgotten)."""
    acts = list(acts)
    for i in range(1, len(acts)):
        if acts[i] != acts[i - 1]:
            for ax in axes:
                ax.axvline(t[i], color="green", lw=1.0, ls=":")
            axes[0].text(t[i], 1, f" act {acts[i - 1]} done", fontsize=7, color="green")


def _act_summary(a: dict) -> str:
    return (f"act {a['act']}: object {a.get('object')}, goal {a.get('goal')}, chain {a.get('chain')}, "
            f"grip {a.get('grip')}, transport {a.get('transport')}"
            + ("" if a.get("complete") else " (incomplete)"))


def plot_sequence(plt, model, result, trial, title: str, path: Path) -> None:
    """A sequence run on the model (cognition.sequence.run_sequence): u(site, t) of every layer over both
    acts, each act's evidence windows, where each act is done, the learning windows, every act's decision."""
    fig, axes = plt.subplots(len(FIELDS), 1, figsize=(11, 13), sharex=True)
    t, tm = result.times, trial.timing
    for ax, field in zip(axes, FIELDS):
        u = result.history[:, model.layout.row(field), :].T
        im = ax.imshow(u, aspect="auto", origin="lower", cmap="RdBu_r", vmin=-VMAX, vmax=VMAX,
                       extent=(t[0], t[-1], -0.5, u.shape[0] - 0.5), interpolation="nearest")
        ticks, labels = _yticks(model, field)
        ax.set_yticks(ticks, labels, fontsize=7)
        ax.set_ylabel(TITLES[field], fontsize=8)
        for k, act in enumerate(trial.acts):
            t0 = k * tm.act
            for (a, b), label in ((tm.grasp, act.grip), (tm.transport, act.transport), (tm.placed, act.placed)):
                if label is not None:
                    ax.axvspan(t0 + a, t0 + b, color="k", alpha=0.06)
    for k, d in enumerate(result.decisions):
        if d.decision.t_decision is not None:
            axes[3].text(d.decision.t_decision, 1, f" act {k} decided", fontsize=7)
    _mark_acts(axes, t, result.act_index)
    t_learn = (len(trial.acts) - 1) * tm.act + tm.planning
    for r in result.reinforcement:
        if r > 0:
            for ax in axes:
                ax.axvspan(t_learn, t_learn + tm.learning, color="gold", alpha=0.15)
            t_learn += tm.learning
        t_learn += tm.gap
    axes[-1].set_xlabel("model time since the sequence's start (s)")
    fig.colorbar(im, ax=axes, shrink=0.4, label="activation u (u_TH = 0)")
    lines = [_act_summary({"act": d.act, "object": d.object, "goal": d.decision.goal, "chain": d.decision.chain,
                           "grip": d.decision.grip, "transport": d.decision.transport, "complete": d.complete})
             for d in result.decisions]
    fig.suptitle(title + "\n" + "\n".join(lines), fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_sequence(outdir: Path) -> list[Path]:
    """The sequence figures from the model: sequence-train (R = 1), then sequence-infer and sequence-order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cognition.sequence import SEQUENCE_EXPERIMENTS, SequenceModel, run_sequence

    outdir.mkdir(parents=True, exist_ok=True)
    model = SequenceModel()
    written = []
    for name, title, planner in (
            ("sequence-train", "A sequence shown in full: red PG + AT to high, then blue FG + BT to low (R = 1)",
             lambda d: 1.0),
            ("sequence-infer", "After it: act 0 seen, act 1's grasp seen (blue, FG), the rest hidden", None),
            ("sequence-order", "After it: act 0 seen, act 1 hidden: decided from the learned order", None)):
        trial = SEQUENCE_EXPERIMENTS[name]
        result = run_sequence(model, trial, planner)
        path = outdir / f"seq_{name.split('-')[1]}.png"
        plot_sequence(plt, model, result, trial, title, path)
        written.append(path)
    return written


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
    vmax = VMAX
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
    """Fig. 3 in PFC preshaped by the task input (both goals, below u_TH): A, a stimulus of 3 UNIT at the
    high goal and one of 2 UNIT at the low goal at once: the high goal's peak stabilises itself and its
    rising inhibition suppresses the low goal, which the same 2 UNIT alone ignites; B, u at the high
    goal's site for a stimulus of 2.5 UNIT with and without preshaping (the goals not part of the task)."""
    lay_model = Model()
    lay, n = lay_model.layout, lay_model.layout.n
    row = lay.row("PFC")
    hi, lo = (int(round(lay.height_to_site(h))) for h in (0.12, 0.0))

    def course(goals, stimuli, seconds=0.3, before=0.5):
        m = Model()
        m.set_task(goals)
        m.step(before)
        ext = m.external_input()
        for label, amplitude in stimuli:
            height = next(g.height for g in goals if g.label == label)
            ext[row] += amplitude * UNIT * gaussian(n, lay.height_to_site(height), m.params.inputs.sigma)
        m.engine.set_external(ext)
        ts, us = [], []
        for _ in range(int(round(seconds / m.params.dt))):
            m.step(m.params.dt)
            ts.append(m.t - before)
            us.append(m.snapshot()["PFC"])
        return np.array(ts), np.array(us)

    t_a, u_a = course(DEFAULT_GOALS, [("high", 3.0), ("low", 2.0)])
    _, u_alone = course(DEFAULT_GOALS, [("low", 2.0)])
    t_pre, u_pre = course(DEFAULT_GOALS, [("high", 2.5)])
    t_rest, u_rest = course((Goal("high", 0.12, 0.0), Goal("low", 0.0, 0.0)), [("high", 2.5)])
    fig, (a, a2, b) = plt.subplots(1, 3, figsize=(15, 4))
    im = a.imshow(u_a.T, aspect="auto", origin="lower", cmap="RdBu_r", vmin=-VMAX, vmax=VMAX,
                  extent=(t_a[0], t_a[-1], -0.5, n - 0.5))
    a.set_yticks([hi, lo], ["high", "low"])
    a.set_xlabel("time since stimulus onset (s)")
    a.set_title("A: PFC preshaped by the task: the stronger stimulus wins", fontsize=9)
    fig.colorbar(im, ax=a, label="u")
    a2.plot(t_a, u_a[:, hi], "-", label="high (3 UNIT)")
    a2.plot(t_a, u_a[:, lo], "--", label="low (2 UNIT), high stimulated too")
    a2.plot(t_a, u_alone[:, lo], ":", label="low (2 UNIT) alone")
    a2.axhline(U_TH, color="grey", lw=0.8)
    a2.set_xlabel("time since stimulus onset (s)")
    a2.set_ylabel("u at the goal's site")
    a2.set_title("A: the rising inhibition suppresses the alternative", fontsize=9)
    a2.legend(fontsize=7)
    b.plot(t_pre, u_pre[:, hi], "-", label="with pre-activation (task input)")
    b.plot(t_rest, u_rest[:, hi], "--", label="without pre-activation")
    b.axhline(U_TH, color="grey", lw=0.8)
    b.set_xlabel("time since stimulus onset (s)")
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


def memory_decision_times(counts=((4, 1), (2, 1), (1, 1), (1, 2), (1, 4))) -> list[tuple[float, float, float]]:
    """(p(low) memorized, t_decision of FG alone -> low, of PG alone -> high) after training, for each
    memory of (low, high) experiences: the task input's goal probabilities set how fast a goal is inferred."""
    model = Model()
    train(model)
    links = {name: (w.p.copy(), w.q.copy(), w.c.copy()) for name, w in model.weights.items()}
    out = []
    for n_low, n_high in counts:
        model.goal_counts = {"low": float(n_low), "high": float(n_high)}
        for name, (p, q, c) in links.items():
            model.weights[name].set_terms(p, q, c)
        p_low = next(g.probability for g in model.remembered(DEFAULT_GOALS) if g.label == "low")
        t_fg = run_trial(model, EXPERIMENTS["infer-goal"]).decision.t_decision
        t_pg = run_trial(model, Trial("PG", None, None)).decision.t_decision
        out.append((p_low, t_fg, t_pg))
    return out


def plot_memory(plt, path: Path) -> None:
    rows = memory_decision_times()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    p = [r[0] for r in rows]
    ax.plot(p, [r[1] - 0.3 for r in rows], "o-", label="FG seen: low goal, FG + BT")
    ax.plot(p, [r[2] - 0.3 for r in rows], "s--", label="PG seen: high goal, PG + AT")
    ax.set_xlabel("p(low) memorized by the task input")
    ax.set_ylabel("decision time after the grasp (s)")
    ax.set_title("memorized goal probabilities: a less expected goal is inferred later", fontsize=9)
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
    plot_memory(plt, outdir / "goal_memory.png")
    written.append(outdir / "goal_memory.png")
    return written + render_sequence(outdir)


def run(args: argparse.Namespace) -> int:
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:
        print("mirrorfield figures: matplotlib is not installed (pip install matplotlib)", file=sys.stderr)
        return 2
    if args.run is not None:
        try:
            written = render_run(args.run, args.outdir)
        except (OSError, ValueError) as exc:
            print(f"mirrorfield figures: {exc}", file=sys.stderr)
            return 2
        written.append(args.outdir / "fig3_competition_preshaping.png")
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        plot_fig3(plt, written[-1])
    elif getattr(args, "sequence", False):
        written = render_sequence(args.outdir)
    else:
        written = render(args.outdir)
    for path in written:
        print(path)
    return 0
