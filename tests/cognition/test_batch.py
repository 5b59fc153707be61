"""The batched engine against its oracle, the single-model engine: same trials, same decisions and fields."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cognition.batch import BatchModel
from cognition.errors import ParameterError
from cognition.model import Model
from cognition.params import UNIT, ModelParams
from cognition.sweep import OPERATING, run_batch_trial, sample, with_param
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


# --- chunks and the batch axis (issue 12: the batched engine's speed must not change what it computes) ---
CHUNK_TRIALS = [(Trial("PG", "AT", "high"), True), (EXPERIMENTS["infer-goal"], False)]


def _run(bm):
    return [run_batch_trial(bm, trial, reinforce=learn) for trial, learn in CHUNK_TRIALS]


def _same_decisions(a, b, ia, ib):
    for cat in ("goal", "grip", "transport", "chain"):
        assert a.labels[cat][ia] == b.labels[cat][ib], cat
        ta, tb = a.times[cat][ia], b.times[cat][ib]
        assert (np.isnan(ta) and np.isnan(tb)) or ta == tb, (cat, ta, tb)


def test_an_element_decides_the_same_alone_in_another_place_and_in_chunks_of_any_size():
    """Batch axis independence: set b's decisions and crossing times are the same whether it runs alone, in
    a batch of others in reverse order, or in chunks of 1, 2 or 32 sets; its fields agree to float32 rounding
    (a gemm of another shape sums in another order: about 1e-5 of max |u| after a trial, up to 8e-4 at a
    site held near an edge of its bump, where Eq. 1 amplifies the difference: measured at element 2 of this
    sample, A = 3.3 UNIT, row 2 site 1, u = 2.9, decisions and crossing times identical)."""
    _, params = sample(ModelParams(), OPERATING, 0.15, 5, seed=11)
    runs = {ch: _run(BatchModel(params, chunk=ch)) for ch in (1, 2, 32)}
    rev = _run(BatchModel(params[::-1], chunk=2))
    for b, p in enumerate(params):
        alone = _run(BatchModel([p]))
        for k in range(len(CHUNK_TRIALS)):
            ref = alone[k]
            scale = np.abs(ref.u_end[0]).max()
            for other, at in [(runs[ch][k], b) for ch in runs] + [(rev[k], len(params) - 1 - b)]:
                _same_decisions(other, ref, at, 0)
                assert np.abs(other.u_end[at] - ref.u_end[0]).max() <= 2e-3 * scale


def test_chunked_steps_equal_single_steps():
    """step(n dt) and n step(dt) both run chunk by chunk: the same arithmetic, the same numbers."""
    _, params = sample(ModelParams(), OPERATING, 0.15, 4, seed=5)
    a, b = BatchModel(params, chunk=2), BatchModel(params, chunk=2)
    for bm in (a, b):
        bm.set_task(EXPERIMENTS["infer-goal"].goals)
        bm.set_grip("PG")
    a.step(60 * a.dt)
    for _ in range(60):
        b.step(b.dt)
    assert a.steps == b.steps == 60
    assert np.array_equal(a.u, b.u)
    for cat in a.labels:
        assert (a.labels[cat] == b.labels[cat]).all()
        assert np.array_equal(a.times[cat], b.times[cat], equal_nan=True)


def test_products_split_into_blas_blocks_compute_the_same(monkeypatch):
    """A chunk larger than BLAS_BLOCK runs its element-axis products (the fixed pathway's, the shared
    kernel's) in blocks (OpenBLAS would go multi-threaded on a large one): the same decisions and crossing
    times as one block, fields to float32 rounding; the fixed pathway's gemm writes into the state itself."""
    import cognition.batch as batch

    _, params = sample(ModelParams(), OPERATING, 0.15, 5, seed=3)
    whole = _run(BatchModel(params, chunk=5))
    for shared in (False, True):
        ps = [params[0]] * 5 if shared else params
        ref = _run(BatchModel(ps, chunk=5)) if shared else whole
        monkeypatch.setattr(batch, "BLAS_BLOCK", 2)
        bm = BatchModel(ps, chunk=5)
        monkeypatch.undo()
        assert [len(ch.gemm_blocks) for ch in bm._chunks] == [3]
        assert (bm._m_shared is not None) == shared
        for ch in bm._chunks:
            for _, vt in ch.gemm_blocks:
                assert np.shares_memory(vt, ch.v)
        split = _run(bm)
        for k in range(len(CHUNK_TRIALS)):
            for b in range(5):
                _same_decisions(split[k], ref[k], b, b)
            assert np.abs(split[k].u_end - ref[k].u_end).max() <= 1e-4 * np.abs(ref[k].u_end).max()


def test_noise_draws_do_not_depend_on_how_the_batch_is_stepped():
    """One generator per chunk: the same seed gives the same noisy run for step(n dt) and n step(dt)."""
    params = [with_param(p, "noise", 0.05) for p in sample(ModelParams(), OPERATING, 0.15, 3, seed=2)[1]]
    a, b = BatchModel(params, seed=7, chunk=2), BatchModel(params, seed=7, chunk=2)
    a.step(30 * a.dt)
    for _ in range(30):
        b.step(b.dt)
    assert np.abs(a.u - b.u).max() <= 1e-5 * np.abs(a.u).max()
    c = BatchModel(params, seed=8, chunk=2)
    c.step(30 * c.dt)
    assert np.abs(a.u - c.u).max() > 1e-3


@settings(max_examples=4, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**16))
def test_batched_engine_matches_the_single_model_on_random_parameter_sets(seed):
    """The oracle on random sets of the joint +-15 % box, both in float64 (float32 rounding alone can move a
    peak whose plateau is two sites wide; the oracle checks the equations, not rounding): decisions equal,
    crossing times within 2 dt (the learning refresh falls on a fixed 10-step grid in the batch, at
    crossings too in the single model), fields within 3 % of max |u|."""
    _, params = sample(ModelParams(), OPERATING, 0.15, 3, seed=seed)
    bm = BatchModel(params, dtype=np.float64, chunk=2)
    models = [Model(p, dtype=np.float64) for p in params]
    for trial, learn in CHUNK_TRIALS:
        bt = run_batch_trial(bm, trial, reinforce=learn)
        for b, m in enumerate(models):
            r = run_trial(m, trial, always(1.0) if learn else None)
            for cat in ("goal", "grip", "transport", "chain"):
                i = bt.labels[cat][b]
                assert (bm._pops[cat][i] if i >= 0 else None) == getattr(r.decision, cat), (seed, b, cat)
                t = getattr(r.decision, f"t_{cat}")
                if t is not None:
                    assert abs(bt.times[cat][b] - t) <= 2 * bm.dt + 1e-9, (seed, b, cat)
            assert np.abs(bt.u_end[b] - r.history[-1]).max() <= 0.03 * np.abs(r.history[-1]).max()


def test_the_noise_draws_are_standard_normal():
    """The Box-Muller draws (cognition.batch._normal): zero mean, unit variance, Gaussian kurtosis and tail,
    the two halves of each pair uncorrelated, in float32 and float64; another seed gives other draws."""
    from cognition.batch import _normal

    for dtype in (np.float32, np.float64):
        z = np.empty(400_000, dtype)
        _normal(np.random.default_rng(3), z)
        se = 1.0 / np.sqrt(z.size)
        assert abs(z.mean()) < 5 * se
        assert abs(z.std() - 1.0) < 0.01
        assert abs(((z / z.std()) ** 4).mean() - 3.0) < 0.05
        assert abs((np.abs(z) > 3.0).mean() - 0.0027) < 0.0006
        a, b = z[: z.size // 2], z[z.size // 2:]
        assert abs(np.corrcoef(a, b)[0, 1]) < 5 * se * 1.5 and abs(np.corrcoef(a * a, b * b)[0, 1]) < 0.01
        other = np.empty_like(z)
        _normal(np.random.default_rng(4), other)
        assert not np.allclose(z, other)


def test_a_batch_with_theta2_off_zero_matches_the_single_model():
    """The batch integrates w = beta (u - theta2) / 2: with theta2 != 0 (different in each element) the
    shift must not move a decision, a crossing of u_TH = 0 or the fields against the single model (float64)."""
    params = [with_param(ModelParams(), "fields.theta2", t) for t in (-0.4, 0.3)]
    bm = BatchModel(params, dtype=np.float64, chunk=1)
    assert not np.all(bm._c2 == 0)
    models = [Model(p, dtype=np.float64) for p in params]
    for trial, learn in CHUNK_TRIALS:
        bt = run_batch_trial(bm, trial, reinforce=learn)
        for b, m in enumerate(models):
            r = run_trial(m, trial, always(1.0) if learn else None)
            for cat in ("goal", "grip", "transport", "chain"):
                i = bt.labels[cat][b]
                assert (bm._pops[cat][i] if i >= 0 else None) == getattr(r.decision, cat), (b, cat)
                t = getattr(r.decision, f"t_{cat}")
                if t is not None:
                    assert abs(bt.times[cat][b] - t) <= 2 * bm.dt + 1e-9, (b, cat)
            assert np.abs(bt.u_end[b] - r.history[-1]).max() <= 0.03 * np.abs(r.history[-1]).max()
            assert (bt.end_above[b] == (r.history[-1].reshape(-1)[bm._idx].max(axis=1) > 0)).all()
