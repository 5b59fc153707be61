"""Execution: the PD drives follow a trajectory, grips hold by friction, outcomes are what the physics says."""

import dataclasses

import numpy as np
import pytest

from twin import execution as ex
from twin import layout, rig, scripted
from twin import scenario as scn
from twin.robot import HOME

S = scn.default()
YAW = {"PG": np.deg2rad(90.0), "FG": np.deg2rad(-60.0)}  # hand headings the scripted IK reaches from HOME
OVER_THE_BAR = [[0.36, 0.0, 0.26], [0.69, 0.07, 0.26]]  # object-centre via points for AT to the high target


def hold(q, seconds: float) -> ex.Trajectory:
    return ex.Trajectory(np.array([0.0, seconds]), np.array([q, q]))


def test_pd_drives_track_a_smooth_trajectory():
    r = rig.build_rig(S, bar=False)
    t = np.linspace(0.0, 2.0, 41)
    swing = np.deg2rad([25.0, 15.0, -20.0, 30.0, 25.0, 40.0])
    q = HOME + np.outer(np.sin(np.pi * t / 2.0) ** 2, swing)
    out = ex.execute(r.scene, r.robot, r.object, S, ex.Trajectory(t, q))
    assert out.max_tracking_error < np.deg2rad(1.0)
    assert np.abs(r.robot.arm_q - q[-1]).max() < np.deg2rad(0.2)
    assert out.collisions == 0


def test_min_jerk_segments_start_and_end_at_rest_on_the_waypoints():
    times = np.array([0.0, 1.0, 3.0])
    q = np.array([HOME, HOME + 0.2, HOME - 0.1])
    ref = ex.min_jerk(times, q)
    pos, vel = ref([0.0, 1.0, 3.0])
    assert pos == pytest.approx(q) and vel == pytest.approx(np.zeros((3, 6)), abs=1e-12)
    pos, vel = ref(0.5)  # mid-segment: half way, at the peak speed 1.875 x the mean
    assert pos[0] == pytest.approx(HOME + 0.1) and vel[0] == pytest.approx(np.full(6, 0.2 * 1.875))


def test_pd_drives_track_a_min_jerk_trajectory():
    r = rig.build_rig(S, bar=False)
    q = np.array([HOME, HOME + np.deg2rad([30, 20, -25, 40, 30, 60]), HOME])
    traj = ex.Trajectory(np.array([0.0, 1.5, 3.0]), q, interpolation="min-jerk")
    out = ex.execute(r.scene, r.robot, r.object, S, traj)
    assert out.max_tracking_error < np.deg2rad(1.0)


@pytest.mark.parametrize("grip", ["PG", "FG"])
def test_grip_lifts_the_object_and_keeps_it_through_a_transport(grip):
    r = rig.build_rig(S, bar=False)
    via = [[0.36, -0.10, 0.20], [0.45, 0.05, 0.25]]
    traj = scripted.pick_and_place(r.robot, S, grip, None, YAW[grip], via=via)
    out = ex.execute(r.scene, r.robot, r.object, S, traj)
    held_at = r.robot.link_pose(scripted.FRAMES[grip])[:3, 3]
    assert out.object_position[2] > 0.2  # lifted off the table (start centre at 0.04)
    assert np.linalg.norm(np.subtract(out.object_position, held_at)) < 0.02  # still in the hand
    assert out.placed_at is None and out.collisions == 0


@pytest.mark.parametrize("goal", ["high", "low"])
def test_an_object_resting_on_a_target_is_reported_there(goal):
    r = rig.build_rig(S)
    rig.place_object(r, layout.place_position(S, goal))
    out = ex.execute(r.scene, r.robot, r.object, S, hold(HOME, 0.3))
    assert out.placed_at == goal and out.upright
    assert out.object_position[:2] == pytest.approx(S.targets[goal].position, abs=2e-3)


def test_an_object_on_the_table_beside_the_targets_is_reported_nowhere():
    r = rig.build_rig(S)
    out = ex.execute(r.scene, r.robot, r.object, S, hold(HOME, 0.3))
    assert out.placed_at is None and out.collisions == 0


def test_a_pg_over_the_bar_places_the_object_on_the_high_target():
    r = rig.build_rig(S)
    traj = scripted.pick_and_place(r.robot, S, "PG", "high", YAW["PG"], via=OVER_THE_BAR)
    out = ex.execute(r.scene, r.robot, r.object, S, traj)
    assert out.placed_at == "high" and out.upright
    assert out.collisions == 0, out.contacts


def test_a_trajectory_driven_into_the_bar_is_a_collision():
    r = rig.build_rig(S)
    through = [[0.36, 0.0, 0.10], [0.69, 0.07, 0.10]]  # the hand passes at the bar's height
    traj = scripted.pick_and_place(r.robot, S, "PG", "high", YAW["PG"], via=through)
    out = ex.execute(r.scene, r.robot, r.object, S, traj)
    assert out.collisions >= 1
    assert any(c.endswith("/bar") for c in out.contacts), out.contacts


def test_the_same_trajectory_gives_the_same_outcome():
    outcomes = []
    for _ in range(2):
        r = rig.build_rig(S, bar=False)
        traj = scripted.pick_and_place(r.robot, S, "PG", None, YAW["PG"], via=[[0.36, 0.0, 0.12]])
        outcomes.append(ex.execute(r.scene, r.robot, r.object, S, traj))
    assert outcomes[0] == outcomes[1]


@pytest.fixture(scope="module")
def robot():
    return rig.build_rig(S).robot


@pytest.mark.parametrize("change, match", [
    (dict(times=np.array([0.0, 1.0, 1.0])), "times"),
    (dict(q=np.zeros((3, 5))), "q"),
    (dict(q=np.array([HOME, HOME, HOME + [0, 0, 0, 0, 3.0, 0]])), "A5"),
    (dict(times=np.array([0.0, 1.0, 1.01])), "rad/s"),
    (dict(grip="XG"), "grip"),
    (dict(grip="PG", t_close=5.0), "t_close"),
    (dict(interpolation="spline"), "interpolation"),
    # A6 turns 8 rad in 1 s: 8 rad/s on average is within its 10.7 rad/s, the min-jerk peak (15 rad/s) is not
    (dict(q=np.array([HOME + [0, 0, 0, 0, 0, -4], HOME + [0, 0, 0, 0, 0, 4], HOME + [0, 0, 0, 0, 0, 4]]),
          interpolation="min-jerk"), "A6 would move"),
])
def test_malformed_trajectories_are_refused_naming_the_field(robot, change, match):
    q = np.array([HOME, HOME + 0.1, HOME + 0.2])
    traj = dataclasses.replace(ex.Trajectory(np.array([0.0, 1.0, 2.0]), q), **change)
    with pytest.raises(ex.ExecutionError, match=match):
        ex.validate(traj, robot)


def _world_and_robot(bar: bool):
    from twin.robot import build_robot
    from twin.world import World

    world = World(S)
    world.set_bar(bar)
    return world, build_robot(world.scene)


@pytest.mark.parametrize("bar, hits_bar", [(True, True), (False, False)])
def test_in_the_workspace_world_the_bar_counts_only_when_it_is_there(bar, hits_bar):
    """twin/world.py's scene: the robot added to it, the kinematic bar present or parked away."""
    world, robot = _world_and_robot(bar)
    through = [[0.36, 0.0, 0.10], [0.69, 0.07, 0.10]]
    traj = scripted.pick_and_place(robot, S, "PG", "high", YAW["PG"], via=through)
    out = ex.execute(world.scene, robot, world.object, S, traj)
    assert any(c.endswith("/bar") for c in out.contacts) == hits_bar, out.contacts


def test_in_the_workspace_world_a_pg_over_the_bar_lands_on_the_high_target():
    world, robot = _world_and_robot(True)
    traj = scripted.pick_and_place(robot, S, "PG", "high", YAW["PG"], via=OVER_THE_BAR)
    out = ex.execute(world.scene, robot, world.object, S, traj)
    assert out.placed_at == "high" and out.collisions == 0, out
