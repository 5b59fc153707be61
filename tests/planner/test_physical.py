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


def _hand_shapes(state_q):
    """The twin's hand collision shapes at hand posture `state_q`: (group, link, lo, hi) per shape, its
    bounding box in the flange frame F (exact for boxes and spheres; a cylinder's or capsule's box in
    its own frame, turned into F)."""
    from twin.robot import build_robot
    from twin.world import World

    from tests.planner.hand_sweep import part_of, shape_points

    world = World(default())  # held: the robot's scene lives as long as the world
    rb = build_robot(world.scene)
    rb.reset(rb.arm_q, state_q)
    out = []
    for name, pts in shape_points(rb, ("palm", "thumb", "fingers")):
        out.append((part_of(name)[0], name, pts.min(0), pts.max(0)))
    return out


def test_the_open_hand_of_the_planner_encloses_the_twins_open_hand():
    """P_O's open hand (reach, approach, retreat) must enclose the twin's: the thumb's box once ended
    8 mm above the distal fingertip sphere, and a reach that the planner judged clear by 5 mm swept
    the tip through the object's top edge and knocked it over before the grasp (campaign seed 1,
    world 19, PG + AT). Every shape of the twin's open hand lies in a box of its group (the palm's
    wrist adapter in the flange box), standing, to 0.1 mm; ROBOT_MARGIN covers the PD-held hand's sag."""
    from twin import hand

    boxes = {b.name: b for b in (*robot.HAND_SHAPES["open"], *robot.ARM_BOXES)}
    allowed = {"palm": ("palm", "flange"), "thumb": ("thumb",), "fingers": ("fingers",)}

    def inside(lo, hi, b):
        c, h = np.asarray(b.center), np.asarray(b.half_size)
        return np.all(lo >= c - h - 1e-4) and np.all(hi <= c + h + 1e-4)

    for group, link, lo, hi in _hand_shapes(hand.OPEN):
        assert any(inside(lo, hi, boxes[n]) for n in allowed[group]), (link, lo.round(4), hi.round(4))


@pytest.mark.parametrize("grip", ["PG", "FG"])
def test_the_opening_hands_boxes_enclose_the_twins_hand_as_it_opens(grip):
    """The place is checked with the hand opening (planner/robot.py "opening-<grip>"): at progress steps
    between the measured ones, every collision shape of the twin's fingers and thumb, as it leaves the
    closed grip (after the first span: the hand still round the object, the "closed" boxes), lies in one
    of the sweep's boxes (across the fingers as wide as the closed hand's boxes)."""
    from tests.planner.hand_sweep import PALM_Y, SPANS, part_of, shape_points
    from twin import hand
    from twin.robot import build_robot
    from twin.world import World

    world = World(default())
    rb = build_robot(world.scene)
    boxes = [(np.asarray(b.center) - b.half_size, np.asarray(b.center) + b.half_size)
             for b in robot.HAND_SHAPES[f"opening-{grip}"] if b.name.startswith("opening_")]
    for part, (first, last, spans) in SPANS.items():
        start = first + (last - first) / spans
        for p in np.linspace(start, last, 23):
            rb.reset(rb.arm_q, hand.opening(hand.CLOSED[grip], float(p)))
            for link, c in shape_points(rb):
                if part_of(link)[0] != part:
                    continue
                lo, hi = c.min(0), c.max(0)
                lo[1], hi[1] = max(lo[1], -PALM_Y), min(hi[1], PALM_Y)
                assert any(np.all(lo >= a - 1e-4) and np.all(hi <= b + 1e-4) for a, b in boxes), (grip, link, p)


def test_a_fg_beside_a_pillar_opens_its_hand_clear_of_it(model, net):
    """Campaign seed 1 world 27 (the low target 8.8 cm toward the left pillar): the FG place the planner
    chose before the opening hand was modelled left three fingertips on the pillar as the hand opened.
    The place is now chosen with the opening hand clear, and the object rests on the low target with
    no contact. Planned, as the stack plans, on vision's estimate of the rendered world."""
    from services.bench.scene_error import Perceiver
    from services.protocol.campaign import draw_world

    s = draw_world(1, 27)
    r = plan_act(model, net, Perceiver().workspace(s), robot.HOME, "FG", "BT", "low")
    assert r.ok, r.reason
    out = execute(s, r)
    assert out.placed_at == "low" and out.collisions == 0, out
