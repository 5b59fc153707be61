"""Sequences in scenario files (issue 16): several objects, a demonstration of several acts, what
`check` refuses, and the demonstrator's sequence plan (twin.demo_sequence)."""

import dataclasses

import numpy as np
import pytest

from bus import messages
from twin import demo_sequence, layout
from twin import scenario as scn

TWO = """
[[objects]]
position = [0.36, -0.13]
color = "blue"

[[objects]]
position = [0.36, 0.0]
color = "red"

[demonstration]
bar = true

[[demonstration.acts]]
object = "red"
grip = "PG"
transport = "AT"
goal = "high"

[[demonstration.acts]]
object = "blue"
grip = "FG"
transport = "BT"
goal = "low"
occlusion = "after-grasp"
"""


def two(**replace_text) -> str:
    text = TWO
    for old, new in replace_text.items():
        text = text.replace(old, new)
    return text


def test_a_sequence_loads_with_act_0_s_object_first_and_round_trips():
    s = scn.loads(TWO)
    assert s.object.color == "red" and [o.color for o in s.others] == ["blue"]
    assert [a.object for a in s.sequence] == ["red", "blue"]
    assert s.sequence[1].occlusion == "after-grasp"
    d = s.demonstration  # every single-act consumer sees act 0
    assert (d.grip, d.transport, d.goal, d.occlusion) == ("PG", "AT", "high", "none")
    assert scn.loads(scn.dumps(s)) == s
    assert scn.check(s) is s


def test_single_act_scenarios_are_unchanged():
    s = scn.default()
    assert s.others == () and s.acts == () and len(s.sequence) == 1
    assert s.sequence[0] == scn.ActSpec("red", "PG", "AT", "high", "none")
    assert "[object]" in scn.dumps(s) and "acts" not in scn.dumps(s)


def test_with_acts_rearranges_the_objects_and_with_demonstration_drops_the_sequence():
    s = scn.loads(TWO)
    t = s.with_acts([scn.ActSpec("blue", "FG", "BT", "low"), scn.ActSpec("red", "PG", "AT", "high")])
    assert t.object.color == "blue" and t.demonstration.grip == "FG"
    assert t.objects[1] == s.object
    assert s.with_demonstration(grip="FG", transport="BT", goal="low").acts == ()


def test_the_max_acts_cap_is_the_bus_s():
    assert scn.MAX_ACTS == messages.MAX_ACTS


@pytest.mark.parametrize("text, key, why", [
    (two(**{'color = "blue"': 'color = "red"'}), "objects[1].color", "already the colour"),
    (two(**{"[0.36, -0.13]": "[0.36, -0.06]"}), "objects[1].position", "closer than 2 cm"),
    (two(**{"[0.36, -0.13]": "[0.60, -0.13]"}), "objects[1].position", "in front of the bridge"),
    (two(**{"[0.36, -0.13]": "[0.05, 0.0]"}), "objects[1].position", "too close"),
    (two(**{'object = "blue"': 'object = "green"'}), "demonstration.acts[1].object", "no green object"),
    (two(**{'object = "blue"': 'object = "red"'}), "demonstration.acts[1].object", "already moved"),
    (two(**{'goal = "low"': 'goal = "high"'}), "demonstration.acts[1].goal", "already holds"),
    (two(**{'grip = "FG"': 'grip = "XG"'}), "demonstration.acts[1].grip", "expected one of"),
    (two(**{'occlusion = "after-grasp"': 'shade = 1'}), "demonstration.acts[1].shade", "unknown key"),
    (two(**{"bar = true": 'bar = true\ngrip = "PG"'}), "demonstration.grip", "not beside them"),
    (two(**{'object = "blue"\n': ''}), "demonstration.acts[1].object", "names the object"),
    (TWO + '\n[object]\ncolor = "green"\n', "objects", "not both"),
    ("objects = []\n", "objects", "non-empty"),
    ("[demonstration]\nacts = []\n", "demonstration.acts", "non-empty"),
])
def test_broken_sequences_name_the_key(text, key, why):
    with pytest.raises(scn.ScenarioError) as err:
        scn.loads(text)
    assert str(err.value).startswith(key) and why in str(err.value)


def test_too_many_acts_are_refused():
    acts = "".join('\n[[demonstration.acts]]\nobject = "red"\n' for _ in range(scn.MAX_ACTS + 1))
    with pytest.raises(scn.ScenarioError, match="at most 8 acts"):
        scn.loads("[demonstration]\n" + acts)


def test_check_refuses_a_sequence_the_hand_cannot_play_naming_the_act():
    # blue 3 cm beside red's -y face: apart enough to stand, but FG's hand (on blue's +y side) reaches
    # down into red when blue goes first; red first leaves blue's side free
    s = scn.loads(two(**{"[0.36, -0.13]": "[0.36, -0.08]"}))
    assert scn.check(s) is s
    t = s.with_acts([scn.ActSpec("blue", "FG", "BT", "low"), scn.ActSpec("red", "PG", "AT", "high")])
    with pytest.raises(scn.ScenarioError) as err:
        scn.check(t)
    assert "act 0 (blue object)" in str(err.value) and "hits object_red during reach" in str(err.value)


def test_the_sequence_plan_plays_the_acts_back_to_back():
    s = scn.loads(TWO)
    sp = demo_sequence.playable(s)
    assert len(sp.plans) == 2 and sp.starts[0] == 0.0 and sp.starts[1] == pytest.approx(sp.plans[0].duration)
    assert sp.act_at(sp.starts[1] - 1e-6) == 0 and sp.act_at(sp.starts[1]) == 1
    held = {sp.holding(t) for t in np.arange(0.0, sp.duration, 0.05)}
    assert held == {None, "red", "blue"}
    # act 1's hand starts at the rest pose act 0 ended in, and the two acts draw different jitter
    assert np.allclose(sp.hand_pose(sp.starts[1]), sp.plans[0].hand_pose(sp.plans[0].duration))
    assert sp.plans[0].segments[0].t1 != sp.plans[1].segments[0].t1
    assert sp.occluded_from() == pytest.approx(sp.grasp_time_of(1))
    # where each object rests when act 1 begins: red on high, blue at its start
    assert demo_sequence.resting_before(s, 1) == {"red": "high", "blue": None}
    (box,) = demo_sequence.other_boxes(s, 1)
    red_on_high = layout.object_box(dataclasses.replace(s, others=(), acts=()), "high")
    assert box.name == "object_red" and box.center == red_on_high.center
    # deterministic in the seed
    assert demo_sequence.plan(s).duration == sp.duration
