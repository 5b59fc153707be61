"""The paper's experiments (section 4) as specifications, run on the library alone.

Every decision is read from the fields (peaks above u_TH in F5 and PFC); nothing but the dynamics decides.
"""

from dataclasses import replace

import numpy as np
import pytest

from cognition.errors import WeightsFileError
from cognition.model import Model
from cognition.params import U_TH, UNIT, ModelParams
from cognition.trials import EXPERIMENTS, Trial, always, run_trial, train


def _peaks(model: Model, result) -> dict[str, tuple[str, ...]]:
    """The populations above u_TH in each decision layer at the end of a trial (goals by PFC site)."""
    u, lay = result.history[-1], model.layout
    out = {}
    for field in ("PF", "F5_G", "F5_T"):
        row = u[lay.row(field)]
        out[field] = tuple(p for p in lay.populations(field) if row[int(lay.centre(field, p))] > U_TH)
    row = u[lay.row("PFC")]
    out["PFC"] = tuple(g for g, h in (("high", 0.12), ("low", 0.0))
                       if row[int(round(lay.height_to_site(h)))] > U_TH)
    return out


def _link(model: Model, goal: str, chain: str) -> float:
    """a(x, y) between the centre of a PF chain and the PFC site of a goal height."""
    lay = model.layout
    height = {"high": 0.12, "low": 0.0}[goal]
    return model.link_strength("PFC-PF", lay.centre("PF", chain), lay.height_to_site(height))


def test_experiment1_naive_model_copies_the_observed_means():
    model = Model()
    result = run_trial(model, EXPERIMENTS["copy-means"])
    d = result.decision
    assert (d.grip, d.transport, d.goal, d.chain) == ("PG", "AT", "high", "PG-AT")
    assert _peaks(model, result) == {"PF": ("PG-AT",), "F5_G": ("PG",), "F5_T": ("AT",), "PFC": ("high",)}
    # grasp seen from 0.3 s, transport from 0.8 s, placed object from 1.3 s: F5 follows the evidence.
    assert 0.8 < d.t_grip < 1.3 and 0.8 < d.t_transport < 1.3 and 1.3 < d.t_goal < 1.8


@pytest.mark.parametrize("grip, transport, goal", [("PG", "AT", "high"), ("FG", "BT", "low")])
def test_training_demonstrations_each_end_in_one_decision(grip, transport, goal):
    model = Model()
    if goal == "low":
        run_trial(model, Trial("PG", "AT", "high"), always(1.0))
    result = run_trial(model, Trial(grip, transport, goal), always(1.0))
    assert _peaks(model, result) == {"PF": (f"{grip}-{transport}",), "F5_G": (grip,), "F5_T": (transport,),
                                     "PFC": (goal,)}


def test_experiment1_with_reinforcement_learning_links_the_high_goal_to_pg_at():
    model = Model()
    assert _link(model, "high", "PG-AT") == 0.0
    run_trial(model, EXPERIMENTS["copy-means"], always(1.0))
    strong = _link(model, "high", "PG-AT")
    assert strong > 0.5
    assert _link(model, "high", "FG-BT") < 0.05 * strong
    assert _link(model, "low", "PG-AT") < 0.1 * strong


def test_experiment1_without_reinforcement_nothing_is_learned():
    model = Model()
    result = run_trial(model, EXPERIMENTS["copy-means"], always(0.0))
    assert result.decision.complete and result.reinforcement == 0.0
    assert all(w.rank == 0 or np.all(w.c == 0) for w in model.weights.values())


def test_after_training_the_task_input_alone_ignites_nothing(trained):
    result = run_trial(trained, Trial(None, None, None))
    assert result.history.max() < 15 * UNIT  # the cue field holds its colour peak; nothing else
    peaks = result.history[-1].max(axis=1)
    assert np.all(np.delete(peaks, 6) < U_TH)


def test_experiment2_fg_alone_infers_the_low_goal(trained):
    result = run_trial(trained, EXPERIMENTS["infer-goal"])
    d = result.decision
    assert (d.chain, d.goal, d.grip, d.transport) == ("FG-BT", "low", "FG", "BT")
    # one decision per layer, held to the end of the trial
    assert _peaks(trained, result) == {"PF": ("FG-BT",), "F5_G": ("FG",), "F5_T": ("BT",), "PFC": ("low",)}
    # the paper's order: the chain FG-BT first, then the associated lower goal
    assert d.t_chain <= d.t_goal


def test_experiment3_the_goal_overrides_the_observed_grip(trained):
    result = run_trial(trained, EXPERIMENTS["goal-override"])
    d = result.decision
    assert (d.goal, d.grip, d.transport, d.chain) == ("high", "PG", "AT", "PG-AT")
    assert _peaks(trained, result) == {"PF": ("PG-AT",), "F5_G": ("PG",), "F5_T": ("AT",), "PFC": ("high",)}
    # STS still describes what was seen: the full grip
    sts = result.history[-1][trained.layout.row("STS_G")]
    assert sts[int(trained.layout.centre("STS_G", "FG"))] > U_TH


@pytest.mark.parametrize("grip, transport, goal, means", [
    ("FG", None, "high", ("PG", "AT")), ("FG", "AT", "high", ("PG", "AT")),
    ("PG", None, "low", ("FG", "BT")), ("PG", "AT", "low", ("FG", "BT")),
], ids=["FG-then-high", "FG+AT-then-high", "PG-then-low", "PG+AT-then-low"])
def test_experiment3_a_goal_seen_late_still_overrides(trained, grip, transport, goal, means):
    # The placed object seen only at 1.3 s, after a chain and a goal were inferred from the grasp: the
    # outcome seen beats the inference, and F5 switches to the means learned for that goal.
    result = run_trial(trained, Trial(grip, transport, goal))
    d = result.decision
    assert (d.goal, d.grip, d.transport) == (goal, *means)
    assert d.t_goal > 1.3
    assert _peaks(trained, result) == {"PF": (f"{means[0]}-{means[1]}",), "F5_G": (means[0],),
                                       "F5_T": (means[1],), "PFC": (goal,)}


def test_experiment2_mirror_pg_alone_infers_the_high_goal(trained):
    d = run_trial(trained, Trial("PG", None, None)).decision
    assert (d.chain, d.goal, d.grip, d.transport) == ("PG-AT", "high", "PG", "AT")


def test_two_peaks_in_one_category_are_reported_as_ambiguous():
    model = Model()
    model.set_grip("PG")
    model.step(0.4)
    both = model.engine.u
    both[model.layout.row("F5_G")] = np.where(np.arange(64) % 32 == 16, 5.0, -3.0)  # a PG and an FG peak
    model.engine.set_u(both)
    model.step(model.params.dt)
    d = model.decision()
    assert d.grip is None and "grip" in d.ambiguous


def test_experiment3_needs_the_learned_links():
    # The naive model has no goal-to-means links: the goal cannot choose the means.
    d = run_trial(Model(), EXPERIMENTS["goal-override"]).decision
    assert d.grip != "PG"


@pytest.mark.parametrize("colour, goal", [("red", "high"), ("blue", "low")])
def test_object_colour_alone_biases_pfc_to_the_goal_it_predicted(colour, goal):
    model = Model()
    train(model, colours=("red", "blue"))
    u = run_trial(model, Trial(None, None, None, colour=colour)).history[-1][model.layout.row("PFC")]
    site = {g: int(round(model.layout.height_to_site(h))) for g, h in (("high", 0.12), ("low", 0.0))}
    other = "low" if goal == "high" else "high"
    assert u[site[goal]] > u[site[other]] + 0.05 * UNIT
    naive = run_trial(Model(), Trial(None, None, None, colour=colour)).history[-1][model.layout.row("PFC")]
    assert u[site[goal]] > naive[site[goal]] + 0.05 * UNIT


def test_same_inputs_and_seed_give_the_same_decision_and_timings():
    noisy = replace(ModelParams(), noise=0.3, seed=7)
    runs = []
    for _ in range(2):
        model = Model(noisy)
        train(model)
        runs.append(run_trial(model, EXPERIMENTS["infer-goal"]))
    assert runs[0].decision == runs[1].decision
    assert np.array_equal(runs[0].history, runs[1].history)
    other = Model(replace(noisy, seed=8))
    train(other)
    assert not np.array_equal(run_trial(other, EXPERIMENTS["infer-goal"]).history, runs[0].history)


def test_learned_weights_survive_a_restart(trained, tmp_path):
    path = trained.save(tmp_path / "weights.npz")
    fresh = Model()
    fresh.load(path)
    for name in trained.weights:
        assert np.allclose(fresh.weights[name].dense(), trained.weights[name].dense())
    for name in ("infer-goal", "goal-override"):
        assert run_trial(fresh, EXPERIMENTS[name]).decision == run_trial(trained, EXPERIMENTS[name]).decision


def test_a_weights_file_for_another_model_is_refused(tmp_path):
    small = Model(replace(ModelParams(), n_sites=48))
    run_trial(small, EXPERIMENTS["copy-means"], always(1.0))
    path = small.save(tmp_path / "small.npz")
    with pytest.raises(WeightsFileError, match="shapes"):
        Model().load(path)
    future = tmp_path / "future.npz"
    np.savez(future, format_version=np.array(99), n_sites=np.array(64), names=np.array(["CUE-PFC", "PFC-PF"]))
    with pytest.raises(WeightsFileError, match="format version 99"):
        Model().load(future)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(WeightsFileError, match="cannot read"):
        Model().load(tmp_path / "junk.npz")
