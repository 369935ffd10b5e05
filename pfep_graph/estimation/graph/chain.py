"""Exact elimination of the full-flight graph's state chain, in numpy.

The graph of :mod:`pfep_graph.graph` is a chain of 6-D states with a
handful of bias blocks: the dynamics factor of interval k ties x_k, x_k+1
and the guidance blocks, a radar factor ties x_k and tracking blocks, the
priors are unary. Eliminating it state by state through GTSAM with a
Python elimination function costs hundreds of tiny LAPACK calls per state
from Python; this module eliminates the same graph, in the same order
(states in reverse time, then the estimated bias blocks; neglected blocks
never), with a few whole-flight numpy operations.

Variables in scaled units: states in SI, the bias vector ``B`` in units of
each component's prior sigma, in the layout's B-space order (estimated
blocks first, then the neglected ones). Dynamics of interval k:
x_k+1 = Phi_k x_k + Gu_k B_g + c_k, with B_g the guidance components and
c_k the factor's right-hand side (zero at the nominal, minus the nonlinear
residual in a Gauss-Newton step).

**Noise-free dynamics** (the report's, zero Q: exact constraints). The
conditional of each state given its predecessor is the dynamics itself,
zero sigma, whatever the data: eliminating x_K, ..., x_1 substitutes
x_k = A_k x_0 + B_k B_g + s_k into every factor on x_k, where

    M_0 = [I | 0 | 0],   M_k+1 = Phi_k M_k + [0 | Gu_k | c_k],   M_k = [A_k | B_k | s_k].

So every radar row h x_k + g B = y becomes a row on z = (x_0 [when its
prior is not a constraint], estimated B) and the neglected B: after all
states but x_0, the factor GTSAM's elimination carries is exactly the
stack of these condensed rows and the priors, and its QR is one large
dense QR (backward stable, as the sequence of small ones). A liftoff
constraint x_0 = b0 is substituted the same way (M_0 = [I | 0 | b0]).

**Noisy dynamics** (telemetry or thrust noise: whitened Gaussian dynamics)
are eliminated state by state (one QR of 70-odd rows per state).

Constraint rows are exact everywhere: no weighting by large numbers. The
one constraint a graph built by :func:`pfep_graph.graph.build_linear_graph`
can hold besides the dynamics is the liftoff prior, which fixes x_0; no
row is dropped. (The general elimination function for GTSAM,
:func:`.elimination.make_eliminate_state`, handles any graph and checks
the rows it drops.)

Covariance recovery (:meth:`ChainElimination.covariances`) and the
filtered history (:mod:`.filtered`, the graph cut at every epoch) follow
from the same arrays, in one BLAS thread (:mod:`pfep_graph.estimation.threads`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dgeqrf as _GEQRF
from scipy.linalg.lapack import dtpqrt as _TPQRT
from scipy.linalg.lapack import dtrtrs as _TRTRS

from ...errors import IllPosedError

_RANK_TOL = 1e-12      # |R_ii| below this fraction of its column's norm: not determined
_QR_CHUNK = 768        # rows a block of the tall QR (cache-sized: 768 x 86 x 8 B = 0.5 MB)
_QR_BLOCK = 12         # LAPACK block size of the triangular-pentagonal QR (measured, 1 and 10 Hz)


@dataclass
class ChainSystem:
    """The graph's whitened linear system in arrays (scaled units, B-space).

    ``phi`` (K, 6, 6), ``gu`` (K, 6, n_g) on the B-space columns ``g_cols``
    (n_g,), ``c`` (K, 6); ``wq`` (K, 6, 6) whitening of each interval's Q
    (W Q W^T = I) or None for noise-free dynamics. Liftoff: ``b0`` (6,) and
    ``w0`` (6, 6) whitening of P0, or None for the exact constraint
    x_0 = b0. Bias priors on the estimated components: ``prior_sigma``
    (n_be,), right-hand side ``prior_rhs`` (n_be,). Observations (sorted by
    epoch): ``obs_epoch`` (M,), whitened ``obs_h`` (M, 6), ``obs_g`` (M,
    n_b) and ``obs_rhs`` (M,); optionally ``obs_slots`` (M, s), the B-space
    columns where a row of ``obs_g`` may be nonzero (-1: none), which the
    filtered history uses to find the blocks of B that no row ties together.
    ``obs_g`` is given as the dense array, or as its slots (``obs_slots``
    with the whitened values ``obs_slot_val`` (M, s)), from which it is
    formed on first use (the compiled filtered history reads the slots and
    never needs the dense rows).
    """

    n_epochs: int
    n_b: int
    n_be: int
    phi: np.ndarray
    gu: np.ndarray
    g_cols: np.ndarray
    c: np.ndarray
    wq: np.ndarray | None
    b0: np.ndarray
    w0: np.ndarray | None
    prior_sigma: np.ndarray
    prior_rhs: np.ndarray
    obs_epoch: np.ndarray
    obs_h: np.ndarray
    obs_rhs: np.ndarray
    labels: tuple = ()           # name of each B-space component (for errors)
    obs_slots: np.ndarray | None = None   # (M, s) B-space column of each row's bias slots (-1: none)
    obs_slot_val: np.ndarray | None = None   # (M, s) whitened value of each slot
    dense_g: np.ndarray | None = field(default=None, repr=False)   # obs_g, when given or formed
    cache: dict = field(default_factory=dict, repr=False)

    @property
    def obs_g(self) -> np.ndarray:
        """The whitened bias columns of the observations (M, n_b), formed from
        the slots on first use (the values added slot by slot, in slot order)."""
        if self.dense_g is None:
            g = np.zeros((self.obs_slots.shape[0], self.n_b))
            for slot in range(self.obs_slots.shape[1]):
                rows = np.nonzero(self.obs_slots[:, slot] >= 0)[0]
                g[rows, self.obs_slots[rows, slot]] += self.obs_slot_val[rows, slot]
            self.dense_g = g
        return self.dense_g

    @property
    def noise_free(self) -> bool:
        return self.wq is None

    @property
    def x0_free(self) -> bool:
        return self.w0 is not None

    @property
    def n_z(self) -> int:
        """Unknowns of the final dense problem: x_0 (if free) and the estimated B."""
        return (6 if self.x0_free else 0) + self.n_be

    def epoch_bounds(self) -> np.ndarray:
        """Start of each epoch's observation rows, (K + 2,)."""
        return np.searchsorted(self.obs_epoch, np.arange(self.n_epochs + 1))

    def z_names(self) -> list:
        return ([f"x0[{i}]" for i in range(6)] if self.x0_free else []) + list(self.labels[:self.n_be])


# ---------------------------------------------------------------------------
# noise-free: the condensed transition and rows
# ---------------------------------------------------------------------------
def condensed_transition(cs: ChainSystem) -> np.ndarray:
    """M_k = [A_k | B_k | s_k] (K+1, 6, 6 + n_g + 1): x_k = A_k x_0 + B_k B_g + s_k,
    with s including the liftoff value b0 when x_0 is constrained."""
    k_ep = cs.n_epochs
    ng = cs.g_cols.size
    m = np.zeros((k_ep, 6, 7 + ng))
    m[0, :, :6] = np.eye(6)
    if not cs.x0_free:
        m[0, :, -1] = cs.b0
    inc = np.zeros((k_ep - 1, 6, 7 + ng))
    inc[:, :, 6:6 + ng] = cs.gu
    inc[:, :, -1] = cs.c
    ms, mm = list(m), np.matmul                 # views: no indexing in the loop
    for k, (ph, ic) in enumerate(zip(cs.phi, inc)):
        mm(ph, ms[k], out=ms[k + 1])
        ms[k + 1] += ic
    return m


def _z_columns(cs: ChainSystem):
    """Column layout of the condensed rows: [x_0 (if free) | B (est, neg) | rhs];
    returns (offset of B, total width)."""
    ob = 6 if cs.x0_free else 0
    return ob, ob + cs.n_b + 1


def condensed_rows(cs: ChainSystem, m: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Every observation row as a row on [x_0 | B | rhs] (the states
    substituted through the noise-free dynamics), (M, width).

    h_m M_e for all rows at once: the epochs with the same number of rows c
    batched into one product (n_epochs(c), c, 6) @ (n_epochs(c), 6, 6 + n_g + 1)
    (a handful of distinct counts; measured 1.5 times faster than padding every
    epoch to the largest count, and faster than gathering M_e per row)."""
    ob, width = _z_columns(cs)
    n = cs.obs_epoch.size
    if out is None:
        out = np.empty((n, width))
    if n == 0:
        return out
    ng = cs.g_cols.size
    bounds = cs.epoch_bounds()
    counts = np.diff(bounds)[:cs.n_epochs]
    hm = np.empty((n, m.shape[2]))                                  # (M, 6 + ng + 1)
    for c in np.unique(counts[counts > 0]).tolist():
        eps = np.nonzero(counts == c)[0]
        idx = (bounds[eps][:, None] + np.arange(c)).ravel()
        hm[idx] = np.matmul(cs.obs_h[idx].reshape(eps.size, c, 6), m[eps]).reshape(-1, m.shape[2])
    if cs.x0_free:
        out[:, :6] = hm[:, :6]
    out[:, ob:ob + cs.n_b] = cs.obs_g
    if ng and np.array_equal(cs.g_cols, np.arange(cs.g_cols[0], cs.g_cols[0] + ng)):
        out[:, ob + cs.g_cols[0]:ob + cs.g_cols[0] + ng] += hm[:, 6:6 + ng]     # contiguous: a slice
    elif ng:
        out[:, ob + cs.g_cols] += hm[:, 6:6 + ng]
    out[:, -1] = cs.obs_rhs - hm[:, -1]
    return out


def prior_rows(cs: ChainSystem) -> np.ndarray:
    """The liftoff prior (if not a constraint) and the bias priors as rows on
    [x_0 | B | rhs]."""
    ob, width = _z_columns(cs)
    n = (6 if cs.x0_free else 0) + cs.n_be
    out = np.zeros((n, width), order="F")
    if cs.x0_free:
        out[:6, :6] = cs.w0
        out[:6, -1] = cs.w0 @ cs.b0
    i = np.arange(cs.n_be)
    r = (6 if cs.x0_free else 0) + i
    out[r, ob + i] = 1.0 / cs.prior_sigma
    out[r, -1] = cs.prior_rhs / cs.prior_sigma
    return out


_MASKS: dict = {}


def _triu(a: np.ndarray) -> np.ndarray:
    mk = _MASKS.get(a.shape)
    if mk is None:
        mk = _MASKS[a.shape] = np.triu(np.ones(a.shape))
    return a * mk


def _triangular(stack: np.ndarray, n_rows: int) -> np.ndarray:
    """Upper-triangular factor (first ``n_rows`` rows) of a Fortran-ordered stack, in place."""
    qr = _GEQRF(stack, overwrite_a=1)[0]
    k = min(n_rows, qr.shape[0])
    r = _triu(qr[:k])
    if k < n_rows:                  # fewer rows than unknowns: pad (caught by the rank check)
        r = np.vstack([r, np.zeros((n_rows - k, r.shape[1]))])
    return r


def tall_triangular(stack: np.ndarray, n_rows: int, chunk: int = _QR_CHUNK) -> np.ndarray:
    """Triangular factor of a tall stack by chunks: the running factor on top
    of the next ``chunk`` rows, QR, repeat (a sequential TSQR). The same R as
    one QR up to row signs. Each step is LAPACK's triangular-pentagonal QR
    (``dtpqrt``: Householder reflections that leave the zeros below the running
    factor's diagonal alone): on this 2-core machine, one thread, 1.7 times
    faster than ``dgeqrf`` of the stacked block, which was 4 times faster than
    LAPACK's QR of the whole 90 000 x 61 stack (measured)."""
    n, w = stack.shape
    first = max(chunk, w)                # the running factor is square (w x w) from here on
    if n <= first + chunk:
        return _triangular(np.array(stack, order="F"), n_rows)     # a copy: the stack is kept
    r = np.asfortranarray(_triu(_GEQRF(np.array(stack[:first], order="F"), overwrite_a=1)[0][:w]))
    nb = min(_QR_BLOCK, w)
    for s in range(first, n, chunk):
        blk = np.array(stack[s:s + chunk], order="F")          # a copy: the stack is kept
        r = _TPQRT(0, nb, r, blk, overwrite_a=1, overwrite_b=1)[0]
    return _triu(r)[:n_rows]


def _check_rank(r_zz: np.ndarray, col_norm: np.ndarray, names: list, labels_b: tuple, off_b: int):
    d = np.abs(np.diag(r_zz))
    bad = np.nonzero(d <= _RANK_TOL * col_norm)[0]
    if bad.size:
        what = [names[i] for i in bad]
        srcs = [labels_b[i - off_b] for i in bad if i >= off_b]
        raise IllPosedError("ill-posed estimation problem: no prior and no observation determines "
                            f"{', '.join(what)}: give it a prior sigma or remove it from the case",
                            srcs)


# ---------------------------------------------------------------------------
# the elimination result
# ---------------------------------------------------------------------------
@dataclass
class ChainElimination:
    """The Bayes net of the chain elimination, in arrays.

    States: x_k = T_x[k] x_k-1 + T_b[k] B + d[k] + noise N[k] (T_x[0] = 0);
    noise-free dynamics give T_x = Phi, T_b = Gu, N = 0 and are kept
    condensed in ``m`` (see :func:`condensed_transition`) instead. The
    final dense factor on z = (x_0 if free, estimated B): ``r_zz`` z =
    ``d_z`` - ``r_zn`` B_neglected, unit noise.
    """

    cs: ChainSystem
    r_zz: np.ndarray
    r_zn: np.ndarray
    d_z: np.ndarray
    m: np.ndarray | None = None            # noise-free
    t_x: np.ndarray | None = None          # noisy: (K+1, 6, 6)
    t_b: np.ndarray | None = None          # (K+1, 6, n_b)
    d: np.ndarray | None = None            # (K+1, 6)
    noise: np.ndarray | None = None        # (K+1, 6, 6)

    def solve(self):
        """The least-squares solution with the neglected components at zero:
        states (K+1, 6) and B (n_b,)."""
        cs = self.cs
        z = _TRTRS(self.r_zz, self.d_z)[0] if self.r_zz.size else np.zeros(0)
        off = 6 if cs.x0_free and self.m is not None else 0
        bvec = np.zeros(cs.n_b)
        bvec[:cs.n_be] = z[off:]
        if self.m is not None:
            ng = cs.g_cols.size
            x0 = z[:6] if cs.x0_free else np.zeros(6)
            coef = np.concatenate([x0, bvec[cs.g_cols], [1.0]])
            return self.m[:, :, :7 + ng] @ coef, bvec
        x = np.empty((cs.n_epochs, 6))
        x[0] = self.t_b[0] @ bvec + self.d[0]
        for k in range(1, cs.n_epochs):
            x[k] = self.t_x[k] @ x[k - 1] + self.t_b[k] @ bvec + self.d[k]
        return x, bvec

    def sqrt_joint(self):
        """S with S S^T the joint covariance over [z | neglected B]:
        S = [[R^-1, T_n], [0, I]], T_n = -R^-1 R_zn (the neglected components
        at their prior, the identity in scaled units). Products with S give
        every marginal as a sum of squares (no cancellation of large terms)."""
        cs = self.cs
        nz = self.r_zz.shape[0]
        nn = cs.n_b - cs.n_be
        rinv = _TRTRS(self.r_zz, np.eye(nz, order="F"))[0]
        sq = np.zeros((nz + nn, nz + nn))
        sq[:nz, :nz] = rinv
        if nn:
            sq[:nz, nz:] = -rinv @ self.r_zn
            sq[nz:, nz:] = np.eye(nn)
        return sq

    def covariances(self):
        """(p_x (K+1, 6, 6), c_xb (K+1, 6, n_b), p_bb (n_b, n_b)): every
        state's smoothed marginal, its cross-covariance with B, and B's joint."""
        cs = self.cs
        sq = self.sqrt_joint()
        if self.m is not None:
            return _condensed_covariances(cs, self.m, sq)
        p_bb = sq @ sq.T
        p_bb = 0.5 * (p_bb + p_bb.T)
        k_ep = cs.n_epochs
        p_x = np.empty((k_ep, 6, 6))
        c_xb = np.empty((k_ep, 6, cs.n_b))
        tb = self.t_b
        c_xb[0] = tb[0] @ p_bb
        p_x[0] = c_xb[0] @ tb[0].T + self.noise[0]
        for k in range(1, k_ep):
            tx = self.t_x[k]
            tx_c = tx @ c_xb[k - 1]
            tb_p = tb[k] @ p_bb
            pk = tx @ p_x[k - 1] @ tx.T + tx_c @ tb[k].T + tb[k] @ tx_c.T + tb_p @ tb[k].T + self.noise[k]
            c_xb[k] = tx_c + tb_p
            p_x[k] = 0.5 * (pk + pk.T)
        return p_x, c_xb, p_bb


def _condensed_covariances(cs: ChainSystem, m: np.ndarray, sq: np.ndarray):
    """x_k = L_k [x_0 | B] = (L_k S) w with w ~ N(0, I): P_x = (L S)(L S)^T,
    C_xB = (L S) S_B^T, batched over epochs."""
    ng = cs.g_cols.size
    ob = 6 if cs.x0_free else 0
    sub = np.concatenate([np.arange(ob), ob + cs.g_cols])        # columns L_k touches
    lk = m[:, :, (0 if cs.x0_free else 6):6 + ng]               # (K+1, 6, ob + ng)
    ls_ = lk @ sq[sub, :]                                        # (K+1, 6, ob + n_b)
    p_x = ls_ @ np.swapaxes(ls_, 1, 2)
    p_x = 0.5 * (p_x + np.swapaxes(p_x, 1, 2))
    s_b = sq[ob:, :]
    c_xb = ls_ @ s_b.T
    p_bb = s_b @ s_b.T
    return p_x, c_xb, 0.5 * (p_bb + p_bb.T)


# ---------------------------------------------------------------------------
# elimination
# ---------------------------------------------------------------------------
def eliminate(cs: ChainSystem) -> ChainElimination:
    """Eliminate the states (reverse time), then the estimated B; the
    neglected B stays in the separator (consider analysis)."""
    if cs.noise_free:
        return _eliminate_noise_free(cs)
    return _eliminate_noisy(cs)


def _dense_factor(cs: ChainSystem, stack: np.ndarray, names: list):
    """Triangular factor of the final dense stack on [z | B_neglected | rhs]."""
    nz = stack.shape[1] - 1 - (cs.n_b - cs.n_be)
    col_norm = np.sqrt(np.einsum("ij,ij->j", stack[:, :nz], stack[:, :nz]))
    r = tall_triangular(stack, nz)
    _check_rank(r[:, :nz], col_norm, names, cs.labels, nz - cs.n_be)
    return r[:, :nz], r[:, nz:-1], r[:, -1].copy()


def _eliminate_noise_free(cs: ChainSystem) -> ChainElimination:
    m, stack = _condensed(cs)
    r_zz, r_zn, d_z = _dense_factor(cs, stack, cs.z_names())
    return ChainElimination(cs, r_zz, r_zn, d_z, m=m)


def _condensed(cs: ChainSystem):
    """(M_k, [prior rows; condensed observation rows]), computed once per
    system (the smoothed solve and the filtered history share them)."""
    got = cs.cache.get("condensed")
    if got is None:
        m = condensed_transition(cs)
        pr = prior_rows(cs)
        n_obs = cs.obs_epoch.size
        stack = np.empty((pr.shape[0] + n_obs, pr.shape[1]))      # C order: row blocks are contiguous
        stack[:pr.shape[0]] = pr
        condensed_rows(cs, m, out=stack[pr.shape[0]:])
        got = cs.cache["condensed"] = (m, stack)
    return got


def _eliminate_noisy(cs: ChainSystem) -> ChainElimination:
    """Reverse-time elimination with whitened dynamics, one QR per state.

    Rows carried from x_k to x_k-1 live on [x | B | rhs]; at state k the
    stack [carried rows; radar rows at k; dynamics rows of interval k-1]
    on [x_k | x_k-1 | B | rhs] is triangularised: its first 6 rows are x_k's
    conditional, the next ones the rows carried on.
    """
    k_ep = cs.n_epochs
    nb = cs.n_b
    w_c = 6 + nb + 1                        # carried width
    n_keep = 6 + cs.n_be                    # rows worth carrying (x and estimated B)
    bounds = cs.epoch_bounds()
    t_x = np.zeros((k_ep, 6, 6))
    t_b = np.zeros((k_ep, 6, nb))
    dd = np.zeros((k_ep, 6))
    noise = np.zeros((k_ep, 6, 6))
    carried = np.zeros((0, w_c))
    gcol = 6 + cs.g_cols
    for k in range(k_ep - 1, 0, -1):
        a, b = bounds[k], bounds[k + 1]
        n_rows = carried.shape[0] + (b - a) + 6
        st = np.zeros((n_rows, 6 + w_c), order="F")
        nc = carried.shape[0]
        st[:nc, :6] = carried[:, :6]
        st[:nc, 12:] = carried[:, 6:]
        st[nc:nc + b - a, :6] = cs.obs_h[a:b]
        st[nc:nc + b - a, 12:12 + nb] = cs.obs_g[a:b]
        st[nc:nc + b - a, -1] = cs.obs_rhs[a:b]
        w = cs.wq[k - 1]
        r0 = nc + b - a
        st[r0:, :6] = w
        st[r0:, 6:12] = -w @ cs.phi[k - 1]
        st[r0:, 6 + gcol] = -w @ cs.gu[k - 1]
        st[r0:, -1] = w @ cs.c[k - 1]
        r = _triangular(st, min(n_rows, 6 + n_keep))
        r_f = r[:6, :6]
        if np.abs(np.diag(r_f)).min() <= _RANK_TOL * np.abs(r_f).max():
            raise IllPosedError(f"ill-posed estimation problem: the state at epoch {k} is not "
                                "determined: check the initial-state prior and the dynamics noise")
        sol = _TRTRS(np.asfortranarray(r_f), np.asfortranarray(r[:6, 6:]))[0]
        t_x[k] = -sol[:, :6]
        t_b[k] = -sol[:, 6:6 + nb]
        dd[k] = sol[:, -1]
        rinv = _TRTRS(np.asfortranarray(r_f), np.eye(6, order="F"))[0]
        noise[k] = rinv @ rinv.T
        carried = r[6:, 6:]
    # x_0: carried rows, its radar rows and the liftoff prior
    a, b = bounds[0], bounds[1]
    rows = np.zeros((carried.shape[0] + (b - a), w_c))
    rows[:carried.shape[0]] = carried
    rows[carried.shape[0]:, :6] = cs.obs_h[a:b]
    rows[carried.shape[0]:, 6:6 + nb] = cs.obs_g[a:b]
    rows[carried.shape[0]:, -1] = cs.obs_rhs[a:b]
    bias_rows = _bias_prior_rows(cs)
    if cs.x0_free:
        pr = np.zeros((6, w_c))
        pr[:, :6] = cs.w0
        pr[:, -1] = cs.w0 @ cs.b0
        st = np.asfortranarray(np.vstack([pr, rows]))
        r = _triangular(st, min(st.shape[0], 6 + n_keep))
        r_f = r[:6, :6]
        sol = _TRTRS(np.asfortranarray(r_f), np.asfortranarray(r[:6, 6:]))[0]
        t_b[0] = -sol[:, :nb]
        dd[0] = sol[:, -1]
        rinv = _TRTRS(np.asfortranarray(r_f), np.eye(6, order="F"))[0]
        noise[0] = rinv @ rinv.T
        rest = r[6:, 6:]
    else:                                   # x_0 = b0 exactly: substitute
        dd[0] = cs.b0
        rest = rows[:, 6:].copy()
        rest[:, -1] -= rows[:, :6] @ cs.b0
    st = np.asfortranarray(np.vstack([bias_rows, rest]))
    r_zz, r_zn, d_z = _dense_factor(cs, st, list(cs.labels[:cs.n_be]))
    return ChainElimination(cs, r_zz, r_zn, d_z, t_x=t_x, t_b=t_b, d=dd, noise=noise)


def _bias_prior_rows(cs: ChainSystem) -> np.ndarray:
    """The estimated components' priors as rows on [B | rhs]."""
    out = np.zeros((cs.n_be, cs.n_b + 1))
    i = np.arange(cs.n_be)
    out[i, i] = 1.0 / cs.prior_sigma
    out[i, -1] = cs.prior_rhs / cs.prior_sigma
    return out
