"""`mirrorfield bench planner`: the Mel posture-network planner against OMPL RRTConnect and PRM.

Scenes: seeded variations of the default bridge scene (object position, target positions, bar height;
every one a valid scenario). Each scene poses the transport of one of the paper's successful acts
(FG + BT to the low target, PG + AT to the high one, alternating): from the lift postures over X1 to the
pre-place postures at the goal, holding the object. The inverse kinematics that yields those posture
sets is shared and not timed. All three planners get the same start and goal sets, the same state
validity (not in P_O and in P_F5, planner.constraint) and the same dense motion check (a Python
MotionValidator calling planner.constraint.motion_valid), and their paths are smoothed (Mel:
planner.trajectory.shortcut, OMPL: SimpleSetup.simplifySolution) inside the timed call. Mel's time
includes the per-query P_O / P_F5 tests of all network nodes, the wavefront, lazy edge checks and
refinement; the network is built once (network_build_s, with its nodes' link frames and nearest
neighbours) and shared by all scenes.

Measured on the shared 2-core CI-like machine (50 scenes, OMPL timeout 5 s): goal sets in 43 (the other 7
are FG + BT scenes whose bar is too low for the side-grasping hand); success Mel 43, RRTConnect 25, PRM 25
(FG + BT under the deck: Mel 18 of 18, RRTConnect 0); p50 Mel 455 ms (p95 2169), RRTConnect 875 ms over
its successes (ratio 0.52; 0.45 where both succeeded), PRM 1913 ms; smoothed joint-space path length
Mel 3.94 rad, RRTConnect 5.36, PRM 8.40; network build 0.55 s for 3000 nodes.

The whole act (issue 15): `act_cold_*` plan the planner service's cold request, planner.act.plan_act
from HOME (IK goal sets, straight phases, reach and transport on the network, smoothing, timing) over
act_cases(ACT_WORLDS): the default scene and campaign worlds 0..7 of seed 1 with the perceived margins,
PG + AT to high and FG + BT to low (18 acts); wall and CPU time per act (CPU: time.process_time, what the
other processes' load does not add) and the load average around them. Before/after figures: see the
note of issue 15 (CPU median 991 ms on main b75cbc2 at load 7-11; the same-process A/B of the changes
is in the commit messages). With the closed-form goal sets (planner.ik.closed_form), against main
48b8f92 in the same window: act_cold_cpu_ms_p50 266 (was 422), max 727 (was 1515), load 7.8-8.8;
the interleaved same-process A/B of the 18 acts gave p50 258 (was 426) at load 7.0-7.4 and, against
main b18dea1 at load 2.4-4.1, 229 (was 399). With the exact speed-ups of the validity tests, the kNN
graph and the node masks (the same plans bit for bit: collision.NodeMasks, PostureNetwork.neighbours,
constraint.valid_each), against main bb0977f run the same way in the same window (load 6.5-6.8):
act_cold_cpu_ms_p50 166 / 142 (was 352 / 345), max 403 / 386 (was 650 / 849); `bench planner --json`
at load 7.5-8.5: act_cold_cpu_ms_p50 147, max 357; the interleaved same-process A/B of 27 acts (with
FG + AT to high) against main a345fa9: p50 260 (was 472), median per-act ratio 0.54, load 7.3-8.6.
The network is built with its link frames and nearest neighbours (network_build_s), as the planner
service does at start-up.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

import numpy as np

from planner import network, robot
from planner.act import prepare_act
from planner.constraint import Constraint, motion_valid
from planner.search import Budget, connect
from planner.trajectory import path_length, shortcut
from planner.workspace import PERCEPTION_MARGINS
from twin import layout
from twin import scenario as scn
from twin.scenario import ScenarioError

TASKS = (("FG", "BT", "low"), ("PG", "AT", "high"))


def scenes(n: int, seed: int = 0) -> list:
    """n valid, seeded variations of the default scene."""
    rng = np.random.default_rng(seed)
    base = scn.default()
    out = []
    while len(out) < n:
        t = dict(base.targets)
        t["low"] = dataclasses.replace(t["low"], position=(rng.uniform(0.54, 0.58), rng.uniform(-0.10, -0.05)))
        t["high"] = dataclasses.replace(t["high"], position=(rng.uniform(0.68, 0.71), rng.uniform(0.03, 0.10)))
        s = dataclasses.replace(
            base, seed=len(out), targets=t,
            object=dataclasses.replace(base.object, position=(rng.uniform(0.32, 0.40), rng.uniform(-0.06, 0.06))),
            bridge=dataclasses.replace(base.bridge, bar_height=rng.uniform(0.15, 0.19)))
        try:
            out.append(scn.validate(s))
        except ScenarioError:
            continue
    return out


ACT_TASKS = (("PG", "AT", "high"), ("FG", "BT", "low"))  # the paper's two successful acts
ACT_WORLDS = 8  # campaign worlds of the act figures (with the default scene: 18 acts)
FAILING_TASK = ("FG", "AT", "high")  # the side-grasping hand cannot pass over the bar: a clear failure


def act_cases(worlds: int, seed: int = 1, failing: bool = False) -> list[tuple]:
    """Whole acts (name, Workspace, grip, primitive, goal) as the planner service plans them: the default
    scene and campaign worlds 0..worlds-1 of campaign `seed` (services.protocol.campaign.draw_world), each
    with the perceived margins (planner.workspace.PERCEPTION_MARGINS, the Workspace default), the paper's
    two acts, and with `failing` one act that has no plan."""
    from services.protocol.campaign import draw_world

    worlds_ = [("default", scn.default())] + [(f"world{i}", draw_world(seed, i)) for i in range(worlds)]
    tasks = ACT_TASKS + ((FAILING_TASK,) if failing else ())
    return [(f"{name} {g}+{p}->{goal}", layout.workspace_of(sc, margins=PERCEPTION_MARGINS), g, p, goal)
            for name, sc in worlds_ for g, p, goal in tasks]


def _space(c: Constraint):
    from ompl import base as ob, util as ou

    ou.setLogLevel(ou.LOG_ERROR)
    dof = c.model.dof
    space = ob.RealVectorStateSpace(dof)
    bounds = ob.RealVectorBounds(dof)
    for i in range(dof):
        bounds.setLow(i, float(c.model.lower[i]))
        bounds.setHigh(i, float(c.model.upper[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    def arr(s) -> np.ndarray:
        return np.array([s[i] for i in range(dof)])

    si.setStateValidityChecker(lambda s: bool(c.valid(arr(s))[0]))

    class Motion(ob.MotionValidator):
        def checkMotion(self, s1, s2, *rest):  # the same dense check as the Mel planner's
            return motion_valid(c, arr(s1), arr(s2))

    mv = Motion(si)
    si.setMotionValidator(mv)
    si.setup()
    return si, arr, mv


def _state(si, q: np.ndarray):
    st = si.allocState()
    for i in range(len(q)):
        st[i] = float(q[i])
    return st


def _rrtconnect(c: Constraint, starts: np.ndarray, goals: np.ndarray, timeout: float):
    from ompl import base as ob, geometric as og

    si, arr, _mv = _space(c)
    ss = og.SimpleSetup(si)
    keep = [_state(si, q) for q in starts]
    for st in keep:
        ss.addStartState(st)
    goal = ob.GoalStates(si)
    for q in goals:
        keep.append(_state(si, q))
        goal.addState(keep[-1])
    ss.setGoal(goal)
    ss.setPlanner(og.RRTConnect(si))
    t0 = time.perf_counter()
    ok = bool(ss.solve(timeout)) and ss.haveExactSolutionPath()
    length = float("nan")
    if ok:
        ss.simplifySolution()
        p = ss.getSolutionPath()
        length = path_length(np.array([arr(p.getState(i)) for i in range(p.getStateCount())]))
    return ok, 1e3 * (time.perf_counter() - t0), length


def _prm(c: Constraint, starts: np.ndarray, goals: np.ndarray, timeout: float, k: int = 10):
    """OMPL's PRM roadmap, grown in this thread (PRM.solve grows it in a second thread, which
    deadlocks on the Python validity checker), then queried: starts and goals joined to their k
    nearest milestones through the same motion check, shortest path by Dijkstra, the same shortcut
    smoothing as the Mel planner's."""
    from ompl import base as ob, geometric as og
    import scipy.sparse as sp
    from scipy.sparse import csgraph
    from scipy.spatial import cKDTree

    si, arr, _mv = _space(c)
    prm = og.PRM(si)
    prm.setProblemDefinition(ob.ProblemDefinition(si))
    prm.setup()
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        prm.growRoadmap(min(0.25, max(0.01, timeout - (time.perf_counter() - t0))))
        data = ob.PlannerData(si)
        prm.getPlannerData(data)
        n = data.numVertices()
        if n < 2:
            continue
        x = np.array([arr(data.getVertex(i).getState()) for i in range(n)])
        rows, cols = [], []
        for i in range(n):
            for j in data.getEdges(i):
                rows.append(i)
                cols.append(j)
        ends = np.concatenate([starts, goals])
        m = n + len(ends)
        allx = np.concatenate([x, ends])
        _, idx = cKDTree(x).query(ends, k=min(k, n))
        for e, near in enumerate(np.atleast_2d(idx)):
            for j in near:
                if motion_valid(c, ends[e], x[j]):
                    rows.append(n + e)
                    cols.append(int(j))
        r, cl = np.array(rows), np.array(cols)
        w = np.linalg.norm(allx[r] - allx[cl], axis=1) + 1e-12
        g = sp.coo_matrix((w, (r, cl)), shape=(m, m)).tocsr()
        dist, pred, _ = csgraph.dijkstra(g, directed=False, indices=np.arange(n, n + len(starts)),
                                      min_only=True, return_predecessors=True)
        gl = np.arange(n + len(starts), m)
        if np.isfinite(dist[gl]).any():
            node = int(gl[np.argmin(dist[gl])])
            path = [node]
            while pred[node] >= 0:
                node = int(pred[node])
                path.append(node)
            smooth = shortcut(allx[path[::-1]], c)
            return True, 1e3 * (time.perf_counter() - t0), path_length(smooth)
    return False, 1e3 * (time.perf_counter() - t0), float("nan")


def _median(values) -> float:
    v = [x for x in values if np.isfinite(x)]
    return float(np.median(v)) if v else float("nan")


def act_cold(model, net, worlds: int) -> dict:
    """The whole act (reach, transport, place: planner.act.plan_act from HOME) planned cold, as the
    planner service plans a request PlanMemo has not seen, over act_cases(worlds): wall and CPU time
    (time.process_time: this process only, robust to the other processes' load) per act, and the
    1-min load average before and after."""
    from planner.act import plan_act

    load = os.getloadavg()[0]
    walls, cpus, ok = [], [], 0
    for name, ws, grip, prim, goal in act_cases(worlds):
        w, c = time.perf_counter(), time.process_time()
        r = plan_act(model, net, ws, robot.HOME, grip, prim, goal)
        cpus.append(1e3 * (time.process_time() - c))
        walls.append(1e3 * (time.perf_counter() - w))
        ok += r.ok
        print({"act": name, "ok": r.ok, "wall_ms": round(walls[-1], 1), "cpu_ms": round(cpus[-1], 1)},
              file=sys.stderr, flush=True)
    return {"act_cold_acts": len(walls), "act_cold_success": ok, "act_cold_worlds": worlds,
            "act_cold_ms_p50": float(np.median(walls)), "act_cold_ms_max": float(np.max(walls)),
            "act_cold_cpu_ms_p50": float(np.median(cpus)), "act_cold_cpu_ms_max": float(np.max(cpus)),
            "act_cold_load_1min": [round(load, 2), round(os.getloadavg()[0], 2)]}


def measure(quick: bool = False) -> dict:
    model = robot.load_or_default()
    t0 = time.perf_counter()
    net = network.build(model)
    net.frames(model)  # the per-network work of the first query (as the planner service does at start-up)
    net.neighbours()
    build_s = time.perf_counter() - t0
    acts = act_cold(model, net, 1 if quick else ACT_WORLDS)
    n = 4 if quick else 50
    timeout = 2.0 if quick else 5.0
    rows = []
    for i, sc in enumerate(scenes(n)):
        grip, prim, goal = TASKS[i % 2]
        prep = prepare_act(model, layout.workspace_of(sc), grip, prim, goal)
        row = {"scene": i, "task": f"{grip}+{prim}->{goal}", "prepared": prep.ok}
        if prep.ok:
            best = prep.plans[0]
            c = prep.carry(best.family.grasp.held)
            starts, goals = best.family.lifts[:, -1], best.lowers[:, 0]
            t = time.perf_counter()
            mt = connect(net, c, starts, goals, Budget())
            path = shortcut(mt.path, c) if mt.ok else None
            row.update(mel_ok=mt.ok, mel_ms=1e3 * (time.perf_counter() - t),
                       mel_len=path_length(path) if mt.ok else float("nan"))
            row["rrt_ok"], row["rrt_ms"], row["rrt_len"] = _rrtconnect(c, starts, goals, timeout)
            row["prm_ok"], row["prm_ms"], row["prm_len"] = _prm(c, starts, goals, timeout)
        rows.append(row)
        print(row, file=sys.stderr, flush=True)
    done = [r for r in rows if r["prepared"]]
    both = [r for r in done if r["mel_ok"] and r["rrt_ok"]]
    mel_ms = [r["mel_ms"] for r in done if r["mel_ok"]]
    rrt_ms = [r["rrt_ms"] for r in done if r["rrt_ok"]]
    prm_ms = [r["prm_ms"] for r in done if r["prm_ok"]]
    mel_p50 = float(np.percentile(mel_ms, 50)) if mel_ms else float("nan")
    rrt_p50 = float(np.percentile(rrt_ms, 50)) if rrt_ms else float("nan")
    return {
        "scenes": len(rows),
        "scenes_with_goal_sets": len(done),
        "mel_success": sum(r["mel_ok"] for r in done),
        "ompl_rrtconnect_success": sum(r["rrt_ok"] for r in done),
        "ompl_prm_success": sum(r["prm_ok"] for r in done),
        "mel_p50_ms": mel_p50,
        "mel_p95_ms": float(np.percentile(mel_ms, 95)) if mel_ms else float("nan"),
        "ompl_rrtconnect_p50_ms": rrt_p50,
        "ompl_prm_p50_ms": float(np.percentile(prm_ms, 50)) if prm_ms else float("nan"),
        "ratio_p50_vs_rrtconnect": mel_p50 / rrt_p50 if rrt_ms and mel_ms else float("nan"),
        "mel_path_len": _median(r["mel_len"] for r in done),
        "ompl_rrtconnect_path_len": _median(r["rrt_len"] for r in done),
        "ompl_prm_path_len": _median(r["prm_len"] for r in done),
        "ratio_p50_where_both_succeeded": (float(np.median([r["mel_ms"] for r in both]) / np.median([r["rrt_ms"] for r in both]))
                                           if both else float("nan")),
        "ompl_rrtconnect_p50_ms_failures_at_timeout": float(np.median([r["rrt_ms"] for r in done])) if done else float("nan"),
        "bt_scenes": sum(r["task"].startswith("FG+BT") for r in done),
        "mel_success_bt": sum(r["mel_ok"] for r in done if r["task"].startswith("FG+BT")),
        "ompl_rrtconnect_success_bt": sum(r["rrt_ok"] for r in done if r["task"].startswith("FG+BT")),
        "network_build_s": build_s,
        "network_nodes": net.size,
        "ompl_timeout_s": timeout,
        **acts,
    }
