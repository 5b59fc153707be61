"""The paper's experiments as pass/fail checks over a batch of parameter sets (cognition.batch).

`evaluate(params)` runs, for every parameter set at once: Fig. 3A (competition in STS), Fig. 3B
(preshaping speeds the suprathreshold response), the two training demonstrations, the task input alone
(nothing may ignite), experiments 1-3, a goal seen late (after another was inferred from the grasp) that
still overrides ("late", tests/cognition/test_experiments.py), and the cue experiment; it returns one boolean per check and
element. Each check is the specification its test in tests/cognition/test_experiments.py states for
the shipped parameters. `perturb`, `grid` and `sample` build the parameter sets of a sweep.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from cognition.batch import BatchModel, get_param
from cognition.layout import FIELDS, gaussian
from cognition.model import Goal
from cognition.params import U_TH, ModelParams
from cognition.trials import DEFAULT_GOALS, EXPERIMENTS, Trial

CUE_REPETITIONS = 3
"""The cue experiment trains red -> high and blue -> low this many times (cognition.trials.CUE_TRAINING)."""

CHECKS = ("bistable", "fig3a", "fig3b", "train", "quiet", "exp1", "exp2", "exp3", "late", "cue")
"""Every check of `evaluate`, in the order it reports them ("bistable" is the regime check)."""

EXPERIMENT_CHECKS = tuple(c for c in CHECKS if c != "bistable")
"""The behaviour checks: a set that passes the regime check but fails one of these is an experiment
failure; a set outside the bistable regime is counted apart (`summarise`)."""

PAPER_CHECKS = ("fig3a", "fig3b", "train", "quiet", "exp1", "exp2", "exp3", "cue")
"""The behaviours issue 12's operating region names (Fig. 3A/B, training, experiments 1-3, the cue);
"late" (a goal seen after another was inferred still overrides) is reported beside them."""


def summarise(res: dict[str, np.ndarray]) -> dict[str, float]:
    """Fractions over the elements of an evaluate() result, regime failures apart from experiment ones:
    out_of_regime (the regime check fails), experiment_failures (in the regime, some behaviour check
    fails), pass (every check, "all"), paper (in the regime and every PAPER_CHECKS check), and each check."""
    ok = np.asarray(res["bistable"], bool)
    n = max(1, len(ok))
    paper = ok & np.logical_and.reduce([res[c] for c in PAPER_CHECKS])
    every = ok & np.logical_and.reduce([res[c] for c in EXPERIMENT_CHECKS])
    out = {"out_of_regime": float((~ok).sum() / n), "experiment_failures": float((ok & ~every).sum() / n),
           "pass": float(every.sum() / n), "paper": float(paper.sum() / n)}
    out.update({c: float(np.mean(res[c])) for c in CHECKS})
    return out

OPERATING = ("fields.h", "fields.beta", "fields.theta1", "fields.a_exc", "fields.sigma_exc", "fields.w_inhib",
             "couplings.w_sts_pf", "couplings.w_pf_f5", "couplings.gain_pfc_pf", "couplings.gain_pf_pfc",
             "couplings.gain_cue_pfc", "learning.eta")
"""The parameters whose neighbourhood defines the operating region (issue 12: each +-25 % alone)."""

ALIASES = {"h": "fields.h", "beta": "fields.beta", "theta1": "fields.theta1", "theta2": "fields.theta2",
           "tau": "fields.tau", "A": "fields.a_exc", "a_exc": "fields.a_exc", "sigma": "fields.sigma_exc",
           "sigma_exc": "fields.sigma_exc", "w_inhib": "fields.w_inhib", "eta": "learning.eta",
           "tau_s": "learning.tau_s"}


def resolve(name: str) -> str:
    """A parameter's dotted name from a short one ('h', 'w_sts_pf', 'inputs.a_task' ...); KeyError if none."""
    if name in ALIASES:
        return ALIASES[name]
    if "." in name:
        get_param(ModelParams(), name)
        return name
    for group in ("fields", "couplings", "learning", "inputs"):
        if hasattr(getattr(ModelParams(), group), name):
            return f"{group}.{name}"
    if name == "noise":
        return name
    raise KeyError(f"unknown parameter {name!r}")


def with_param(p: ModelParams, dotted: str, value: float) -> ModelParams:
    """A copy of p with one (dotted) parameter replaced."""
    if "." not in dotted:
        return replace(p, **{dotted: value})
    group, name = dotted.split(".")
    return replace(p, **{group: replace(getattr(p, group), **{name: value})})


def noise_for_spread(spread: float, tau: float) -> float:
    """Noise amplitude (ModelParams.noise) whose stationary spread about the resting level is `spread`:
    the engine adds (noise / tau) dW to du, and that Ornstein-Uhlenbeck process about the rest state,
    du = -(u - h) dt / tau + (noise / tau) dW, has stationary standard deviation noise / sqrt(2 tau)."""
    return float(spread) * math.sqrt(2.0 * float(tau))


def perturb(base: ModelParams, names: Sequence[str], fraction: float) -> list[tuple[str, ModelParams]]:
    """One parameter at a time at (1 - fraction) and (1 + fraction) of its value."""
    out = []
    for name in names:
        v = float(get_param(base, name))
        for f in (1.0 - fraction, 1.0 + fraction):
            out.append((f"{name}={v * f:.4g}", with_param(base, name, v * f)))
    return out


def sample(base: ModelParams, names: Sequence[str], fraction: float, count: int,
           seed: int = 0) -> tuple[np.ndarray, list[ModelParams]]:
    """`count` points drawn uniformly from the joint box value * [1 - fraction, 1 + fraction] of `names`."""
    rng = np.random.default_rng(seed)
    factors = rng.uniform(1.0 - fraction, 1.0 + fraction, size=(count, len(names)))
    out = []
    for row in factors:
        p = base
        for name, f in zip(names, row):
            p = with_param(p, name, float(get_param(base, name)) * f)
        out.append(p)
    return factors, out


@dataclass
class BatchTrial:
    """What a batched trial decided per element (label index arrays, -1 where none) and its end state."""

    labels: dict[str, np.ndarray]
    times: dict[str, np.ndarray]       # s from the trial's start, nan where none
    complete: np.ndarray
    end_above: np.ndarray              # (B, populations) above u_TH at the end of the trial
    u_end: np.ndarray                  # (B, fields, n)


def run_batch_trial(bm: BatchModel, trial: Trial, reinforce: bool = False) -> BatchTrial:
    """cognition.trials.run_trial for every element: the same schedule; R = 1 where the decision is complete."""
    bm.reset_activity()
    bm.set_task(trial.goals, bm.remembered(trial.goals) if trial.memorized else None)
    bm.set_cue(trial.colour)
    t0 = bm.t
    ev = []
    tm = trial.timing
    if trial.grip is not None:
        ev += [(tm.grasp[0], bm.set_grip, trial.grip), (tm.grasp[1], bm.set_grip, None)]
    if trial.transport is not None:
        ev += [(tm.transport[0], bm.set_transport, trial.transport), (tm.transport[1], bm.set_transport, None)]
    if trial.placed is not None:
        start, end = (tm.grasp[0], tm.placed[1]) if trial.goal_with_grasp else tm.placed
        ev += [(start, bm.set_placed, trial.placed), (end, bm.set_placed, None)]

    def advance_to(t_rel: float) -> None:
        steps = int(round((t_rel - (bm.t - t0)) / bm.dt))
        if steps > 0:
            bm.step(steps * bm.dt)

    for t_ev, setter, value in sorted(ev, key=lambda e: e[0]):
        advance_to(t_ev)
        setter(value)
    advance_to(tm.planning)
    labels = {c: v.copy() for c, v in bm.labels.items()}
    times = {c: v - t0 for c, v in bm.times.items()}
    complete = bm.complete()
    if reinforce:
        bm.set_reinforcement(complete.astype(float))
        advance_to(tm.planning + tm.learning)
        bm.set_reinforcement(0.0)
    return BatchTrial(labels, times, complete, bm.above(), bm.u)


def _is(bt: BatchTrial, bm: BatchModel, **want) -> np.ndarray:
    ok = np.ones(bm.B, bool)
    for cat, label in want.items():
        ok &= bm.label_index(cat, label) == bt.labels[cat]
    return ok


def _peaks_exactly(bm: BatchModel, bt: BatchTrial, **want) -> np.ndarray:
    """At the end of the trial each named category holds exactly the wanted population above u_TH."""
    ok = np.ones(bm.B, bool)
    for cat, label in want.items():
        sl = bm._slices[cat]
        expect = np.array([p == label for p in bm._pops[cat]])
        ok &= np.all(bt.end_above[:, sl] == expect, axis=1)
    return ok


def _link(bm: BatchModel, goal: str, chain: str) -> np.ndarray:
    lay = bm.layout
    height = next(g.height for g in DEFAULT_GOALS if g.label == goal)
    a = bm.dense("PFC-PF")
    return a[:, int(round(lay.centre("PF", chain))), int(round(lay.height_to_site(height)))]


def _fig3a(params: list[ModelParams], seed: int) -> np.ndarray:
    """STS grip layer: PG seen with confidence 1 and FG with 0.5 at once -> one PG peak that outlasts the
    input, FG below u_TH; FG at 0.5 alone ignites (so the competition, not weakness, suppresses it)."""
    out = []
    for both in (True, False):
        bm = BatchModel(params, seed)
        lay, n = bm.layout, bm.n
        ip = bm.inp
        strength = ip["a_vis"] * (ip["evidence_floor"] + (1 - ip["evidence_floor"]) * 0.5)
        ext = np.zeros((bm.B, len(FIELDS), n))
        sig = ip["sigma"]
        for b in range(bm.B):
            g = gaussian(n, lay.centre("STS_G", "FG"), sig[b]) * strength[b]
            if both:
                g = g + ip["a_vis"][b] * gaussian(n, lay.centre("STS_G", "PG"), sig[b])
            ext[b, lay.row("STS_G")] = g
        bm.set_external(ext)
        bm.step(0.3)
        bm.set_external(np.zeros_like(ext))
        bm.step(0.5)
        u = bm.u[:, lay.row("STS_G")]
        half = n // 2
        out.append((u[:, :half].max(axis=1), u[:, half:].max(axis=1)))
    (pg_both, fg_both), (_, fg_alone) = out
    return (pg_both > U_TH) & (fg_both < U_TH) & (fg_alone > U_TH)


FIG3B_SPEEDUP = 0.5
"""Fig. 3B passes when the preshaped goal crosses u_TH in under this fraction of the time from rest."""


def _fig3b(params: list[ModelParams], seed: int) -> np.ndarray:
    """PFC: the placed object seen with confidence 0.3 reaches u_TH in under half the time (FIG3B_SPEEDUP)
    when the task input preshapes its goal than from rest (the goal not part of the task)."""
    times = []
    for goals in (DEFAULT_GOALS, (Goal("high", 0.12, 0.0),)):
        bm = BatchModel(params, seed)
        bm.set_task(goals)
        bm.step(0.5)
        bm.set_placed("high", 0.3)
        site = int(round(bm.layout.height_to_site(0.12)))
        row = bm.layout.row("PFC")
        t = np.full(bm.B, np.inf)
        before = bm.u[:, row, site]
        for i in range(500):
            bm.step(bm.dt)
            now = bm.u[:, row, site]
            crossed = (now > U_TH) & np.isinf(t)
            # the crossing time interpolated within the step: a strong input crosses in a few dt, and
            # whole steps would quantise the ratio (2 steps against 5 is 0.4, 3 against 5 already 0.6)
            t[crossed] = (i + (U_TH - before[crossed]) / (now[crossed] - before[crossed])) * bm.dt
            before = now
            if np.isfinite(t).all():
                break
        times.append(t)
    return times[0] < FIG3B_SPEEDUP * times[1]


def evaluate(params: Sequence[ModelParams], seed: int = 0) -> dict[str, np.ndarray]:
    """Every check of CHECKS for every parameter set: {check: (B,) bool}, plus "all", and "regime": why
    each set leaves the bistable regime ("" where it does not; cognition.amari.regime_batch)."""
    params = list(params)
    res: dict[str, np.ndarray] = {}
    naive = BatchModel(params, seed)
    res["bistable"] = naive.bistable.copy()
    res["regime"] = np.array(["; ".join(r.reasons) for r in naive.regime], dtype=object)   # why not
    res["fig3a"] = _fig3a(params, seed)
    res["fig3b"] = _fig3b(params, seed)
    e1 = run_batch_trial(naive, EXPERIMENTS["copy-means"])
    res["exp1"] = _is(e1, naive, grip="PG", transport="AT", goal="high", chain="PG-AT")
    bm = BatchModel(params, seed)
    d1 = run_batch_trial(bm, Trial("PG", "AT", "high"), reinforce=True)
    d2 = run_batch_trial(bm, Trial("FG", "BT", "low"), reinforce=True)
    train = (_peaks_exactly(bm, d1, chain="PG-AT", grip="PG", transport="AT", goal="high")
             & _peaks_exactly(bm, d2, chain="FG-BT", grip="FG", transport="BT", goal="low"))
    hi, lo = _link(bm, "high", "PG-AT"), _link(bm, "low", "FG-BT")
    train &= (hi > 0.5) & (lo > 0.5) & (_link(bm, "high", "FG-BT") < 0.2 * hi) & (_link(bm, "low", "PG-AT") < 0.2 * lo)
    res["train"] = train
    q = run_batch_trial(bm, Trial(None, None, None))
    lay = bm.layout
    res["quiet"] = (q.u_end[:, lay.row("PF")].max(axis=1) < U_TH) & (q.u_end[:, lay.row("PFC")].max(axis=1) < U_TH)
    e2 = run_batch_trial(bm, EXPERIMENTS["infer-goal"])
    res["exp2"] = (_is(e2, bm, chain="FG-BT", goal="low", grip="FG", transport="BT")
                   & (e2.times["chain"] <= e2.times["goal"]))
    e3 = run_batch_trial(bm, EXPERIMENTS["goal-override"])
    res["exp3"] = _is(e3, bm, goal="high", grip="PG", transport="AT")
    late = np.ones(len(params), bool)
    for grip, goal, means in (("FG", "high", ("PG", "AT")), ("PG", "low", ("FG", "BT"))):
        lt = run_batch_trial(bm, Trial(grip, None, goal))
        late &= (_peaks_exactly(bm, lt, goal=goal, grip=means[0], transport=means[1],
                                chain=f"{means[0]}-{means[1]}")
                 & (lt.times["goal"] > Trial().timing.placed[0]))
    res["late"] = late
    cue_model = BatchModel(params, seed)
    for _ in range(CUE_REPETITIONS):
        run_batch_trial(cue_model, Trial("PG", "AT", "high", colour="red"), reinforce=True)
        run_batch_trial(cue_model, Trial("FG", "BT", "low", colour="blue"), reinforce=True)
    cue = np.ones(len(params), bool)
    for colour, want in (("red", ("high", "PG", "AT")), ("blue", ("low", "FG", "BT"))):
        c = run_batch_trial(cue_model, Trial(None, None, None, colour=colour))
        cue &= _is(c, cue_model, goal=want[0], grip=want[1], transport=want[2])
    res["cue"] = cue
    res["all"] = np.logical_and.reduce([res[c] for c in CHECKS])
    return res
