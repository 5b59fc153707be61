"""Planning one motion on the posture network: valid subgraph, wavefront, lazy edge checks, refinement.

`connect(net, constraint, start, goals)`:
1. P_F5 minus P_O: the network's nodes valid under the constraint, plus the start posture and the
   goal set P_G; a k-nearest-neighbour graph among them (scipy cKDTree), w = exp(-d).
2. The wavefront from P_G (planner/wavefront.py) until it reaches the start; backtrack.
3. Mel tests nodes only; the edges of the path are then tested densely (constraint.motion_valid).
   A failed edge is removed and the wave runs again (at most `lazy` times per round).
4. Refinement when the wave cannot reach the start: add nodes near obstacles and around a rough path,
   then re-plan, until a path exists or the budget (`rounds`, `per_round` candidates) is spent:
   - around the rough path: the wave on the graph of *all* nodes (obstacles ignored) gives a rough
     route; candidates are drawn around its nodes;
   - near obstacles: candidates between the closest pair of nodes of the part reached from the goal
     and the part reached from the start, where the obstacle separates them.
   Only valid candidates join. New nodes live in a copy of the network unless `learn=True`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from planner.constraint import Constraint, interpolate, owners_valid, valid_each
from planner.errors import PlannerInputError
from planner.network import PostureNetwork
from planner.wavefront import backtrack, wavefront


@dataclass(frozen=True)
class Budget:
    rounds: int = 6  # refinement rounds after the first attempt
    per_round: int = 300  # candidate nodes drawn per round
    lazy: int = 80  # wave runs with edge removals per round before refining
    sigma: float = 0.25  # rad: spread of candidates around a node
    seed: int = 0


@dataclass
class Motion:
    ok: bool
    path: np.ndarray  # (P, 6) postures from the start to a goal; empty when not ok
    reason: str
    goal_index: int = -1  # which goal posture the path ends at
    telemetry: dict = field(default_factory=dict)
    start_index: int = -1  # which start posture it leaves from


def _knn(x: np.ndarray, kk: int, ids: np.ndarray, near: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
    """`cKDTree(x).query(x, k=kk)` without its first column (each point itself): (dist, idx) (n, kk - 1).

    With `near` (PostureNetwork.neighbours: the NEAR nearest other nodes of the network's first N0
    nodes), a row of such a node (ids < N0) is taken from them: its nearest among the nodes in x, merged
    with its nearest among the other points of x (the query's starts and goals, nodes added by
    refinement; one small tree). That is the query's answer whenever the last one kept is nearer than
    the node's NEAR-th cached neighbour (every node of x nearer than that is among the cached ones), is
    not tied with the next candidate and no point of x coincides with the node; every other row (and
    every row without `near`) is queried on the tree of x itself. The distances are cKDTree's own, so
    the graph is bit for bit the one of the plain query (tests/planner/test_speed.py)."""
    n = len(x)
    ids = np.asarray(ids)
    cached = np.zeros(n, bool) if near is None or n <= 2 * kk else ids < len(near[0])
    rows, others = np.nonzero(cached)[0], np.nonzero(~cached)[0]
    dist, idx = np.empty((n, kk - 1)), np.empty((n, kk - 1), np.intp)
    todo = others
    if len(rows):
        cd, ci = near[0][ids[rows]], near[1][ids[rows]]
        pos = np.full(len(near[0]), -1, np.intp)
        pos[ids[rows]] = rows
        cand_i = pos[ci]  # (r, NEAR): the cached neighbours' rows in x, -1 where not in x
        cand_d = np.where(cand_i >= 0, cd, np.inf)
        if len(others):
            ko = min(kk, len(others))
            od, oi = cKDTree(x[others]).query(x[rows], k=ko)
            cand_d = np.concatenate([cand_d, np.reshape(od, (len(rows), ko))], axis=1)
            cand_i = np.concatenate([cand_i, others[np.reshape(oi, (len(rows), ko))]], axis=1)
        # the kk - 1 nearest candidates (in no particular order: the graph's matrix sorts them) and the next
        order = np.argpartition(cand_d, kk - 1, axis=1)[:, :kk]
        top_d = np.take_along_axis(cand_d, order, axis=1)
        top_i = np.take_along_axis(cand_i, order, axis=1)
        last = top_d[:, :kk - 1].max(axis=1)
        exact = (last < cd[:, -1]) & (last < top_d[:, kk - 1]) & (top_d[:, :kk - 1].min(axis=1) > 0)
        dist[rows[exact]], idx[rows[exact]] = top_d[exact, :kk - 1], top_i[exact, :kk - 1]
        todo = np.sort(np.concatenate([others, rows[~exact]]))
    if len(todo):
        d, i = cKDTree(x).query(x[todo], k=kk)
        dist[todo], idx[todo] = np.reshape(d, (len(todo), kk))[:, 1:], np.reshape(i, (len(todo), kk))[:, 1:]
    return dist, idx


def _graph(x: np.ndarray, k: int, banned: set[tuple[int, int]], ids: np.ndarray,
           near: tuple[np.ndarray, np.ndarray] | None = None) -> sp.csr_matrix:
    n = len(x)
    kk = min(k + 1, n)
    dist, idx = _knn(x, kk, ids, near)
    rows = np.repeat(np.arange(n), kk - 1)
    cols, d = idx.ravel(), dist.ravel()
    keep = np.isfinite(d) & (cols < n)
    rows, cols, d = rows[keep], cols[keep], d[keep]
    if banned:
        lookup = {int(g): i for i, g in enumerate(ids)}
        bad = np.array([(lookup[a], lookup[b]) for a, b in banned if a in lookup and b in lookup], np.int64)
        if len(bad):
            codes = np.concatenate([bad[:, 0] * n + bad[:, 1], bad[:, 1] * n + bad[:, 0]])
            drop = np.isin(rows.astype(np.int64) * n + cols, codes)
            rows, cols, d = rows[~drop], cols[~drop], d[~drop]
    w = np.exp(-d)
    m = sp.coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
    return m.maximum(m.T).tocsr()  # symmetric: i ~ j when either is among the other's neighbours


def _edges_valid(c: Constraint, x: np.ndarray, pairs: list[tuple[int, int]]) -> np.ndarray:
    """Dense validity of several straight edges in one vectorised call: (E,) bool."""
    chunks = [interpolate(x[a], x[b]) for a, b in pairs]
    owner = np.repeat(np.arange(len(chunks)), [len(ch) for ch in chunks])
    return owners_valid(c, np.concatenate(chunks), owner, len(chunks))


def _check(start: np.ndarray, goals: np.ndarray, dof: int) -> tuple[np.ndarray, np.ndarray]:
    start = np.atleast_2d(np.asarray(start, float))
    goals = np.atleast_2d(np.asarray(goals, float))
    if start.shape[1:] != (dof,) or len(start) == 0 or not np.all(np.isfinite(start)):
        raise PlannerInputError(f"start: expected finite ({dof},) or (S, {dof}) postures, got shape {start.shape}")
    if goals.shape[1:] != (dof,) or not np.all(np.isfinite(goals)):
        raise PlannerInputError(f"goals: expected finite (G, {dof}) postures, got shape {goals.shape}")
    return start, goals


def connect(net: PostureNetwork, c: Constraint, start: np.ndarray, goals: np.ndarray,
            budget: Budget = Budget(), learn: bool = False) -> Motion:
    """A valid joint path from `start` ((6,), or (S, 6) alternatives) to one of `goals` (G, 6), or a
    failure with its reason. `Motion.start_index` / `goal_index` say which ones it joins."""
    t0 = time.perf_counter()
    starts, goals = _check(start, goals, net.nodes.shape[1])
    empty = np.empty((0, starts.shape[1]))
    if goals.shape[0] == 0:
        return Motion(False, empty, "the goal set is empty")
    s_ok, g_ok = valid_each([c, c], [starts, goals])  # one test for both (the same answers)
    if not s_ok.any():
        return Motion(False, empty, f"the start posture is not valid: {c.why(starts[0])}")
    if not g_ok.any():
        return Motion(False, empty, f"no goal posture is valid: {c.why(goals[0])}")
    s_map, g_map = np.nonzero(s_ok)[0], np.nonzero(g_ok)[0]
    starts, goals = starts[s_ok], goals[g_ok]
    ns, ng = len(starts), len(goals)
    # the nodes' link frames, nearest neighbours and memoised shape tests, kept by the network itself
    # for the next queries (the copy below shares them)
    valid = c.valid_nodes(net.masks(c.model))  # = c.valid_frames(net.frames(c.model)), bit for bit
    net.neighbours()
    net = net if learn else net.copy()
    rng = np.random.default_rng(budget.seed)
    banned: set[tuple[int, int]] = set()
    good: set[tuple[int, int]] = set()
    tele = {"network_size": net.size, "valid_nodes": int(valid.sum()), "rounds": 0, "edges_removed": 0,
            "wavefront_reach": 0}
    for rnd in range(budget.rounds + 1):
        tele["rounds"] = rnd
        node_ids = np.nonzero(valid)[0]
        n_nodes = len(node_ids)
        x = np.concatenate([net.nodes[node_ids], starts, goals])
        # global ids, stable across rounds: network nodes by index, then the starts, then the goals
        big = 1 << 40
        ids = np.concatenate([node_ids, big + np.arange(ns), 2 * big + np.arange(ng)])
        s_local = np.arange(n_nodes, n_nodes + ns)
        goal_local = np.arange(n_nodes + ns, n_nodes + ns + ng)
        adj = _graph(x, net.params.k, banned, ids, net.neighbours())
        for _ in range(budget.lazy):
            wave = wavefront(adj, goal_local, start=s_local)
            tele["wavefront_reach"] = wave.reach
            if not wave.reached_start:
                break
            hit = s_local[wave.step[s_local] >= 0]
            first = int(hit[np.argmax(wave.log_v[hit])])
            path = backtrack(adj, wave, first)
            pairs = [(int(a), int(b)) for a, b in zip(path[:-1], path[1:])]
            keys = [(min(ids[a], ids[b]), max(ids[a], ids[b])) for a, b in pairs]
            todo = [i for i, key in enumerate(keys) if key not in good]
            ok = _edges_valid(c, x, [pairs[i] for i in todo]) if todo else np.zeros(0, bool)
            for i, fine in zip(todo, ok):
                if fine:
                    good.add(keys[i])
                else:
                    a, b = pairs[i]
                    banned.add(keys[i])
                    tele["edges_removed"] += 1
                    adj[a, b] = 0.0
                    adj[b, a] = 0.0
            if ok.all():
                tele.update(path_nodes=int(len(path)), plan_ms=1e3 * (time.perf_counter() - t0), network_size=net.size)
                return Motion(True, x[path], "ok", int(g_map[path[-1] - n_nodes - ns]), tele,
                              int(s_map[first - n_nodes]))
            adj.eliminate_zeros()
        if rnd == budget.rounds:
            break
        cand = _candidates(net, x, adj, s_local, goal_local, starts[0], goals, budget, rng, c.model.lower, c.model.upper)
        ok = c.valid(cand)
        net.add(cand[ok])
        valid = np.concatenate([valid, np.ones(int(ok.sum()), bool)])
    tele.update(plan_ms=1e3 * (time.perf_counter() - t0), network_size=net.size)
    return Motion(False, empty, f"no valid path within the refinement budget ({budget.rounds} rounds, "
                  f"{net.size} nodes, the wave reached {tele['wavefront_reach']})", telemetry=tele)


def _candidates(net: PostureNetwork, x: np.ndarray, adj: sp.csr_matrix, s: int, goal_local: np.ndarray,
                start: np.ndarray, goals: np.ndarray, budget: Budget, rng: np.random.Generator,
                lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    lo, hi = lower, upper
    half = budget.per_round // 2
    # around a rough path: the wave over all nodes, obstacles ignored
    allx = np.concatenate([net.nodes, start[None], goals])
    full = _graph(allx, net.params.k, set(), np.arange(len(allx)), net.neighbours())
    n = net.size
    rough_wave = wavefront(full, np.arange(n + 1, n + 1 + len(goals)), start=n)
    if rough_wave.reached_start:
        rough = allx[backtrack(full, rough_wave, n)]
    else:
        rough = np.linspace(start, goals[0], 8)
    centres = rough[rng.integers(0, len(rough), half)]
    around = centres + rng.normal(0.0, budget.sigma, centres.shape)
    # near obstacles: between the closest nodes of the goal side and the start side
    from_goal = wavefront(adj, goal_local).step >= 0
    from_start = wavefront(adj, np.atleast_1d(s)).step >= 0
    a_idx, b_idx = np.nonzero(from_goal)[0], np.nonzero(from_start & ~from_goal)[0]
    if len(b_idx) == 0:
        b_idx = np.atleast_1d(s)
    d, j = cKDTree(x[a_idx]).query(x[b_idx], k=1)
    order = np.argsort(d)[: max(1, min(8, len(d)))]
    pairs = [(x[a_idx[j[o]]], x[b_idx[o]]) for o in order]
    t = rng.uniform(0.0, 1.0, (budget.per_round - half, 1))
    which = rng.integers(0, len(pairs), budget.per_round - half)
    pa = np.array([pairs[w][0] for w in which])
    pb = np.array([pairs[w][1] for w in which])
    between = pa + t * (pb - pa) + rng.normal(0.0, budget.sigma, pa.shape)
    return np.clip(np.concatenate([around, between]), lo, hi)
