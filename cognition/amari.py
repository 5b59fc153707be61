"""The sigmoids of Eq. 1 and Amari's bistability condition (MODEL.md section 3).

With a Heaviside output and w(x) = A exp(-x^2 / 2 sigma^2) - w_inhib, W(a) = integral_0^a w(x) dx. A bump of
width a exists where W(a) = -h; rest and bump coexist when h < 0 and max W > -h > W(inf) = -inf. The
maximum of W lies at a* = sigma * sqrt(2 ln(A / w_inhib)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cognition.errors import ParameterError
from cognition.params import FieldParams


def sigmoid(u: np.ndarray | float, beta: float, theta: float) -> np.ndarray:
    """f(u) = 1 / (1 + exp(-beta (u - theta))), written with tanh (overflow-free, same value)."""
    return 0.5 * (1.0 + np.tanh(0.5 * beta * (np.asarray(u, dtype=float) - theta)))


def amari_w_integral(a: float, p: FieldParams) -> float:
    """W(a) = integral_0^a [A exp(-x^2 / 2 sigma^2) - w_inhib] dx, in sites (dx = 1)."""
    s = p.sigma_exc
    return p.a_exc * s * math.sqrt(math.pi / 2.0) * math.erf(a / (s * math.sqrt(2.0))) - p.w_inhib * a


@dataclass(frozen=True)
class AmariCheck:
    """Amari's numbers for one parameter set: where max W lies, its value, and the bump width W(a) = -h."""

    a_star: float
    w_max: float
    bump_width: float
    margin: float  # max W - (-h): > 0 for bistability


def check_bistable(p: FieldParams) -> AmariCheck:
    """Check h < 0, theta1 > theta2, A > w_inhib > 0 and max W > -h; raise ParameterError naming the failure."""
    if not p.h < 0:
        raise ParameterError(f"resting level h must be negative, got {p.h}")
    if not p.theta1 > p.theta2:
        raise ParameterError(f"theta1 ({p.theta1}) must exceed theta2 ({p.theta2})")
    if not p.tau > 0 or not p.beta > 0 or not p.sigma_exc > 0:
        raise ParameterError("tau, beta and sigma_exc must be positive")
    if not 0 < p.w_inhib < p.a_exc:
        raise ParameterError(f"need 0 < w_inhib ({p.w_inhib}) < a_exc ({p.a_exc}) for a localized bump")
    a_star = p.sigma_exc * math.sqrt(2.0 * math.log(p.a_exc / p.w_inhib))
    w_max = amari_w_integral(a_star, p)
    margin = w_max + p.h
    if margin <= 0:
        raise ParameterError(f"not bistable: max W = {w_max:.3f} <= -h = {-p.h:.3f}")
    # The stable bump: the root of W(a) = -h beyond a* (w(a) < 0 there), found by bisection.
    lo, hi = a_star, a_star
    while amari_w_integral(hi, p) > -p.h:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if amari_w_integral(mid, p) > -p.h else (lo, mid)
    return AmariCheck(a_star=a_star, w_max=w_max, bump_width=0.5 * (lo + hi), margin=margin)
