"""Connections between fields: fixed Gaussian population-to-population maps and learned weights (Eq. 3).

Every connection is a sum of outer products, S_tgt(x) = sum_k c_k p_k(x) <q_k, f2(u_src)>:
- a fixed map from population P of one field to population Q of another is one term with p = a unit-height
  Gaussian at Q, q = a unit-mass Gaussian at P, c = the weight (a full peak at P gives +c at Q's centre);
- learned weights a(x, y) follow paper Eq. 3, tau_s da/dt = R (-a + eta f2(u1_bar(x)) f2(u2_bar(y))).
  For R constant over an interval of length D and u_bar frozen at the window's start (the relaxed state),
  its exact solution is a <- a exp(-R D / tau_s) + eta f2(u1_bar) f2(u2_bar)^T (1 - exp(-R D / tau_s)):
  every old term decays and the window's own outer product grows. So a(x, y) stays a short sum of outer
  products, which is exact and much cheaper to apply than a dense matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cognition.layout import CHAINS, Layout, chain_parts, gaussian
from cognition.params import CouplingParams, LearningParams


@dataclass(frozen=True)
class Term:
    """One outer-product connection: input c * p(x) * <q, f2(u_src)> into field `target`."""

    target: str
    source: str
    p: np.ndarray
    q: np.ndarray
    c: float


def fixed_terms(layout: Layout, cp: CouplingParams) -> list[Term]:
    """The fixed pathway STS -> PF -> F5: each chain gets its grip and its transport from STS, and drives
    its grip in F5_G and its transport in F5_T."""
    n, s = layout.n, cp.sigma_map
    terms = []

    def link(src: str, src_pop: str, tgt: str, tgt_pop: str, w: float) -> None:
        q = gaussian(n, layout.centre(src, src_pop), s)
        terms.append(Term(tgt, src, gaussian(n, layout.centre(tgt, tgt_pop), s), q / q.sum(), w))

    for chain in CHAINS:
        grip, transport = chain_parts(chain)
        link("STS_G", grip, "PF", chain, cp.w_sts_pf)
        link("STS_T", transport, "PF", chain, cp.w_sts_pf)
        link("PF", chain, "F5_G", grip, cp.w_pf_f5)
        link("PF", chain, "F5_T", transport, cp.w_pf_f5)
    return terms


class LearnedWeights:
    """a(x, y) between site x of layer `x_field` and site y of layer `y_field`, as sum_k c_k p_k(x) q_k(y).

    `reciprocal` uses the same a both ways (y -> x through a, x -> y through a^T), as for PF <-> PFC.
    `balance` (per site) makes the y -> x projection balanced: the input is (I - balance 1 1^T) a f2(u_y),
    excitation where the learned association points and a uniform inhibition proportional to the
    projection's total (CouplingParams.cue_balance says why the cue needs it).
    """

    def __init__(self, x_field: str, y_field: str, n: int, reciprocal: bool, balance: float = 0.0,
                 timescale: str = "tau_s"):
        self.x_field, self.y_field, self.n, self.reciprocal = x_field, y_field, int(n), bool(reciprocal)
        self.balance = float(balance)
        self.timescale = timescale  # the LearningParams field that is this link's tau_s in Eq. 3
        self.p = np.zeros((0, n))
        self.q = np.zeros((0, n))
        self.c = np.zeros(0)
        self.open = False  # a learning window's term is the last one while open

    @property
    def name(self) -> str:
        return f"{self.y_field}-{self.x_field}"

    @property
    def rank(self) -> int:
        return len(self.c)

    def dense(self) -> np.ndarray:
        """a(x, y) as an (n, n) matrix, rows x, columns y."""
        return (self.p * self.c[:, None]).T @ self.q

    def begin_window(self, f2_x_bar: np.ndarray, f2_y_bar: np.ndarray) -> None:
        """Start a learning window: u_bar frozen now; its outer product enters with weight 0."""
        self.p = np.vstack([self.p, np.asarray(f2_x_bar, float)[None]])
        self.q = np.vstack([self.q, np.asarray(f2_y_bar, float)[None]])
        self.c = np.append(self.c, 0.0)
        self.open = True

    def advance(self, r: float, duration: float, lp: LearningParams) -> None:
        """Exact Eq. 3 over `duration` seconds at constant reinforcement r: old terms decay, the open grows."""
        if r <= 0 or duration <= 0:
            return
        decay = math.exp(-r * duration / getattr(lp, self.timescale))
        self.c *= decay
        if self.open:
            self.c[-1] += lp.eta * (1.0 - decay)

    def end_window(self, lp: LearningParams) -> None:
        self.open = False
        if self.rank > lp.max_rank:
            self.compress(lp.max_rank)

    def compress(self, rank: int) -> None:
        """Replace the terms by the best rank-`rank` approximation of a (SVD); exact if a has that rank."""
        u, s, vt = np.linalg.svd(self.dense())
        self.p, self.c, self.q = u[:, :rank].T.copy(), s[:rank].copy(), vt[:rank].copy()

    def set_terms(self, p: np.ndarray, q: np.ndarray, c: np.ndarray) -> None:
        self.p, self.q, self.c = np.array(p, float), np.array(q, float), np.array(c, float)
        self.open = False

    def terms(self, gain_xy: float, gain_yx: float) -> list[Term]:
        """Engine terms: y -> x through a (gain_xy), and x -> y through a^T (gain_yx) when reciprocal."""
        out = [Term(self.x_field, self.y_field, self.p[k] - self.balance * self.p[k].sum(), self.q[k],
                    gain_xy * self.c[k]) for k in range(self.rank)]
        if self.reciprocal:
            out += [Term(self.y_field, self.x_field, self.q[k], self.p[k], gain_yx * self.c[k])
                    for k in range(self.rank)]
        return out


def learned_weights(n: int, cue_balance: float = 0.0) -> dict[str, LearnedWeights]:
    """The learned connections of Fig. 2: PFC <-> PF (reciprocal) and the object cue CUE -> PFC (balanced
    by `cue_balance` per site, on the slower time scale LearningParams.tau_s_cue)."""
    pfc_pf = LearnedWeights("PF", "PFC", n, reciprocal=True)
    cue_pfc = LearnedWeights("PFC", "CUE", n, reciprocal=False, balance=cue_balance, timescale="tau_s_cue")
    return {pfc_pf.name: pfc_pf, cue_pfc.name: cue_pfc}


LINK_TIMESCALES = {"PFC-PF": "tau_s", "CUE-PFC": "tau_s_cue"}
"""The LearningParams field that is each learned link's tau_s in Eq. 3 (learned_weights)."""


def learned_gains(cp: CouplingParams) -> dict[str, tuple[float, float]]:
    return {"PFC-PF": (cp.gain_pfc_pf, cp.gain_pf_pfc), "CUE-PFC": (cp.gain_cue_pfc, 0.0)}
