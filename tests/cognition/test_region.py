"""The operating region's edges, pinned: where the paper's experiments hold and which check fails outside.

Measured with `mirrorfield sweep --around 0.25` and `--box 0.15 --samples 1000` (cognition.sweep.evaluate
on the batched engine; inputs and couplings normalised to each field's own scales, cognition.scales);
every case here is one element of one batch, so the whole file is one batched run. A parameter set
outside the region fails a named check; one that leaves the bistable regime is reported by the regime
check ("bistable", with its reason) and counted apart from experiment failures (summarise).
"""

from dataclasses import replace

import numpy as np
import pytest

from cognition.batch import get_param
from cognition.params import UNIT, ModelParams
from cognition.scales import effective
from cognition.sweep import CHECKS, PAPER_CHECKS, evaluate, noise_for_spread, summarise, with_param

BASE = ModelParams()


def _at(name: str, factor: float) -> ModelParams:
    return with_param(BASE, name, get_param(BASE, name) * factor)


def _task_times(p: ModelParams, factor: float) -> ModelParams:
    """p as it enters Eq. 1 (cognition.scales.effective) with the task input times `factor`, entered as it
    stands (its own fields as the reference): what another rule for the task input would give."""
    e = effective([p])[0]
    return replace(e, inputs=replace(e.inputs, a_task=e.inputs.a_task * factor), reference=e.fields)


def _joint(**factors: float) -> ModelParams:
    p = BASE
    for name, factor in factors.items():
        p = with_param(p, name, get_param(BASE, name) * factor)
    return p


# (id, parameter set, the check that must fail, or None where every check passes); BASE is the shipped set,
# A = 3.3 UNIT with the numbers written at A = 3.0 (cognition.params.WRITTEN_AT)
CASES = [
    ("shipped", BASE, None),
    # inside: +-25 % alone, where the threshold distance moves 2.3:1 (h) or the peak changes (beta)
    ("h*0.8", _at("fields.h", 0.8), None),
    ("beta*0.75", _at("fields.beta", 0.75), None),
    ("theta1*0.75", _at("fields.theta1", 0.75), None),
    ("w_sts_pf*0.6", _at("couplings.w_sts_pf", 0.6), None),
    ("gain_cue_pfc*1.25", _at("couplings.gain_cue_pfc", 1.25), None),
    ("eta*0.75", _at("learning.eta", 0.75), None),
    ("gain_pfc_pf*0.75", _at("couplings.gain_pfc_pf", 0.75), None),
    # inside, in the joint box: a shallow sigmoid with low A that makes a preshaped goal leak (learned
    # links normalised to the leak too, cognition.scales.PRESHAPED)
    ("leaky preshape", _joint(**{"fields.beta": 0.87, "fields.a_exc": 0.88, "learning.eta": 1.1}), None),
    # the open end: the paper's checks hold, a goal seen late no longer displaces the inferred one
    ("narrow held peak", _joint(**{"fields.sigma_exc": 0.85, "fields.w_inhib": 1.08, "couplings.w_sts_pf": 1.14}),
     "late"),
    ("A*1.25", _at("fields.a_exc", 1.25), "late"),
    ("w_sts_pf*1.25", _at("couplings.w_sts_pf", 1.25), "late"),
    ("w_sts_pf*2", _at("couplings.w_sts_pf", 2.0), "late"),       # at A = 3.0 1.5x let one primitive decide
    ("gain_pfc_pf*0.5", _at("couplings.gain_pfc_pf", 0.5), "late"),
    ("h*1.25", _at("fields.h", 1.25), "late"),
    ("h*1.8", _at("fields.h", 1.8), "late"),                        # at A = 3.0 1.6x left the regime
    # outside, in the regime: an experiment fails
    ("w_sts_pf*5", _at("couplings.w_sts_pf", 5.0), "train"),        # one primitive decides a chain
    ("gain_cue_pfc*2", _at("couplings.gain_cue_pfc", 2.0), "train"),  # one pairing lets the colour decide
    ("eta*0.5", _at("learning.eta", 0.5), "cue"),                     # three pairings no longer decide
    ("h*0.75", _at("fields.h", 0.75), "fig3b"),   # rest nearer u_TH: the speed-up ratio 0.504 (0.491 at A = 3.0)
    ("h*0.6", _at("fields.h", 0.6), "fig3b"),                         # rest so near u_TH: no speed-up
    # h*0.75 is the edge itself: the plain PFC ignites about 1 UNIT below u_TH, so the task input has a
    # window of a few per cent between Fig. 3B's head start (x1.0 misses it) and a preshaped goal so near
    # ignition that its learned chain ignites from the task input (x1.1; measured: x1.01-1.06 pass,
    # x1.07 fails); a task input that kept its share of -h (x1.24) would cross T: the regime check fails
    ("h*0.75 task x1.03", _task_times(_at("fields.h", 0.75), 1.03), "late"),
    ("h*0.75 task x1.1", _task_times(_at("fields.h", 0.75), 1.1), "quiet"),
    ("h*0.75 task x1.24", _task_times(_at("fields.h", 0.75), 1.24), "bistable"),
    # outside the bistable regime: the regime check says so, and why
    ("A*0.65", _at("fields.a_exc", 0.65), "bistable"),               # no bump at all (Amari)
    ("A*0.75", _at("fields.a_exc", 0.75), "bistable"),               # the gated layers hold no peak
    ("h=-0.5", with_param(BASE, "fields.h", -0.5 * UNIT), "bistable"),  # the plain field ignites at rest
    ("h*2", _at("fields.h", 2.0), "bistable"),                       # the gated layers hold no peak
]
OUT_OF_REGIME = {"A*0.65": "Amari", "A*0.75": "no self-sustained peak", "h=-0.5": "ignites at rest",
                 "h*2": "no self-sustained peak", "h*0.75 task x1.24": "the task input alone"}
NOISE_SEEDS = 3


@pytest.fixture(scope="module")
def results():
    noisy = [BASE.with_(noise=noise_for_spread(0.25, BASE.fields.tau))] * NOISE_SEEDS
    return evaluate([p for _, p, _ in CASES] + noisy, seed=3)


@pytest.mark.parametrize("index", range(len(CASES)), ids=[c[0] for c in CASES])
def test_region_edges(results, index):
    name, _, failing = CASES[index]
    fails = [c for c in CHECKS if not results[c][index]]
    if failing is None:
        assert fails == [], name
    elif failing == "late":
        assert fails == ["late"], name
        assert all(results[c][index] for c in PAPER_CHECKS)
    else:
        assert failing in fails, (name, fails)
        assert ("bistable" in fails) == (name in OUT_OF_REGIME), (name, fails)


def test_the_regime_check_names_why_a_set_leaves_the_bistable_regime(results):
    for index, (name, _, _) in enumerate(CASES):
        why = results["regime"][index]
        if name in OUT_OF_REGIME:
            assert OUT_OF_REGIME[name] in why, (name, why)
        else:
            assert why == "", (name, why)


def test_the_sweep_counts_regime_failures_apart_from_experiment_failures(results):
    n = len(CASES)
    part = {c: results[c][:n] for c in (*CHECKS, "regime")}
    s = summarise(part)
    assert s["out_of_regime"] == pytest.approx(len(OUT_OF_REGIME) / n)
    failing_in_regime = sum(1 for _, _, f in CASES if f is not None and f != "bistable")
    assert s["experiment_failures"] == pytest.approx(failing_in_regime / n)
    assert s["pass"] == pytest.approx(sum(1 for _, _, f in CASES if f is None) / n)
    assert s["paper"] == pytest.approx((sum(1 for _, _, f in CASES if f in (None, "late"))) / n)


def test_field_noise_of_spread_025_keeps_every_experiment(results):
    # `mirrorfield sweep --noise 0.25 --seeds 64` passes in every seed; here a few, in the same batch
    assert np.all(results["all"][len(CASES):])
