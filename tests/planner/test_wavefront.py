"""The wavefront (MODEL.md section 5) against graph-search oracles."""

import numpy as np
import pytest
import scipy.sparse as sp

from planner.errors import PlannerInputError
from planner.wavefront import (backtrack, oracle_best_log_product, oracle_walk_sums, path_log_product,
                               wavefront)


def random_graph(seed: int, n: int = 40, p: float = 0.12, tree: bool = False) -> sp.csr_matrix:
    rng = np.random.default_rng(seed)
    if tree:
        rows = np.arange(1, n)
        cols = np.array([rng.integers(0, i) for i in rows])
    else:
        a = np.triu(rng.random((n, n)) < p, 1)
        rows, cols = np.nonzero(a)
    w = np.exp(-rng.uniform(0.05, 2.0, rows.size))
    m = sp.coo_matrix((w, (rows, cols)), shape=(n, n))
    return sp.csr_matrix(m + m.T)


def small_graph() -> sp.csr_matrix:
    # 0 -a- 1 -b- 3 ; 0 -c- 2 -d- 3 ; 3 -e- 4      goal {0}, start 4
    w = {(0, 1): 0.5, (1, 3): 0.5, (0, 2): 0.9, (2, 3): 0.8, (3, 4): 0.6}
    rows, cols = zip(*w)
    m = sp.coo_matrix((list(w.values()), (rows, cols)), shape=(5, 5))
    return sp.csr_matrix(m + m.T)


def test_hand_computed_sums_and_backtrack():
    wave = wavefront(small_graph(), [0], start=4)
    assert wave.reached_start
    assert wave.step.tolist() == [0, 1, 1, 2, 3]
    v = np.exp(wave.log_v)
    assert v[3] == pytest.approx(0.5 * 0.5 + 0.9 * 0.8)  # both hop-shortest paths summed
    assert v[4] == pytest.approx((0.25 + 0.72) * 0.6)
    assert backtrack(small_graph(), wave, 4).tolist() == [4, 3, 2, 0]  # via the more excited node 2


@pytest.mark.parametrize("seed", range(12))
def test_wave_equals_walk_sum_oracle_on_random_graphs(seed):
    adj = random_graph(seed)
    goals = np.array([0, 5])
    wave = wavefront(adj, goals)
    hops, value = oracle_walk_sums(adj, goals)
    assert np.array_equal(wave.step, hops)
    hit = hops >= 0
    np.testing.assert_allclose(wave.log_v[hit], np.log(value[hit]), rtol=1e-9, atol=1e-9)
    assert np.all(np.isneginf(wave.log_v[~hit]))


@pytest.mark.parametrize("seed", range(8))
def test_wave_equals_best_product_on_trees(seed):
    adj = random_graph(seed, n=30, tree=True)
    wave = wavefront(adj, [3])
    np.testing.assert_allclose(wave.log_v, oracle_best_log_product(adj, [3]), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("seed", range(12))
def test_backtracked_path_is_hop_shortest_and_bounded_by_both_values(seed):
    adj = random_graph(seed)
    start = 17
    wave = wavefront(adj, [0], start=start)
    if not wave.reached_start:
        pytest.skip("start not connected in this random graph")
    path = backtrack(adj, wave, start)
    assert path[0] == start and path[-1] == 0
    assert len(path) - 1 == wave.step[start]
    for a, b in zip(path[:-1], path[1:]):
        assert adj[a, b] > 0
    lp = path_log_product(adj, path)
    assert lp <= wave.log_v[start] + 1e-12
    assert lp <= oracle_best_log_product(adj, [0])[start] + 1e-12


def test_stops_at_the_start_node():
    adj = random_graph(3, n=60, p=0.08)
    full = wavefront(adj, [0])
    start = int(np.argmax(full.step == 2))
    early = wavefront(adj, [0], start=start)
    assert early.steps == 2 and early.reach < full.reach


def test_unreachable_start_and_long_chains_do_not_underflow():
    n = 2000
    rows = np.arange(n - 1)
    m = sp.coo_matrix((np.full(n - 1, np.exp(-1.0)), (rows, rows + 1)), shape=(n + 1, n + 1))
    adj = sp.csr_matrix(m + m.T)
    wave = wavefront(adj, [0], start=n)  # node n is isolated
    assert not wave.reached_start
    assert wave.log_v[n - 1] == pytest.approx(-(n - 1))  # exp(-1999) underflows a float
    with pytest.raises(PlannerInputError, match="never reached"):
        backtrack(adj, wave, n)


def test_bad_input_is_named():
    with pytest.raises(PlannerInputError, match="goal set"):
        wavefront(small_graph(), [])
    with pytest.raises(PlannerInputError, match="out of range"):
        wavefront(small_graph(), [9])
