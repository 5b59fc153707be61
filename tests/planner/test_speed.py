"""The planner's fast paths decide exactly what the plain tests decide (issue 15: the act in 300 ms).

- segment_box_distance2 in closed form against a densely sampled segment and a bounded scalar minimiser;
- in_collision (shapes stacked into one call per kind) against contacts + self_contacts, shape by shape;
- paths_valid / first_invalid (every path's dense postures in one test) against motion_valid per step;
- offset_paths with one offset per posture (one IK for all) against one call per posture;
- PlanMemo: a repeated request is answered from memory with the same result, any change plans anew.
"""

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from planner import collision, network
from planner.act import prepare_act
from planner.constraint import first_invalid, interpolate, motion_valid, paths_valid
from planner.geometry import point_box_distance2, segment_box_distance2
from planner.goals import offset_paths
from planner.grasp import APPROACH, approach_direction
from planner.kinematics import fk
from twin import layout, scenario

WS = layout.workspace_of(scenario.default())


@pytest.fixture(scope="module")
def prepared(model):
    return prepare_act(model, WS, "FG", "BT", "low")


def test_segment_box_distance_is_the_exact_minimum():
    rng = np.random.default_rng(3)
    n = 400
    a = rng.uniform(-1, 1, (n, 3))
    d = rng.uniform(-1, 1, (n, 3)) * rng.choice([0.0, 1.0, 1.0], (n, 3))  # some axis-parallel segments
    d[:5] = 0.0  # points
    lo = rng.uniform(-0.5, 0.0, (n, 3))
    hi = lo + rng.uniform(0.0, 0.5, (n, 3))
    got = segment_box_distance2(a, d, lo, hi)
    t = np.linspace(0.0, 1.0, 2001)
    sampled = point_box_distance2(a[:, None] + t[None, :, None] * d[:, None], lo[:, None], hi[:, None]).min(axis=1)
    assert np.all(got <= sampled + 1e-12)  # never above any point of the segment
    for i in range(0, n, 20):
        f = lambda s, i=i: float(point_box_distance2(a[i] + s * d[i], lo[i], hi[i]))  # noqa: E731
        best = minimize_scalar(f, bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-12}).fun
        assert got[i] == pytest.approx(min(best, f(0.0), f(1.0)), abs=1e-12)
    assert (got == 0).any() and (got > 0).any()


def test_in_collision_is_the_union_of_every_named_contact(model, prepared):
    rng = np.random.default_rng(0)
    frames = fk(model, rng.uniform(model.lower, model.upper, (3000, 6)))
    constraints = [prepared.c_reach, prepared.c_open, prepared.carry(prepared.plans[0].family.grasp.held)]
    for c in constraints:
        b = collision.bodies(model, frames, c.hand, c.held)
        plain = np.any([h.any(axis=1) for h in collision.contacts(c.scene, b).values()]
                       + list(collision.self_contacts(b).values()), axis=0)
        fast = collision.in_collision(c.scene, b)
        assert np.array_equal(fast, plain)
        assert fast.any() and not fast.all()


def test_batched_path_checks_decide_what_the_step_by_step_checks_decide(model, prepared):
    c = prepared.carry(prepared.plans[0].family.grasp.held)
    rng = np.random.default_rng(1)
    good = prepared.plans[0].lowers  # checked valid lowering paths
    noisy = good + rng.normal(0.0, 0.3, good.shape)  # many of them collide now
    paths = np.clip(np.concatenate([good, noisy]), model.lower, model.upper)
    got = paths_valid(c, paths)
    want = np.array([c.valid(p).all() and all(motion_valid(c, a, b) for a, b in zip(p[:-1], p[1:])) for p in paths])
    assert np.array_equal(got, want) and want.any() and not want.all()
    reasons = first_invalid(c, paths)
    for p, ok, why in zip(paths, want, reasons):
        dense = np.concatenate([interpolate(a, b) for a, b in zip(p[:-1], p[1:])])
        bad = np.nonzero(~c.valid(dense))[0]
        assert why == ("valid" if ok else c.why(dense[bad[0]]))


def test_offset_paths_batched_equal_one_call_per_posture(model, prepared):
    fam = prepared.plans[:2]
    q = np.concatenate([p.family.grasp.q for p in fam])
    offsets = np.concatenate([np.tile(-APPROACH * approach_direction(model, "FG", p.family.grasp.rot_f),
                                      (len(p.family.grasp.q), 1)) for p in fam])
    paths, ok = offset_paths(model, q, offsets)
    for i in range(len(q)):
        one, one_ok = offset_paths(model, q[i:i + 1], offsets[i])
        assert np.array_equal(paths[i], one[0]) and ok[i] == one_ok[0]


def test_a_repeated_request_is_answered_from_memory_and_a_changed_one_is_planned(net, tmp_path, monkeypatch):
    from dataclasses import replace

    from bus.messages import PlanRequest
    from planner.robot import HOME
    from services.nodes.planner import PlannerConfig, PlannerService
    from tests.scenes import scene_message_of

    scene = scene_message_of(scenario.default())
    service = PlannerService(PlannerConfig(cache_dir=str(tmp_path), memo=4), net=net)
    req = PlanRequest(t=1.0, scene=scene, start=HOME.copy(), goal="high", grip="PG", transport="AT")
    first, again = service.plan(req), service.plan(replace(req, t=2.0))
    assert first.reply.ok and not first.reply.telemetry["memo"] and again.reply.telemetry["memo"]
    assert np.array_equal(first.reply.trajectory.q, again.reply.trajectory.q)
    assert again.reply.trajectory.t == 2.0 and again.reinforcement[0].t == 2.0  # this request's own time
    assert again.reply.telemetry["planned_ms"] == first.reply.telemetry["plan_ms"]
    assert again.reply.telemetry["plan_ms"] < first.reply.telemetry["plan_ms"]
    from planner.act import PlanResult
    from services.nodes import planner as node

    calls = []  # from here on the planning itself is not what is tested: count what reaches plan_act
    monkeypatch.setattr(node, "plan_act", lambda *a, **k: calls.append(a) or PlanResult(False, "stub", None, {"plan_ms": 5.0}))
    moved = replace(scene, object_position=tuple(np.add(scene.object_position, (0.001, 0.0, 0.0))))
    assert not service.plan(replace(req, scene=moved)).reply.telemetry["memo"]  # another scene: planned anew
    assert not service.plan(replace(req, start=HOME + 0.01)).reply.telemetry["memo"]
    assert not service.plan(replace(req, grip="FG", transport="BT", goal="low")).reply.telemetry["memo"]
    assert service.plan(replace(req, scene=moved)).reply.telemetry["memo"] and len(calls) == 3
    assert (service.memo.hits, service.memo.misses) == (2, 4)
    service.plan(replace(req, goal="low"))  # a fifth act: the least recently used (the first) is forgotten
    assert not service.plan(req).reply.telemetry["memo"] and len(calls) == 5
    off = PlannerService(PlannerConfig(cache_dir=str(tmp_path), memo=0), net=net)
    assert not any(off.plan(req).reply.telemetry["memo"] for _ in range(2)) and len(calls) == 7


def test_the_memo_size_is_checked():
    from services.nodes.planner import PlannerConfig

    assert PlannerConfig.from_env({"MF_PLANNER_MEMO": "0"}).memo == 0
    for bad in ("many", "-1"):
        with pytest.raises(ValueError, match="MF_PLANNER_MEMO"):
            PlannerConfig.from_env({"MF_PLANNER_MEMO": bad})


# ---- the whole act cold (issue 15, item 4): the second round of fast paths, each against its plain form


def test_fk_is_bit_for_bit_the_joint_by_joint_chain(model):
    from planner.kinematics import _fk_joint_by_joint

    rng = np.random.default_rng(5)
    for m in (1, 7, 3000):
        q = rng.uniform(1.5 * model.lower, 1.5 * model.upper, (m, 6))
        assert np.array_equal(fk(model, q), _fk_joint_by_joint(model, q))


def test_ik_rotation_error_is_scipys_rotvec():
    from scipy.spatial.transform import Rotation

    from planner.ik import rotvec

    rng = np.random.default_rng(6)
    big = Rotation.random(20000, random_state=7)
    small = Rotation.from_rotvec(rng.normal(size=(2000, 3)) * 1e-4)  # the Taylor branch near convergence
    half_turns = Rotation.from_rotvec(rng.normal(size=(200, 3)) * 0.01 + [0.0, 0.0, 3.1])  # angles near pi
    for r in (big, small, half_turns, Rotation.identity(3)):
        m = r.as_matrix()
        np.testing.assert_allclose(rotvec(m), Rotation.from_matrix(m).as_rotvec(), rtol=0, atol=1e-12)


def test_ik_iteration_cap_loses_no_goal_posture(model, prepared):
    """80 iterations (planner.ik.IKParams) converge exactly the rows that 120 converge, at the same
    postures, for the grasp and the place IK of the FG + BT act (the rows left never converge)."""
    from planner.goals import _flange_sets
    from planner.grasp import flange_pose, flange_rotations
    from planner.ik import IKParams, seeds_for, solve

    x1 = WS.object_start()
    target = WS.place_position("low")
    held = prepared.plans[0].family.grasp.held
    for centre in (x1, target):
        poses = np.array([flange_pose(centre, r, held) for r in flange_rotations(model, "FG", centre)])
        q80, ok80 = solve(model, poses, seeds_for(centre))
        q120, ok120 = solve(model, poses, seeds_for(centre), IKParams(iterations=120))
        assert np.array_equal(ok80, ok120) and ok80.any() and not ok80.all()
        assert np.array_equal(q80[ok80], q120[ok120])
        assert len(_flange_sets(model, poses, seeds_for(centre), IKParams())) == len(poses)


def test_owners_valid_is_the_plain_all_of_each_owner(model, prepared):
    from planner.constraint import owners_valid

    c = prepared.carry(prepared.plans[0].family.grasp.held)
    rng = np.random.default_rng(8)
    good = prepared.plans[0].lowers.reshape(-1, 6)  # valid postures; noisy copies, many not
    q = np.concatenate([np.clip(good + rng.normal(0.0, 0.4, good.shape), model.lower, model.upper), good])
    owner = np.sort(rng.integers(0, 40, len(q)))
    want = np.bincount(owner[~c.valid(q)], minlength=41) == 0  # owner 40 has no posture: valid
    for stride in (1, 3, 8, 1000):
        assert np.array_equal(owners_valid(c, q, owner, 41, stride), want)
    assert want.any() and not want.all()


def test_batched_reasons_are_the_reasons_one_by_one(model, prepared):
    rng = np.random.default_rng(9)
    q = rng.uniform(model.lower, model.upper, (60, 6))
    for c in (prepared.c_reach, prepared.carry(prepared.plans[0].family.grasp.held)):
        whys = c.whys(q)
        assert whys == [c.why(p) for p in q]
        assert "valid" in whys and len(set(whys)) > 2
    assert prepared.c_reach.whys(np.zeros((0, 6))) == []


def test_the_network_keeps_its_nodes_frames(model, net):
    frames = net.frames(model)
    assert net.frames(model) is frames and np.array_equal(frames, fk(model, net.nodes))
    grown = net.copy()
    extra = net.nodes[:5] + 0.01
    grown.add(extra)
    assert np.array_equal(grown.frames(model), fk(model, grown.nodes)) and net.frames(model) is frames


# ---- the whole act cold, third round (issue 15, item 4): each fast path against its plain form, bit for bit


def _acts(model):
    """The default scene's two paper acts, prepared: their reach, open-hand and carry constraints."""
    out = []
    for grip, prim, goal in (("PG", "AT", "high"), ("FG", "BT", "low")):
        p = prepare_act(model, WS, grip, prim, goal)
        out.append((p, [p.c_reach, p.c_open, *(p.carry(pp.family.grasp.held) for pp in p.plans[:2])]))
    return out


def _postures(model, net, prepared, rng):
    """Network nodes, random postures and postures near the act's place paths (near contacts)."""
    lowers = prepared.plans[0].lowers.reshape(-1, 6)
    near = np.clip(np.repeat(lowers, 20, axis=0) + rng.normal(0.0, 0.05, (20 * len(lowers), 6)), model.lower, model.upper)
    return [net.nodes, rng.uniform(model.lower, model.upper, (5000, 6)), near, net.nodes[:7]]


def test_overlap_broad_phase_is_the_all_of_the_three_axes():
    from planner.geometry import _overlap

    rng = np.random.default_rng(10)
    c, e = rng.uniform(-1, 1, (500, 3)), rng.uniform(0, 0.3, (500, 3))
    bc, be = rng.uniform(-1, 1, (9, 3)), rng.uniform(0, 0.3, (9, 3))
    want = np.all(np.abs(c[:, None, :] - bc[None]) <= e[:, None, :] + be[None] + 1e-12, axis=-1)
    got = _overlap(np.abs(c[:, 0, None] - bc[None, :, 0]) <= (e[:, 0, None] + be[None, :, 0]) + 1e-12,
                   lambda i: np.abs(c[:, i, None] - bc[None, :, i]) <= (e[:, i, None] + be[None, :, i]) + 1e-12)
    assert np.array_equal(got, want) and want.any() and not want.all()


def test_bodies_from_shape_tables_are_the_shapes_one_by_one(model, prepared):
    from dataclasses import fields

    rng = np.random.default_rng(11)
    held = prepared.plans[0].family.grasp.held
    for m in (1, 7, collision.BATCHED_BODIES + 100):  # both of `bodies`' ways
        frames = fk(model, rng.uniform(model.lower, model.upper, (m, 6)))
        for hand in ("open", "closed", "opening-FG"):
            for h in (None, held):
                a, b = collision.bodies(model, frames, hand, h), collision._bodies_shape_by_shape(model, frames, hand, h)
                for f in fields(a):
                    x, y = getattr(a, f.name), getattr(b, f.name)
                    assert (x == y) if isinstance(x, tuple) else (np.array_equal(x, y) and x.dtype == y.dtype), f.name


def test_compatible_tests_exactly_what_every_probe_point_says(model, net):
    from planner.primitive import _compatible_all_points, compatible

    rng = np.random.default_rng(12)
    for prepared, cs in _acts(model):
        for c in cs[2:]:  # the carry constraints hold the primitive
            for q in _postures(model, net, prepared, rng):
                b = collision.bodies(model, fk(model, q), c.hand, c.held)
                want = _compatible_all_points(c.scene, b, c.primitive)
                assert np.array_equal(compatible(c.scene, b, c.primitive), want)
        b = collision.bodies(model, fk(model, net.nodes), cs[2].hand, cs[2].held)
        fits = compatible(cs[2].scene, b, cs[2].primitive)
        assert fits.any() and not fits.all()  # both answers occur over the network


def test_valid_each_answers_what_one_call_per_constraint_answers(model, net):
    from planner.constraint import owners_valid, owners_valid_each, paths_valid, paths_valid_each, valid_each

    rng = np.random.default_rng(13)
    for prepared, cs in _acts(model):
        qs = _postures(model, net, prepared, rng)
        many = [c for c in cs for _ in qs]  # several holds in one group, other constraints beside them
        got = valid_each(many, qs * len(cs), chunk=1000)  # chunks cut across the constraints' postures
        want = [c.valid(q) for c, q in zip(many, qs * len(cs))]
        assert all(np.array_equal(g, w) for g, w in zip(got, want))
        assert any(w.any() and not w.all() for w in want)
        assert [len(v) for v in valid_each(cs[:2], [np.zeros((0, 6)), qs[3]])] == [0, 7]
        paths = [p.lowers for p in prepared.plans[:2]]
        noisy = [np.clip(p + rng.normal(0.0, 0.2, p.shape), model.lower, model.upper) for p in paths]
        pc = [cs[2], cs[-1], cs[2], cs[1]]
        pp = [paths[0], paths[-1], noisy[0], noisy[-1][:0]]
        assert all(np.array_equal(g, paths_valid(c, p)) for g, c, p in zip(paths_valid_each(pc, pp), pc, pp))
        q = qs[2]
        owner = np.sort(rng.integers(0, 30, len(q)))
        jobs = [(q, owner, 31), (q[:0], owner[:0], 2), (q[::2], owner[::2], 31)]
        for g, (pts, own, n), c in zip(owners_valid_each(cs[1:4], jobs), jobs, cs[1:4]):
            assert np.array_equal(g, owners_valid(c, pts, own, n))


def test_knn_graph_from_the_networks_neighbours_is_the_plain_graph(model, net):
    from planner.search import _graph

    rng = np.random.default_rng(14)
    near = net.neighbours()
    big = 1 << 40
    assert near is not None and near[0].shape == (net.size, network.NEAR)
    for prepared, cs in _acts(model):
        for c in cs:
            valid = c.valid_frames(net.frames(model))
            ids = np.nonzero(valid)[0]
            starts = prepared.plans[0].family.lifts[:, -1]
            goals = np.concatenate([prepared.plans[0].lowers[:, 0], net.nodes[ids[:1]]])  # a goal on a node
            added = rng.uniform(model.lower, model.upper, (50, 6))  # nodes refinement added (ids >= N0)
            for extra, extra_ids in ((np.zeros((0, 6)), np.zeros(0, int)), (added, net.size + np.arange(50))):
                x = np.concatenate([net.nodes[ids], extra, starts, goals])
                gid = np.concatenate([ids, extra_ids, big + np.arange(len(starts)), 2 * big + np.arange(len(goals))])
                banned = {(int(gid[0]), int(gid[5]))}
                a, b = _graph(x, net.params.k, banned, gid, near), _graph(x, net.params.k, banned, gid)
                assert a.shape == b.shape and np.array_equal(a.indptr, b.indptr)
                assert np.array_equal(a.indices, b.indices) and np.array_equal(a.data, b.data)
    tiny = network.PostureNetwork(np.repeat(net.nodes[:5], 2, axis=0), net.params, net.model_key)
    assert tiny.neighbours() is None  # coinciding nodes: every row is queried


def test_memoised_node_masks_are_the_plain_node_masks(model, net):
    """Every constraint of two acts in one scene, a moved scene and a fresh network's memo: the node
    mask from the memo (NodeMasks, filled by the constraints before it) is bit for bit valid_frames'."""
    from dataclasses import replace

    from planner.collision import NodeMasks

    frames = net.frames(model)
    memo = NodeMasks(model, frames)
    cs = [c for _, group in _acts(model) for c in group]
    shift = np.array([0.03, 0.02, 0.0])  # every box moved over the table
    moved = replace(cs[0], scene=replace(cs[0].scene, lo=cs[0].scene.lo + shift, hi=cs[0].scene.hi + shift))
    for c in (*cs, moved, *cs[:3]):
        want = c.valid_frames(frames)
        assert np.array_equal(c.valid_nodes(memo), want) and want.any() and not want.all()
    assert len(memo._memo) > 0 and net.masks(model) is net.masks(model)
    small = NodeMasks(model, frames)
    small.LIMIT = 5  # entries dropped as it fills: still the same answers
    for c in cs[:4]:
        assert np.array_equal(c.valid_nodes(small), c.valid_frames(frames)) and len(small._memo) <= 5


def test_offset_paths_of_several_lengths_in_one_ik_per_step_are_each_its_own(model, prepared):
    from planner.goals import offset_paths_each
    from planner.grasp import LIFT, UP

    q = np.concatenate([p.family.grasp.q for p in prepared.plans[:2]])
    back = np.tile(-APPROACH * approach_direction(model, "FG", prepared.plans[0].family.grasp.rot_f), (len(q), 1))
    jobs = [(q, back), (q, LIFT * UP), (q[:0], LIFT * UP), (q[:3], 0.045 * UP)]  # 6, 3, no and 5 steps
    for (paths, ok), (qj, off) in zip(offset_paths_each(model, jobs), jobs):
        one, one_ok = offset_paths(model, qj, off)
        assert np.array_equal(paths, one) and np.array_equal(ok, one_ok)
    assert offset_paths_each(model, [(q, back)])[0][1].any()
