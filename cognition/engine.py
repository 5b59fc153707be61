"""The fast step of paper Eq. 1 for every field at once: one stacked state, preallocated buffers.

tau du/dt = -u + h + S + f1(u) [w * f2(u) - w_inhib sum f2(u)], forward Euler at fixed dt:
    u <- (1 - k) u + k (h + S) + k f1(u) (K f2(u)),   k = dt / tau,   K = A_s Gaussian - w_inhib (dense).
Written with f_i = (1 + g_i) / 2, g_i = tanh(v - beta theta_i / 2), v = beta u / 2 the stored state (the same
sigmoid, no overflow), so every constant folds into precomputed arrays and one step is 12 numpy calls on
the whole architecture (+1 per field in the plain Amari form, whose 2 f1 is held at 2), plus 2 to watch for
a site crossing u_TH (so the readout costs nothing otherwise):
- the lateral term: one matrix product (fields, n + 1) @ (n + 1, n) (every field has the same kernel), the
  extra row carrying K 1 against a constant entry 1 of g2;
- all connections between fields: pooled = B g2 (one row per outer-product term, plus the constant) and
  S = A pooled (one column per term, plus h, the external inputs and the terms' constant parts).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cognition.couplings import Term
from cognition.layout import FIELDS, Layout
from cognition.params import U_TH, FieldParams


def lateral_kernel(n: int, fp: FieldParams) -> np.ndarray:
    """K[i, j] = A_s exp(-(i - j)^2 / 2 sigma^2) - w_inhib (sites, dx = 1)."""
    d = np.arange(n)[:, None] - np.arange(n)[None, :]
    return fp.a_exc * np.exp(-(d**2) / (2.0 * fp.sigma_exc**2)) - fp.w_inhib


class Engine:
    """Stacked state u of shape (len(FIELDS), n); `step(count)` advances count Euler steps of dt."""

    def __init__(self, layout: Layout, fp: FieldParams, dt: float, noise: float = 0.0, seed: int = 0,
                 dtype=np.float32, plain_fields: Sequence[str] = ()):
        self.layout, self.fp, self.dt, self.dtype = layout, fp, float(dt), np.dtype(dtype)
        L, n = len(FIELDS), layout.n
        self.L, self.n = L, n
        k = self.dt / fp.tau
        self.k = k
        f = self.dtype
        self._scale = 0.5 * fp.beta                 # v = scale * u
        self._v = np.full((L, n), self._scale * fp.h, dtype=f)
        self._g2a = np.ones((L, n + 1), f)          # g2 in [:, :n]; the constant 1 in [:, n]
        self._g2 = self._g2a[:, :n]
        self._g2flat = self._g2a.reshape(-1)
        self._g1 = np.empty((L, n), f)
        self._j = np.empty((L, n), f)
        self._c2, self._c1 = f.type(0.5 * fp.beta * fp.theta2), f.type(0.5 * fp.beta * fp.theta1)
        self._omk = f.type(1.0 - k)
        kern = lateral_kernel(n, fp)
        kg = np.empty((n, n + 1))
        kg[:, :n], kg[:, n] = kern, kern.sum(axis=1)
        # every field shares the kernel, so the lateral term of all fields is one (L, n+1) @ (n+1, n) gemm
        self._kgt = np.ascontiguousarray((self._scale * 0.25 * k * kg).T, dtype=f)
        self._rng = np.random.default_rng(seed)
        self._noise_scale = f.type(self._scale * noise * np.sqrt(self.dt) / fp.tau)
        self._xi = np.empty((L, n), f)
        self._ext = np.zeros((L, n))
        self._base_cut = 0
        # crossing watch: which sites are above u_TH (any change: a peak formed, died, widened or moved)
        self._flags = np.zeros(8 * ((L * n + 7) // 8), bool)
        self._above_now = self._flags[:L * n].reshape(L, n)
        self._above = self._flags.tobytes()
        self._v_th = f.type(self._scale * U_TH)
        self.crossed = False
        # rows in the plain Amari form (no f1 gate): their 2 f1 is held at 2
        rows = sorted(layout.row(f) for f in plain_fields)
        self._plain = [slice(r, r + 1) for r in rows]
        self.set_terms([])

    @property
    def u(self) -> np.ndarray:
        """Activation u of every field, (fields, n), float64 copy."""
        return self._v / self._scale

    def max_u(self) -> np.ndarray:
        """max_x u(x) of each field."""
        return self._v.max(axis=1) / self._scale

    # --- wiring -------------------------------------------------------------------------------------
    def set_terms(self, terms: Sequence[Term]) -> None:
        """Rebuild the connection matrices for these outer-product terms (order kept for coefficients)."""
        L, n, K = self.L, self.n, len(terms)
        self._b = np.zeros((K + 1, L * (n + 1)), self.dtype)
        self._b[K, n] = 1.0                           # picks the constant entry of g2 row 0
        self._p = np.zeros((L * n, K))                # 0.5 k p_k at the target rows, coefficient 1
        self._qsum = np.zeros(K)
        for i, t in enumerate(terms):
            rs, rt = self.layout.row(t.source), self.layout.row(t.target)
            self._b[i, rs * (n + 1): rs * (n + 1) + n] = t.q
            self._p[rt * n: (rt + 1) * n, i] = self._scale * 0.5 * self.k * t.p
            self._qsum[i] = float(np.sum(t.q))
        self._a = np.zeros((L * n, K + 1), self.dtype, order="F")   # column-major: faster gemv
        self._pooled = np.empty(K + 1, self.dtype)
        self._s = np.empty(L * n, self.dtype)
        self._s2 = self._s.reshape(L, n)
        self._coef = np.array([t.c for t in terms], float)
        self._refresh()

    def set_coefficients(self, coef: np.ndarray) -> None:
        """New term weights c_k (same terms as the last set_terms); only the columns from the first changed
        one onwards are rewritten (learned terms come after the fixed ones, so learning touches few)."""
        coef = np.asarray(coef, float)
        if coef.shape != self._coef.shape:
            raise ValueError(f"expected {self._coef.shape[0]} coefficients, got {coef.shape}")
        changed = np.flatnonzero(coef != self._coef)
        if changed.size == 0:
            return
        lo = int(changed[0])
        self._coef = coef.copy()
        np.multiply(self._p[:, lo:], coef[lo:], out=self._a[:, lo:len(coef)])
        self._set_base(lo)

    def set_external(self, ext: np.ndarray) -> None:
        """External input S_ext (fields, n) from vision, the task and the cue, held until changed."""
        self._ext = np.array(ext, float).reshape(self.L, self.n)
        self._refresh()

    def _refresh(self) -> None:
        K = len(self._coef)
        self._a[:, :K] = self._p * self._coef
        self._set_base(0)

    def _set_base(self, lo: int) -> None:
        """The base column: k (h + S_ext) plus the terms' constant parts (f2 = (1 + g2) / 2). The share of
        the terms before column `lo` (unchanged) is cached, so a learning refresh costs little."""
        K = len(self._coef)
        if lo == 0 or lo < self._base_cut:
            self._base_lo = (self._scale * self.k * (self.fp.h + self._ext).reshape(-1)
                             + self._p[:, :lo] @ (self._coef[:lo] * self._qsum[:lo]))
            self._base_cut = lo
        cut = self._base_cut
        self._a[:, K] = self._base_lo + self._p[:, cut:] @ (self._coef[cut:] * self._qsum[cut:])

    # --- dynamics ------------------------------------------------------------------------------------
    def step(self, count: int = 1, stop_on_crossing: bool = False) -> int:
        """Advance up to `count` forward-Euler steps of Eq. 1 (no allocation inside the loop).

        With stop_on_crossing, return right after the first step at which some field's maximum crossed
        u_TH (either way) at some site (`self.crossed` then True): a new peak anywhere, even in a field that
        already holds one. The return value is the number of steps done.
        """
        v, g1, g2, j = self._v, self._g1, self._g2, self._j
        mul, sub, add, tanh, matmul, greater = np.multiply, np.subtract, np.add, np.tanh, np.matmul, np.greater
        kgt, g2a, b, g2flat, pooled, a, s, s2 = (self._kgt, self._g2a, self._b, self._g2flat, self._pooled,
                                                 self._a, self._s, self._s2)
        c1, c2, omk, now, flags, vth = (self._c1, self._c2, self._omk, self._above_now, self._flags,
                                        self._v_th)
        gated = self.fp.gated
        noisy = self._noise_scale != 0
        for done in range(1, count + 1):
            sub(v, c2, out=g2)
            tanh(g2, out=g2)                          # g2 = 2 f2(u) - 1
            if gated:
                sub(v, c1, out=g1)
                tanh(g1, out=g1)
                add(g1, 1.0, out=g1)                  # 2 f1(u)
                for r in self._plain:
                    g1[r] = 2.0
            matmul(g2a, kgt, out=j)                   # k/4 K (1 + g2) = k/2 K f2   (times beta/2)
            if gated:
                mul(g1, j, out=j)                     # k f1 K f2
            else:
                add(j, j, out=j)                      # k K f2 (plain Amari form)
            matmul(b, g2flat, out=pooled)
            matmul(a, pooled, out=s)                  # k (h + S_ext + C f2)
            mul(v, omk, out=v)
            add(v, s2, out=v)
            add(v, j, out=v)
            if noisy:
                self._rng.standard_normal(out=self._xi, dtype=self.dtype)
                mul(self._xi, self._noise_scale, out=self._xi)
                add(v, self._xi, out=v)
            if stop_on_crossing:
                greater(v, vth, out=now)
                if flags.tobytes() != self._above:
                    self._above = flags.tobytes()
                    self.crossed = True
                    return done
        self.crossed = False
        return count

    def f2(self) -> np.ndarray:
        """f2(u) of every field (float64 copy)."""
        return 0.5 * (1.0 + np.tanh(self._v.astype(float) - self._scale * self.fp.theta2))

    def reset(self) -> None:
        """All fields back to the resting level h."""
        self._v[...] = self._scale * self.fp.h
        self._flags[:] = False
        self._above = self._flags.tobytes()

    def set_u(self, u: np.ndarray) -> None:
        """Set the activation of every field (tests, restoring a snapshot)."""
        self._v[...] = self._scale * np.asarray(u, float).reshape(self.L, self.n)
        np.greater(self._v, self._v_th, out=self._above_now)
        self._above = self._flags.tobytes()
