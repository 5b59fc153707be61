"""The cognition service over a sequence (issue 16): per-act evidence in, per-act decisions out, order saved.

A fake vision: evidence frames at 25 Hz carrying Evidence.act (vision opens act 1 when the hand grasps the
second object), against the service's logic alone (no bus).
"""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bus.messages import Decision, Reinforcement, TrialStart
from services.nodes.cognition import CognitionConfig, CognitionService
from tests.cognition.test_service import FPS, evidence, scene

ACT = 2.0  # s between the acts' starts


def act_frames(t0: float, act: int, colour: str, grip, transport, goal, start_index: int, end: float = ACT):
    """One act's frames: grasp 0.3-0.8 s, transport 0.8-1.3 s, the object seen at its goal from 1.3 s."""
    frames, i, t = [], start_index, 0.0
    while t < end:
        g = grip if 0.3 <= t < 0.8 else None
        tr = transport if 0.8 <= t < 1.3 else None
        go = goal if t >= 1.3 else None
        ev = evidence(i, t0 + t, g, tr, go, color=colour if t >= 0.3 or act == 0 else "red")
        frames.append(ev.__class__(**{**ev.__dict__, "act": act if t >= 0.3 else max(0, act - 1)}))
        i, t = i + 1, round(t + 1 / FPS, 9)
    return frames


def sequence(t0: float, second=("blue", "FG", "BT", "low")):
    first = act_frames(t0, 0, "red", "PG", "AT", "high", 0)
    if second is None:
        return first + act_frames(t0 + ACT, 1, "red", None, None, None, len(first))[:5]
    return first + act_frames(t0 + ACT, 1, *second, len(first))


def run(svc, msgs):
    out = []
    for m in msgs:
        out += svc.handle(m)
    return out


def final(out) -> dict[int, Decision]:
    last = {}
    for m in out:
        if isinstance(m, Decision):
            last[m.act] = m
    return last


def _what(d: Decision):
    return (d.act, d.object, d.goal, d.grip, d.transport, d.complete)


def test_a_sequence_is_trained_saved_and_completed_after_a_restart(tmp_path):
    cfg = CognitionConfig(weights_path=str(tmp_path / "w.npz"))
    svc = CognitionService(cfg, incarnation="one")
    svc.start_trial(TrialStart(trial=1, experiment="sequence-train", weights="naive", persist=True, acts=2))
    out = run(svc, [scene(10.0)] + sequence(10.0))
    got = final(out)
    assert _what(got[0]) == (0, "red", "high", "PG", "AT", True)
    assert _what(got[1]) == (1, "blue", "low", "FG", "BT", True)
    assert 10.3 < got[0].t_grip < 11.0 and got[1].t_grip > 12.3     # sim time, per act
    t = 10.0 + 2 * ACT + 0.2
    # the trial plans act 0 (high) then act 1 (low): one learning window each, matched by goal
    run(svc, [Reinforcement(t=t, r=1.0, goal="high"), Reinforcement(t=t + 0.5, r=0.0, goal="high"),
              Reinforcement(t=t + 0.7, r=1.0, goal="low"), Reinforcement(t=t + 1.2, r=0.0, goal="low")])
    assert svc.counters["saves"] == 2
    assert svc.model.sequence_strength("CUE", "red", "blue") > 0.5

    restarted = CognitionService(cfg, incarnation="two")   # resumes the naive trial's settings
    restarted.start_trial(TrialStart(trial=2, experiment="sequence-order", weights="links", acts=2))
    assert restarted.model.sequence_strength("CUE", "red", "blue") > 0.5
    out = run(restarted, [scene(30.0)] + sequence(30.0, second=None))
    got = final(out)
    assert _what(got[0]) == (0, "red", "high", "PG", "AT", True)
    assert _what(got[1]) == (1, "blue", "low", "FG", "BT", True)          # hidden: from the learned order
    assert got[1].incarnation == "two"


def test_sequence_infer_through_the_service_and_stale_evidence_is_dropped(tmp_path):
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz")))
    svc.start_trial(TrialStart(trial=1, experiment="sequence-train", weights="naive", acts=2))
    run(svc, [scene(0.0)] + sequence(0.0))
    t = 2 * ACT + 0.2
    run(svc, [Reinforcement(t=t, r=1.0, goal="high"), Reinforcement(t=t + 0.5, r=0.0),
              Reinforcement(t=t + 0.7, r=1.0, goal="low"), Reinforcement(t=t + 1.2, r=0.0)])
    svc.start_trial(TrialStart(trial=2, experiment="sequence-infer", weights="keep", acts=2))
    frames = sequence(10.0, second=("blue", "FG", None, None))
    # the scene of two objects names one of them; a sequence takes each act's object from its evidence
    late = frames[-1].__class__(**{**frames[-1].__dict__, "act": 0, "t": frames[-1].t + 0.04,
                                   "index": frames[-1].index + 1})
    got = final(run(svc, [scene(10.0, color="blue")] + frames + [late]))
    assert _what(got[0]) == (0, "red", "high", "PG", "AT", True)
    assert _what(got[1]) == (1, "blue", "low", "FG", "BT", True)
    assert svc.counters["stale_act"] >= 1
    outside = late.__class__(**{**late.__dict__, "act": 5, "index": late.index + 1, "t": late.t + 0.04})
    run(svc, [outside])
    assert svc.counters["bad_Evidence"] == 1                              # refused by name, service alive


def test_a_single_act_trial_publishes_exactly_what_it_did(tmp_path):
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz")))
    svc.start_trial(TrialStart(trial=1, experiment="copy-means", weights="naive"))
    out = run(svc, [scene(0.0)] + act_frames(0.0, 0, "red", "PG", "AT", "high", 0, end=2.2))
    decisions = [m for m in out if isinstance(m, Decision)]
    assert {(d.act, d.object) for d in decisions} == {(0, None)}
    assert (decisions[-1].goal, decisions[-1].grip, decisions[-1].transport) == ("high", "PG", "AT")


EVIDENCE_ITEM = st.tuples(st.integers(0, 7), st.sampled_from([None, "PG", "FG"]), st.sampled_from([None, "AT", "BT"]),
                          st.sampled_from([None, "high", "low"]),
                          st.sampled_from(["red", "blue", "green"]))


@settings(max_examples=15, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(acts=st.integers(1, 8), items=st.lists(st.one_of(EVIDENCE_ITEM, st.floats(0.0, 1.0)), max_size=20))
def test_any_sequence_of_evidence_and_reinforcement_never_stops_the_service(tmp_path, acts, items):
    """Evidence of any act (in order or not, outside the sequence) and R at any moment:
    every message is handled or counted, and every act keeps one Decision with its own act number."""
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz")))
    svc.start_trial(TrialStart(trial=1, experiment="fuzz", weights="naive", acts=acts))
    out = svc.handle(scene(0.0))
    t = 0.0
    for i, item in enumerate(items):
        t = round(t + 0.04, 9)
        if isinstance(item, float):
            out += svc.handle(Reinforcement(t=t, r=item, goal="high" if i % 2 else None))
        else:
            act, grip, transport, goal, colour = item
            ev = evidence(i, t, grip, transport, goal, color=colour)
            out += svc.handle(ev.__class__(**{**ev.__dict__, "act": act}))
    assert {d.act for d in out if isinstance(d, Decision)} == set(range(acts))
    assert all(d.object is None for d in out if isinstance(d, Decision) and acts == 1)


@pytest.mark.parametrize("second_at", [0.0, 20.0], ids=["both-stamped-at-once", "after-a-long-execution"])
def test_every_acts_learning_window_counts_however_the_plans_are_stamped(tmp_path, second_at):
    """The trial plans act 0 and act 1 from one moment (two windows stamped alike), or act 1 only after
    executing act 0 (a gap beyond max_gap): both windows are integrated in full and nothing is reset."""
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz")))
    svc.start_trial(TrialStart(trial=1, experiment="sequence-train", weights="naive", acts=2))
    run(svc, [scene(0.0)] + sequence(0.0))
    trial, t = svc.trial, 2 * ACT + 0.2
    run(svc, [Reinforcement(t=t, r=1.0, goal="high"), Reinforcement(t=t + 0.5, r=0.0, goal="high"),
              Reinforcement(t=t + second_at, r=1.0, goal="low"), Reinforcement(t=t + second_at + 0.5, r=0.0)])
    assert svc.trial == trial                                              # the acts decided are kept
    assert svc.model.goal_counts == {"high": 1.0, "low": 1.0}
    assert svc.model.sequence_strength("CUE", "red", "blue") > 0.5
    assert svc.model.sequence_strength("PF", "PG-AT", "FG-BT") > 0.5
