"""Field dynamics (paper section 3.2, Fig. 3): bistability, u_TH, competition, preshaping; fast == naive."""

from dataclasses import replace

import numpy as np
import pytest

from cognition.layout import gaussian
from cognition.model import Goal, Model
from cognition.params import U_TH, UNIT, FieldParams, ModelParams
from cognition.reference import Reference

GOALS = (Goal("high", 0.12, 0.5), Goal("low", 0.0, 0.5))


def _sts_grip(model: Model, pg: float = 0.0, fg: float = 0.0) -> None:
    lay, n = model.layout, model.layout.n
    ext = np.zeros((7, n))
    ext[0] = UNIT * (pg * gaussian(n, lay.centre("STS_G", "PG"), 3) + fg * gaussian(n, lay.centre("STS_G", "FG"), 3))
    model.engine.set_external(ext)


def test_transient_input_leaves_a_self_sustained_peak():
    model = Model()
    model.set_grip("PG")
    model.step(0.4)
    model.set_grip(None)
    model.step(1.0)
    u = model.snapshot()["STS_G"]
    assert u.max() > 2.0 * UNIT
    assert abs(np.argmax(u) - model.layout.centre("STS_G", "PG")) <= 2
    assert model.decision().as_dict()["goal"] is None


@pytest.mark.parametrize("confidence", [0.5, 1.0])
def test_evidence_vision_reports_as_seen_ignites_sts(confidence):
    model = Model()
    model.set_grip("FG", confidence)
    model.step(0.3)
    model.set_grip(None)
    model.step(0.3)
    assert model.decision().as_dict()["grip"] is None  # F5 needs PF: one primitive alone decides nothing
    assert model.readout.labels["seen_grip"] == "FG"


def test_without_input_the_field_rests_at_h():
    model = Model()
    model.step(1.0)
    assert np.allclose(model.engine.u, model.params.fields.h, atol=1e-3 * UNIT)


def test_task_input_alone_stays_below_threshold_even_for_a_certain_goal():
    model = Model()
    model.set_task([Goal("high", 0.12, 1.0)])
    model.step(2.0)
    pfc = model.snapshot()["PFC"]
    assert -1.5 * UNIT < pfc.max() < U_TH
    assert model.decision().goal is None


def test_rising_inhibition_suppresses_the_competing_grip():
    # FG alone would ignite; with the stronger PG input the PG peak's inhibition keeps FG below u_TH.
    alone = Model()
    _sts_grip(alone, fg=2.8)
    alone.step(0.5)
    assert alone.snapshot()["STS_G"][32:].max() > U_TH
    both = Model()
    _sts_grip(both, pg=4.5, fg=2.8)
    both.step(0.5)
    u = both.snapshot()["STS_G"]
    assert u[:32].max() > 5.0 * UNIT
    assert u[32:].max() < U_TH


def test_preshaping_brings_the_suprathreshold_response_markedly_earlier():
    # a moderate input: the placed object seen with confidence 0.3 (12 * (0.5 + 0.5 * 0.3) = 7.8)
    def time_to_threshold(preshaped: bool) -> float:
        model = Model()
        model.set_task(GOALS if preshaped else [Goal("high", 0.12, 0.5)])
        model.step(0.5)
        model.set_placed("high", 0.3)
        t0 = model.t
        while model.snapshot()["PFC"][int(model.layout.height_to_site(0.12))] <= U_TH:
            model.step(model.params.dt)
            assert model.t - t0 < 1.0
        return model.t - t0

    # "without pre-activation": the goal is not part of the task, PFC starts from rest.
    def from_rest() -> float:
        model = Model()
        model.set_task([Goal("high", 0.12, 0.0)])
        model.set_placed("high", 0.3)
        t0 = model.t
        while model.snapshot()["PFC"].max() <= U_TH:
            model.step(model.params.dt)
        return model.t - t0

    with_pre, without = time_to_threshold(True), from_rest()
    assert with_pre < 0.5 * without


def test_plain_amari_form_is_available_and_also_bistable():
    model = Model(replace(ModelParams(), fields=replace(FieldParams(), gated=False, theta1=1.0 * UNIT,
                                                            theta2=0.5 * UNIT)))
    model.set_grip("PG")
    model.step(0.4)
    model.set_grip(None)
    model.step(0.6)
    u = model.snapshot()["STS_G"]
    assert u[:32].max() > U_TH
    # without the gate, the peak's global inhibition reaches every site: the competitor sinks below h
    assert u[32:].max() < model.params.fields.h


def test_fast_engine_matches_the_naive_one_field_at_a_time_implementation(trained):
    trained.reset_activity()
    trained.set_task(GOALS)
    trained.set_grip("FG")
    trained.set_cue("red")
    ref = Reference(trained)
    trained.step(0.3)
    ref.step(150)
    assert np.abs(np.array(ref.u) - trained.engine.u).max() < 1e-3
    trained.set_reinforcement(1.0)
    ref.set_reinforcement(1.0)
    trained.step(0.2)
    ref.step(100)
    trained.set_reinforcement(0.0)
    a_ref, a = ref.learned["PFC-PF"][3], trained.weights["PFC-PF"].dense()
    assert np.abs(a_ref - a).max() < 1e-2 * np.abs(a).max()
    # weights refresh every 10 ms in the fast engine, every step in the naive one: within 3 % of the peaks
    assert np.abs(np.array(ref.u) - trained.engine.u).max() < 0.03 * np.abs(trained.engine.u).max()
