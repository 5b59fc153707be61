"""`mirrorfield bench sequence`: the sequence dynamics (issue 16) measured on the cognition package alone.

Figures: how long after its done signal each field's peak of the done act falls below u_TH, and how long
after it the hidden act of sequence-order is decided (model time); the one-at-a-time +-25 % sets of
every SequenceParams number that keep every sequence check (cognition.sequence.sequence_checks); the
noise seeds that keep them at a stationary spread of 0.25 (the level the single-act region is pinned at)
and 0.5. Anchor: the wall time of one sequence-train on this machine. `--quick`: the defaults only.
"""

from __future__ import annotations

import time
from dataclasses import fields, replace

import numpy as np

from cognition.layout import FIELDS
from cognition.params import U_TH, ModelParams
from cognition.sequence import (SEQUENCE_EXPERIMENTS, SequenceModel, SequenceParams, run_sequence,
                                sequence_checks, train_sequence)
from cognition.sweep import noise_for_spread


def forgetting_times() -> dict[str, float | None]:
    """Per field: seconds from act 0's done signal (sequence-order) until its peaks are all below u_TH."""
    model = SequenceModel()
    train_sequence(model)
    r = run_sequence(model, SEQUENCE_EXPERIMENTS["sequence-order"], record_every=0.005)
    i_done = int(np.argmax(r.act_index >= 1))
    t_done = r.times[i_done]
    before = r.history[i_done - 1] > U_TH                     # the done act's sites above threshold
    out: dict[str, float | None] = {}
    for k, name in enumerate(FIELDS):
        sites = before[k]
        if not sites.any():
            continue
        later = r.history[i_done:, k][:, sites].max(axis=1)
        below = np.flatnonzero(later <= U_TH)
        out[name] = round(float(r.times[i_done + below[0]] - t_done), 3) if len(below) else None
    d = r.decisions[1].decision
    out["hidden act decided after"] = None if d.t_decision is None else round(float(d.t_decision - t_done), 3)
    return out


def measure(quick: bool = False) -> dict:
    t = time.perf_counter()
    train_sequence(SequenceModel())
    anchor = time.perf_counter() - t
    figures: dict = {"anchor: one sequence-train (s wall)": round(anchor, 3),
                     "forgetting after done (s model)": forgetting_times(),
                     "default checks": sequence_checks()}
    if not quick:
        base, held, failed = SequenceParams(), 0, []
        names = [f.name for f in fields(SequenceParams) if f.name != "chunk"]
        for name in names:
            for scale in (0.75, 1.25):
                ok = sequence_checks(sequence=replace(base, **{name: getattr(base, name) * scale}))
                if all(ok.values()):
                    held += 1
                else:
                    failed.append(f"{name} x{scale}: {[k for k, v in ok.items() if not v]}")
        figures["+-25 % one at a time: sets holding every check"] = f"{held} of {2 * len(names)}"
        figures["+-25 % failures"] = failed
        seeds = 6
        for spread in (0.25, 0.5):
            passed = sum(all(sequence_checks(ModelParams(noise=noise_for_spread(spread, 0.02), seed=s)).values())
                         for s in range(seeds))
            figures[f"noise spread {spread}: seeds holding every check"] = f"{passed} of {seeds}"
    return figures
