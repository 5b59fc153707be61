"""The trial's bookkeeping and the via-point imitator's copy, without processes (fast specifications)."""

import dataclasses
import json

import numpy as np
import pytest

from bus.messages import Decision, Evidence, Outcome
from services.commands.experiment import format_report
from services.protocol.experiments import EXPERIMENTS, PROTOCOL, scenario_from
from services.protocol.trial import Observation, TrialRecord
from twin.scenario import ScenarioError, default, dumps



def ev(index, grip=None, transport=None, goal=None, obj=None, grip_visible=True):
    return Evidence(t=0.1 * index, index=index, grip=grip, grip_confidence=0.9 if grip else 0.0,
                    grip_visible=grip_visible, transport=transport, transport_confidence=0.9 if transport else 0.0,
                    transport_visible=transport is not None, goal=goal, goal_confidence=0.9 if goal else 0.0,
                    goal_visible=goal is not None, color="red", color_confidence=1.0, hand=None, object=obj)


def decision(t, complete=True):
    return Decision(t=t, goal="low" if complete else None, grip="FG", transport="BT" if complete else None,
                    chain="FG-BT", t_goal=t if complete else None, t_grip=t - 0.2, t_transport=t - 0.1 if complete else None,
                    t_chain=t - 0.15, complete=complete)


def test_the_observed_labels_are_the_last_visible_verdicts():
    obs = Observation(evidence=[(0.0, ev(0)), (0.1, ev(1, "FG")), (0.2, ev(2, "FG", grip_visible=False))])
    assert obs.observed() == {"grip": "FG", "transport": None, "goal": None}


def test_observe_to_decision_runs_from_the_frame_that_made_the_grasp_classifiable():
    obs = Observation(evidence=[(1.0, ev(3)), (1.5, ev(4, "FG")), (1.6, ev(5, "FG"))],
                      decisions=[(1.7, decision(0.6, complete=False)), (1.9, decision(0.7))],
                      frames={4: 1.2})
    assert obs.observe_to_decision_ms() == pytest.approx(700.0)


def test_the_report_has_the_contract_shape_and_success_needs_the_demonstrated_goal_without_collisions():
    sc = default().with_demonstration(grip="FG", transport="BT", goal="low", occlusion="after-grasp")
    obs = Observation(evidence=[(0.0, ev(1, "FG"))], decisions=[(0.1, decision(2.5))], act_start=2.0)
    out = Outcome(t=9.0, placed_at="low", object_position=np.array([0.56, -0.08, 0.04]), upright=True, collisions=0,
                  contacts=[], duration=6.0, max_tracking_error=0.01)
    rec = TrialRecord(1, "infer-goal", sc, obs, decision=obs.decision(), outcome=out, walls={"demo": 1.0})
    report = json.loads(json.dumps(rec.report()))
    assert report == {"experiment": "infer-goal", "observed": {"grip": "FG", "transport": None, "goal": None},
                      "decision": {"goal": "low", "grip": "FG", "transport": "BT", "t_decision": 0.5},
                      "outcome": {"placed_at": "low", "collisions": 0, "success": True}, "wall_s": 1.0}
    rec.outcome = dataclasses.replace(out, collisions=2)
    assert not rec.success
    rec.outcome = dataclasses.replace(out, placed_at="high")
    assert not rec.success and "failure" in format_report(rec.report())


def test_each_experiment_sets_only_the_demonstration_and_train_comes_first():
    # the paper's protocol; cue-inference (issue 12), infer-goal-pg (its PG mirror) and the sequences (issue 16,
    # tests/e2e/test_sequence_trial.py) are extra presets
    sequences = {n for n, e in EXPERIMENTS.items() if any("acts" in d for d in e.demonstrations)}
    assert sequences == {"sequence-train", "sequence-infer", "sequence-order"}
    assert PROTOCOL[0] == "train" and set(PROTOCOL) == set(EXPERIMENTS) - {"cue-inference", "infer-goal-pg"} - sequences
    assert [EXPERIMENTS[n].weights for n in PROTOCOL] == ["naive", "naive", "links", "links"]
    assert EXPERIMENTS["infer-goal-pg"].demonstrations[0] == dict(grip="PG", transport="AT", goal="high", bar=True,
                                                                  occlusion="after-grasp")
    assert [n for n, e in EXPERIMENTS.items() if e.persist] == ["train"]
    assert EXPERIMENTS["infer-goal"].demonstrations[0]["occlusion"] == "after-grasp"
    assert EXPERIMENTS["goal-override"].demonstrations[0] == dict(grip="FG", transport="AT", goal="high", bar=False,
                                                                  occlusion="none")
    base = scenario_from(None, 7)
    for e in EXPERIMENTS.values():
        if e.name in sequences:
            continue
        for demo in e.demonstrations:
            demo = dict(demo)
            color = demo.pop("color", None)     # cue-inference also sets the object's colour, nothing else
            s = base.with_demonstration(**demo)
            assert dataclasses.replace(s, demonstration=base.demonstration) == base
            assert color is None or e.name == "cue-inference"


def test_a_scenario_with_a_bad_key_is_refused_naming_it():
    with pytest.raises(ScenarioError, match="bogus"):
        scenario_from(dumps(default()) + "\nbogus = 1\n", None)


def test_cognition_starts_a_trial_naive_or_from_the_persisted_links_and_says_when_there_are_none(tmp_path):
    from bus.messages import TrialStart
    from cognition.errors import CognitionError
    from services.nodes.cognition import CognitionConfig, CognitionService

    path = tmp_path / "links.npz"
    svc = CognitionService(CognitionConfig(weights_path=str(path)))
    with pytest.raises(CognitionError, match="run the train experiment first"):
        svc.start_trial(TrialStart(trial=1, experiment="infer-goal", weights="links"))
    svc.model.save(path)
    trial = svc.trial
    svc.start_trial(TrialStart(trial=2, experiment="infer-goal", weights="links"))
    assert svc.trial == trial + 1 and not svc.persist
    before = svc.model
    svc.start_trial(TrialStart(trial=3, experiment="train", weights="naive", persist=True))
    assert svc.model is not before and svc.persist
