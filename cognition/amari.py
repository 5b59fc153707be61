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


def gated_margin(p: FieldParams) -> float:
    """max W + h - theta1: Amari's margin with the f1 gate of Eq. 1 as printed. The gate lets the
    interaction act only where u is near or above theta1, so a bump's edge sits there rather than at
    u_TH and it needs W(a) = -h + theta1: the gated layers hold a peak where this margin exceeds about
    +0.2 UNIT (measured: it separates the joint +-15 % box's regime failures from the rest in 99.2 % of
    1,000 points; Amari's own margin max W + h in 93.6 %). -inf where A <= w_inhib (no bump)."""
    if not 0 < p.w_inhib < p.a_exc or not p.sigma_exc > 0:
        return float("-inf")
    a_star = p.sigma_exc * math.sqrt(2.0 * math.log(p.a_exc / p.w_inhib))
    return amari_w_integral(a_star, p) + p.h - p.theta1


@dataclass(frozen=True)
class Regime:
    """Whether a parameter set keeps a field in the bistable regime, measured on a lone field, and why not."""

    ok: bool
    reasons: tuple[str, ...]


REGIME_FORMS = (True, False)
"""Both forms the architecture uses: Eq. 1 as printed (f1-gated) and the plain Amari form."""


def regime_batch(fields: list[FieldParams], n: int, a_task: list[float], a_vis: list[float],
                 dt: float = 0.002) -> list[Regime]:
    """The bistable regime, checked numerically for many parameter sets at once (one lone field each, in
    both forms of Eq. 1), because Amari's condition assumes a Heaviside output: with the sigmoid, a field
    can satisfy it and still ignite at rest or under the task input, or let a peak die or spread.

    Each set must: (1) satisfy Amari's condition (check_bistable); (2) rest below u_TH = 0 with no input
    for 0.5 s; (3) stay below u_TH under the task input alone (a Gaussian of amplitude a_task, sigma 3:
    preshaping is sub-threshold); (4) after a transient input of amplitude a_vis (0.3 s) is removed, hold
    a self-sustained peak above u_TH 0.5 s later that covers less than half the field (localized).
    """
    B = len(fields)
    reasons: list[list[str]] = [[] for _ in range(B)]
    for b, fp in enumerate(fields):
        try:
            check_bistable(fp)
        except ParameterError as exc:
            reasons[b].append(f"Amari: {exc}")
    x = np.arange(n, dtype=float)
    d = x[:, None] - x[None, :]

    def arr(name):
        return np.array([getattr(fp, name) for fp in fields], float)[:, None]

    h, beta, th1, th2 = arr("h"), arr("beta"), arr("theta1"), arr("theta2")
    a, s, w = arr("a_exc")[:, :, None], arr("sigma_exc")[:, :, None], arr("w_inhib")[:, :, None]
    k = dt / arr("tau")
    kern = a * np.exp(-(d[None] ** 2) / (2.0 * s**2)) - w
    bump = np.exp(-((x - n / 2) ** 2) / 18.0)[None]
    task, vis = np.array(a_task, float)[:, None] * bump, np.array(a_vis, float)[:, None] * bump
    for gated in REGIME_FORMS:
        form = "Eq. 1 as printed" if gated else "plain Amari form"

        def run(u, inp, seconds, gated=gated):
            for _ in range(int(round(seconds / dt))):
                f2 = 0.5 * (1.0 + np.tanh(0.5 * beta * (u - th2)))
                lat = np.einsum("bij,bj->bi", kern, f2)
                if gated:
                    lat = lat * 0.5 * (1.0 + np.tanh(0.5 * beta * (u - th1)))
                u = u + k * (-u + h + inp + lat)
            return u

        rest = run(np.repeat(h, n, axis=1), 0.0, 0.5)
        pre = run(rest, task, 0.5)
        lit = run(run(rest, vis, 0.3), 0.0, 0.5)
        for b in range(B):
            if rest[b].max() >= 0.0:
                reasons[b].append(f"{form}: ignites at rest (max u {rest[b].max():.2f})")
            elif pre[b].max() >= 0.0:
                reasons[b].append(f"{form}: the task input alone ({a_task[b]:g}) crosses u_TH")
            if lit[b].max() < 0.0:
                why = f"{form}: no self-sustained peak after an input of {a_vis[b]:g}"
                if gated:
                    why += f" (gated margin max W + h - theta1 = {gated_margin(fields[b]):.3g})"
                reasons[b].append(why)
            elif (lit[b] > 0).sum() >= n / 2:
                reasons[b].append(f"{form}: the peak spreads over {(lit[b] > 0).sum()} of {n} sites")
    return [Regime(not r, tuple(r)) for r in reasons]


def regime(p, n: int | None = None) -> Regime:
    """regime_batch for one ModelParams (n defaults to its n_sites), with the inputs that enter Eq. 1
    (cognition.scales.effective: normalised to the field's own scales)."""
    from cognition.scales import effective

    e = effective([p])[0]
    return regime_batch([e.fields], n or e.n_sites, [e.inputs.a_task], [e.inputs.a_vis], e.dt)[0]

