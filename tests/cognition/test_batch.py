"""The batched engine against its oracle, the single-model engine: same trials, same decisions and fields."""

import numpy as np
import pytest

from cognition.batch import BatchModel
from cognition.errors import ParameterError
from cognition.model import Model
from cognition.params import UNIT, ModelParams
from cognition.sweep import run_batch_trial, with_param
from cognition.trials import EXPERIMENTS, Trial, always, run_trial

# the shipped parameters and two neighbours that differ in every kind of per-element number
PARAMS = [ModelParams(),
          with_param(with_param(ModelParams(), "fields.h", -3.1 * UNIT), "couplings.w_sts_pf", 2.4 * UNIT),
          with_param(with_param(ModelParams(), "fields.sigma_exc", 3.3), "learning.eta", 4.0)]
TRIALS = [("train-high", Trial("PG", "AT", "high"), True), ("train-low", Trial("FG", "BT", "low"), True),
          ("infer-goal", EXPERIMENTS["infer-goal"], False), ("goal-override", EXPERIMENTS["goal-override"], False),
          ("late-goal", Trial("FG", None, "high"), False)]


@pytest.fixture(scope="module")
def both():
    """Every trial of TRIALS on the batch and on one single Model per parameter set."""
    batch = BatchModel(PARAMS)
    singles = [Model(p) for p in PARAMS]
    out = []
    for name, trial, learn in TRIALS:
        bt = run_batch_trial(batch, trial, reinforce=learn)
        rs = [run_trial(m, trial, always(1.0) if learn else None) for m in singles]
        out.append((name, batch, bt, singles, rs))
    return out


@pytest.mark.parametrize("index", range(len(TRIALS)), ids=[t[0] for t in TRIALS])
def test_batched_trials_decide_as_the_single_model(both, index):
    name, batch, bt, singles, rs = both[index]
    for b, r in enumerate(rs):
        d = r.decision
        for cat in ("goal", "grip", "transport", "chain"):
            label = bt.labels[cat][b]
            assert (batch._pops[cat][label] if label >= 0 else None) == getattr(d, cat), (name, b, cat)
            t_single, t_batch = getattr(d, f"t_{cat}"), bt.times[cat][b]
            if t_single is not None:
                assert abs(t_batch - t_single) <= 2 * batch.dt + 1e-9, (name, b, cat)


def test_batched_fields_and_links_match_the_single_model(both):
    _, batch, bt, singles, rs = both[-1]
    for b, (m, r) in enumerate(zip(singles, rs)):
        # learning refreshes at crossings in the single model, on a fixed 10-step grid in the batch
        assert np.abs(bt.u_end[b] - r.history[-1]).max() < 0.01 * np.abs(r.history[-1]).max()
        for name in ("PFC-PF", "CUE-PFC"):
            a = m.weights[name].dense()
            assert np.abs(batch.dense(name)[b] - a).max() < 0.01 * np.abs(a).max()
        assert {k: v for k, v in m.goal_counts.items()} == {k: float(v[b]) for k, v in batch.goal_counts.items()}


def test_a_batch_refuses_parameter_sets_of_different_shapes():
    with pytest.raises(ParameterError, match="n_sites"):
        BatchModel([ModelParams(), ModelParams(n_sites=48)])


def test_the_regime_check_reports_sets_that_leave_the_bistable_regime():
    low = with_param(ModelParams(), "fields.h", -0.5 * UNIT)        # ignites at rest (inputs scale with h)
    weak = with_param(ModelParams(), "fields.a_exc", 1.2 * UNIT)    # cannot hold a peak
    batch = BatchModel([ModelParams(), low, weak])
    assert batch.bistable.tolist() == [True, False, False]
    assert any("task input alone" in r or "at rest" in r for r in batch.regime[1].reasons)
    assert any("Amari" in r for r in batch.regime[2].reasons)
    assert any("no self-sustained peak" in r for r in batch.regime[2].reasons)


def test_a_batch_of_one_parameter_set_takes_the_shared_kernel_path_and_still_matches():
    batch = BatchModel([ModelParams()] * 2)
    assert batch._m_shared is not None
    model = Model()
    bt = run_batch_trial(batch, EXPERIMENTS["copy-means"])
    r = run_trial(model, EXPERIMENTS["copy-means"])
    assert np.abs(bt.u_end - r.history[-1]).max() < 1e-3 * np.abs(r.history[-1]).max()
