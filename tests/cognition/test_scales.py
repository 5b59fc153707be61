"""Inputs and couplings relative to each field's own scales (cognition.scales), and the slow cue link."""

from dataclasses import replace

import numpy as np
import pytest

from cognition.model import Model
from cognition.params import UNIT, FieldParams, ModelParams
from cognition.scales import effective, field_scales
from cognition.sweep import with_param
from cognition.trials import Trial, always, run_trial


def test_the_shipped_set_enters_as_written():
    p = ModelParams()
    assert effective([p])[0] is p
    assert Model().effective == p


def test_the_threshold_distance_grows_with_minus_h_and_every_input_follows_it():
    sets = [with_param(ModelParams(), "fields.h", f * ModelParams().fields.h) for f in (0.75, 1.0, 1.25)]
    scales = field_scales([p.fields for p in sets], 64)
    plain = [s[False].ignition for s in scales]
    gated = [s[True].ignition for s in scales]
    assert plain[0] < plain[1] < plain[2] and gated[0] < gated[1] < gated[2]
    assert plain[2] / plain[0] > 2.0          # more than h's own 1.67:1: why fixed inputs could not cope
    eff = effective(sets)
    for p, e, s in zip(sets, eff, scales):
        # one STS primitive's share of PF's threshold and the task input's share of PFC's stay put
        share = e.couplings.w_sts_pf * s[True].pooled / s[False].ignition
        ref = scales[1]
        assert share == pytest.approx(ModelParams().couplings.w_sts_pf * ref[True].pooled / ref[False].ignition)
        assert e.inputs.a_task / s[False].ignition == pytest.approx(ModelParams().inputs.a_task / ref[False].ignition)
        assert e.inputs.a_vis / s[True].ignition == pytest.approx(ModelParams().inputs.a_vis / ref[True].ignition)
        assert e.fields == p.fields and e.learning == p.learning


def test_scales_do_not_depend_on_the_batch_they_are_measured_in():
    fp = replace(FieldParams(), beta=0.9 / UNIT * 4, sigma_exc=3.3)
    alone = field_scales([fp], 64)[0]
    among = field_scales([FieldParams(), replace(fp, w_inhib=3.9), fp], 64)[2]
    assert alone == among


def test_a_field_without_a_peak_keeps_its_numbers_and_the_regime_check_says_why():
    weak = with_param(ModelParams(), "fields.a_exc", 1.2 * UNIT)        # Amari: no bump at all
    assert effective([weak])[0] == weak
    assert np.isnan(field_scales([replace(FieldParams(), a_exc=2.25 * UNIT)], 64)[0][True].pooled)


def test_the_cue_link_grows_with_consistent_pairings_not_one():
    # LearningParams.tau_s_cue: after three pairings of red with the high goal the link is more than
    # 2.4 times what one pairing left (with the PFC <-> PF time scale it was 1.5 times)
    def red_high_link(pairings: int) -> float:
        model = Model()
        for _ in range(pairings):
            run_trial(model, Trial("PG", "AT", "high", colour="red"), always(1.0))
            run_trial(model, Trial("FG", "BT", "low", colour="blue"), always(1.0))
        lay = model.layout
        return model.link_strength("CUE-PFC", lay.height_to_site(0.12), lay.centre("CUE", "red"))

    one, three = red_high_link(1), red_high_link(3)
    assert one > 0 and three / one > 2.4
