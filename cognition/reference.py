"""A straightforward implementation of the same equations, one field at a time (the bench's anchor).

No stacking, no folding: for every field, f1 and f2 by exp, the lateral term by direct convolution
(np.convolve) minus global inhibition, every connection as a dense matrix product, forward Euler; and the
learned weights a(x, y) integrated by forward Euler of Eq. 3 every step. Used to check the fast engine and
to measure what batching buys. Built from a Model, so both start from the same state and inputs.
"""

from __future__ import annotations

import numpy as np

from cognition.couplings import learned_gains
from cognition.layout import FIELDS


class Reference:
    """The cognition model stepped naively; `u` is a list of per-field float64 arrays."""

    def __init__(self, model):
        p = model.params
        self.fp, self.lp, self.dt, self.n = p.fields, p.learning, p.dt, model.layout.n
        self.u = [model.engine.u[i].astype(float) for i in range(len(FIELDS))]
        self.ext = [model.engine._ext[i].copy() for i in range(len(FIELDS))]
        d = np.arange(-(self.n - 1), self.n)
        self.kernel = self.fp.a_exc * np.exp(-(d**2) / (2.0 * self.fp.sigma_exc**2))
        self.fixed: dict[tuple[int, int], np.ndarray] = {}
        for t in model._fixed:
            key = (FIELDS.index(t.target), FIELDS.index(t.source))
            self.fixed[key] = self.fixed.get(key, 0.0) + t.c * np.outer(t.p, t.q)
        self.gains = learned_gains(model.effective.couplings)
        self.tau_s = {name: getattr(p.learning, w.timescale) for name, w in model.weights.items()}
        self.learned = {name: (w.x_field, w.y_field, w.reciprocal, w.dense()) for name, w in model.weights.items()}
        self.balance = {name: w.balance for name, w in model.weights.items()}
        self.plain = {FIELDS.index(f) for f in p.plain_fields}
        self.r = 0.0
        self.targets: dict[str, np.ndarray] = {}

    def _f(self, u, theta):
        return 1.0 / (1.0 + np.exp(-self.fp.beta * (u - theta)))

    def set_reinforcement(self, r: float) -> None:
        """R(t); when it rises, u_bar is frozen and eta f2(u1_bar) f2(u2_bar)^T becomes the target of Eq. 3."""
        if r > 0 and self.r == 0:
            for name, (xf, yf, _, _) in self.learned.items():
                f2x = self._f(self.u[FIELDS.index(xf)], self.fp.theta2)
                f2y = self._f(self.u[FIELDS.index(yf)], self.fp.theta2)
                self.targets[name] = self.lp.eta * np.outer(f2x, f2y)
        self.r = float(r)

    def step(self, count: int = 1) -> None:
        fp, n = self.fp, self.n
        for _ in range(count):
            f1 = [self._f(u, fp.theta1) for u in self.u]
            f2 = [self._f(u, fp.theta2) for u in self.u]
            inputs = [e.copy() for e in self.ext]
            for (tgt, src), m in self.fixed.items():
                inputs[tgt] += m @ f2[src]
            for name, (xf, yf, recip, a) in self.learned.items():
                gxy, gyx = self.gains[name]
                x, y = FIELDS.index(xf), FIELDS.index(yf)
                s = a @ f2[y]
                inputs[x] += gxy * (s - self.balance[name] * s.sum())
                if recip:
                    inputs[y] += gyx * (a.T @ f2[x])
            for i in range(len(self.u)):
                lateral = np.convolve(f2[i], self.kernel, mode="full")[n - 1: 2 * n - 1]
                lateral -= fp.w_inhib * f2[i].sum()
                interaction = f1[i] * lateral if fp.gated and i not in self.plain else lateral
                self.u[i] = self.u[i] + self.dt / fp.tau * (-self.u[i] + fp.h + inputs[i] + interaction)
            if self.r > 0:
                for name, (*_, a) in self.learned.items():
                    a += self.dt / self.tau_s[name] * self.r * (-a + self.targets[name])
