"""Every field's own scales, measured, and the model's inputs and couplings normalised to them.

Why (issue 12): in Eq. 1 h and the inputs add, so a layer that must ignite for two coincident inputs but
not for one holds that only while its threshold distance stays within a 2:1 band; h +-25 % alone moves it
by more (2.26:1 in PF), and beta, A, sigma, w_inhib move it too. With every strength written as a number
times the target field's own threshold distance T (FieldScale.ignition), "strong" and "weak" mean the same
whatever the field parameters: the decisions depend on ratios of inputs to T, which do not move with h.

`effective(p)` is that normalisation: each input and coupling of ModelParams is written at the
field parameters it was measured at (the reference, cognition.params.WRITTEN_AT: the shipped fields
with A = 3.0 UNIT; ModelParams.reference) and enters the dynamics as
    value * T(target) / T_ref(target)                              (external inputs, a_expect)
    value * T(target) / T_ref(target) * c_ref(src) / c(src)   (fixed maps, c = sqrt(d (d + s)), d and s
                                  what a source peak pools driven and held: one driven peak and one driven
                                  plus one held keep their place either side of T, FieldScale.driven)
    value * T(target) / T_ref(target) * [peak energy]_ref / [peak energy]   (learned links, Eq. 3:
                                  a = eta f2 f2^T pools f2^2 of both; from a preshaped source, PFC or PF,
                                  also * min(1, leak_ref / leak), its sub-threshold output: PRESHAPED)
so a set at the reference is unchanged (every factor exactly 1), the shipped A = 3.3 gets each number at the
fraction of its target's scales it was measured at, and Eq. 1 and Eq. 3 are integrated as written:
only the numbers S_i(x, t) are chosen relative to the layer that receives them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cognition.amari import check_bistable, sigmoid
from cognition.errors import ParameterError
from cognition.params import U_TH, WRITTEN_AT, FieldParams, ModelParams


@dataclass(frozen=True)
class FieldScale:
    """A lone field's own scales in one form of Eq. 1, measured (field_scales).

    ignition: T, the amplitude of a held Gaussian input (sigma 3 sites) that brings the resting field to
        u_TH = 0 within IGNITION_WINDOW: the field's threshold distance expressed as an input. It is not
        -h: lateral excitation helps near threshold (plain form) and a steep or shallow sigmoid moves it.
    peak_f2: max f2 of the self-sustained peak left after a strong transient input (nan: no peak).
    pooled: <q, f2(u)> of that peak, q a unit-mass Gaussian (sigma 3) at its centre: what a fixed map
        from this field delivers per unit weight once the evidence is gone (CouplingParams: about 0.76 at
        the shipped numbers).
    driven: <q, f2(u)> at the end of the 0.3 s input of 2 T, the peak while its evidence is still on: what
        a fixed map delivers from a source being driven. It stays near 0.76 over the whole +-25 % region
        (the input holds the peak wide) while `pooled` drops to 0.6 where a weak interaction (A or sigma
        low, w_inhib high) leaves a narrow self-sustained peak.
    leak: f2 at the top of the field preshaped by a held input of PRESHAPE T (0.5 s): what a preshaped,
        sub-threshold site sends. It is sigma(beta u_pre), so it moves with beta and with the preshaped
        level's distance to theta2 (1.9 times the shipped value at beta -13 % and A -13 %).
    energy: sum f2(u)^2 over the peak: what a learned link a = eta f2 f2^T (Eq. 3) from this field pools.
    """

    ignition: float
    peak_f2: float
    pooled: float
    energy: float
    driven: float = float("nan")
    leak: float = float("nan")


PRESHAPE = 0.83
"""The preshaping input as a fraction of T at which `leak` is measured: the task input's share of PFC's
threshold distance at the shipped numbers (a_task 1.7 against T 2.04, InputParams.a_task)."""

IGNITION_WINDOW = 0.5
"""s: an input counts as igniting when it brings max u to u_TH within this time, the span over which a
trial holds one piece of evidence (cognition.trials.TrialTiming: 0.5 s each)."""

_SCALES: dict[tuple, dict[bool, FieldScale]] = {}


def field_scales(fields: list[FieldParams], n: int, dt: float = 0.002, sigma: float = 3.0,
                 iterations: int = 14) -> list[dict[bool, FieldScale]]:
    """FieldScale of every parameter set in both forms ({gated: scale}), by bisection on the input
    amplitude, all sets and both forms in one batched lone-field simulation; results are cached per
    (FieldParams, n, dt, sigma), so a set's scales do not depend on the batch it is measured in.

    The bisection runs between 0 and 2 |h| + 2 theta_1 (which ignites any field in the bistable regime);
    `iterations` halvings leave T within 2^-14 of that range (< 1e-3 UNIT). The peak measures come from
    an input of 2 T held 0.3 s and removed 0.5 s (nan where no peak survives: outside the regime)."""
    keys = [(fp, int(n), float(dt), float(sigma)) for fp in fields]
    todo = list(dict.fromkeys(k for k in keys if k not in _SCALES))
    if todo:
        fps = [k[0] for k in todo] * 2
        gated = np.array([True] * len(todo) + [False] * len(todo))
        m = len(fps)
        x = np.arange(n, dtype=float)
        d = x[:, None] - x[None, :]

        def arr(name):
            return np.array([getattr(fp, name) for fp in fps], float)[:, None]

        h, beta, th1, th2 = arr("h"), arr("beta"), arr("theta1"), arr("theta2")
        th1 = np.where(gated[:, None], th1, -np.inf)
        a, s, w = arr("a_exc")[:, :, None], arr("sigma_exc")[:, :, None], arr("w_inhib")[:, :, None]
        k = dt / arr("tau")
        kern = a * np.exp(-(d[None] ** 2) / (2.0 * s**2)) - w
        bump = np.exp(-((x - n / 2) ** 2) / (2.0 * sigma**2))[None]

        def run(amp, seconds, u=None, watch=False):
            u = np.repeat(h, n, axis=1) if u is None else u
            top = u.max(axis=1)
            inp = amp[:, None] * bump
            for _ in range(int(round(seconds / dt))):
                f2 = sigmoid(u, beta, th2)
                lat = np.einsum("bij,bj->bi", kern, f2) * sigmoid(u, beta, th1)
                u = u + k * (-u + h + inp + lat)
                if watch:
                    top = np.maximum(top, u.max(axis=1))
            return u, top

        lo, hi = np.zeros(m), 2.0 * (np.abs(h) + np.abs(arr("theta1"))).ravel()
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            _, top = run(mid, IGNITION_WINDOW, watch=True)
            lit = top >= U_TH
            hi, lo = np.where(lit, mid, hi), np.where(lit, lo, mid)
        T = hi
        q = bump / bump.sum()
        u, _ = run(PRESHAPE * T, IGNITION_WINDOW)
        leak = sigmoid(u.max(axis=1), beta.ravel(), th2.ravel())
        u, _ = run(2.0 * T, 0.3)
        driven = (sigmoid(u, beta, th2) * q).sum(axis=1)
        u, _ = run(np.zeros(m), 0.5, u)
        f2 = sigmoid(u, beta, th2)
        alive = u.max(axis=1) >= U_TH
        nan = np.where(alive, 1.0, np.nan)
        peak, pooled, energy = f2.max(axis=1) * nan, (f2 * q).sum(axis=1) * nan, (f2**2).sum(axis=1) * nan
        driven, leak = driven * nan, np.where(leak < 0.5, leak, np.nan) * nan
        for i, key in enumerate(todo):
            _SCALES[key] = {g: FieldScale(float(T[j]), float(peak[j]), float(pooled[j]), float(energy[j]),
                                          float(driven[j]), float(leak[j])) for g, j in ((True, i), (False, i + len(todo)))}
    return [_SCALES[k] for k in keys]


TARGETS = {"a_vis": "STS_G", "a_goal": "PFC", "a_task": "PFC", "a_cue": "CUE", "a_expect": "PF"}
"""The field each external input drives (InputParams)."""

FIXED = {"w_sts_pf": ("STS_G", "PF"), "w_pf_f5": ("PF", "F5_G")}
"""Fixed maps of CouplingParams: (source, target)."""

LEARNED = {"gain_pfc_pf": ("PFC", "PF"), "gain_pf_pfc": ("PF", "PFC"), "gain_cue_pfc": ("CUE", "PFC")}
"""Gains on the learned links of CouplingParams: (source, target); a(x, y) = eta f2 f2^T of both ends."""


PRESHAPED = ("PFC", "PF")
"""Sources of learned links that the task preshapes (the task input, its expectation of means): their
link must carry a peak's drive (a goal decides PF) but not a preshaped site's leak (nothing ignites from the
task input alone, the quiet trial). The peak's drive is some ten times T, the leak's a few tenths of T and
the binding one, so the gain keeps the leak's drive at the same fraction of T: the energy normalisation (a
learned peak pools f2^2) times min(1, leak_ref / leak); the peak's drive then drops by that ratio (to 0.5
in the +-15 % box), within its tenfold margin. Where the leak is smaller than at the reference the energy
normalisation alone holds: the leak bound is only an upper one, and a stronger PF -> PFC link would only
make an inferred goal harder to displace by one seen later (the "late" check: 16 of the 24 +-25 % sets
with the uncapped ratio, 18 with the cap). (The energy alone let beta -13 % with A -13 % double the preshaped
leak: the learned chain and goal then ignited from the task input after one demonstration; the geometric
centre, sqrt(leak_ref / leak), still failed 12 of the 114 box points that failed in the regime, the full
ratio 5; neither lost one of 100 passing points.)
CUE is no such source: it holds a peak while the colour is seen."""


def _gated(p: ModelParams, field: str) -> bool:
    """Whether `field` integrates Eq. 1 as printed (f1-gated) or the plain Amari form."""
    plain = set(p.plain_fields) if p.fields.gated else {field}
    return not any(field == f or field.startswith(f + "_") for f in plain)


def factors(p: ModelParams, scales: dict[bool, FieldScale], ref: dict[bool, FieldScale],
            ref_fields: FieldParams | None = None) -> dict[str, float]:
    """The normalisation factor of every input and coupling (1 where a measure is missing: a field outside
    the bistable regime has no peak to measure; the regime check reports it)."""
    def ratio(a: float, b: float) -> float:
        r = a / b if b else float("nan")
        return r if np.isfinite(r) and r > 0 else 1.0

    def t(field: str) -> float:
        g = _gated(p, field)
        return ratio(scales[g].ignition, ref[g].ignition)

    def out(field: str, what: str) -> float:
        g = _gated(p, field)
        return ratio(getattr(ref[g], what), getattr(scales[g], what))

    def window(field: str) -> float:
        # a fixed map's target must stay below T for one source peak while it is driven (d) and cross it
        # for that plus one held peak (d + s): STS -> PF, one primitive against grip and transport. The
        # weight window is then (T / (d + s), T / d) up to the lateral interplay; its geometric centre
        # T / sqrt(d (d + s)) is what is kept. (Normalising to the held peak s alone over-corrected where
        # s is narrow but d is not: one primitive then decided a chain, issue 12 sweep.)
        g = _gated(p, field)
        d, s, dr, sr = scales[g].driven, scales[g].pooled, ref[g].driven, ref[g].pooled
        return ratio(math.sqrt(dr * (dr + sr)), math.sqrt(d * (d + s)))

    f = {name: t(tgt) for name, tgt in TARGETS.items()}
    rf = ref_fields or WRITTEN_AT
    g = _gated(p, "PFC")
    # the placed object seen must displace a goal already held: T plus the inhibition a rival peak exerts
    f["a_goal"] = ratio(scales[g].ignition + p.fields.w_inhib * scales[g].energy,
                        ref[g].ignition + rf.w_inhib * ref[g].energy)
    f.update({name: t(tgt) * window(src) for name, (src, tgt) in FIXED.items()})
    f.update({name: t(tgt) * out(src, "energy") * out(tgt, "peak_f2") * min(1.0, out(src, "leak"))
              if src in PRESHAPED else t(tgt) * out(src, "energy") * out(tgt, "peak_f2")
              for name, (src, tgt) in LEARNED.items()})
    return f


def _measurable(fp: FieldParams) -> bool:
    try:
        check_bistable(fp)
    except ParameterError:
        return False
    return True


def effective(params: list[ModelParams]) -> list[ModelParams]:
    """The parameter sets with every input and coupling normalised to the fields' own scales (module
    docstring); one batched measurement for all sets (field_scales)."""
    params = list(params)
    if not params:
        return []
    n, dt = params[0].n_sites, params[0].dt
    refs = [p.reference or WRITTEN_AT for p in params]
    # a set Amari's condition rejects (h >= 0, tau <= 0, w_inhib >= A, ...) keeps its numbers as written:
    # Model refuses it and the batch's regime check reports it; there is no peak to measure
    valid = [_measurable(p.fields) and _measurable(rf) for p, rf in zip(params, refs)]
    todo = [i for i, v in enumerate(valid) if v]
    measured = dict(zip(todo, field_scales([params[i].fields for i in todo], n, dt)))
    ref_measured = dict(zip(todo, field_scales([refs[i] for i in todo], n, dt)))
    out = []
    for i, (p, rf) in enumerate(zip(params, refs)):
        if p.fields == rf or not valid[i]:
            out.append(p)
            continue
        sc, ref = measured[i], ref_measured[i]
        f = factors(p, sc, ref, rf)
        ip = replace(p.inputs, **{k: getattr(p.inputs, k) * f[k] for k in TARGETS})
        cp = replace(p.couplings, **{k: getattr(p.couplings, k) * f[k] for k in (*FIXED, *LEARNED)})
        out.append(replace(p, inputs=ip, couplings=cp))
    return out
