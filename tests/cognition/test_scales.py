"""Inputs and couplings relative to each field's own scales (cognition.scales), and the slow cue link."""

from dataclasses import replace

import numpy as np
import pytest

from cognition.model import Model
from cognition.params import UNIT, WRITTEN_AT, FieldParams, ModelParams
from cognition.scales import effective, field_scales
from cognition.sweep import with_param
from cognition.trials import Trial, always, run_trial


def test_the_numbers_enter_as_written_at_their_reference_and_rescaled_at_the_shipped_fields():
    # the inputs and couplings are written at WRITTEN_AT (A = 3.0 UNIT): there they enter Eq. 1 unchanged
    written = ModelParams().with_(fields=WRITTEN_AT)
    assert effective([written])[0] is written
    # the shipped fields (A = 3.3 UNIT) get them rescaled to their own scales: one STS primitive keeps its
    # share of PF's threshold and the task input its share of PFC's
    p = ModelParams()
    e = effective([p])[0]
    assert Model().effective == e and e.fields == p.fields and e.learning == p.learning
    ref, sc = field_scales([WRITTEN_AT, p.fields], 64)
    assert e.inputs.a_task != p.inputs.a_task
    assert e.inputs.a_task / sc[False].ignition == pytest.approx(p.inputs.a_task / ref[False].ignition)
    assert e.inputs.a_vis / sc[True].ignition == pytest.approx(p.inputs.a_vis / ref[True].ignition)
    assert e.couplings.w_sts_pf * _window(sc[True]) / sc[False].ignition == pytest.approx(
        p.couplings.w_sts_pf * _window(ref[True]) / ref[False].ignition)


def _window(sc) -> float:
    """What one STS primitive delivers at the centre of PF's window: sqrt(driven (driven + held))."""
    return float(np.sqrt(sc.driven * (sc.driven + sc.pooled)))


def test_the_threshold_distance_grows_with_minus_h_and_every_input_follows_it():
    sets = [with_param(ModelParams(), "fields.h", f * ModelParams().fields.h) for f in (0.75, 1.0, 1.25)]
    scales = field_scales([p.fields for p in sets], 64)
    plain = [s[False].ignition for s in scales]
    gated = [s[True].ignition for s in scales]
    assert plain[0] < plain[1] < plain[2] and gated[0] < gated[1] < gated[2]
    assert plain[2] / plain[0] > 2.0          # more than h's own 1.67:1: why fixed inputs could not cope
    eff = effective(sets)
    ref = field_scales([WRITTEN_AT], 64)[0]           # the numbers are written there
    for p, e, s in zip(sets, eff, scales):
        # one STS primitive's share of PF's threshold and the task input's share of PFC's stay put
        share = e.couplings.w_sts_pf * _window(s[True]) / s[False].ignition
        assert share == pytest.approx(ModelParams().couplings.w_sts_pf * _window(ref[True]) / ref[False].ignition)
        assert e.inputs.a_task / s[False].ignition == pytest.approx(ModelParams().inputs.a_task / ref[False].ignition)
        assert e.inputs.a_vis / s[True].ignition == pytest.approx(ModelParams().inputs.a_vis / ref[True].ignition)
        assert e.fields == p.fields and e.learning == p.learning


def test_the_plain_field_ignites_a_fixed_distance_below_u_th_so_a_preshape_nearer_rest_has_less_room():
    # the plain field's own interaction ignites it about 1 UNIT below u_TH whatever h (-h - T = 1.05, 1.00,
    # 0.97 UNIT at h x0.75, x1, x1.25), so the room below ignition, T, shrinks faster than the distance from
    # rest to u_TH: at h -25 % a task input that kept the shipped preshape's share of -h (0.56) would cross T
    # (the task input alone ignites PFC), and the preshape keeps its share of T instead, 0.45 of -h: why
    # Fig. 3B's head start shrinks there (tests/cognition/test_region.py, cognition.params.ModelParams)
    base = ModelParams()
    sets = [with_param(base, "fields.h", f * base.fields.h) for f in (0.75, 1.0, 1.25)]
    scales = field_scales([p.fields for p in sets], 64)
    lateral = [(-p.fields.h - s[False].ignition) / UNIT for p, s in zip(sets, scales)]
    assert lateral[0] > lateral[1] > lateral[2] and lateral[0] - lateral[2] < 0.1 and 0.9 < lateral[1] < 1.1
    eff = effective(sets)
    share = eff[1].inputs.a_task / -base.fields.h
    assert share * -sets[0].fields.h > scales[0][False].ignition
    assert eff[0].inputs.a_task / -sets[0].fields.h < 0.85 * share
    assert eff[0].inputs.a_task / scales[0][False].ignition == pytest.approx(
        eff[1].inputs.a_task / scales[1][False].ignition)


def test_a_narrow_held_peak_does_not_let_one_driven_primitive_decide_a_chain():
    # sigma -20 %, w_inhib +10 %: the held STS peak pools 0.6 instead of 0.76, the driven one still 0.76;
    # normalised to the held peak alone, w_sts_pf rose 1.27 times and one primitive ignited PF (at the
    # written A = 3.0 UNIT, sigma -15 % with w_inhib +8 % already did)
    base, narrow = ModelParams(), with_param(with_param(ModelParams(), "fields.sigma_exc", 2.4),
                                             "fields.w_inhib", 1.1 * UNIT)
    (sb, sn), (eb, en) = field_scales([base.fields, narrow.fields], 64), effective([base, narrow])
    assert sn[True].pooled < 0.85 * sb[True].pooled and sn[True].driven == pytest.approx(sb[True].driven, rel=0.02)
    one = [e.couplings.w_sts_pf * s[True].driven / s[False].ignition for e, s in ((eb, sb), (en, sn))]
    assert one[1] < 1.1 * one[0] < 1.0            # one driven primitive stays below PF's threshold


def test_a_leaky_preshaped_goal_sends_no_more_through_its_learned_link_than_at_the_reference():
    # beta and A -12 %: a preshaped PFC site sends about 1.6 times the reference's f2; the learned gains
    # from PFC and PF are lowered by that (cognition.scales.PRESHAPED), the cue's (CUE holds a peak) not
    # (the reference is where the numbers are written, WRITTEN_AT; the shipped fields leak less than it)
    base, written = ModelParams(), ModelParams().with_(fields=WRITTEN_AT)
    leaky = with_param(with_param(base, "fields.beta", 0.88 * base.fields.beta), "fields.a_exc", 0.88 * base.fields.a_exc)
    (sb, sl), (eb, el) = field_scales([written.fields, leaky.fields], 64), effective([written, leaky])
    assert sl[False].leak > 1.3 * sb[False].leak
    drive = [e.couplings.gain_pfc_pf * s[False].leak * s[False].energy / s[False].ignition
             for e, s in ((eb, sb), (el, sl))]
    assert drive[1] <= drive[0] * 1.0001
    assert el.couplings.gain_cue_pfc / eb.couplings.gain_cue_pfc == pytest.approx(
        sl[False].ignition / sb[False].ignition * sb[True].energy / sl[True].energy * sb[False].peak_f2 / sl[False].peak_f2)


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
