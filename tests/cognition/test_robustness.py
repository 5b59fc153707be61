"""The experiments are not knife-edge: they hold for neighbouring values of the parameters chosen here
(the sweeps quoted in cognition/params.py)."""

from dataclasses import replace

import pytest

from cognition.model import Model
from cognition.params import U_TH, ModelParams
from cognition.trials import EXPERIMENTS, Trial, run_trial, train

BASE = ModelParams()
VARIANTS = {
    "w_sts_pf=2.3": replace(BASE, couplings=replace(BASE.couplings, w_sts_pf=2.3)),
    "w_sts_pf=2.8": replace(BASE, couplings=replace(BASE.couplings, w_sts_pf=2.8)),
    "gain_pfc_pf=2.5": replace(BASE, couplings=replace(BASE.couplings, gain_pfc_pf=2.5)),
    "gain_pfc_pf=4.5": replace(BASE, couplings=replace(BASE.couplings, gain_pfc_pf=4.5)),
    "gain_pf_pfc=0.3": replace(BASE, couplings=replace(BASE.couplings, gain_pf_pfc=0.3)),
    "a_task=1.5": replace(BASE, inputs=replace(BASE.inputs, a_task=1.5)),
    "a_expect=0.7": replace(BASE, inputs=replace(BASE.inputs, a_expect=0.7)),
    "a_expect=1.3": replace(BASE, inputs=replace(BASE.inputs, a_expect=1.3)),
    "a_goal=16": replace(BASE, inputs=replace(BASE.inputs, a_goal=16.0)),
    "eta=3.5": replace(BASE, learning=replace(BASE.learning, eta=3.5)),
    "tau=0.03": replace(BASE, fields=replace(BASE.fields, tau=0.03)),
    "n_sites=96": replace(BASE, n_sites=96),
}


@pytest.mark.parametrize("params", VARIANTS.values(), ids=VARIANTS.keys())
def test_experiments_hold_for_neighbouring_parameters(params):
    model = Model(params)
    train(model)
    quiet = run_trial(model, Trial(None, None, None)).history[-1]
    assert quiet[model.layout.row("PF")].max() < U_TH and quiet[model.layout.row("PFC")].max() < U_TH
    d2 = run_trial(model, EXPERIMENTS["infer-goal"]).decision
    assert (d2.goal, d2.grip, d2.transport) == ("low", "FG", "BT")
    d3 = run_trial(model, EXPERIMENTS["goal-override"]).decision
    assert (d3.goal, d3.grip, d3.transport) == ("high", "PG", "AT")
