"""The robot model: the URDF is PLATFORM.md's KUKA with a 16-DoF hand; PD drives with gravity compensation."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from twin import hand, physics
from twin.assets import make_urdf
from twin.robot import ARM_JOINTS, HAND_JOINTS, HOME, RobotError, URDF, build_robot

# PLATFORM.md's table: origin xyz, axis, limits (deg), max speed (deg/s)
KUKA = {
    "A1": ((0, 0, 0.400), (0, 0, -1), (-170, 170), 360),
    "A2": ((0.025, 0, 0), (0, 1, 0), (-190, 45), 300),
    "A3": ((0.455, 0, 0), (0, 1, 0), (-120, 156), 360),
    "A4": ((0, 0, 0.035), (-1, 0, 0), (-185, 185), 381),
    "A5": ((0.420, 0, 0), (0, 1, 0), (-120, 120), 388),
    "A6": ((0.080, 0, 0), (-1, 0, 0), (-350, 350), 615),
}


@pytest.fixture(scope="module")
def urdf_tree():
    return ET.parse(URDF).getroot()


@pytest.fixture
def robot():
    scene = physics.create_scene()
    return scene, build_robot(scene)


def _floats(text):
    return tuple(float(v) for v in text.split())


def test_committed_urdf_is_what_the_generator_writes():
    assert URDF.read_text() == make_urdf.urdf()


@pytest.mark.parametrize("name", list(KUKA))
def test_arm_joints_follow_the_platform_table(urdf_tree, name):
    xyz, axis, (lo, hi), speed = KUKA[name]
    joint = urdf_tree.find(f"joint[@name='{name}']")
    assert _floats(joint.find("origin").get("xyz")) == pytest.approx(xyz)
    assert _floats(joint.find("origin").get("rpy")) == (0, 0, 0)
    assert _floats(joint.find("axis").get("xyz")) == pytest.approx(axis)
    limit = joint.find("limit")
    assert float(limit.get("lower")) == pytest.approx(np.deg2rad(lo), abs=1e-5)
    assert float(limit.get("upper")) == pytest.approx(np.deg2rad(hi), abs=1e-5)
    assert float(limit.get("velocity")) == pytest.approx(np.deg2rad(speed), abs=1e-5)


def test_masses_are_plausible(urdf_tree):
    mass = {link.get("name"): float(link.find("inertial/mass").get("value")) for link in urdf_tree.iter("link")}
    arm = sum(mass[n] for n in ("base_link", "link_1", "link_2", "link_3", "link_4", "link_5", "link_6"))
    hand_mass = sum(m for n, m in mass.items() if n.split("_")[0] in ("palm", "index", "middle", "ring", "thumb"))
    assert 48 <= arm <= 56  # datasheet: about 52 kg
    assert 0.8 <= hand_mass <= 1.5  # Allegro v4: 1.08 kg


def test_sixteen_hand_joints_four_per_finger_and_two_grasp_frames(robot):
    _, r = robot
    assert len(r.joints) == 22 and r.articulation.dof == 22
    assert [j.name for j in r.joints] == list(ARM_JOINTS + HAND_JOINTS)
    assert {"grasp_pg", "grasp_fg", "thumb_tip"} <= set(r.links)


def test_flange_at_zero_posture_is_where_the_platform_says(robot):
    _, r = robot
    r.reset(np.zeros(6), hand.OPEN)
    assert r.link_pose("link_6")[:3, 3] == pytest.approx([0.980, 0.0, 0.435], abs=1e-6)


def test_grasp_frames_sit_on_the_palm_side(robot):
    """At zero the palm faces down: the PG object centre is below the palm, the FG frame's z is the spread axis."""
    _, r = robot
    r.reset(np.zeros(6), hand.OPEN)
    palm, pg, fg = (r.link_pose(n) for n in ("palm", "grasp_pg", "grasp_fg"))
    assert pg[2, 3] < palm[2, 3] - 0.05  # object centre below the palm face (palm down)
    assert fg[:3, 2] == pytest.approx([0, 1, 0], abs=1e-5)  # FG object up = palm +y
    assert fg[:3, 1] == pytest.approx([0, 0, -1], abs=1e-5)  # FG y axis = palm normal


def test_gravity_compensation_holds_a_posture_the_bare_pd_sags_from(robot):
    scene, r = robot
    r.reset(HOME + np.deg2rad([0, 30, -20, 0, 0, 0]), hand.OPEN)
    q0 = r.q.copy()
    for _ in range(500):
        r.compensate_gravity()
        scene.step()
    held = np.abs(r.q - q0)[:6].max()
    r.articulation.set_qf(np.zeros(22))  # no feed-forward: the PD alone must carry the arm's weight
    for _ in range(500):
        scene.step()
    sagged = np.abs(r.q - q0)[:6].max()
    assert held < 1e-3
    assert sagged > 5 * held


def test_hand_closes_freely_onto_its_targets(robot):
    scene, r = robot
    target = hand.posture("FG", 1.0)
    r.set_hand_target(target)
    for _ in range(500):
        r.compensate_gravity()
        scene.step()
    assert np.abs(r.hand_q - target).max() < 0.05


@pytest.mark.parametrize("bad, what", [(np.zeros(5), "arm_q"), (np.full(6, np.nan), "arm_q"),
                                       (np.array([0, 0, 0, 0, 2.5, 0]), "A5")])
def test_reset_refuses_a_wrong_joint_vector(robot, bad, what):
    _, r = robot
    with pytest.raises(RobotError, match=what):
        r.reset(bad, hand.OPEN)


def test_hand_synergy_runs_from_open_to_closed_fingers_before_thumb():
    for grip in hand.GRIPS:
        assert hand.posture(grip, 0.0) == pytest.approx(hand.OPEN)
        assert hand.posture(grip, 1.0) == pytest.approx(hand.CLOSED[grip])
        early = hand.posture(grip, 0.3) - hand.OPEN
        assert np.abs(early[:12]).max() > 0.1 and np.abs(early[12:]).max() == 0.0  # thumb waits


def test_opening_starts_where_the_hand_is_and_ends_open():
    start = hand.posture("PG", 1.0) * 0.8
    assert hand.opening(start, 0.0) == pytest.approx(start)
    assert hand.opening(start, 1.0) == pytest.approx(hand.OPEN)


@pytest.mark.parametrize("args, match", [(("XG", 0.5), "grip"), (("PG", 1.5), "closure")])
def test_hand_refuses_unknown_grip_or_closure(args, match):
    with pytest.raises(hand.HandError, match=match):
        hand.posture(*args)


def test_physics_config_refuses_a_bad_time_step():
    with pytest.raises(physics.PhysicsError, match="dt"):
        physics.validate(physics.PhysicsConfig(dt=0.5))
