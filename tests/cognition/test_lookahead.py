"""Issue 15: cognition publishes a completing decision one evidence period early (CognitionService.lookahead),
and the Decision stream in sim time is the same as without it: the same decisions at the same sim times."""

from dataclasses import asdict

import numpy as np
import pytest

from bus.messages import Decision, Reinforcement
from services.nodes.cognition import CognitionConfig, CognitionService
from services.protocol.trial import Observation
from tests.cognition.test_service import demonstration, scene


def _stream(tmp_path, lookahead: bool, messages):
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / f"w{lookahead}.npz"), lookahead=lookahead),
                           incarnation="same")
    out = []  # (index of the message whose handling published it, the Decision)
    for i, msg in enumerate(messages):
        out += [(i, d) for d in svc.handle(msg) if isinstance(d, Decision)]
    return out, svc


@pytest.mark.parametrize("demo", [("PG", "AT", "high"), ("FG", "BT", "low"), ("FG", None, None)])
def test_the_same_decisions_at_the_same_sim_times_one_evidence_earlier(tmp_path, demo):
    messages = [scene(0.0), *demonstration(0.0, *demo)]
    plain, _ = _stream(tmp_path, False, messages)
    ahead, svc = _stream(tmp_path, True, messages)
    assert [asdict(d) for _, d in ahead] == [asdict(d) for _, d in plain]  # bit for bit, sim times included
    complete = [(i, j) for (i, d), (j, _) in zip(ahead, plain) if d.complete]
    if demo[1] is None:  # a grip alone completes nothing: nothing to publish early
        assert not complete and svc.counters["lookahead_decisions"] == 0
        return
    assert complete and svc.counters["lookahead_decisions"] == 1
    first_ahead, first_plain = complete[0]
    assert first_ahead == first_plain - 1  # published while handling the evidence before
    assert all(i == j for i, j in complete[1:])  # later changes come when they always came


def test_a_fork_has_the_model_s_future_bit_for_bit(tmp_path):
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz"), lookahead=False))
    for msg in [scene(0.0), *demonstration(0.0, "PG", "AT", "high")[:30]]:
        svc.handle(msg)
    fork = svc.model.fork()
    fork.step(0.3)
    svc.model.step(0.3)
    assert np.array_equal(fork.engine.u, svc.model.engine.u) and fork.decision() == svc.model.decision()
    fork.step(0.1)  # and the model does not move with its fork
    assert svc.model.t == pytest.approx(fork.t - 0.1)


def test_a_reinforcement_in_between_is_seen_by_the_model_not_by_the_fork(tmp_path):
    """Something the fork could not know (here R, mid-demonstration) changes nothing of the model's own
    outcome: at the next evidence the model publishes its own decision if it differs."""
    frames = demonstration(0.0, "PG", "AT", "high")
    messages = [scene(0.0), *frames[:30], Reinforcement(t=frames[29].t + 0.01, r=1.0, goal="high"), *frames[30:]]
    plain, _ = _stream(tmp_path, False, messages)
    ahead, _ = _stream(tmp_path, True, messages)
    assert asdict(ahead[-1][1]) == asdict(plain[-1][1])


def test_off_by_config_and_checked():
    assert CognitionConfig.from_env({"MF_COGNITION_LOOKAHEAD": "0"}).lookahead is False
    assert CognitionConfig.from_env({}).lookahead is True
    with pytest.raises(ValueError, match="MF_COGNITION_LOOKAHEAD"):
        CognitionConfig.from_env({"MF_COGNITION_LOOKAHEAD": "yes"})


def test_the_trial_reads_what_the_model_held_at_the_last_evidence(tmp_path):
    """A lookahead Decision timed after the last evidence (no next frame came) is not the trial's decision."""
    messages = [scene(0.0), *demonstration(0.0, "PG", "AT", "high")]
    ahead, _ = _stream(tmp_path, True, messages)
    cut = next(i for i, d in ahead if d.complete)  # the evidence ends right where the early decision came
    obs = Observation(demo_end=messages[cut].t)  # the demonstration ended with that frame
    obs.evidence = [(float(m.t), m) for m in messages[1:cut + 1]]
    obs.decisions = [(float(d.t), d) for i, d in ahead if i <= cut]
    assert obs.decisions[-1][1].complete and not obs.decision().complete
    assert obs.observe_to_decision_ms() is None
    obs.evidence.append((0.0, messages[cut + 1]))  # the next frame did come: now it is the decision
    assert obs.decision().complete
    obs.evidence.pop()
    obs.demo_end = None  # before the demonstration's end is known every decision counts
    assert obs.decision().complete
