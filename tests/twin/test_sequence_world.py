"""The twin with two objects (issue 16): the demonstrator plays a sequence act after act, each act
carries its own object, and the world reports where every object rests."""

import numpy as np
import pytest

from twin import scenario as scn

from tests.twin.test_sequence_scenario import TWO


def staged(text=TWO):
    from twin.cameras import StereoRig, occluder_pose
    from twin.demonstrator import Demonstrator
    from twin.world import World

    world = World(scn.loads(text))
    return world, Demonstrator(world, occluder_pose(StereoRig(width=320, height=240)))


def test_two_objects_stand_at_their_starts_in_their_colours():
    world, _ = staged()
    assert set(world.objects) == {"red", "blue"} and world.object is world.objects["red"]
    assert world.objects["blue"].name == "object_blue"
    assert np.allclose(world.objects["blue"].get_pose().p, (0.36, -0.13, 0.04))
    rests = world.rests()
    assert {c: r.placed_at for c, r in rests.items()} == {"red": None, "blue": None}
    assert all(r.upright for r in rests.values())
    with pytest.raises(KeyError):
        world.hold("green", world.object.get_pose())


def test_the_sequence_is_played_act_after_act_and_each_object_rests_on_its_goal():
    world, d = staged()
    plan = d.start()
    seen = []  # (time, which object moves) while the demonstration plays
    t, start = 0.0, {c: np.array(e.get_pose().p) for c, e in world.objects.items()}
    while t < plan.duration + 0.3:
        d.update(t)
        world.step()
        moved = {c for c, e in world.objects.items() if np.linalg.norm(e.get_pose().p - start[c]) > 0.01}
        seen.append((t, frozenset(moved)))
        t += world.dt
    # red moves first and alone, blue only after red's act is over
    first_blue = next(t for t, m in seen if "blue" in m)
    first_red = next(t for t, m in seen if "red" in m)
    assert first_red < plan.starts[1] <= first_blue
    rests = world.rests()
    assert rests["red"].placed_at == "high" and rests["blue"].placed_at == "low"
    assert rests["red"].upright and rests["blue"].upright
    assert world.placed_at() == "high" and world.placed_at(color="blue") == "low"
    # the occluder came up at act 1's grasp (acts[1] asks for it) and reset puts everything back
    assert world.occluder_shown
    world.reset()
    assert not world.occluder_shown and {r.placed_at for r in world.rests().values()} == {None}
