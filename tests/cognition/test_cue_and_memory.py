"""The object cue (learned CUE -> PFC links), the memorized task input, and experiment 3's race."""

import numpy as np
import pytest

from cognition.model import Goal, Model
from cognition.sweep import CUE_REPETITIONS
from cognition.trials import DEFAULT_GOALS, EXPERIMENTS, Trial, TrialTiming, always, run_trial, train


@pytest.fixture(scope="module")
def cue_trained() -> Model:
    model = Model()
    train(model, repetitions=CUE_REPETITIONS, colours=("red", "blue"))
    return model


@pytest.mark.parametrize("colour, means", [("red", ("high", "PG", "AT")), ("blue", ("low", "FG", "BT"))])
def test_a_hidden_demonstration_of_a_cued_object_yields_the_cued_goal_and_its_means(cue_trained, colour, means):
    d = run_trial(cue_trained, Trial(None, None, None, colour=colour)).decision
    assert (d.goal, d.grip, d.transport) == means


def test_the_cue_links_are_learned_by_eq3_and_carry_the_colour_goal_contrast(cue_trained):
    lay, a = cue_trained.layout, cue_trained.weights["CUE-PFC"].dense()
    hi, lo = (int(round(lay.height_to_site(h))) for h in (0.12, 0.0))
    red, blue = (int(lay.centre("CUE", c)) for c in ("red", "blue"))
    assert a[hi, red] > 5 * a[lo, red] and a[lo, blue] > 5 * a[hi, blue]


def test_a_colour_seen_with_both_goals_decides_nothing():
    # the stack's train: one red object for both demonstrations; the red object alone then ignites nothing
    model = Model()
    train(model)
    d = run_trial(model, Trial(None, None, None, colour="red")).decision
    assert (d.goal, d.grip, d.transport, d.chain) == (None, None, None, None)


def test_one_demonstration_does_not_make_a_colour_decide():
    # a single pairing stays a bias: the second training demonstration (same object) is not prejudged
    model = Model()
    run_trial(model, Trial("PG", "AT", "high"), always(1.0))
    d = run_trial(model, Trial(None, None, None, colour="red")).decision
    assert d.goal is None


def test_goal_counts_come_from_reinforced_outcomes_and_survive_a_restart(tmp_path):
    model = Model()
    assert model.remembered(DEFAULT_GOALS) == tuple(Goal(g.label, g.height, 0.5) for g in DEFAULT_GOALS)
    train(model)
    run_trial(model, Trial("FG", "BT", "low"), always(1.0))
    run_trial(model, Trial("FG", "BT", "low"), always(0.0))          # not reinforced: not an experience
    assert model.goal_counts == {"high": 1.0, "low": 2.0}
    p = {g.label: g.probability for g in model.remembered(DEFAULT_GOALS)}
    assert p == pytest.approx({"high": 2 / 5, "low": 3 / 5})
    fresh = Model()
    fresh.load(model.save(tmp_path / "links.npz"))
    assert fresh.goal_counts == model.goal_counts


def _t_decision(model: Model, trial: Trial) -> float:
    d = run_trial(model, trial).decision
    assert d.complete
    return d.t_decision


@pytest.mark.parametrize("trial, faster_when", [(EXPERIMENTS["infer-goal"], "low"), (Trial("PG", None, None), "high")],
                         ids=["FG-infers-low", "PG-infers-high"])
def test_a_goal_experienced_less_often_is_inferred_later(trial, faster_when):
    # The task input preshapes the most probable goal at a_task and the others at a_task p / p_max
    # (InputParams.a_task): it never exceeds a_task, so it stays below u_TH whatever the memory says.
    model = Model()
    train(model)
    times = {}
    for memory in ({"high": 1.0, "low": 1.0}, {"high": 1.0, "low": 4.0}, {"high": 4.0, "low": 1.0}):
        model.goal_counts = dict(memory)
        times[max(memory, key=memory.get) if memory["high"] != memory["low"] else "even"] = _t_decision(model, trial)
    other = "high" if faster_when == "low" else "low"
    assert times[faster_when] <= times["even"] < times[other]
    assert times[other] - times["even"] > 0.01          # a measurable delay: 5 model steps or more


def test_experiment3_the_goal_wins_the_race_no_complete_wrong_decision_first(cue_trained):
    # The paper's race: the placed object is seen while the grasp is processed; no complete decision for
    # another goal or other means is ever reached before the high goal is taken in.
    model = Model()
    train(model)
    trial = EXPERIMENTS["goal-override"]
    model.reset_activity()
    model.set_task(model.remembered(trial.goals))
    model.set_cue(trial.colour)
    t0, tm = model.t, TrialTiming()
    model.step(tm.grasp[0])
    model.set_grip(trial.grip)
    model.set_placed(trial.placed)
    seen = []
    while model.t - t0 < tm.planning:
        d = model.step(model.params.dt)
        if d.complete:
            seen.append((d.goal, d.grip, d.transport))
    assert seen and set(seen) == {("high", "PG", "AT")}
    assert np.isfinite(model.decision().t_goal)
