"""Sequences of two grasp-and-place acts (issue 16), in cognition alone: forgetting, learned order, completion.

Per-act evidence timetables (cognition.sequence.SEQUENCE_EXPERIMENTS) after a learned sequence-train
(red PG + AT to high, then blue FG + BT to low); every decision is read from the fields.
"""

import numpy as np
import pytest

from cognition.errors import InputError
from cognition.layout import FIELDS
from cognition.model import Model
from cognition.params import U_TH
from cognition.sequence import (FORGET_WITHIN, SEQUENCE_EXPERIMENTS, ActEvidence, SequenceModel, SequenceParams,
                                SequenceTrial, run_sequence, train_sequence)
from cognition.trials import DEFAULT_GOALS, EXPERIMENTS, always, run_trial
from cognition.weights_file import save_weights

HIGH, LOW = 0.12, 0.0


def _what(d):
    return (d.object, d.decision.goal, d.decision.grip, d.decision.transport, d.decision.chain, d.complete)


@pytest.fixture(scope="module")
def learned() -> SequenceModel:
    model = SequenceModel()
    train_sequence(model)
    return model


def test_a_single_act_trial_is_the_model_step_for_step():
    plain, seq = Model(), SequenceModel()
    a = run_trial(plain, EXPERIMENTS["copy-means"], always(1.0))
    b = run_trial(seq, EXPERIMENTS["copy-means"], always(1.0))
    assert a.decision == b.decision
    assert np.array_equal(a.history, b.history)
    assert np.array_equal(plain.weights["PFC-PF"].dense(), seq.weights["PFC-PF"].dense())


def _started(acts: int = 2) -> SequenceModel:
    m = SequenceModel()
    m.begin_sequence(acts)
    m.set_task(DEFAULT_GOALS)
    m.set_cue("red")
    m.set_grip("PG")
    m.set_transport("AT")
    m.step(0.5)
    m.set_grip(None)
    m.set_transport(None)
    return m


def test_a_peak_persists_while_its_act_runs_and_is_forgotten_once_done():
    m = _started()
    m.step(3.0)                                  # the act runs (no done signal): Eq. 1 keeps every peak
    d = m.act_decisions()[0]
    assert (d.object, d.decision.chain, d.decision.grip, d.decision.transport) == ("red", "PG-AT", "PG", "AT")
    active = m.engine.u > U_TH
    assert active[FIELDS.index("PF")].any() and active[FIELDS.index("CUE")].any()
    m.end_act()
    assert m.act == 1 and m.act_decisions()[0].decision.chain == "PG-AT"   # the done act keeps its decision
    m.step(FORGET_WITHIN)
    assert not (m.engine.u[active] > U_TH).any(), "a peak of the done act survived"
    m.step(1.0)                                  # and nothing of it comes back
    assert m.engine.max_u().max() < U_TH
    assert _what(m.act_decisions()[1])[:5] == (None,) * 5


def test_the_act_is_done_settle_seconds_after_its_object_is_first_seen_placed_flicker_or_not():
    m = _started()
    m.set_placed("high")
    m.step(0.1)
    m.set_placed(None)                           # the verdict flickers (or the placement is then occluded)
    m.step(0.05)
    m.set_placed("high")
    m.step(m.seq.settle - 0.15 - 0.02)
    assert m.act == 0
    m.step(0.03)
    assert m.act == 1 and m.act_decisions()[0].decision.goal == "high"


def test_without_forgetting_the_second_act_cannot_form():
    model = SequenceModel(sequence=SequenceParams(k_a=0.0))
    r = run_sequence(model, SEQUENCE_EXPERIMENTS["sequence-train"], lambda d: 1.0)
    assert _what(r.decisions[0]) == ("red", "high", "PG", "AT", "PG-AT", True)
    assert not r.decisions[1].complete          # the first act's peaks hold PF and F5 against the second


def test_sequence_train_decides_both_acts_and_learns_the_order_forward_only(learned):
    r = run_sequence(SequenceModel(), SEQUENCE_EXPERIMENTS["sequence-train"], lambda d: 1.0)
    assert [_what(d) for d in r.decisions] == [("red", "high", "PG", "AT", "PG-AT", True),
                                              ("blue", "low", "FG", "BT", "FG-BT", True)]
    lay = learned.layout
    hi, lo = lay.height_to_site(HIGH), lay.height_to_site(LOW)
    assert learned.sequence_strength("PF", "PG-AT", "FG-BT") > 0.5
    assert learned.sequence_strength("PFC", hi, lo) > 0.5
    assert learned.sequence_strength("CUE", "red", "blue") > 0.5
    # temporally asymmetric: the second act never predicts the first
    assert learned.sequence_strength("PF", "FG-BT", "PG-AT") < 1e-6
    assert learned.sequence_strength("PFC", lo, hi) < 1e-6
    assert learned.sequence_strength("CUE", "blue", "red") < 1e-6
    # each act's own links (Eq. 3 on its relaxed state): high <-> PG-AT, low <-> FG-BT
    assert learned.link_strength("PFC-PF", lay.centre("PF", "PG-AT"), hi) > 0.5
    assert learned.link_strength("PFC-PF", lay.centre("PF", "FG-BT"), lo) > 0.5
    assert learned.link_strength("PFC-PF", lay.centre("PF", "PG-AT"), lo) < 0.05


def test_the_order_is_learned_only_when_reinforced():
    model = SequenceModel()
    run_sequence(model, SEQUENCE_EXPERIMENTS["sequence-train"], lambda d: 0.0)
    assert all(w.rank == 0 for w in model.sequence_links.values())
    r = run_sequence(model, SEQUENCE_EXPERIMENTS["sequence-order"])
    assert not r.decisions[1].complete


def test_sequence_infer_completes_the_second_act_from_its_grasp(learned):
    r = run_sequence(learned, SEQUENCE_EXPERIMENTS["sequence-infer"])
    assert [_what(d) for d in r.decisions] == [("red", "high", "PG", "AT", "PG-AT", True),
                                              ("blue", "low", "FG", "BT", "FG-BT", True)]


def test_sequence_order_decides_the_hidden_act_from_the_learned_order(learned):
    r = run_sequence(learned, SEQUENCE_EXPERIMENTS["sequence-order"])
    assert [_what(d) for d in r.decisions] == [("red", "high", "PG", "AT", "PG-AT", True),
                                              ("blue", "low", "FG", "BT", "FG-BT", True)]
    t_done = r.times[np.argmax(r.act_index >= 1)]
    assert r.decisions[1].decision.t_decision - t_done < FORGET_WITHIN + 0.1
    naive = run_sequence(SequenceModel(), SEQUENCE_EXPERIMENTS["sequence-order"])
    assert _what(naive.decisions[1]) == (None, None, None, None, None, False)   # nothing learned, nothing decided


def test_the_order_follows_the_objects_identity():
    """Trained blue-then-red, the robot that sees blue first goes on with red (to high, PG + AT)."""
    model = SequenceModel()
    reverse = SequenceTrial((ActEvidence("blue", "FG", "BT", "low"), ActEvidence("red", "PG", "AT", "high")))
    run_sequence(model, reverse, lambda d: 1.0)
    assert model.sequence_strength("CUE", "blue", "red") > 0.5
    assert model.sequence_strength("CUE", "red", "blue") < 1e-6
    r = run_sequence(model, SequenceTrial((ActEvidence("blue", "FG", "BT", "low"), ActEvidence())))
    assert _what(r.decisions[1]) == ("red", "high", "PG", "AT", "PG-AT", True)


def test_same_sequence_same_decisions(learned):
    a = run_sequence(learned, SEQUENCE_EXPERIMENTS["sequence-order"])
    b = run_sequence(learned, SEQUENCE_EXPERIMENTS["sequence-order"])
    assert a.decisions == b.decisions and np.array_equal(a.history, b.history)


def test_sequence_links_persist_and_old_files_load(learned, tmp_path):
    path = tmp_path / "links.npz"
    learned.save(path)
    back = SequenceModel()
    back.load(path)
    for name, w in learned.sequence_links.items():
        assert np.allclose(back.sequence_links[name].dense(), w.dense())
    assert _what(run_sequence(back, SEQUENCE_EXPERIMENTS["sequence-order"]).decisions[1])[0] == "blue"
    Model().load(path)                             # a model without sequences reads the file too
    old = tmp_path / "old.npz"                     # a links file from before sequences: naive order
    save_weights(old, learned.weights, learned.goal_counts)
    with np.load(old) as data:
        arrays = {k: data[k] for k in data.files if not k.startswith("sequence")}
    arrays["format_version"] = np.array(2)
    np.savez(old, **arrays)
    back.load(old)
    assert all(w.rank == 0 for w in back.sequence_links.values())
    assert back.weights["PFC-PF"].rank == learned.weights["PFC-PF"].rank


def test_bad_sequence_input_is_refused_by_name():
    m = SequenceModel()
    with pytest.raises(InputError, match="1 to 8 acts"):
        m.begin_sequence(0)
    m.begin_sequence(2)
    with pytest.raises(InputError, match="act 2 outside"):
        m.set_act(2)
    assert m.set_act(1) and not m.set_act(0)       # late evidence of a done act changes nothing
    with pytest.raises(InputError, match="act 5 outside"):
        m.set_reinforcement(1.0, act=5)


def test_a_window_for_an_act_not_reached_associates_nothing():
    m = SequenceModel()
    m.begin_sequence(2)
    m.set_task(DEFAULT_GOALS)
    m.set_reinforcement(1.0, act=1)
    m.step(0.5)
    m.set_reinforcement(0.0)
    assert np.allclose(m.weights["PFC-PF"].dense(), 0.0)


def test_an_act_whose_placement_is_hidden_ends_when_its_plan_is_reinforced():
    """Only act 0's grasp is seen: the fields complete act 0; once its covert plan is reinforced the robot
    turns to act 1, which the learned order decides (blue, low, FG + BT)."""
    trial = SequenceTrial((ActEvidence("red", "PG", None, None), ActEvidence()))
    model = SequenceModel()
    train_sequence(model)
    r = run_sequence(model, trial)
    assert _what(r.decisions[0]) == ("red", "high", "PG", "AT", "PG-AT", True)
    assert model.act == 0 and not r.decisions[1].complete      # nothing says act 0 ended yet
    model.set_reinforcement(1.0)
    model.step(0.5)
    model.set_reinforcement(0.0)
    assert model.act == 1
    model.step(FORGET_WITHIN + 0.1)
    assert _what(model.act_decisions()[1]) == ("blue", "low", "FG", "BT", "FG-BT", True)


def test_every_field_forgets_the_done_act_of_a_trained_model_in_time():
    from services.bench.sequence import forgetting_times

    times = forgetting_times()
    hidden = times.pop("hidden act decided after")
    assert {"STS_G", "STS_T", "PF", "F5_G", "F5_T", "PFC", "CUE"} <= set(times)
    assert all(t is not None and t < FORGET_WITHIN for t in times.values()), times
    assert hidden is not None and hidden < FORGET_WITHIN + 0.1


def test_two_acts_with_the_same_primitives_and_goal_are_both_decided_and_learned():
    """Two precision grips in a row (red, then blue, both PG + AT to high): the second act's populations
    are the first's, free again once its forgetting trace has decayed (SequenceParams.tau_a)."""
    model = SequenceModel()
    twice = SequenceTrial((ActEvidence("red", "PG", "AT", "high"), ActEvidence("blue", "PG", "AT", "high")))
    r = run_sequence(model, twice, lambda d: 1.0)
    assert [_what(d) for d in r.decisions] == [("red", "high", "PG", "AT", "PG-AT", True),
                                              ("blue", "high", "PG", "AT", "PG-AT", True)]
    r = run_sequence(model, SequenceTrial((ActEvidence("red", "PG", "AT", "high"), ActEvidence())))
    assert _what(r.decisions[1]) == ("blue", "high", "PG", "AT", "PG-AT", True)


def test_a_fork_mid_sequence_has_the_same_future(learned):
    """Model.fork (the service's lookahead) of a SequenceModel is a SequenceModel in the same state."""
    m = SequenceModel()
    for name, w in learned.sequence_links.items():
        m.sequence_links[name].set_terms(w.p, w.q, w.c)
    for name, w in learned.weights.items():
        m.weights[name].set_terms(w.p, w.q, w.c)
    m._rewire()
    m.begin_sequence(2)
    m.set_task(DEFAULT_GOALS)
    m.set_cue("red")
    m.set_grip("PG")
    m.step(0.4)
    m.set_placed("high")
    m.step(0.2)
    twin = m.fork()
    assert type(twin) is SequenceModel
    m.step(0.6)
    twin.step(0.6)
    assert np.array_equal(m.engine.u, twin.engine.u) and m.act == twin.act == 1
    assert [_what(d) for d in m.act_decisions()] == [_what(d) for d in twin.act_decisions()]
