"""Plans executed in the twin's world: the failure modes issue 11 found on perturbed scenes, fixed.

1. The whole scene 3 cm closer to the robot: the FG + BT transport to low swung the held object into
   the robot's own base column, which knocked it out of the hand (the object ended on no target). The
   planner now tests the hand and the carried object against the arm (planner/collision.py SELF_PAIRS),
   and the twin counts a carried object hitting the arm as a collision (twin/execution.py ARM_LINKS).
2. A PG placed on the high target close behind the deck touched the bar's back edge with a fingertip
   curled under the palm: the closed hand's shape now holds the fingertips (planner/robot.py).
"""

import dataclasses

import numpy as np
import pytest

from planner import robot
from planner.act import plan_act
from planner.collision import bodies, self_contacts
from planner.constraint import interpolate
from planner.kinematics import fk
from twin import layout
from twin.scenario import default, validate


def shifted(s, dx=0.0, dy=0.0):
    def move(p):
        return (p[0] + dx, p[1] + dy)

    return validate(dataclasses.replace(
        s, object=dataclasses.replace(s.object, position=move(s.object.position)),
        bridge=dataclasses.replace(s.bridge, position=move(s.bridge.position)),
        targets={g: dataclasses.replace(t, position=move(t.position)) for g, t in s.targets.items()}))


def execute(scenario, result):
    from twin import execution as ex
    from twin.robot import build_robot
    from twin.world import World

    tr = result.trajectory
    traj = ex.Trajectory(tr.times, tr.q, tr.grip, tr.close_at, tr.open_at, tr.close_s, tr.open_s, "min-jerk")
    world = World(scenario)
    return ex.execute(world.scene, build_robot(world.scene), world.object, scenario, traj)


@pytest.fixture(scope="module")
def near(model, net):
    s = shifted(default(), dx=-0.03)
    return s, plan_act(model, net, layout.workspace_of(s), robot.HOME, "FG", "BT", "low")


def test_the_transport_keeps_the_carried_object_off_the_arm(model, near):
    _, result = near
    assert result.ok, result.reason
    path, c = result.phases["transport"]
    dense = np.concatenate([interpolate(a, b, 0.005) for a, b in zip(path[:-1], path[1:])])
    hits = self_contacts(bodies(model, fk(model, dense), c.hand, c.held))
    assert not any(h.any() for h in hits.values())


def test_the_shifted_scene_puts_the_object_on_the_low_target(near):
    scenario, result = near
    out = execute(scenario, result)
    assert out.placed_at == "low" and out.collisions == 0, out


def test_a_carried_object_in_the_base_column_is_in_p_o(model):
    """Self-collision by hand: the FG hold of the default object, the flange put so the object sits
    inside the base column's capsule (radius 0.12 m around the A1 axis)."""
    from planner.constraint import Constraint
    from planner.collision import scene_from
    from planner.grasp import flange_rotations, hold

    ws = layout.workspace_of(default())
    rot = flange_rotations(model, "FG", np.array([0.35, 0.0, 0.04]))[0]
    h = hold(model, "FG", np.array(ws.object_size), rot)
    c = Constraint(model, scene_from(ws, object_at=None), "closed", h)
    frames = fk(model, robot.HOME[None])
    b = bodies(model, frames, "closed", h)
    # move the held object's box onto the A1 axis at z = 0.25 (inside the base column), nothing else
    i = b.box_names.index("object")
    b.box_c[i][:] = [0.0, 0.0, 0.25]
    assert self_contacts(b)[("object", "base")].all()
    b.box_c[i][:] = [0.40, 0.0, 0.25]  # 0.4 m out: free of the column
    assert not self_contacts(b)[("object", "base")].any()
    assert c.valid(robot.HOME)[0]  # HOME itself holds the object well clear of the arm
