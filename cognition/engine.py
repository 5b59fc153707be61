"""The fast step of paper Eq. 1 for every field at once: one stacked state, preallocated buffers.

tau du/dt = -u + h + S + f1(u) [w * f2(u) - w_inhib sum f2(u)], forward Euler at fixed dt:
    u <- (1 - k) u + k (h + S) + k f1(u) (K f2(u)),   k = dt / tau,   K = A_s Gaussian - w_inhib (dense).
Written with f_i = (1 + g_i) / 2, g_i = tanh(v - beta theta_i / 2), v = beta u / 2 the stored state (the same
sigmoid, no overflow), so every constant folds into precomputed arrays and one step is 10 numpy calls on
the whole architecture (g1 and g2 computed by one subtract and one tanh; a field in the plain Amari form
has theta1 = -inf, so f1 = 1), plus 2 to watch for a site crossing u_TH (the readout costs nothing else):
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
        # g2 and g1 side by side, so one subtract and one tanh give both: z[0] = g2 (with the constant 1 in
        # column n, for the kernel's K 1 and the base column), z[1] = g1.
        self._z = np.ones((2, L, n + 1), f)
        self._zin = self._z[:, :, :n]
        self._g2a = self._z[0]
        self._g2flat = self._g2a.reshape(-1)
        self._g1 = self._z[1, :, :n]
        self._j = np.empty((L, n), f)
        # theta per row: g = tanh(v - c); a row in the plain Amari form gets c1 = -inf, so g1 = 1 (f1 = 1)
        plain = {layout.row(name) for name in plain_fields} | (set(range(L)) if not fp.gated else set())
        self._c = np.empty((2, L, 1), f)
        self._c[0] = 0.5 * fp.beta * fp.theta2
        self._c[1] = [[-np.inf] if r in plain else [0.5 * fp.beta * fp.theta1] for r in range(L)]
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
        v, g1, j, zin, c = self._v, self._g1, self._j, self._zin, self._c
        mul, sub, add, tanh, matmul, greater = np.multiply, np.subtract, np.add, np.tanh, np.matmul, np.greater
        kgt, g2a, b, g2flat, pooled, a, s, s2 = (self._kgt, self._g2a, self._b, self._g2flat, self._pooled,
                                                 self._a, self._s, self._s2)
        omk, now, flags, vth = self._omk, self._above_now, self._flags, self._v_th
        noisy = self._noise_scale != 0
        for done in range(1, count + 1):
            sub(v, c, out=zin)
            tanh(zin, out=zin)                        # g2 = 2 f2(u) - 1 and g1 = 2 f1(u) - 1
            matmul(g2a, kgt, out=j)                   # k/4 K (1 + g2) = k/2 K f2   (times beta/2)
            mul(g1, j, out=g1)                        # with j: (1 + g1) j = k f1 K f2
            matmul(b, g2flat, out=pooled)
            matmul(a, pooled, out=s)                  # k (h + S_ext + C f2)
            mul(v, omk, out=v)
            add(v, s2, out=v)
            add(v, j, out=v)
            add(v, g1, out=v)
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
