"""Forward and inverse kinematics of the KR 6 R900 sixx (PLATFORM.md) and the shared URDF model."""

import numpy as np
import pytest

from planner import ik, robot
from planner.errors import PlannerInputError, RobotModelError
from planner.kinematics import check_postures, fk, jacobian

DEG = np.pi / 180


def test_zero_posture_points_along_x_with_the_flange_at_platform_md_coordinates():
    f = fk(robot.default(), np.zeros((1, 6)))[0, -1]
    np.testing.assert_allclose(f[:3, 3], [0.980, 0.0, 0.435], atol=1e-12)
    np.testing.assert_allclose(f[:3, :3], np.eye(3), atol=1e-12)


def test_upright_home_puts_the_forearm_horizontal_above_the_shoulder():
    frames = fk(robot.default(), robot.HOME[None])[0]
    np.testing.assert_allclose(frames[3, :3, 3], [0.025, 0.0, 0.855], atol=1e-12)  # elbow above A2
    np.testing.assert_allclose(frames[-1, :3, 3], [0.525, 0.0, 0.890], atol=1e-12)


def test_a1_turns_the_arm_clockwise_seen_from_above():
    q = np.zeros((1, 6))
    q[0, 0] = 90 * DEG  # axis 0 0 -1
    np.testing.assert_allclose(fk(robot.default(), q)[0, -1, :3, 3], [0.0, -0.980, 0.435], atol=1e-12)


def test_urdf_model_is_the_platform_table():
    urdf, table = robot.load(), robot.default()
    for a, b in zip(urdf.joints, table.joints):
        assert a.name == b.name and a.origin == b.origin and a.axis == b.axis
        assert a.lower == pytest.approx(b.lower, abs=1e-5) and a.upper == pytest.approx(b.upper, abs=1e-5)
        assert a.max_speed == pytest.approx(b.max_speed, abs=1e-4)
    # grasp frames (tuned by the twin's simulation, so only their meaning is fixed): z is the object's
    # up axis, palm +z for the top grasp (palm facing down), palm +y for the side grasp (palm vertical)
    np.testing.assert_allclose(urdf.grasp["PG"][:3, 2], [0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(urdf.grasp["FG"][:3, 2], [0, 1, 0], atol=1e-6)
    for grip in ("PG", "FG"):
        r = urdf.grasp[grip][:3, :3]
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
        assert urdf.grasp[grip][2, 3] < -0.02  # the object lies on the palm side (-z)


def test_a_missing_urdf_is_named(tmp_path):
    with pytest.raises(RobotModelError, match="cannot read"):
        robot.load(tmp_path / "nope.urdf")


def test_jacobian_matches_finite_differences():
    model = robot.default()
    rng = np.random.default_rng(0)
    q = rng.uniform(model.lower / 2, model.upper / 2, (5, 6))
    frames = fk(model, q)
    jac = jacobian(model, frames, frames[:, -1, :3, 3])
    eps = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        f2 = fk(model, q + dq)
        dp = (f2[:, -1, :3, 3] - frames[:, -1, :3, 3]) / eps
        np.testing.assert_allclose(jac[:, :3, i], dp, atol=1e-5)


def test_ik_reaches_random_reachable_poses_within_limits():
    model = robot.default()
    rng = np.random.default_rng(1)
    truth = rng.uniform(model.lower / 2, model.upper / 2, (6, 6))
    targets = fk(model, truth)[:, -1]
    params = ik.IKParams(iterations=200)
    for t in targets:
        q, ok = ik.solve(model, t[None], ik.seeds_for(t[:3, 3]), params)
        assert ok.any()
        sol = q[ok]
        assert np.all(sol >= model.lower) and np.all(sol <= model.upper)
        reached = fk(model, sol)[:, -1]
        np.testing.assert_allclose(reached[:, :3, 3], np.broadcast_to(t[:3, 3], (len(sol), 3)), atol=params.pos_tol)


def test_bad_posture_shapes_are_named():
    with pytest.raises(PlannerInputError, match="shape"):
        check_postures(robot.default(), np.zeros(5))
    with pytest.raises(PlannerInputError, match="finite"):
        check_postures(robot.default(), np.full(6, np.nan))
