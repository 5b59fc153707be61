"""Many models at once: paper Eq. 1 and Eq. 3 for a batch of parameter sets in one (B, fields, n) array.

The batch axis carries parameter sets (and noise seeds): element b integrates Eq. 1 with its own tau, h,
beta, theta_1, theta_2, A, sigma, w_inhib, coupling gains, learning rate and input strengths, while every
element sees the same input schedule (one trial for all). So a parameter sweep is one array program:
- the state is w = beta (u - theta_2) / 2, so that f2 = (1 + tanh w) / 2 and f1 = (1 + tanh(w - c)) / 2
  (the sigmoid of Eq. 1 without overflow; c = beta (theta_1 - theta_2) / 2) take one tanh each over the
  whole (B, L, n) state; a layer in the plain Amari form has theta_1 = -inf (f1 = 1);
- the lateral term: one batched matrix product f2 @ K_b^T, K_b = A_b Gaussian(sigma_b) - w_inhib_b;
- the fixed pathway STS -> PF -> F5: two matrix products for the whole batch (the population maps are the
  same for every element; only their weights differ: pooled = f2 Q, S = (pooled * C_b) P), the second a
  BLAS gemm that adds S to the state in place with the decay (1 - dt / tau) as its beta;
- the learned links a(x, y) (PFC <-> PF, CUE -> PFC) as low-rank terms (Eq. 3 adds one per window),
  updated with the exact solution of Eq. 3 at every refresh while R > 0, as the single model does: one
  pooling (np.vecdot) and one product whose output is the links' input plus the external input on the
  rows they drive;
- step() runs the batch chunk by chunk (CHUNK sets, each through every step before the next starts), so
  that a chunk's kernels and state stay in the core's cache from step to step; the elements are
  independent, so the chunking changes no decision (tests: an element decides the same alone, in another
  place and in chunks of any size; its fields agree to float32 rounding; step(n dt) and n step(dt) give
  the same numbers). Every ufunc of a step runs on contiguous arrays (_Chunk says why), about 16 numpy
  calls a chunk-step; the state holds the fields in the order ROWS (not FIELDS: the rows each product
  reads or writes are then consecutive), behind u, set_u, f2() and the external input in FIELDS' order;
- the readout watches each chunk in two stages after every step (_read): one compare of the whole state
  with u_TH, then, only where some site crossed, one gather of the populations' windows; the labels are
  re-read only where a window changed side (a peak that widens or forms outside every window costs no
  re-read).
The single-model engine (cognition.model.Model) is the oracle: tests/cognition/test_batch.py runs the
same trials on both and compares decisions, peak times and activations. Noise (per element standard
deviation) comes from one generator per chunk (seeded from the batch's seed; standard normal draws by the
Box-Muller transform of its uniform draws, _normal), so with noise on an element's draws depend on its
chunk and its place in it (deterministic for the same batch, seed and chunk size, the same whether step()
is called once or step by step; not equal to a lone Model's draws).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from scipy.linalg.blas import get_blas_funcs

from cognition.amari import regime_batch
from cognition.couplings import LINK_TIMESCALES, fixed_terms
from cognition.errors import InputError, ParameterError
from cognition.layout import FIELDS, GRIPS, TRANSPORTS, Layout
from cognition.model import Goal, cue_balance_per_site
from cognition.params import U_TH, ModelParams
from cognition.readout import CATEGORY_FIELDS, Decision
from cognition.scales import effective

SHARED = ("n_sites", "dt", "pfc_heights", "colours", "plain_fields", "fields.gated", "couplings.sigma_map",
          "learning.refresh", "learning.max_rank")
"""Parameters every element of a batch must share (they fix the array shapes and the input schedule)."""

CATEGORIES = tuple(CATEGORY_FIELDS)


ALIGN = 64
"""Byte boundary of the data of every array a step touches (a cache line, one AVX-512 register). numpy's
allocator aligns to 16 bytes only (an array of more than 128 KB starts 16 bytes past a page), and
OpenBLAS's small-matrix sgemm runs the lateral product on 64-byte-aligned kernels some 25 % faster:
measured for a chunk's 32 products of 7 x 64 by 64 x 64, 15 against 20 us of CPU time (the alignment of
f2 and J does not matter, that of the kernels does; elementwise ufuncs are indifferent)."""


def _empty(shape, dtype) -> np.ndarray:
    """An uninitialised C-contiguous array whose data start on an ALIGN-byte boundary."""
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    buf = np.empty(nbytes + ALIGN, np.uint8)
    start = -buf.ctypes.data % ALIGN
    return buf[start:start + nbytes].view(dtype).reshape(shape)


def _zeros(shape, dtype) -> np.ndarray:
    out = _empty(shape, dtype)
    out[...] = 0
    return out


def _aligned(a, dtype) -> np.ndarray:
    """`a` (any array-like, broadcast views included) as a C-contiguous ALIGN-aligned array of `dtype`."""
    a = np.asarray(a)
    out = _empty(a.shape, dtype)
    out[...] = a
    return out


def _flush(a: np.ndarray, dtype) -> np.ndarray:
    """`a` as `dtype` (ALIGN-aligned) with magnitudes below 1e-30 set to 0: float32 subnormals (a
    Gaussian's far tail) make every matrix product that touches them some 50 times slower."""
    a = np.asarray(a, float)
    return _aligned(np.where(np.abs(a) < 1e-30, 0.0, a), dtype)


def _cue_balance(p: ModelParams) -> float:
    """cognition.model.cue_balance_per_site, with the shipped bump width where Amari's condition fails
    (the regime check reports that element; it still runs)."""
    try:
        return cue_balance_per_site(p)
    except ParameterError:
        return cue_balance_per_site(replace(p, fields=ModelParams().fields))


def _rows(rows: list[int]) -> slice | list[int]:
    """`rows` as a slice when they are consecutive (a view of the state instead of a gathered copy)."""
    return slice(rows[0], rows[-1] + 1) if rows == list(range(rows[0], rows[-1] + 1)) else rows


def _normal(rng: np.random.Generator, out: np.ndarray) -> None:
    """Standard normal draws into the flat array `out` (even length) by the Box-Muller transform of uniform
    draws, z = sqrt(-2 ln(1 - u1)) (cos, sin)(2 pi u2): some 3 times cheaper than Generator.standard_normal
    in float32 on the development machine (137 us against 55 us of CPU time for 32 sets' 14,336 sites; the noise
    of a noisy sweep otherwise costs more than the rest of its step). In float32 the tails end at 5.8
    standard deviations (1 - u1 >= 2^-24), a draw beyond that has probability 1e-8."""
    h = out.size // 2
    u = rng.random(out.size, dtype=out.dtype)
    r = np.subtract(1.0, u[:h], out=u[:h])
    np.log(r, out=r)
    r *= -2.0
    np.sqrt(r, out=r)
    t = np.multiply(u[h:], 2.0 * np.pi, out=u[h:])
    np.cos(t, out=out[:h])
    np.sin(t, out=out[h:])
    out[:h] *= r
    out[h:] *= r


def get_param(p: ModelParams, dotted: str):
    """ModelParams attribute by dotted name: 'fields.h', 'couplings.w_sts_pf', 'noise'."""
    obj = p
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


BLAS_BLOCK = 32
"""The products over the element axis (the fixed pathway's two, and the lateral one when the batch shares its
kernel) run in blocks of at most this many elements: beyond about 10^6 multiply-adds a call OpenBLAS goes
multi-threaded, and on a shared 2-core machine its threads spin and wait (measured: the fixed pathway's gemm
for 256 elements 890 us of CPU time multi-threaded under load against 60 us on one thread)."""

ROWS = ("STS_G", "STS_T", "PF", "PFC", "CUE", "F5_G", "F5_T")
"""The order of the fields in the batch's state (what a caller sees, u, f2(), ext and the readout windows
`_idx`, keeps FIELDS' order). Chosen so that every product of a step reads and writes contiguous rows: the
fixed pathway's sources (STS_G, STS_T, PF) are rows 0-2; the learned links' sources (PF, PFC, CUE) rows
2-4, so that with equal ranks one np.vecdot over that span pools every term without gathering its source
rows first; their targets (PF, PFC) rows 2-3, so that the links' output vectors span 2 rows (in FIELDS'
order the span PF .. PFC holds F5_G and F5_T too: twice the memory, half of it zeros). Measured in a
chunk-step (32 sets of the bench's batch, CPU time under load 7.8): 79 -> 73 us."""

CHUNK = 32
"""Parameter sets stepped together as one chunk. step() advances the batch chunk by chunk, each chunk
through every step before the next starts (the elements are independent and share the input schedule, so
the order changes no decision). One set's working set is about 36 KB (its 64 x 64 kernel 16 KB, the links'
output vectors 3.5 KB, state, thresholds, input and scratch about 17 KB): 32 sets, about 1.2 MB, stay in a
core's 2 MB L2 cache from step to step. Smaller chunks pay numpy's call overhead (about 16 calls a step)
more often, larger ones leave L2 (and beyond BLAS_BLOCK split their products). Measured on the shared
2-core development machine (CPU time, batch 256 of the +-15 % box, the variants taking turns in one
process from the same state, best of 10): chunks of 16 / 24 / 32 / 48 / 64 gave 6.0 / 5.55 / 5.31 / 6.04 /
6.4 ns per site-step under load 6.7-7.2 (earlier, before ROWS and ALIGN, under load 7.6: 16 / 24 / 32 / 40
/ 48 / 64 gave 5.49 / 5.03 / 4.76 / 5.45 / 5.75 / 5.5)."""


class _Chunk:
    """Consecutive elements of a batch stepped together: views of the batch arrays on its slice, its own
    scratch buffers, its readout watch, and the noise generators of the chunks it covers. Every array a
    step touches with a ufunc is contiguous (a strided view of part of the rows costs numpy's general
    iterator, some 3 us a call at these sizes, more than the arithmetic)."""

    def __init__(self, sl: slice, shape: tuple[int, int, int], dtype, noise: list, stepped: bool = True):
        size, L, n, K = sl.stop - sl.start, *shape
        self.sl, self.size = sl, size
        if stepped:
            self.g = _empty((2, size, L, n), dtype)    # 2 f2 (row 0) and 2 f1 (row 1), contiguous
            self.j = _empty((size, L, n), dtype)
            self.xi = _empty((size, L, n), dtype)
            self.drawn = _empty((size, L, n), dtype)
            self.pooled = _empty((size, K), dtype)
        self.noise = noise                               # (generator, slice of xi) per chunk covered
        self.links: tuple = ()
        self.watch_at = None
        self.watch_bytes = self.watch_site_bytes = self.watch_code = b""


class BatchModel:
    """B copies of the architecture of Fig. 2, one parameter set each, stepped together."""

    def __init__(self, params: Sequence[ModelParams], seed: int = 0, dtype=np.float32, chunk: int = CHUNK):
        params = list(params)
        if int(chunk) < 1:
            raise InputError(f"chunk must be a positive number of parameter sets, got {chunk}")
        if not params:
            raise InputError("a batch needs at least one parameter set")
        for name in SHARED:
            values = {repr(get_param(p, name)) for p in params}
            if len(values) > 1:
                raise ParameterError(f"every element of a batch must share {name}, got {sorted(values)}")
        # the strengths that enter Eq. 1, as in Model (cognition.scales: normalised to each field's scales)
        self.params = params = effective(params)
        p0 = params[0]
        self.B, self.L = len(params), len(FIELDS)
        self.layout = lay = Layout.from_params(p0)
        n, B, L = lay.n, self.B, self.L
        self.n, self.dt, self.dtype = n, float(p0.dt), np.dtype(dtype)
        # the state's rows in the order ROWS: row(field) there; _perm[i] is the FIELDS index of state row i
        if sorted(ROWS) != sorted(FIELDS):
            raise RuntimeError(f"ROWS {ROWS} must order exactly the fields {FIELDS}")
        row = {name: ROWS.index(name) for name in FIELDS}.__getitem__
        self._perm = np.array([FIELDS.index(name) for name in ROWS])
        self._inv = np.argsort(self._perm)                   # FIELDS index j is state row _inv[j]
        self.regime = regime_batch([p.fields for p in params], n, [p.inputs.a_task for p in params],
                                   [p.inputs.a_vis for p in params], self.dt)
        self.bistable = np.array([r.ok for r in self.regime])

        def col(name: str) -> np.ndarray:
            return np.array([float(get_param(p, name)) for p in params])

        f = self.dtype
        col_h, tau, hb = col("fields.h"), col("fields.tau"), 0.5 * col("fields.beta")
        k = p0.dt / tau
        self.h, self.hb = col_h, hb
        self._hb = hb.astype(f)[:, None, None]
        # 1 - k as one number when the batch shares tau (a scalar multiply), else one full (B, L, n) array
        # (full operands keep every ufunc on its contiguous SIMD loop: broadcasting a (B, 1, 1) or
        # (B, L, 1) operand runs a short inner loop per row, some 2-3 times slower)
        self._omk = (f.type(1.0 - k[0]) if np.all(k == k[0]) else
                     _aligned(np.broadcast_to((1.0 - k).astype(f)[:, None, None], (B, L, n)), f))
        self._khb = k * hb                                   # v = hb u advances by k hb (du terms)
        # the state is w = hb (u - theta2), so that g = 1 + tanh(w - c) = 2 f needs no subtraction for f2
        # (row 0: c = 0) and one for f1 (row 1: c = hb (theta1 - theta2); -1e4 in a plain row, so f1 = 1:
        # finite, because tanh(inf) takes a slow path); c as a full array (see _omk)
        plain = {row(x) for x in p0.plain_fields} | (set(range(L)) if not p0.fields.gated else set())
        self._c2 = hb * col("fields.theta2")                 # w = v - c2, v = hb u
        c1 = np.repeat((hb * col("fields.theta1") - self._c2)[:, None], L, axis=1)
        c1[:, sorted(plain)] = -1e4
        self._c1 = _aligned(np.broadcast_to(c1.astype(f)[..., None], (B, L, n)), f)
        # u > u_TH = 0 where w > -c2: the readout's threshold, one number when the batch shares theta2
        self._wth = (f.type(-self._c2[0]) if np.all(self._c2 == self._c2[0]) else
                     _aligned(np.broadcast_to((-self._c2).astype(f)[:, None, None], (B, L, n)), f))
        # lateral: k hb f1 (K f2) = (2 f1) J, J = k hb / 4 K (2 f2): one batched gemm (2 f2) @ M_b, M_b =
        # k hb K_b / 4 (K symmetric), or one flat gemm when the whole batch shares its kernel
        d = np.arange(n)[:, None] - np.arange(n)[None, :]
        a_exc, sig, w_inh = col("fields.a_exc"), col("fields.sigma_exc"), col("fields.w_inhib")
        kern = a_exc[:, None, None] * np.exp(-(d[None] ** 2) / (2.0 * sig[:, None, None] ** 2)) - w_inh[:, None, None]
        self._m = _flush(0.25 * self._khb[:, None, None] * kern, f)                  # (B, n, n)
        # one kernel for the whole batch (e.g. noise seeds of one set): one flat product instead of B small
        self._m_shared = self._m[0] if np.all(self._m == self._m[:1]) else None
        # the fixed pathway STS -> PF -> F5: maps shared, weights per element: pooled = (2 f2) Q, times
        # k hb c / 2, then S = pooled P, P over all rows (zero outside the targets), so that one gemm adds S
        # to the whole state (with the decay 1 - k folded in as its beta: v <- (1 - k) v + S)
        terms = fixed_terms(lay, p0.couplings)
        self._src = sorted({row(t.source) for t in terms})
        K = len(terms)
        self._Q = np.zeros((len(self._src) * n, K), f)
        self._P = np.zeros((K, L * n), f)
        for i, t in enumerate(terms):
            rs, rt = self._src.index(row(t.source)), row(t.target)
            self._Q[rs * n:(rs + 1) * n, i] = t.q
            self._P[i, rt * n:(rt + 1) * n] = t.p
        self._Q, self._P = _flush(self._Q, f), _flush(self._P, f)
        self._Pt = self._P.T                                 # Fortran-ordered: the gemm takes it as is
        self._gemm = get_blas_funcs("gemm", dtype=f)
        # the source rows as a slice where they are consecutive (a view: no gather)
        self._src_at = _rows(self._src)
        self._K = K
        self.C = np.array([[t.c for t in fixed_terms(lay, p.couplings)] for p in params])
        self._ck = (0.5 * self._khb[:, None] * self.C).astype(f)
        self.gains = {"PFC-PF": (col("couplings.gain_pfc_pf"), col("couplings.gain_pf_pfc")),
                      "CUE-PFC": (col("couplings.gain_cue_pfc"), np.zeros(B))}
        self.eta, self.tau_s = col("learning.eta"), col("learning.tau_s")
        self.link_tau = {name: col(f"learning.{LINK_TIMESCALES[name]}") for name in LINK_TIMESCALES}
        self.max_rank = int(p0.learning.max_rank)
        self.refresh_steps = max(1, round(p0.learning.refresh / p0.dt))
        self.inp = {name: col(f"inputs.{name}") for name in
                    ("a_vis", "a_goal", "a_task", "a_cue", "a_expect", "sigma", "evidence_floor")}
        self._noise = (hb * col("noise") * math.sqrt(self.dt) / tau).astype(f)[:, None, None]
        self._noisy = bool(np.any(self._noise))
        # state w = hb (u - theta2) (called v in the code), buffers
        self._v = _empty((B, L, n), f)
        self._v[...] = (hb * col_h - self._c2)[:, None, None]
        self._hext = _zeros((B, L, n), f)
        # what a step adds besides the lateral term and the fixed pathway: k hb (h + S_ext), plus the learned
        # links' input on the rows they drive (rewritten at every step there by one product, see _euler)
        self._drive = _zeros((B, L, n), f)
        self.ext = np.zeros((B, L, n))
        # learned links a(x, y) = sum_r c_r p_r(x) q_r(y) per element (Eq. 3 adds one term per window)
        self.links = {"PFC-PF": ("PF", "PFC", True), "CUE-PFC": ("PFC", "CUE", False)}
        self._link_rows = {name: (row(x), row(y)) for name, (x, y, _) in self.links.items()}
        self.balance = {"PFC-PF": np.zeros(B), "CUE-PFC": np.array([_cue_balance(p) for p in params])}
        self._lp = {name: np.zeros((B, 0, n), f) for name in self.links}
        self._lq = {name: np.zeros((B, 0, n), f) for name in self.links}
        self._lc = {name: np.zeros((B, 0)) for name in self.links}
        # the batch in chunks of `chunk` sets, each stepped on its own for a whole step() call (see CHUNK);
        # one noise generator per chunk, so an element's draws do not depend on how step() is called
        cuts = list(range(0, B, int(chunk))) + [B]
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(cuts) - 1)]
        shape = (L, n, K)
        self._chunks = [_Chunk(slice(a, b), shape, f, [(rng, slice(0, b - a))])
                        for a, b, rng in zip(cuts[:-1], cuts[1:], rngs)]
        # the whole batch as one chunk for the readout of every element at once (it is never stepped)
        self._whole = (self._chunks[0] if len(self._chunks) == 1 else _Chunk(slice(0, B), shape, f, [], False))
        self._whole.v = self._v
        for ch in self._chunks + [self._whole]:
            ch.wth = self._wth if np.ndim(self._wth) == 0 else self._wth[ch.sl]
        for ch in self._chunks:
            sl = ch.sl
            ch.v, ch.m, ch.ck, ch.drive = self._v[sl], self._m[sl], self._ck[sl], self._drive[sl]
            ch.c1 = self._c1[sl]
            ch.vt = ch.v.reshape(ch.size, L * n).T              # v as the gemm's (Fortran-ordered) C
            ch.omk = self._omk if np.ndim(self._omk) == 0 else self._omk[sl]
            ch.noise_sd = self._noise[sl]
            # the products over the element axis in blocks of BLAS_BLOCK elements (see there)
            f2, cuts = ch.g[0], list(range(0, ch.size, BLAS_BLOCK)) + [ch.size]
            blocks = [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:])]
            src = (f2[:, self._src_at].reshape(ch.size, -1) if isinstance(self._src_at, slice) else None)
            ch.pool_blocks = [(None if src is None else src[s], ch.pooled[s], s) for s in blocks]
            ch.gemm_blocks = [(ch.pooled[s].T, ch.vt[:, s]) for s in blocks]
            ch.flat_blocks = [(f2[s].reshape(-1, n), ch.j[s].reshape(-1, n)) for s in blocks]
        self._check_gemm_in_place()
        self._set_link_coefficients()
        self.r = np.zeros(B)
        self._open = np.zeros(B, bool)
        self._since_refresh = 0
        self.steps = 0
        self.goals: tuple[Goal, ...] = ()
        self.probabilities = np.zeros((B, 0))
        self.goal_counts: dict[str, np.ndarray] = {}
        self._inputs: dict[str, tuple[str | None, float]] = {k: (None, 0.0) for k in ("grip", "transport", "placed")}
        self._cue: str | None = None
        self._rows = {c: lay.row(fl) for c, fl in CATEGORY_FIELDS.items()}      # FIELDS' order
        self._set_readout_sites()
        self.reset_readout()

    # --- time -------------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self.steps * self.dt

    @property
    def u(self) -> np.ndarray:
        """Activation u, (B, fields, n) in FIELDS' order, float64."""
        return ((self._v + self._c2[:, None, None]) / self._hb.astype(float))[:, self._inv]

    def set_u(self, u: np.ndarray) -> None:
        u = np.asarray(u, float).reshape(self._v.shape)[:, self._perm]
        self._v[...] = self._hb * u - self._c2[:, None, None]
        self._read(force=True)

    def step(self, duration: float) -> None:
        """Advance every element by `duration` seconds of model time (whole dt steps)."""
        count = int(float(duration) / self.dt + 1e-9)
        if count <= 0:
            return
        learning, steps0, since0 = self._learning, self.steps, self._since_refresh
        since = since0
        for ch in self._chunks:                                    # chunk by chunk (CHUNK)
            since = since0
            for i in range(count):
                self._euler(ch)
                self._read(ch, (steps0 + i + 1) * self.dt)
                if learning:
                    since += 1
                    if since >= self.refresh_steps:
                        self._advance_learning(since * self.dt, ch.sl)
                        since = 0
        self.steps = steps0 + count
        self._since_refresh = since

    @property
    def _learning(self) -> bool:
        return bool(self.r.any())

    def _euler(self, ch: _Chunk) -> None:
        """One forward-Euler step of Eq. 1 for the chunk's elements, in w = hb (u - theta2) (hb = beta / 2,
        `v` in the code) with constants folded: w <- (1 - k) w + S + [k hb (h - theta2 + S_ext) + learned
        links] + 2 f1 J, in about 14 numpy calls, all on contiguous arrays (see _Chunk)."""
        v, g, j = ch.v, ch.g, ch.j
        f2, f1 = g[0], g[1]
        np.tanh(v, out=f2)                                        # w = hb (u - theta2): f2 needs no shift
        np.subtract(v, ch.c1, out=f1)
        np.tanh(f1, out=f1)
        g += 1.0                                                  # g = 2 f2 (row 0) and 2 f1 (row 1)
        if self._m_shared is not None:                            # J = k hb / 2 (K f2)
            for f2_flat, j_flat in ch.flat_blocks:
                np.matmul(f2_flat, self._m_shared, out=j_flat)
        else:
            np.matmul(f2, ch.m, out=j)
        f1 *= j                                                   # 2 f1 J = k hb f1 (K f2)
        for src, pooled, s in ch.pool_blocks:                     # the fixed pathway's pools, times
            if src is None:
                src = f2[s][:, self._src].reshape(s.stop - s.start, -1)
            np.matmul(src, self._Q, out=pooled)
        ch.pooled *= ch.ck                                        # k hb c / 2
        if ch.links:                                              # the learned links, every term at once:
            y, at, src, pools, pools1, e, out = ch.links
            np.vecdot(y, f2[:, at] if src is None else src, out=pools)   # 2 c <q, f2(source row)> (c in y)
            np.matmul(pools1, e, out=out)                         # sum_r pool_r e_r + k hb (h + S_ext) on
        if ch.beta is None:                                       # the rows they drive, into `drive`
            v *= ch.omk
        beta = 1.0 if ch.beta is None else ch.beta                # v <- (1 - k) v + pooled P, in place
        for pooled_t, vt in ch.gemm_blocks:
            self._gemm(1.0, self._Pt, pooled_t, beta=beta, c=vt, overwrite_c=1)
        v += ch.drive
        v += f1
        if self._noisy:
            for rng, at in ch.noise:                              # drawn in FIELDS' order (as they were
                _normal(rng, ch.drawn[at].reshape(-1))            # before ROWS), then put in state order
            np.take(ch.drawn, self._perm, axis=1, out=ch.xi, mode="clip")
            ch.xi *= ch.noise_sd
            v += ch.xi

    def _check_gemm_in_place(self) -> None:
        """The fixed pathway's gemm must write into the state's memory (a C-ordered (elements, sites) block
        is a Fortran-ordered (sites, elements) one, which the BLAS wrapper takes without a copy)."""
        for ch in self._chunks:
            ch.beta = None if np.ndim(ch.omk) else float(ch.omk)
            ch.pooled[...] = 0.0
            for pooled_t, vt in ch.gemm_blocks:
                out = self._gemm(1.0, self._Pt, pooled_t, beta=1.0, c=vt, overwrite_c=1)
                if not np.shares_memory(out, ch.v):
                    raise RuntimeError("the BLAS gemm wrapper copied the state instead of writing in place")

    def f2(self) -> np.ndarray:
        """f2(u) of every field, (B, fields, n) in FIELDS' order, float64."""
        return 0.5 * (1.0 + np.tanh(self._v.astype(float)))[:, self._inv]

    def dense(self, name: str) -> np.ndarray:
        """a(x, y) of a learned connection, (B, n, n)."""
        return np.einsum("br,brx,bry->bxy", self._lc[name], self._lp[name].astype(float),
                         self._lq[name].astype(float))

    def _set_link_coefficients(self, sl: slice | None = None) -> None:
        """The learned terms folded for the step, all R of them in one (B, R, n) array of pooling vectors and
        one (B, R + 1, span) array of output vectors, so that a step handles every term in two calls: pool
        each term's source row of 2 f2 with c q (c = k hb gain c_r / 2 folded into q: np.vecdot; the terms
        ordered by source row, so that where the sources are consecutive rows with the same number of terms
        each, as in ROWS, it runs on a view of those rows, else on a gather of them), then one product of the pools (and a constant 1) with the output
        vectors e (p; balanced, p - balance sum(p), for CUE -> PFC), each placed at its target row within
        the span of target rows, and k hb (h + S_ext) over that span (row R), written into `drive`. With
        `sl` only the coefficients c of those elements changed (a learning refresh): their rows of the
        folded c q are rewritten in place."""
        n = self.n
        if sl is not None:
            for name, y_of, gain, at, rank in self._lk_fold:
                cy = 0.5 * self._khb[sl, None] * gain[sl, None] * self._lc[name][sl]
                self._lk_y[sl, at:at + rank] = _flush(cy[:, :, None] * y_of()[sl], self.dtype)
            return
        groups, fold = [], []
        for name, (_, _, recip) in self.links.items():
            if self._lc[name].shape[1] == 0:
                continue
            gxy, gyx = self.gains[name]
            p, q = self._lp[name], self._lq[name]
            pe = p if not self.balance[name].any() else p - self.balance[name][:, None, None] * p.sum(
                axis=2, keepdims=True)
            rx, ry = self._link_rows[name]
            sides = [(rx, ry, q, gxy, pe, lambda name=name: self._lq[name])]
            if recip:
                sides.append((ry, rx, p, gyx, q, lambda name=name: self._lp[name]))
            for target, source, y, gain, e, y_of in sides:
                groups.append((name, target, source, y, gain, e, y_of))
        groups.sort(key=lambda g: g[2])                 # by source row (stable: a target's terms keep their order)
        for ch in self._chunks:
            ch.links = ()
        self._lk_fold = []
        self._lk_span = None
        if not groups:
            self._set_drive()
            return
        lo, hi = min(g[1] for g in groups), max(g[1] for g in groups) + 1
        self._lk_span = slice(lo, hi)
        rank = sum(g[3].shape[1] for g in groups)
        self._lk_y = _empty((self.B, rank, n), self.dtype)
        self._lk_e = _zeros((self.B, rank + 1, (hi - lo) * n), self.dtype)
        self._lk_src = np.empty(rank, int)
        at = 0
        for name, target, source, y, gain, e, y_of in groups:
            r = y.shape[1]
            cy = 0.5 * self._khb[:, None] * gain[:, None] * self._lc[name]
            self._lk_y[:, at:at + r] = _flush(cy[:, :, None] * y, self.dtype)
            self._lk_e[:, at:at + r, (target - lo) * n:(target - lo + 1) * n] = _flush(e, self.dtype)
            self._lk_src[at:at + r] = source
            fold.append((name, y_of, gain, at, r))
            at += r
        self._lk_fold = fold
        L = self.L
        # the sources as consecutive rows a .. b - 1 with `each` terms per row: pool on a view, no gather
        a, b = int(self._lk_src[0]), int(self._lk_src[-1]) + 1
        each = rank // (b - a)
        span = bool(np.array_equal(self._lk_src, np.repeat(np.arange(a, b), each)))
        for ch in self._chunks:
            pools = _empty((ch.size, rank + 1), self.dtype)         # the last pool is the constant 1
            pools[...] = 1.0
            out = ch.drive.reshape(ch.size, 1, L * n)[:, :, lo * n:hi * n]
            y, pooled = self._lk_y[ch.sl], pools[:, :rank]
            src = None
            if span:
                y, pooled = y.reshape(ch.size, b - a, each, n), pooled.reshape(ch.size, b - a, each)
                src = ch.g[0][:, a:b, None, :]                    # (elements, rows, 1, n): 2 f2 of each source
                assert np.shares_memory(pooled, pools)
            ch.links = (y, self._lk_src, src, pooled, pools[:, None, :], self._lk_e[ch.sl], out)
        self._set_drive()

    def _set_hext(self) -> None:
        """What a step adds that does not depend on the state: k hb (h + S_ext) - k c2 (w = v - c2)."""
        self._hext[...] = _flush(self._khb[:, None, None] * (self.h[:, None, None] + self.ext[:, self._perm])
                                 - (self._khb * self._c2 / self.hb)[:, None, None], self.dtype)
        self._set_drive()

    def _set_drive(self) -> None:
        """`drive` is k hb (h + S_ext) where no learned link enters; the links' product writes the span of
        rows they drive at every step, k hb (h + S_ext) there included (the last row of its output vectors)."""
        self._drive[...] = self._hext
        if self._lk_span is not None:
            self._lk_e[:, -1] = self._hext[:, self._lk_span].reshape(self.B, -1)

    # --- readout ----------------------------------------------------------------------------------------
    def _set_readout_sites(self) -> None:
        """Index windows (centre +- 2 sites) of every population, flattened over (fields, n)."""
        lay, n, w = self.layout, self.n, 2
        self._pops: dict[str, tuple[str, ...]] = {}
        idx = []
        for cat, field in CATEGORY_FIELDS.items():
            if field == "PFC":
                sites = {g.label: lay.height_to_site(g.height) for g in self.goals}
            else:
                sites = {p: lay.centre(field, p) for p in lay.populations(field)}
            self._pops[cat] = tuple(sites)
            for c in sites.values():
                c = int(round(c))
                win = np.clip(np.arange(c - w, c + w + 1), 0, min(n - 1, c + w))
                idx.append(self._rows[cat] * n + win)
        self._idx = np.array(idx, int).reshape(-1, 2 * w + 1) if idx else np.zeros((0, 2 * w + 1), int)
        self._watch_idx = self._inv[self._idx // n] * n + self._idx % n     # the same sites in state order
        for ch in self._chunks + [self._whole]:
            ch.watch_at = None                          # the readout watches are rebuilt for these sites
        self._slices, start = {}, 0
        # (populations, categories): the product of an (elements, populations) above-u_TH mask with it gives
        # per category the code K x (populations above) + (the sum of their indices there), K = the most
        # populations of a category + 1: the one above reads off as code - K where K <= code < 2 K, none is
        # 0, two or more are >= 2 K (small integers: exact in float32); _code_label and _code_ambiguous
        # map every code to the readout
        C, K = len(CATEGORIES), max(len(p) for p in self._pops.values()) + 1
        self._code_w = np.zeros((len(idx), C), self.dtype)
        for k, cat in enumerate(CATEGORIES):
            self._slices[cat] = sl = slice(start, start + len(self._pops[cat]))
            self._code_w[sl, k] = K + np.arange(len(self._pops[cat]))
            start += len(self._pops[cat])
        codes = np.arange(int(self._code_w.sum(axis=0).max()) + 1)
        self._code_label = np.where((codes >= K) & (codes < 2 * K), codes - K, -1)
        self._code_ambiguous = codes >= 2 * K

    def reset_readout(self) -> None:
        B, C = self.B, len(CATEGORIES)
        self._lab, self._tim, self._amb = np.full((B, C), -1), np.full((B, C), np.nan), np.zeros((B, C), bool)
        self._published = None
        self._read(force=True)

    def _publish(self) -> tuple[dict, dict, dict]:
        """labels, times and ambiguous per category: columns of the (B, categories) readout arrays, built
        when first asked for after a change (a read that changes them writes new arrays, so what a caller
        took before stays as it was)."""
        if self._published is None:
            self._published = tuple({c: a[:, k] for k, c in enumerate(CATEGORIES)}
                                    for a in (self._lab, self._tim, self._amb))
        return self._published

    @property
    def labels(self) -> dict[str, np.ndarray]:
        """The decided population per category, (B,) each: its index in the category, -1 where none."""
        return self._publish()[0]

    @property
    def times(self) -> dict[str, np.ndarray]:
        """When each category's label last changed to a population, (B,) each: model time, NaN where none."""
        return self._publish()[1]

    @property
    def ambiguous(self) -> dict[str, np.ndarray]:
        """Whether two or more populations of a category are above u_TH, (B,) each."""
        return self._publish()[2]

    def above(self) -> np.ndarray:
        """(B, populations) whether each population's activation exceeds u_TH (readout order; v and u
        have the same sign, u_TH = 0)."""
        return self.u.reshape(self.B, -1)[:, self._idx].max(axis=2) > U_TH

    def _read(self, ch: _Chunk | None = None, t: float | None = None, force: bool = False) -> None:
        """Re-read the categories of the chunk's elements (default: the whole batch) where some population
        changed side of u_TH since the chunk's last step; `t` is the time of the chunk's step (default: the
        batch's). The watch has two stages. First one compare of the whole state with the threshold and its
        bytes against the last step's (about 2 us of CPU time a chunk-step: most steps end here). Where some
        site crossed, the readout windows: one gather of every window of the chunk (window site first, so
        that the max over a window is one contiguous fmax reduction), one compare, and the bytes of that
        (elements x populations) mask against the last one; the labels are re-read only where that changed.
        A peak that widens, moves within its window or forms outside every window so costs one gather, not a
        re-read (watching the whole state alone re-read at every such step: in the bench's window, grip
        seen, 30-80 % of chunk-steps, some 50 us of CPU time each; watching the windows alone costs some
        8 us a chunk-step)."""
        ch = self._whole if ch is None else ch
        if ch.watch_at is None:
            pops, w = self._watch_idx.shape
            at = np.arange(ch.size)[:, None, None] * (self.L * self.n) + self._watch_idx[None]  # (elements, pops, w)
            ch.watch_at = np.ascontiguousarray(at.transpose(2, 0, 1).reshape(w, -1))   # (w, elements x pops)
            ch.watch_win = np.empty(ch.watch_at.shape, self.dtype)
            ch.watch_peak = np.empty(ch.watch_at.shape[1], self.dtype)
            ch.watch_above = np.empty(ch.watch_at.shape[1], self.dtype)    # 1.0 where above u_TH
            ch.watch_sites = np.empty(ch.v.shape, bool)
            # the threshold -hb theta2 is one number per element (the same at every site)
            ch.watch_th = ch.wth if np.ndim(ch.wth) == 0 else np.ascontiguousarray(
                ch.wth.reshape(-1)[ch.watch_at[0]])
            ch.watch_bytes = ch.watch_site_bytes = b""
        np.greater(ch.v, ch.wth, out=ch.watch_sites)              # u > u_TH = 0 where w > -hb theta2
        sites = ch.watch_sites.tobytes()
        if not force and sites == ch.watch_site_bytes:
            return
        ch.watch_site_bytes = sites
        np.take(ch.v.reshape(-1), ch.watch_at, out=ch.watch_win, mode="clip")
        np.fmax.reduce(ch.watch_win, axis=0, out=ch.watch_peak)   # fmax: a NaN site does not hide the others
        np.greater(ch.watch_peak, ch.watch_th, out=ch.watch_above)
        now = ch.watch_above.tobytes()
        if not force and now == ch.watch_bytes:
            return
        for other in (self._chunks if ch is self._whole else (self._whole,)):
            # an overlapping watch re-reads at its next step
            other.watch_bytes = other.watch_site_bytes = other.watch_code = b""
        ch.watch_bytes = now
        code = np.matmul(ch.watch_above.reshape(ch.size, -1), self._code_w)      # (elements, categories)
        key = code.tobytes()
        if not force and key == ch.watch_code:
            return                                   # e.g. a third population above: still ambiguous
        ch.watch_code = key
        t, sl = (self.t if t is None else t), ch.sl
        code = code.astype(np.intp)
        label, amb = self._code_label[code], self._code_ambiguous[code]
        changed = label != self._lab[sl]
        if changed.any() or (amb != self._amb[sl]).any():
            self._lab, self._tim, self._amb = self._lab.copy(), self._tim.copy(), self._amb.copy()
            self._amb[sl] = amb
            self._lab[sl] = label
            np.copyto(self._tim[sl], np.where(label >= 0, t, np.nan), where=changed)
            self._published = None

    def label(self, cat: str) -> np.ndarray:
        """The decided population of category `cat` per element (object array, None where undecided)."""
        pops = self._pops[cat]
        return np.array([pops[i] if i >= 0 else None for i in self.labels[cat]], dtype=object)

    def label_index(self, cat: str, label: str) -> int:
        """The index of population `label` in category `cat` (as in `labels`)."""
        return self._pops[cat].index(label)

    def complete(self) -> np.ndarray:
        return (self.labels["goal"] >= 0) & (self.labels["grip"] >= 0) & (self.labels["transport"] >= 0)

    def decision(self, b: int, offset: float = 0.0) -> Decision:
        """Element b's decision as the single model reports it (times minus `offset`)."""
        def lab(c):
            i = self.labels[c][b]
            return self._pops[c][i] if i >= 0 else None

        def tm(c):
            v = self.times[c][b]
            return None if np.isnan(v) else round(float(v) - offset, 9)

        amb = tuple(c for c in ("goal", "chain", "grip", "transport") if self.ambiguous[c][b])
        return Decision(goal=lab("goal"), grip=lab("grip"), transport=lab("transport"), chain=lab("chain"),
                        t_goal=tm("goal"), t_grip=tm("grip"), t_transport=tm("transport"), t_chain=tm("chain"),
                        ambiguous=amb)

    # --- inputs -----------------------------------------------------------------------------------------
    def set_task(self, goals: Sequence[Goal], probabilities: np.ndarray | None = None) -> None:
        """The task input for every element; `probabilities` (B, goals) overrides the goals' own."""
        goals = tuple(goals)
        for g in goals:
            self.layout.height_to_site(g.height)
        probs = (np.tile([g.probability for g in goals], (self.B, 1)) if probabilities is None
                 else np.asarray(probabilities, float).reshape(self.B, len(goals)))
        self.goals, self.probabilities = goals, probs
        self._set_readout_sites()
        self.reset_readout()
        self._update_inputs()

    def remembered(self, goals: Sequence[Goal]) -> np.ndarray:
        """(B, goals): Model.remembered's probabilities, (n_g + 1) / (N + G), from each element's counts."""
        n = np.stack([self.goal_counts.get(g.label, np.zeros(self.B)) for g in goals], axis=1)
        return (n + 1.0) / (n.sum(axis=1, keepdims=True) + len(goals))

    def set_grip(self, label: str | None, confidence: float = 1.0) -> None:
        self._set("grip", label, confidence, GRIPS)

    def set_transport(self, label: str | None, confidence: float = 1.0) -> None:
        self._set("transport", label, confidence, TRANSPORTS)

    def set_placed(self, label: str | None, confidence: float = 1.0) -> None:
        self._set("placed", label, confidence, tuple(g.label for g in self.goals))

    def set_cue(self, colour: str | None) -> None:
        if colour is not None and colour not in self.layout.colours:
            raise InputError(f"unknown colour {colour!r}; known: {self.layout.colours}")
        self._cue = colour
        self._update_inputs()

    def _set(self, what: str, label, confidence, known) -> None:
        if label is not None and label not in known:
            raise InputError(f"unknown {what} {label!r}; known: {known}")
        self._inputs[what] = (label, float(confidence)) if label is not None else (None, 0.0)
        self._update_inputs()

    def _gauss(self, centre: float) -> np.ndarray:
        """(B, n): each element's input Gaussian (its own input sigma) at `centre`."""
        x = np.arange(self.n, dtype=float)
        return np.exp(-((x[None] - centre) ** 2) / (2.0 * self.inp["sigma"][:, None] ** 2))

    def external_input(self) -> np.ndarray:
        """(B, fields, n): the same inputs as Model.external_input, with each element's strengths."""
        lay, ip = self.layout, self.inp
        ext = np.zeros((self.B, self.L, self.n))
        floor = ip["evidence_floor"][:, None]
        for field, what in (("STS_G", "grip"), ("STS_T", "transport")):
            label, conf = self._inputs[what]
            if label is not None:
                ext[:, lay.row(field)] += ip["a_vis"][:, None] * (floor + (1 - floor) * conf) * self._gauss(
                    lay.centre(field, label))
        if self.goals:
            pmax = self.probabilities.max(axis=1, keepdims=True)
            rel = self.probabilities / np.where(pmax > 0, pmax, 1.0)
            a = self.dense("PFC-PF")
            chains = np.zeros((self.B, self.n))
            strongest = np.zeros(self.B)
            for i, g in enumerate(self.goals):
                site = self._gauss(lay.height_to_site(g.height))
                ext[:, lay.row("PFC")] += ip["a_task"][:, None] * rel[:, i, None] * site
                unit = site / site.sum(axis=1, keepdims=True)
                chain = rel[:, i, None] * np.einsum("bxy,by->bx", a, unit)
                chains += chain
                strongest = np.maximum(strongest, chain.max(axis=1))
            scale = np.where(strongest > 0, ip["a_expect"] / np.where(strongest > 0, strongest, 1.0), 0.0)
            ext[:, lay.row("PF")] += scale[:, None] * chains
        label, conf = self._inputs["placed"]
        if label is not None:
            g = next(g for g in self.goals if g.label == label)
            ext[:, lay.row("PFC")] += ip["a_goal"][:, None] * (floor + (1 - floor) * conf) * self._gauss(
                lay.height_to_site(g.height))
        if self._cue is not None:
            ext[:, lay.row("CUE")] += ip["a_cue"][:, None] * self._gauss(lay.centre("CUE", self._cue))
        return ext

    def set_external(self, ext: np.ndarray) -> None:
        """Set the external input (B, fields, n) directly (Fig. 3 checks), until the next input change."""
        self.ext = np.asarray(ext, float).reshape(self._v.shape)
        self._set_hext()

    def _update_inputs(self) -> None:
        self.ext = self.external_input()
        self._set_hext()

    def reset_activity(self) -> None:
        """Between trials: fields at rest, evidence and cue cleared, R = 0; links and task kept."""
        self.set_reinforcement(np.zeros(self.B))
        self._v[...] = (self.hb * self.h - self._c2)[:, None, None]
        self._inputs = {k: (None, 0.0) for k in self._inputs}
        self._cue = None
        self._update_inputs()
        self.reset_readout()

    # --- learning (Eq. 3) -------------------------------------------------------------------------------
    def set_reinforcement(self, r) -> None:
        """R(t) per element (scalar or (B,)): where it rises, u_bar is frozen and a learning window opens
        (each link gains a term eta f2(u1_bar) f2(u2_bar)^T whose weight grows by Eq. 3)."""
        r = np.broadcast_to(np.asarray(r, float), (self.B,)).copy()
        if np.any((r < 0) | (r > 1)) or np.any(np.isnan(r)):
            raise InputError("reinforcement must be in [0, 1]")
        rising = (r > 0) & (self.r == 0)
        falling = (r == 0) & (self.r > 0)
        if self._since_refresh:
            self._advance_learning(self._since_refresh * self.dt)
        if rising.any():
            f2, row = self.f2(), self.layout.row
            for name, (xf, yf, _) in self.links.items():
                p = np.where(rising[:, None], f2[:, row(xf)], 0.0)
                q = np.where(rising[:, None], f2[:, row(yf)], 0.0)
                self._lp[name] = np.concatenate([self._lp[name], _flush(p[:, None], self.dtype)], axis=1)
                self._lq[name] = np.concatenate([self._lq[name], _flush(q[:, None], self.dtype)], axis=1)
                self._lc[name] = np.concatenate([self._lc[name], np.zeros((self.B, 1))], axis=1)
            self._open = rising
            self._set_link_coefficients()
        self._open &= r > 0
        self.r = r
        if falling.any():
            for i, g in enumerate(self.goals):        # a reinforced outcome: one more experience of g
                won = falling & (self.labels["goal"] == i)
                self.goal_counts[g.label] = self.goal_counts.get(g.label, np.zeros(self.B)) + won
            if self._lc["PFC-PF"].shape[1] > self.max_rank:
                self._compress()
            self._set_link_coefficients()
            self._update_inputs()                 # the task's expectation of means uses the new links

    def _advance_learning(self, duration: float, sl: slice = slice(None)) -> None:
        """Exact Eq. 3 over `duration` at each element's R (of the elements `sl`): old terms decay by
        exp(-R D / tau_s), the open window's term grows by eta (1 - that)."""
        self._since_refresh = 0
        if duration <= 0 or not self.r[sl].any():
            return
        for name in self.links:
            decay = np.exp(-self.r[sl] * duration / self.link_tau[name][sl])   # each link its own tau_s
            c = self._lc[name][sl]
            c *= decay[:, None]
            c[:, -1] += np.where(self._open[sl], self.eta[sl] * (1.0 - decay), 0.0)
        self._set_link_coefficients(sl)

    def _compress(self) -> None:
        """Beyond max_rank terms, each link becomes its best rank-max_rank approximation (SVD), as in Model."""
        for name in self.links:
            u, sv, vt = np.linalg.svd(self.dense(name))
            k = self.max_rank
            self._lp[name] = _flush(u[:, :, :k].transpose(0, 2, 1), self.dtype)
            self._lq[name] = _flush(vt[:, :k], self.dtype)
            self._lc[name] = sv[:, :k].copy()

    def load_links(self, model) -> None:
        """Every element takes the learned links of a single Model (e.g. to start the batch trained)."""
        for name in self.links:
            w = model.weights[name]
            self._lp[name] = _flush(np.tile(w.p[None], (self.B, 1, 1)), self.dtype)
            self._lq[name] = _flush(np.tile(w.q[None], (self.B, 1, 1)), self.dtype)
            self._lc[name] = np.tile(w.c[None], (self.B, 1)).astype(float)
        self._set_link_coefficients()
        self._update_inputs()
