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


# --- the readout watch and the state's row order (issue 12: cheaper steps, the same readout) ---
def _brute_readout(bm):
    """Labels and ambiguity per category from bm.above() alone (every population's window, every step)."""
    above = bm.above()
    labels, amb = {}, {}
    for cat, sl in bm._slices.items():
        hit = above[:, sl]
        count = hit.sum(axis=1)
        labels[cat] = np.where(count == 1, hit.argmax(axis=1), -1)
        amb[cat] = count > 1
    return labels, amb


@pytest.mark.parametrize("theta2", [(0.0, 0.0, 0.0), (-0.4, 0.3, 0.1)], ids=["shared", "per-element"])
def test_the_readout_watch_misses_no_change_of_a_population(theta2):
    """The two-stage watch (the whole state, then the windows) re-reads only where a window changed side of
    u_TH: after every step of a demonstration and of experiment 2 the labels, ambiguity and crossing times
    equal a brute-force readout of every window (with one threshold for the batch and one per element)."""
    _, params = sample(ModelParams(), OPERATING, 0.15, 3, seed=9)
    params = [with_param(p, "fields.theta2", t) for p, t in zip(params, theta2)]
    bm = BatchModel(params, chunk=2)
    changes = 0
    for grip, goal in (("PG", "high"), (EXPERIMENTS["infer-goal"].grip, None)):
        bm.reset_activity()
        bm.set_task(EXPERIMENTS["infer-goal"].goals)
        if goal is not None:
            bm.set_placed(goal)
        last = {c: bm.labels[c].copy() for c in bm.labels}
        events = {25: (bm.set_grip, grip), 150: (bm.set_transport, "AT"), 250: (bm.set_grip, None),
                  350: (bm.set_transport, None)}
        for i in range(450):
            if i in events:
                events[i][0](events[i][1])
            bm.step(bm.dt)
            labels, amb = _brute_readout(bm)
            for cat in labels:
                assert np.array_equal(bm.labels[cat], labels[cat]), (i, cat)
                assert np.array_equal(bm.ambiguous[cat], amb[cat]), (i, cat)
                moved = bm.labels[cat] != last[cat]
                decided = moved & (bm.labels[cat] >= 0)
                assert np.all(bm.times[cat][decided] == bm.t), (i, cat)
                changes += int(moved.sum())
            last = {c: bm.labels[c].copy() for c in bm.labels}
    assert changes >= 24                  # grips, transports, chains, goals and seen evidence decided and undone


def test_the_state_is_in_rows_order_and_the_public_arrays_in_fields_order():
    """u, set_u, f2() and the external input speak FIELDS' order; the state holds the rows in ROWS' order
    (the links' sources consecutive, their targets adjacent)."""
    from cognition.batch import ROWS
    from cognition.layout import FIELDS

    bm = BatchModel(PARAMS)
    u = np.random.default_rng(1).normal(0.0, 2.0, (len(PARAMS), len(FIELDS), bm.n))
    bm.set_u(u)
    assert np.allclose(bm.u, u, atol=1e-5)
    for i, field in enumerate(FIELDS):
        w = bm.hb[:, None] * (u[:, i] - np.array([p.fields.theta2 for p in bm.params])[:, None])
        assert np.allclose(bm._v[:, ROWS.index(field)], w, atol=1e-5), field
        assert np.allclose(bm.f2()[:, i], 0.5 * (1.0 + np.tanh(w)), atol=1e-6), field
    ext = np.zeros_like(u)
    ext[:, FIELDS.index("CUE")] = 1.0
    bm.set_external(ext)
    k = bm.dt / np.array([p.fields.tau for p in bm.params])
    rows = [ROWS.index(f) for f in FIELDS if f != "CUE"]
    assert np.allclose(bm._hext[:, ROWS.index("CUE")] - bm._hext[:, rows[0]],
                       (k * bm.hb)[:, None], rtol=1e-5)
    assert np.allclose(bm._hext[:, rows] - bm._hext[:, rows[:1]], 0.0, atol=1e-7)


def test_links_pooled_from_a_gather_give_the_same_fields_as_from_a_view():
    """With the same number of terms per source row the links pool on a view of the source rows; a link with
    one term more (here a zero-weight one, so the same physics) takes the gather: the same decisions and
    fields."""
    single = Model()
    run_trial(single, Trial("PG", "AT", "high"), always(1.0))
    bms = []
    for extra in (False, True):
        bm = BatchModel(PARAMS, chunk=2)
        bm.load_links(single)
        if extra:
            for part in ("_lp", "_lq"):
                a = getattr(bm, part)["CUE-PFC"]
                getattr(bm, part)["CUE-PFC"] = np.concatenate([a, np.zeros_like(a[:, :1])], axis=1)
            bm._lc["CUE-PFC"] = np.concatenate([bm._lc["CUE-PFC"], np.zeros((bm.B, 1))], axis=1)
            bm._set_link_coefficients()
        assert all((ch.links[2] is None) == extra for ch in bm._chunks)
        bms.append(bm)
    view, gather = (run_batch_trial(bm, Trial(EXPERIMENTS["infer-goal"].grip, None, None, colour="red"))
                    for bm in bms)
    for b in range(len(PARAMS)):
        _same_decisions(view, gather, b, b)
    assert np.abs(view.u_end - gather.u_end).max() <= 1e-5 * np.abs(view.u_end).max()


def test_the_arrays_a_step_touches_are_aligned_to_cache_lines():
    """OpenBLAS's small sgemm is some 25 % faster on 64-byte-aligned kernels (cognition.batch.ALIGN): the
    state, the kernels of every chunk and element, the links' vectors and the chunks' buffers start there."""
    from cognition.batch import ALIGN

    single = Model()
    run_trial(single, Trial("PG", "AT", "high"), always(1.0))
    _, params = sample(ModelParams(), OPERATING, 0.15, 5, seed=1)
    bm = BatchModel(params, chunk=2)
    bm.load_links(single)
    arrays = [bm._v, bm._drive, bm._hext, bm._c1, bm._Q, bm._P, bm._lk_y, bm._lk_e]
    arrays += [bm._m[b] for b in range(bm.B)]
    for ch in bm._chunks:
        arrays += [ch.v, ch.m, ch.g, ch.j, ch.xi, ch.pooled, ch.links[0], ch.links[5]]
    assert all(a.ctypes.data % ALIGN == 0 for a in arrays)
    assert all(a.flags.c_contiguous for a in arrays)
