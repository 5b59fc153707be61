"""Experiment 3's race in the cognition service, from evidence timetables as tracking sends them (10 Hz).

Vision reports the goal as soon as the carried object's heading shows it and says, until then, that the
goal is still to come (Evidence.goal_pending); where the demonstrator's bridge is not the robot's
(Evidence.demonstrator_bar, experiment 3) or not judged, the service holds the means seen until it is
not. So the grip and the goal reach the fields together and the published Decision stream never holds a
complete decision for the goal inferred from the grasp (paper section 4, experiment 3); with the goal
hidden (experiment 2) the grasp alone still decides. Where the demonstrator has the robot's own bridge
the means are the robot's: they enter at once and the grasp decides within a frame.
"""

from dataclasses import replace

import pytest

from bus.messages import Decision, Evidence
from cognition.params import ModelParams
from cognition.sequence import SequenceModel
from cognition.trials import train
from services.nodes.cognition import CognitionConfig, CognitionService
from tests.cognition.test_service import scene

HZ = 10.0


@pytest.fixture(scope="module")
def trained():
    from twin.scenario import COLORS

    model = SequenceModel(ModelParams(colours=tuple(COLORS)))  # the service's model class
    train(model)
    return model


def timetable(t0, grip, goal, transport=None, hidden_from=None, pend=True, end=3.0, bar=None):
    """One demonstration's evidence: the grip seen from 0.3 s (the hand at the object), the lift at 1.0 s,
    the goal from its heading at 1.6 s (confidence 0.35, rising), the transport over the bar from 1.8 s,
    set down at 2.4 s (goal confidence 0.95). `hidden_from`: the object hidden from then on (no goal, no
    transport; goal_pending ends three frames later). `pend` False: evidence without goal_pending. `bar`:
    the demonstrator's bridge as vision judged it (Evidence.demonstrator_bar), from the first frame."""
    out, i, t = [], 0, 0.0
    while t < end:
        hidden = hidden_from is not None and t >= hidden_from
        g = grip if t >= 0.3 else None
        go = None if hidden or t < 1.6 else goal
        conf = 0.0 if go is None else (0.95 if t >= 2.4 else min(0.9, 0.35 + (t - 1.6)))
        tr = transport if (transport and not hidden and t >= 1.8) else None
        pending = pend and go is None and not (hidden and t >= hidden_from + 0.3 - 1e-9)
        out.append(Evidence(t=t0 + t, index=i, grip=g, grip_confidence=0.9 if g else 0.0, grip_visible=g is not None,
                            transport=tr, transport_confidence=0.9 if tr else 0.0, transport_visible=tr is not None,
                            goal=go, goal_confidence=conf, goal_visible=go is not None, color="red",
                            color_confidence=1.0, hand=None, object=None if hidden else [0.4, 0.0, 0.04],
                            goal_pending=pending, demonstrator_bar=bar))
        i, t = i + 1, round(t + 1 / HZ, 9)
    return out


def decisions(model, messages):
    svc = CognitionService(CognitionConfig(weights_path="/nonexistent/w.npz"), model=model)
    out = []
    for msg in [scene(10.0)] + messages:
        out += [m for m in svc.handle(msg) if isinstance(m, Decision)]
    return svc, out


def complete(ds):
    return [(d.t, (d.goal, d.grip, d.transport)) for d in ds if d.complete]


def test_the_goal_seen_while_carried_decides_the_means_no_wrong_decision_first(trained):
    svc, ds = decisions(trained, timetable(10.0, "FG", "high", transport="AT"))
    done = complete(ds)
    assert done and {labels for _, labels in done} == {("high", "PG", "AT")}, done
    assert done[0][0] >= 11.6 - 1e-9           # decided once the goal was taken in, not from the grasp
    assert svc.counters["means_held"] > 0


def test_without_the_hold_the_grasp_alone_decides_the_wrong_goal_first(trained):
    # the same evidence as tracking sent it before goal_pending: FG + BT + low is published first (the
    # revision after the fact of issue 12); this pins that the hold, not the timetable, makes the race
    _, ds = decisions(trained, timetable(10.0, "FG", "high", transport="AT", pend=False))
    done = complete(ds)
    assert done[0][1] == ("low", "FG", "BT") and done[0][0] < 10.6


def test_a_hidden_goal_releases_the_grasp_which_infers_the_goal(trained):
    svc, ds = decisions(trained, timetable(10.0, "FG", "low", hidden_from=1.0))
    done = complete(ds)
    assert done and {labels for _, labels in done} == {("low", "FG", "BT")}
    assert 11.3 - 1e-9 <= done[0][0] < 11.8       # three hidden frames after the occluder, then ~0.1 s


def test_copying_the_means_to_the_goal_seen_is_decided_with_the_goal(trained):
    _, ds = decisions(trained, timetable(10.0, "PG", "high", transport="AT"))
    done = complete(ds)
    assert done and {labels for _, labels in done} == {("high", "PG", "AT")}


def test_a_new_observation_holds_the_means_again(trained):
    svc, _ = decisions(trained, timetable(10.0, "FG", "low", hidden_from=1.0))
    assert svc._goal_settled
    svc.handle(scene(20.0))
    assert not svc._goal_settled


def test_with_the_robots_own_bridge_the_grasp_decides_within_a_frame(trained):
    # experiment 2 where the human had the robot's bar: the means are the robot's; no wait for the occluder
    svc, ds = decisions(trained, timetable(10.0, "FG", "low", hidden_from=1.0, bar=True))
    done = complete(ds)
    assert done and {labels for _, labels in done} == {("low", "FG", "BT")}
    assert done[0][0] <= 10.3 + 0.1 + 1e-9       # the frame after the grip was first seen
    assert svc.counters["means_held"] == 0


def test_copying_the_means_with_the_robots_bridge_needs_no_goal(trained):
    _, ds = decisions(trained, timetable(10.0, "PG", "high", transport="AT", bar=True))
    done = complete(ds)
    assert done and {labels for _, labels in done} == {("high", "PG", "AT")}
    assert done[0][0] < 11.6                      # before the heading shows the goal


@pytest.mark.parametrize("bar", [False, None])
def test_a_bridge_other_than_the_robots_or_unjudged_holds_the_means_for_the_goal(trained, bar):
    # experiment 3: the bar removed for the human (or not seen): the race, no wrong decision first
    svc, ds = decisions(trained, timetable(10.0, "FG", "high", transport="AT", bar=bar))
    done = complete(ds)
    assert done and {labels for _, labels in done} == {("high", "PG", "AT")}, done
    assert done[0][0] >= 11.6 - 1e-9
    assert svc.counters["means_held"] > 0


def test_the_robots_bridge_before_the_demonstration_does_not_release_the_means_later(trained):
    # the lead-in frames show the robot's bar; the human's (removed) is seen from the demonstration on
    ev = timetable(10.0, "FG", "high", transport="AT", bar=False)
    ev = [replace(e, demonstrator_bar=True) if e.t < 10.2 else e for e in ev]
    svc, ds = decisions(trained, ev)
    done = complete(ds)
    assert done and {labels for _, labels in done} == {("high", "PG", "AT")}, done
    assert done[0][0] >= 11.6 - 1e-9
