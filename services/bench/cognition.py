"""`mirrorfield bench cognition`: the fast stacked field engine against a naive numpy implementation.

Both step the whole architecture (7 fields, all couplings, a learning window open so Eq. 3 runs too) from
the same state in the same process. Times are the best of several repetitions, the two taking turns (the
machine is shared; the minimum is the least disturbed figure). Anchor: a C++ DNF simulator's 10.7 ns per site-step
(PLATFORM.md); target speed-up over the naive implementation >= 5.
"""

from __future__ import annotations

import os
import time

from cognition.layout import FIELDS
from cognition.model import Model
from cognition.reference import Reference
from cognition.trials import DEFAULT_GOALS, EXPERIMENTS, TrialTiming, train

TARGET_NS_PER_SITE_STEP = 10.7
TARGET_SPEEDUP = 5.0


def _prepared_model() -> Model:
    """A trained model observing a full grip with the task and cue on (every coupling carries input)."""
    model = Model()
    train(model)
    model.reset_activity()
    model.set_task(DEFAULT_GOALS)
    model.set_cue("red")
    model.set_grip("FG")
    model.step(0.3)
    return model


def _interleaved_best(runs: dict, steps: dict, repeats: int) -> dict[str, float]:
    """Best us/step of each run, the runs taking turns (so a load spike on the shared machine hits both)."""
    best = {name: float("inf") for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            t0 = time.perf_counter()
            run(steps[name])
            best[name] = min(best[name], (time.perf_counter() - t0) / steps[name] * 1e6)
    return best


def _decision_wall_ms(model: Model) -> tuple[float, float]:
    """Wall time (ms) of experiment 2 from the grasp being seen to a complete decision, and its model time."""
    timing = TrialTiming()
    model.reset_activity()
    model.set_task(DEFAULT_GOALS)
    model.set_cue("red")
    model.step(timing.grasp[0])
    t0_model = model.t
    t0 = time.perf_counter()
    model.set_grip(EXPERIMENTS["infer-goal"].grip)
    while not model.decision().complete:
        model.step(model.params.dt)
        if model.t - t0_model > 2.0:
            raise RuntimeError("experiment 2 reached no decision within 2 s of model time")
    return (time.perf_counter() - t0) * 1e3, model.t - t0_model


def measure(quick: bool = False) -> dict:
    # one learning window of repeats x steps x dt of model time (1.5 s: weights grow, as in a long window)
    steps, ref_steps, repeats = (100, 10, 5) if quick else (100, 20, 15)
    model = _prepared_model()
    reference = Reference(model)
    model.set_reinforcement(1.0)
    reference.set_reinforcement(1.0)
    dt = model.params.dt
    best = _interleaved_best({"fast": lambda n: model.step(n * dt), "naive": reference.step},
                             {"fast": steps, "naive": ref_steps}, repeats)
    fast, naive = best["fast"], best["naive"]
    model.set_reinforcement(0.0)
    sites = len(FIELDS) * model.layout.n
    trained = Model()
    train(trained)
    wall_ms = min(_decision_wall_ms(trained)[0] for _ in range(repeats))
    _, t_model = _decision_wall_ms(trained)
    ns = fast * 1e3 / sites
    return {
        "us_per_step": round(fast, 2),
        "sites": sites,
        "ns_per_site_step": round(ns, 1),
        "reference_us_per_step": round(naive, 1),
        "speedup_vs_reference": round(naive / fast, 2),
        "decision_wall_ms": round(wall_ms, 2),
        "decision_model_s": round(t_model, 3),
        "fields": len(FIELDS),
        "sites_per_field": model.layout.n,
        "dt_s": dt,
        "dtype": str(model.engine.dtype),
        "target_ns_per_site_step": TARGET_NS_PER_SITE_STEP,
        "target_speedup": TARGET_SPEEDUP,
        "meets_ns_target": ns <= TARGET_NS_PER_SITE_STEP,
        "meets_speedup_target": naive / fast >= TARGET_SPEEDUP,
        "load_avg_1min": round(os.getloadavg()[0], 2),
    }
