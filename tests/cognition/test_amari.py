"""Amari's bistability condition holds for the shipped parameters and rejects ones that cannot hold a peak."""

from dataclasses import replace

import pytest

from cognition.amari import amari_w_integral, check_bistable, sigmoid
from cognition.errors import ParameterError
from cognition.params import UNIT, WRITTEN_AT, FieldParams


def test_default_field_is_bistable_with_margin():
    check = check_bistable(FieldParams())
    assert check.margin > 0.5
    # a* = sigma sqrt(2 ln(A / w_inhib)) is where W peaks: W is smaller on either side.
    p = FieldParams()
    assert amari_w_integral(check.a_star, p) > amari_w_integral(0.8 * check.a_star, p)
    assert amari_w_integral(check.a_star, p) > amari_w_integral(1.2 * check.a_star, p)
    # the stable bump solves W(a) = -h beyond a*
    assert check.bump_width > check.a_star
    assert amari_w_integral(check.bump_width, p) == pytest.approx(-p.h, abs=1e-6)


@pytest.mark.parametrize("change, message", [
    ({"h": 0.5}, "resting level"),
    ({"theta1": -1.0, "theta2": 0.0}, "theta1"),
    ({"w_inhib": 5.0 * UNIT}, "w_inhib"),
    ({"a_exc": 1.2 * UNIT}, "not bistable"),
], ids=["h>=0", "theta1<theta2", "inhibition>excitation", "weak-excitation"])
def test_parameters_that_cannot_hold_a_peak_are_rejected(change, message):
    with pytest.raises(ParameterError, match=message):
        check_bistable(replace(FieldParams(), **change))


def test_sigmoid_is_half_at_threshold_and_never_overflows():
    assert float(sigmoid(0.3, 4.0, 0.3)) == pytest.approx(0.5)
    assert float(sigmoid(-1e6, 4.0, 0.0)) == 0.0
    assert float(sigmoid(1e6, 4.0, 0.0)) == 1.0


def test_the_numerical_regime_check_flags_what_amaris_condition_misses():
    from cognition.model import Model
    from cognition.params import ModelParams

    assert Model().regime().ok
    # the inputs scale with the field's threshold distance (cognition.scales), so a resting level close to
    # u_TH stays in the regime down to h = -0.8 UNIT; at -0.5 UNIT (Amari: still bistable) the plain
    # field's sigmoid output at rest already ignites it
    assert Model(replace(ModelParams(), fields=replace(FieldParams(), h=-0.8 * UNIT))).regime().ok
    near = replace(ModelParams(), fields=replace(FieldParams(), h=-0.5 * UNIT))
    check_bistable(near.fields)
    report = Model(near).regime()
    assert not report.ok and any("at rest" in r for r in report.reasons)


def test_the_gated_margin_names_why_the_gated_layers_lose_their_peak():
    from cognition.amari import gated_margin, regime_batch

    shipped = FieldParams()
    assert gated_margin(shipped) == pytest.approx((6.25 - 3.0 - 0.5) * UNIT, abs=0.01 * UNIT)
    # at the A the numbers are written at (3.0 UNIT) the margin was 1.77 UNIT, less than the +-15 % box's
    # corner takes from it: why A is 3.3 (FieldParams.a_exc)
    assert gated_margin(WRITTEN_AT) == pytest.approx((5.27 - 3.0 - 0.5) * UNIT, abs=0.01 * UNIT)
    # A -20 %, sigma -10 %, w_inhib +10 %: Amari's own margin is still positive, the gated one is not
    weak = replace(shipped, a_exc=0.8 * shipped.a_exc, sigma_exc=0.9 * shipped.sigma_exc, w_inhib=1.1 * shipped.w_inhib)
    check_bistable(weak)
    assert gated_margin(weak) < 0
    (r,) = regime_batch([weak], 64, [6.8], [18.0])
    assert not r.ok and any("no self-sustained peak" in x and "gated margin" in x for x in r.reasons)
