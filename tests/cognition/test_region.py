"""The operating region's edges, pinned: where the paper's experiments hold and which check fails outside.

Measured with `mirrorfield sweep --around 0.25` (cognition.sweep.evaluate on the batched engine); every
case here is one element of one batch, so the whole file is one batched run. A parameter set outside the
region fails a named check (the regime check "bistable" where it leaves the bistable regime).
"""

import numpy as np
import pytest

from cognition.batch import get_param
from cognition.params import ModelParams
from cognition.sweep import CHECKS, evaluate, noise_for_spread, with_param

BASE = ModelParams()


def _at(name: str, factor: float) -> ModelParams:
    return with_param(BASE, name, get_param(BASE, name) * factor)


# (id, parameter set, the check that must fail, or None where every check passes)
CASES = [
    ("shipped", BASE, None),
    ("h*1.033", _at("fields.h", 31 / 30), None),
    ("w_pf_f5*0.75", _at("couplings.w_pf_f5", 0.75), None),
    ("gain_pfc_pf*1.25", _at("couplings.gain_pfc_pf", 1.25), None),
    ("theta1*1.25", _at("fields.theta1", 1.25), None),
    ("h*0.967", _at("fields.h", 29 / 30), "train"),          # rest closer to threshold: one primitive decides
    ("h*1.067", _at("fields.h", 32 / 30), "fig3b"),          # preshaping too far below u_TH to speed up
    ("beta*0.75", _at("fields.beta", 0.75), "train"),
    ("A*0.75", _at("fields.a_exc", 0.75), "bistable"),       # no self-sustained peak: the regime check says so
    ("A*1.25", _at("fields.a_exc", 1.25), "train"),
    ("w_sts_pf*1.25", _at("couplings.w_sts_pf", 1.25), "train"),
    ("eta*1.25", _at("learning.eta", 1.25), "train"),
]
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
    else:
        assert failing in fails, (name, fails)


def test_field_noise_of_spread_025_keeps_every_experiment(results):
    # `mirrorfield sweep --noise 0.25 --seeds 64` passes in every seed; here a few, in the same batch
    assert np.all(results["all"][len(CASES):])
