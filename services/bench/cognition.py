"""`mirrorfield bench cognition`: the fast stacked field engine against a naive numpy implementation.

Both step the whole architecture (7 fields, all couplings, a learning window open so Eq. 3 runs too) from
the same state in the same process. Times are the best of several repetitions, the two taking turns (the
machine is shared; the minimum is the least disturbed figure). Anchor: a C++ DNF simulator's 10.7 ns per site-step
(PLATFORM.md); target speed-up over the naive implementation >= 5.

The batched engine (cognition.batch, one (B, fields, n) array for B parameter sets, stepped in chunks of
cognition.batch.CHUNK sets) is timed on `batch` = 256 sets drawn from the joint +-15 % box of the operating
parameters, trained links and the same inputs, 50 steps per repetition (a step() of many dt, as a trial
makes): `batched_ns_per_site_step` (and `batched_us_per_step`) is the process's CPU time (target <= 5 at batch >= 256; on the shared
machine the wall figure, `batched_wall_ns_per_site_step`, mostly measures how often the process was
scheduled). `batched_unchunked_ns_per_site_step` times the same batch as one chunk (its element-axis
products still in blocks of cognition.batch.BLAS_BLOCK, so that OpenBLAS stays on one thread), the
repetitions taking turns with the chunked run (the anchor: its ratio is `batched_chunk_speedup`).
Measured on the shared 2-core machine (2026-12-15, never quiet that evening): this bench gave 4.59 / 4.52 /
4.12 CPU ns per site-step in three runs under load 4-6; with this bench's timing, the engine before the
readout watch, ROWS and ALIGN (cognition.batch) taking turns in one process gave 6.12 against 4.41 (load
3.0). From one saved state (identical work), 12 repetitions: ratio 0.73 in the steady state, 0.63 in the
window right after the grasp is seen, where most labels change.
`batched_matches_single` runs a training demonstration and experiment 2 on a batch of 4 sets (in chunks of
2) and on one single Model per set (the oracle, both in float64: a sampled set can hold a peak whose
plateau is two sites wide, and float32 rounding alone then decides on which site it settles) and says
whether every decision agrees, every crossing time within 2 dt and the fields within 3 % of max |u| (the
learning refresh falls on a fixed 10-step grid in the batch, at crossings too in the single model).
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
TARGET_BATCHED_NS = 5.0
BATCH = 256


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


def _batched(quick: bool) -> dict:
    """Batched ns per site-step at BATCH parameter sets, and the oracle check against single models."""
    import numpy as np

    from cognition.batch import CHUNK, BatchModel
    from cognition.params import ModelParams
    from cognition.sweep import OPERATING, run_batch_trial, sample

    batch = 32 if quick else BATCH
    _, params = sample(ModelParams(), OPERATING, 0.15, batch, seed=0)
    single = Model()
    train(single)
    runs = {}
    for name, chunk in (("chunked", CHUNK), ("unchunked", batch)):
        bm = BatchModel(params, chunk=chunk)
        bm.load_links(single)
        bm.set_task(DEFAULT_GOALS)
        bm.set_cue("red")
        bm.set_grip("FG")
        bm.step(0.02)
        runs[name] = bm
    steps, repeats = (10, 2) if quick else (50, 5)
    wall = {name: float("inf") for name in runs}
    cpu = {name: float("inf") for name in runs}
    for _ in range(repeats):
        for name, bm in runs.items():                     # taking turns: a load spike hits both
            t0, c0 = time.perf_counter(), time.process_time()
            bm.step(steps * bm.dt)
            wall[name] = min(wall[name], (time.perf_counter() - t0) / steps)
            cpu[name] = min(cpu[name], (time.process_time() - c0) / steps)
    bm = runs["chunked"]
    site_steps = batch * len(FIELDS) * bm.n
    ns, wall_ns = cpu["chunked"] * 1e9 / site_steps, wall["chunked"] * 1e9 / site_steps
    oracle = params[:2 if quick else 4]
    ob = BatchModel(oracle, dtype=np.float64, chunk=2)
    models = [Model(p, dtype=np.float64) for p in oracle]
    from cognition.trials import Trial, always, run_trial

    matches = True
    for trial, learn in ((Trial("PG", "AT", "high"), True), (EXPERIMENTS["infer-goal"], False)):
        bt = run_batch_trial(ob, trial, reinforce=learn)
        for b, m in enumerate(models):
            r = run_trial(m, trial, always(1.0) if learn else None)
            for cat in ("goal", "grip", "transport", "chain"):
                i = bt.labels[cat][b]
                matches &= (ob._pops[cat][i] if i >= 0 else None) == getattr(r.decision, cat)
                t = getattr(r.decision, f"t_{cat}")
                matches &= t is None or bool(abs(bt.times[cat][b] - t) <= 2 * ob.dt + 1e-9)
            matches &= bool(np.abs(bt.u_end[b] - r.history[-1]).max() <= 0.03 * np.abs(r.history[-1]).max())
    return {"batch": batch, "batched_chunk": CHUNK, "batched_us_per_step": round(cpu["chunked"] * 1e6, 1),
            "batched_ns_per_site_step": round(ns, 2), "batched_cpu_ns_per_site_step": round(ns, 2),
            "batched_wall_ns_per_site_step": round(wall_ns, 2),
            "batched_unchunked_ns_per_site_step": round(cpu["unchunked"] * 1e9 / site_steps, 2),
            "batched_chunk_speedup": round(cpu["unchunked"] / cpu["chunked"], 2),
            "target_batched_ns_per_site_step": TARGET_BATCHED_NS, "meets_batched_target": ns <= TARGET_BATCHED_NS,
            "batched_matches_single": bool(matches), "batched_oracle_dtype": "float64",
            "batched_oracle_tolerance": "decisions equal, crossing times within 2 dt, fields within 3 % of max |u|",
            "batched_dtype": str(bm.dtype)}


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
        **_batched(quick),
        "load_avg_1min": round(os.getloadavg()[0], 2),
    }
