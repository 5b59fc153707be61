"""Mel's wavefront over the posture network, its backtracking, and graph-search oracles (MODEL.md 5).

The wavefront, literally: v(0) = 1 on the goal set P_G; at step t every inactive node i next to the
active set takes v_i(t) = sum_j v_j(t-1) w(i, j) over its active neighbours j and becomes active;
active nodes keep their value and do not interact. It stops when the start node is active (or nothing
new activates). The path backtracks from the start, one step down in activation time at a time, to the
neighbour with the highest v (the maximally excited one).

What it computes (the relation the tests check): a node's inactive neighbours all activate on the step
after it does, so the active neighbours of a node activating at step t are exactly those activated at
t-1, activation time is the hop distance h_i from P_G, and

    v_i = (W^h_i 1_G)_i = sum over walks of h_i edges from P_G to i of the product of their weights,

every such walk being a hop-shortest path. So v_i is *not* the best product of weights in general; it
is when the hop-shortest path is unique (on trees it equals max over paths of prod w, the shortest
path in -log w). The backtracked path is hop-shortest and its weight product is at most both v_start
and the best product over all paths. Values are kept as a per-step scale (log) times a mantissa, so
long waves do not underflow; the argmax within a step is unaffected by the common scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from planner.errors import PlannerInputError


@dataclass(frozen=True)
class Wave:
    step: np.ndarray  # (n,) activation step, -1 where never reached
    log_v: np.ndarray  # (n,) log of the wavefront value, -inf where never reached
    reached_start: bool
    steps: int

    @property
    def reach(self) -> int:
        """How many nodes the wave activated."""
        return int((self.step >= 0).sum())


def _check(adj: sp.spmatrix, goals: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    adj = sp.csr_matrix(adj)
    n = adj.shape[0]
    if adj.shape != (n, n):
        raise PlannerInputError(f"adjacency: expected a square matrix, got {adj.shape}")
    if adj.nnz and (adj.data.min() <= 0 or adj.data.max() > 1):
        raise PlannerInputError("adjacency: weights must lie in (0, 1] (w = exp(-d))")
    goals = np.unique(np.asarray(goals, dtype=int))
    if goals.size == 0:
        raise PlannerInputError("goals: the goal set P_G is empty")
    if goals.min() < 0 or goals.max() >= n:
        raise PlannerInputError(f"goals: node index out of range 0..{n - 1}")
    return adj, goals


def wavefront(adj: sp.spmatrix, goals: np.ndarray, start: int | np.ndarray | None = None) -> Wave:
    """Run the wave from `goals` over a symmetric weighted adjacency (n, n) until it reaches `start`
    (a node, or any node of an array of start candidates)."""
    adj, goals = _check(adj, goals)
    starts = None if start is None else np.atleast_1d(np.asarray(start, dtype=int))
    n = adj.shape[0]
    step = np.full(n, -1)
    mant = np.zeros(n)
    scale = [0.0]
    step[goals] = 0
    mant[goals] = 1.0
    frontier = goals
    t = 0
    f = np.zeros((n, 2))
    while frontier.size and not (starts is not None and (step[starts] >= 0).any()):
        t += 1
        f[:] = 0.0
        f[frontier, 0] = mant[frontier]
        f[frontier, 1] = 1.0  # the frontier: the nodes activated at t - 1
        both = adj @ f  # one pass over the matrix for both columns (each the sum its matvec makes)
        contrib = both[:, 0]  # sum_j w(i, j) v_j(t-1); only frontier nodes are non-zero
        touch = both[:, 1]  # > 0 exactly where an (i, j) entry meets the frontier: every w > 0
        new = np.nonzero((touch > 0) & (step < 0))[0]
        if new.size == 0:
            break
        top = contrib[new].max()
        mant[new] = contrib[new] / top
        scale.append(scale[-1] + np.log(top))
        step[new] = t
        frontier = new
    log_v = np.full(n, -np.inf)
    hit = step >= 0
    with np.errstate(divide="ignore"):
        log_v[hit] = np.log(mant[hit]) + np.asarray(scale)[step[hit]]
    reached = starts is not None and bool((step[starts] >= 0).any())
    return Wave(step, log_v, bool(reached), t)


def backtrack(adj: sp.spmatrix, wave: Wave, start: int) -> np.ndarray:
    """Node indices from `start` to a goal node along maximally excited nodes, one step down at a time."""
    adj = sp.csr_matrix(adj)
    if wave.step[start] < 0:
        raise PlannerInputError("backtrack: the wave never reached the start node")
    path = [start]
    i = start
    while wave.step[i] > 0:
        nbrs = adj.indices[adj.indptr[i]:adj.indptr[i + 1]]
        below = nbrs[wave.step[nbrs] == wave.step[i] - 1]
        i = int(below[np.argmax(wave.log_v[below])])
        path.append(i)
    return np.array(path)


def oracle_best_log_product(adj: sp.spmatrix, goals: np.ndarray) -> np.ndarray:
    """Oracle: log of the best product of edge weights from P_G to every node (Dijkstra on -log w)."""
    adj, goals = _check(adj, goals)
    cost = adj.copy()
    cost.data = -np.log(cost.data) + 1e-300  # keep w = 1 edges as explicit zero-cost entries
    dist = csgraph.dijkstra(cost, directed=False, indices=goals, min_only=True)
    return -dist


def oracle_walk_sums(adj: sp.spmatrix, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Oracle for the literal wave: hop distance h (csgraph BFS; -1 unreached) and (W^h 1_G)_i."""
    adj, goals = _check(adj, goals)
    n = adj.shape[0]
    hops = csgraph.dijkstra(adj, directed=False, indices=goals, unweighted=True, min_only=True)
    h = np.where(np.isfinite(hops), hops, -1).astype(int)
    x = np.zeros(n)
    x[goals] = 1.0
    value = np.zeros(n)
    for t in range(h.max() + 1):
        value[h == t] = x[h == t]
        x = adj @ x
    return h, value


def path_log_product(adj: sp.spmatrix, path: np.ndarray) -> float:
    adj = sp.csr_matrix(adj)
    return float(sum(np.log(adj[a, b]) for a, b in zip(path[:-1], path[1:])))
