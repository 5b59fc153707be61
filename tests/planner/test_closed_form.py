"""The closed-form inverse kinematics of the spherical wrist (planner.ik.closed_form, issue 15): exact
postures for every reachable flange pose, the iterative solver's goal postures among them, and the
iterative solver where the closed form does not apply (another arm, the wrist singularity)."""

import dataclasses

import numpy as np

from planner.goals import _flange_sets
from planner.grasp import flange_pose, flange_rotations, hold
from planner.ik import IKParams, closed_form, seeds_for, solve, spherical_wrist, unique
from planner.kinematics import fk
from twin import layout, scenario

WS = layout.workspace_of(scenario.default())


def _angle(d: np.ndarray) -> np.ndarray:
    return np.abs(np.angle(np.exp(1j * d)))


def test_every_branch_reaches_the_pose_and_the_posture_it_came_from_is_among_them(model):
    wrist = spherical_wrist(model)
    assert wrist is not None and wrist.d6 == 0.08
    rng = np.random.default_rng(3)
    q = rng.uniform(model.lower, model.upper, (500, 6))
    poses = fk(model, q)[:, -1]
    qs, ok, singular = closed_form(model, wrist, poses)
    assert qs.shape == (500, 8, 6) and not singular.any()
    reached = fk(model, qs[ok])[:, -1]
    np.testing.assert_allclose(reached, np.repeat(poses, ok.sum(axis=1), axis=0), rtol=0, atol=1e-9)
    assert np.all(qs[ok] >= model.lower) and np.all(qs[ok] <= model.upper)
    found = _angle(qs - q[:, None]).max(axis=2) < 1e-7
    assert found.any(axis=1).all()  # the original posture, up to a turn of 2 pi of a joint


def test_a_pose_out_of_reach_has_no_posture(model):
    pose = np.eye(4)
    pose[:3, 3] = (1.2, 0.0, 0.4)  # 1.2 m: the arm is 0.93 m long
    _, ok, _ = closed_form(model, spherical_wrist(model), pose[None])
    assert not ok.any()


def test_the_iterative_goal_postures_are_front_elbow_up_branches(model):
    """Every posture the iterative solver converges to from seeds_for (the base towards the target,
    elbow up) at the default scene's grasp and place poses is one of the two front branches, within its
    tolerances, up to a turn of 2 pi of A4 or A6; the closed form finds each of those branches."""
    size = np.asarray(WS.object_size, float)
    for grip, centre in (("PG", WS.object_start()), ("FG", WS.object_start()), ("PG", WS.place_position("high"))):
        rots = flange_rotations(model, grip, centre)
        poses = np.array([flange_pose(centre, r, hold(model, grip, size, r)) for r in rots])
        q, ok = solve(model, poses, seeds_for(centre), IKParams(closed_form=False))
        front, fok, _ = closed_form(model, spherical_wrist(model), poses, front_only=True)
        s = len(seeds_for(centre))
        for p in range(len(poses)):
            for row in q[p * s:(p + 1) * s][ok[p * s:(p + 1) * s]]:
                near = _angle(front[p] - row).max(axis=1) < 0.02
                assert (near & fok[p]).any()


def test_goal_sets_are_the_closed_form_front_branches_and_the_iterative_solver_without_it(model):
    centre = WS.object_start()
    size = np.asarray(WS.object_size, float)
    rots = flange_rotations(model, "PG", centre)
    poses = np.array([flange_pose(centre, r, hold(model, "PG", size, r)) for r in rots])
    sets = _flange_sets(model, poses, seeds_for(centre), IKParams())
    front, ok, _ = closed_form(model, spherical_wrist(model), poses, front_only=True)
    for p, got in enumerate(sets):
        np.testing.assert_array_equal(got, unique(front[p][ok[p]], IKParams().duplicate))
    # an arm whose A6 is off A4's axis has no spherical wrist: the iterative solver's sets
    j = list(model.joints)
    j[5] = dataclasses.replace(j[5], origin=(0.08, 0.01, 0.0))
    other = dataclasses.replace(model, joints=tuple(j))
    assert spherical_wrist(other) is None
    q, conv = solve(other, poses, seeds_for(centre))
    s = len(seeds_for(centre))
    iterative = _flange_sets(other, poses, seeds_for(centre), IKParams())
    for p, got in enumerate(iterative):
        np.testing.assert_array_equal(got, unique(q[p * s:(p + 1) * s][conv[p * s:(p + 1) * s]], 0.05))


def test_the_wrist_singularity_is_left_to_the_iterative_solver(model):
    """A5 = 0: A4 and A6 turn about one axis (a continuum of postures); the pose is flagged and its set
    comes from the iterative solver, whose postures reach it."""
    q = np.array([[0.1, -1.2, 1.4, 0.3, 0.0, -0.2]])
    pose = fk(model, q)[:, -1]
    _, _, singular = closed_form(model, spherical_wrist(model), pose)
    assert singular.all()
    got = _flange_sets(model, pose, seeds_for(pose[0, :3, 3]), IKParams())[0]
    assert len(got)
    np.testing.assert_allclose(fk(model, got)[:, -1, :3, 3], np.repeat(pose[:, :3, 3], len(got), 0), atol=2e-4)
