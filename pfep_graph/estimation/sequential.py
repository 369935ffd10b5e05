"""The Powered Flight Error Propagation Program: sequential covariance analysis.

Report equations (2-18) to (2-41). The state is position and velocity plus
the bias parameters of the case (guidance error sources and tracking
biases). Each parameter is *estimated* (part of the filter's state) or
*neglected* (the filter ignores it; its variance stays constant and its
correlations C with the estimated state are carried, 2-27..2-31). At every
epoch the filter:

1. propagates with the expanded transition (2-24): P_e <- Phi_e P_e Phi_e^T
   + Q, and C <- Phi_e C + Phi_en D_o (2-28, 2-29);
2. processes the epoch's observations (all at once by default, or the
   report's scalar sequence, one at a time: 2-22, 2-25) with the Joseph
   form (symmetric, positive semi-definite for any gain):
   P_e <- (I - K h) P_e (I - K h)^T + K r K^T, and
   C <- (I - K h) C - K h_n D_o (2-30, 2-31);
3. records the total covariance P_T = P_e + C D_o^-1 C^T (2-32) over the
   whole state (with the neglected block D_o and the cross block C).

Internally every parameter is scaled by its prior sigma (unit prior
variance), which keeps the 60 x 60 matrices well balanced; results are
returned in SI.

Equivalent observations (2-33..2-39) change the initial variance of a
parameter by a factor k after the run (many k, many parameters, one run);
perfect observations (2-40, 2-41, Section 6.4) condition on a parameter or
on the final state.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.blas import dger
from scipy.linalg.lapack import dpotrf as _POTRF
from scipy.linalg.lapack import dpotrs as _POTRS

from ..errors import IllPosedError
from ..physics.frames import udc_R_li
from .linear_system import LinearSystem
from .threads import small_matrix_threads


@dataclass
class FilterResult:
    """Output of :func:`run` (SI, state order of ``ls``).

    ``sigma`` (K+1, n) standard deviations of P_T at every epoch (after the
    epoch's observations); ``p_xx`` (K+1, 6, 6) the position/velocity block
    of P_T in li; ``p_full`` dict epoch index -> full P_T (n, n) at the
    output epochs (the end always); ``p_epochs`` (K+1, n, n) when run with
    ``store_all``.
    """

    ls: LinearSystem
    sigma: np.ndarray
    p_xx: np.ndarray
    p_full: dict
    p_epochs: np.ndarray | None = None
    n_updates: int = 0
    info: dict = field(default_factory=dict)

    @property
    def t_s(self):
        return self.ls.t_epoch

    @property
    def p_final(self) -> np.ndarray:
        return self.p_full[self.ls.n_epochs - 1]

    def rmsp_m(self):
        return np.sqrt(np.trace(self.p_xx[:, :3, :3], axis1=1, axis2=2))

    def rmsv_m_s(self):
        return np.sqrt(np.trace(self.p_xx[:, 3:, 3:], axis1=1, axis2=2))

    def sigma_udc(self):
        """(K+1, 6): position and velocity sigmas in UP, DR, CR."""
        return udc_sigmas(self.p_xx, self.ls.x_nom[:, :3])

    def param_sigma(self, key):
        """History (K+1,) of a parameter's standard deviation."""
        return self.sigma[:, 6 + self.ls.param_index(key)]

    def percent_decrease(self):
        """100 (1 - sigma_final / sigma_initial) per parameter, by id."""
        s0 = self.ls.prior_sigma
        s1 = self.sigma[-1, 6:]
        return {p.id: float(100.0 * (1.0 - s1[i] / s0[i])) for i, p in enumerate(self.ls.params)}

    def correlation(self, a, b, epoch=-1):
        p = self.p_full[self.ls.n_epochs - 1 if epoch == -1 else epoch]
        i = 6 + self.ls.param_index(a)
        j = 6 + self.ls.param_index(b)
        return float(p[i, j] / np.sqrt(p[i, i] * p[j, j]))


def udc_sigmas(p_xx, r_li):
    rot = udc_R_li(r_li)
    t6 = np.zeros(rot.shape[:-2] + (6, 6))
    t6[..., :3, :3] = rot
    t6[..., 3:, 3:] = rot
    pu = t6 @ p_xx @ np.swapaxes(t6, -1, -2)
    return np.sqrt(np.maximum(np.diagonal(pu, axis1=-2, axis2=-1), 0.0))


class _Blocks:
    """Index bookkeeping: estimated / neglected parameters in scaled units."""

    def __init__(self, ls: LinearSystem):
        self.ls = ls
        ng = ls.n_guidance
        params = ls.params
        self.est = [i for i, p in enumerate(params) if not p.neglected]
        self.neg = [i for i, p in enumerate(params) if p.neglected]
        self.n_e = 6 + len(self.est)
        self.n_n = len(self.neg)
        # position in the estimated / neglected vectors of each parameter
        self.pos_e = {i: 6 + k for k, i in enumerate(self.est)}
        self.pos_n = {i: k for k, i in enumerate(self.neg)}
        self.g_est = [i for i in self.est if i < ng]
        self.g_neg = [i for i in self.neg if i < ng]
        sig = ls.prior_sigma
        self.sig = sig
        # scaled sensitivities: columns of phi_u times the prior sigma
        self.phi_u_e = ls.phi_u[:, :, self.g_est] * sig[self.g_est] if self.g_est else None
        self.phi_u_n = ls.phi_u[:, :, self.g_neg] * sig[self.g_neg] if self.g_neg else None
        self.ge_cols = np.array([self.pos_e[i] for i in self.g_est], dtype=int)
        self.gn_cols = np.array([self.pos_n[i] for i in self.g_neg], dtype=int)

    def fused_transition(self):
        """[Phi | Phi_u] over the state and the estimated guidance sources,
        (K, 6, 6 + n_g_est), when those sources follow the state
        contiguously (always, by construction of ``est``); else None."""
        ng = len(self.g_est)
        if not np.array_equal(self.ge_cols, np.arange(6, 6 + ng)):
            return None
        ls = self.ls
        t = np.empty((ls.phi.shape[0], 6, 6 + ng))
        t[:, :, :6] = ls.phi
        if ng:
            t[:, :, 6:] = self.phi_u_e
        return t

    def dense_rows(self, obs_order):
        """Dense scaled rows of the observations ``obs_order`` on the estimated
        and on the neglected vectors: (M, n_e), (M, n_n)."""
        ls = self.ls
        h_e = np.zeros((obs_order.size, self.n_e))
        h_n = np.zeros((obs_order.size, self.n_n))
        h_e[:, :6] = ls.obs_h[obs_order]
        col_e = np.full(len(ls.params), -1)
        col_n = np.full(len(ls.params), -1)
        for i, p in self.pos_e.items():
            col_e[i] = p
        for i, p in self.pos_n.items():
            col_n[i] = p
        gi = ls.obs_g_idx[obs_order]
        gv = ls.obs_g_val[obs_order]
        for slot in range(gi.shape[1]):
            rows = np.nonzero(gi[:, slot] >= 0)[0]
            pi = ls.n_guidance + gi[rows, slot]
            v = gv[rows, slot] * self.sig[pi]
            e = col_e[pi] >= 0
            np.add.at(h_e, (rows[e], col_e[pi[e]]), v[e])
            np.add.at(h_n, (rows[~e], col_n[pi[~e]]), v[~e])
        return h_e, h_n

    def obs_rows(self, m):
        """Sparse scaled rows of observation m: (idx_e, val_e, idx_n, val_n)."""
        ls = self.ls
        ie = list(range(6))
        ve = list(ls.obs_h[m])
        in_, vn = [], []
        off = ls.n_guidance
        for gi, gv in zip(ls.obs_g_idx[m], ls.obs_g_val[m]):
            if gi < 0:
                continue
            pi = off + gi
            v = gv * self.sig[pi]
            if pi in self.pos_e:
                ie.append(self.pos_e[pi])
                ve.append(v)
            else:
                in_.append(self.pos_n[pi])
                vn.append(v)
        return (np.array(ie), np.array(ve), np.array(in_, dtype=int), np.array(vn))


def _joseph(p, idx, val, r):
    """Joseph-form scalar update of ``p`` in place; returns the gain K.

    P <- (I - K h) P (I - K h)^T + K r K^T as three rank-one BLAS updates of
    the Fortran-ordered ``p`` (h is sparse: ``val`` at ``idx``). The caller
    symmetrises once per epoch.
    """
    ph = p[:, idx] @ val
    s = float(val @ ph[idx]) + r
    if not s > 0.0:
        raise IllPosedError(f"innovation variance {s:.3e} is not positive (a perfect "
                            "observation of an already perfectly known quantity?)")
    k = ph / s
    q = dger(-1.0, k, ph, a=p, overwrite_a=1)          # (I - K h) P
    mh = q[:, idx] @ val                               # (I - K h) P h^T
    q = dger(-1.0, mh, k, a=q, overwrite_a=1)          # ... (I - K h)^T
    if r:
        q = dger(r, k, k, a=q, overwrite_a=1)          # + K r K^T
    if q is not p:  # BLAS worked on a copy: keep the caller's array current
        p[:] = q
    return k


def _propagate(pe, c, b: _Blocks, ls: LinearSystem, j: int, has_q: bool, n_n: int) -> None:
    """Propagate P_e and C in place from epoch j - 1 to epoch j: the expanded
    transition (2-24) P_e <- Phi_e P_e Phi_e^T + Q, and C <- Phi_e C + Phi_en D_o
    (2-28, 2-29)."""
    phi = ls.phi[j - 1]
    # expanded transition (2-24) on the estimated block
    if b.phi_u_e is not None:
        pu = b.phi_u_e[j - 1]
        cols = b.ge_cols
        # x <- phi x + pu u : P_x. <- phi P_x. + pu P_u.
        new_x = phi @ pe[:6, :] + pu @ pe[cols, :]
    else:
        new_x = phi @ pe[:6, :]
    pe[:6, :] = new_x
    if b.phi_u_e is not None:
        new_xx = pe[:6, :6] @ phi.T + pe[:6, b.ge_cols] @ b.phi_u_e[j - 1].T
    else:
        new_xx = pe[:6, :6] @ phi.T
    pe[:, :6] = pe[:6, :].T
    pe[:6, :6] = 0.5 * (new_xx + new_xx.T)
    if has_q:
        pe[:6, :6] += ls.q[j - 1]
    if n_n:
        cx = phi @ c[:6, :]
        if b.phi_u_e is not None:
            cx += b.phi_u_e[j - 1] @ c[b.ge_cols, :]
        if b.phi_u_n is not None:
            cx[:, b.gn_cols] += b.phi_u_n[j - 1]          # (2-28), D_o = I scaled
        c[:6, :] = cx


def _update(pe, c, rows, obs_r, n_n: int) -> None:
    """An epoch's scalar observations one at a time (2-22, 2-25), Joseph form,
    on P_e and C in place; ``rows`` are their sparse rows, ``obs_r`` their variances."""
    for (ie, ve, in_, vn), r in zip(rows, obs_r):
        k = _joseph(pe, ie, ve, r)
        if n_n:
            # (2-30), (2-31): C <- (I - K h) C - K h_n W_o (W_o = I scaled)
            c -= np.outer(k, ve @ c[ie, :])
            if in_.size:
                c[:, in_] -= np.outer(k, vn)


UPDATES = ("vector", "scalar")


def _propagate_fused(pe, c, b: _Blocks, ls: LinearSystem, t, j: int, has_q: bool, n_n: int) -> None:
    """:func:`_propagate` with the transition T = [Phi | Phi_u] of the state
    and the estimated guidance sources (contiguous after the state) applied
    as one product: P_x. <- T P_[xu]. and P_xx <- (T P_[xu].)_[xu] T^T."""
    w = t.shape[1]
    new_x = t @ pe[:w, :]
    pe[:6, :] = new_x
    new_xx = new_x[:, :w] @ t.T
    pe[:, :6] = pe[:6, :].T
    pe[:6, :6] = 0.5 * (new_xx + new_xx.T)
    if has_q:
        pe[:6, :6] += ls.q[j - 1]
    if n_n:
        cx = t @ c[:w, :]
        if b.phi_u_n is not None:
            cx[:, b.gn_cols] += b.phi_u_n[j - 1]          # (2-28), D_o = I scaled
        c[:6, :] = cx


def _joseph_vector(pe, c, h, h_n, r) -> None:
    """Joseph-form update of ``pe`` (and the neglect cross block ``c``) in
    place with all of an epoch's observations at once.

    With U = P h^T, S = h U + diag(r) and K = U S^-1 (Cholesky of S):
    P <- (I - K h) P (I - K h)^T + K diag(r) K^T, evaluated as
    P - K U^T - (U - K S) K^T (the same expression multiplied out: valid for
    any gain, first-order insensitive to round-off in K, O(n^2 m) instead of
    O(n^3)); C <- (I - K h) C - K h_n (2-30, 2-31 with W_o = I).
    """
    u = pe @ h.T
    s = h @ u
    s.flat[::s.shape[0] + 1] += r
    chol, info = _POTRF(s, lower=1)
    if info != 0:
        raise IllPosedError("innovation covariance of an epoch's observations is not positive "
                            "definite (a perfect observation of an already perfectly known "
                            "quantity?)")
    kt = _POTRS(chol, u.T, lower=1)[0]            # K^T = S^-1 U^T, (m, n)
    pe -= kt.T @ u.T + (u - kt.T @ s) @ kt
    if h_n is not None:
        c -= kt.T @ (h @ c + h_n)


def run(ls: LinearSystem, output_epochs=(), store_all: bool = False, order=None,
        progress=None, update: str = "vector") -> FilterResult:
    """Run the sequential covariance analysis over a case's linear system.

    Parameters
    ----------
    ls : LinearSystem
        From :func:`.linearize.build`.
    output_epochs : iterable of int
        Epochs at which the full P_T is kept (the final epoch always is).
    store_all : bool
        Keep the full P_T at every epoch (memory n^2 per epoch).
    order : array_like of int, optional
        Processing order of the observations (a permutation that keeps each
        epoch's observations together); default the schedule's order. Only
        the scalar update depends on it (in round-off).
    update : {"vector", "scalar"}
        ``"vector"``: each epoch's observations in one Joseph-form update
        (:func:`_joseph_vector`); ``"scalar"``: the report's sequence of
        scalar updates (2-22, 2-25), one observation at a time (what the
        reproduction uses, to keep its numbers to the last bit). The same
        covariances in exact arithmetic (1e-10 relative or better measured).
    """
    if update not in UPDATES:
        raise ValueError(f"update = {update!r}: use one of {', '.join(UPDATES)}")
    with small_matrix_threads():
        return _run(ls, output_epochs, store_all, order, progress, update)


class _Record:
    """What the filter keeps of each epoch, in the ls state order and SI."""

    def __init__(self, ls, b: _Blocks, output_epochs, store_all: bool, full_every_epoch: bool):
        n, k_ep = ls.n_state, ls.n_epochs
        self.sigma = np.zeros((k_ep, n))
        self.p_xx = np.zeros((k_ep, 6, 6))
        self.p_full = {}
        self.p_all = np.zeros((k_ep, n, n)) if store_all else None
        self.outputs = set(int(j) for j in output_epochs) | {k_ep - 1}
        # permutation from (x, est, neg) to the ls state order
        self.perm = np.array(list(range(6)) + [6 + i for i in b.est] + [6 + i for i in b.neg])
        self.inv_perm = np.argsort(self.perm)
        self.scale = np.concatenate([np.ones(6), b.sig])
        self.full_every_epoch = full_every_epoch or store_all
        self.n, self.n_e = n, b.n_e

    def __call__(self, j: int, pe, c) -> None:
        if self.full_every_epoch or j in self.outputs:
            pt = _total(pe, c)
            full = np.empty((self.n, self.n))
            full[np.ix_(self.perm, self.perm)] = pt
            full *= np.outer(self.scale, self.scale)
            self.sigma[j] = np.sqrt(np.maximum(np.diag(full), 0.0))
            self.p_xx[j] = full[:6, :6]
            if j in self.outputs:
                self.p_full[j] = full
            if self.p_all is not None:
                self.p_all[j] = full
            return
        # the diagonal of P_T = P_e + C C^T (2-32) and its state block only
        d = np.empty(self.n)
        d[:self.n_e] = np.diagonal(pe)
        d[self.n_e:] = 1.0
        pxx = pe[:6, :6].copy()
        if c.shape[1]:
            d[:self.n_e] += np.einsum("ij,ij->i", c, c)
            pxx += c[:6] @ c[:6].T
        self.sigma[j] = np.sqrt(np.maximum(d[self.inv_perm], 0.0)) * self.scale
        self.p_xx[j] = pxx


def _run(ls, output_epochs, store_all, order, progress, update) -> FilterResult:
    b = _Blocks(ls)
    n_e, n_n = b.n_e, b.n_n
    k_ep = ls.n_epochs
    pe = np.zeros((n_e, n_e), order="F")
    pe[:6, :6] = ls.p0_x
    pe[6:, 6:] = np.eye(n_e - 6)
    c = np.zeros((n_e, n_n))
    obs_order = np.arange(ls.obs_t.size) if order is None else np.asarray(order)
    ep_of = ls.obs_epoch[obs_order]
    if np.any(np.diff(ep_of) < 0):
        raise ValueError("order must keep observations in epoch order")
    bounds = np.searchsorted(ep_of, np.arange(k_ep + 1)).tolist()
    r_all = ls.obs_r[obs_order]
    if update == "scalar":
        rows = [b.obs_rows(m) for m in obs_order]
        fused = None
    else:
        h_e, h_n = b.dense_rows(obs_order)
        fused = b.fused_transition()
    rec = _Record(ls, b, output_epochs, store_all, full_every_epoch=update == "scalar")
    has_q = bool(np.any(ls.q))
    iterator = range(k_ep)
    if progress is not None:
        iterator = progress.bar(iterator, total=k_ep, label="sequential filter")
    for j in iterator:
        if j > 0 and fused is not None:
            _propagate_fused(pe, c, b, ls, fused[j - 1], j, has_q, n_n)
        elif j > 0:
            _propagate(pe, c, b, ls, j, has_q, n_n)
        m0, m1 = bounds[j], bounds[j + 1]
        if update == "scalar" and m1 > m0:
            _update(pe, c, rows[m0:m1], r_all[m0:m1], n_n)
        elif m1 > m0:
            _joseph_vector(pe, c, h_e[m0:m1], h_n[m0:m1] if n_n else None, r_all[m0:m1])
        if m1 > m0:
            pe[:] = 0.5 * (pe + pe.T)
        rec(j, pe, c)
    return FilterResult(ls=ls, sigma=rec.sigma, p_xx=rec.p_xx, p_full=rec.p_full,
                        p_epochs=rec.p_all, n_updates=int(bounds[-1]), info={"update": update})


def _total(pe, c):
    """Total covariance of (estimated, neglected) in scaled units (2-32)."""
    n_e, n_n = c.shape
    out = np.zeros((n_e + n_n, n_e + n_n))
    out[:n_e, :n_e] = pe + (c @ c.T if n_n else 0.0)
    if n_n:
        out[:n_e, n_e:] = c
        out[n_e:, :n_e] = c.T
        out[n_e:, n_e:] = np.eye(n_n)
    return out


# ---------------------------------------------------------------------------
# equivalent and perfect observations (at the end of a run)
# ---------------------------------------------------------------------------
def equivalent_q(p0_ii: float, k: float) -> float:
    """Variance q of an equivalent observation changing P0_ii to k P0_ii (2-35)."""
    if k == 1.0:
        return float("inf")
    return p0_ii * k / (1.0 - k)


def equivalent_observation(p, index: int, p0_ii: float, k: float, neglected=()) -> np.ndarray:
    """P after an equivalent observation of state element ``index`` (2-38).

    ``p`` is a full covariance (SI) at the end of a run whose element was
    estimated with initial variance ``p0_ii``; returns the covariance the run
    would have given with initial variance ``k p0_ii``. k > 1 gives q < 0
    (negative information), exact in this form.

    ``neglected`` (full-state indices) are the case's neglected parameters: then ``p`` is
    the total covariance P_T = P_e + C D^-1 C^T (2-32) and the rank-one update (2-38) on
    P_T is not the re-run's (the filter's gain sees P_e, not P_T). Exact instead: the
    update acts on the computed P_e, and the error's sensitivity to the neglected
    parameters, C D^-1 = -P_e J_en, follows it through P_e' P_e^-1 (priors do not couple
    estimated and neglected parameters, so J_en is unchanged):
    C' = C - P_e[:, i] C[i, :] / (P_e,ii + q). A neglected ``index`` scales its own prior:
    its column of C and its variance by k (docs/design.md, "Equivalent observations with
    neglected parameters").
    """
    if k <= 0:
        raise ValueError(f"k = {k} must be positive")
    if k == 1.0:
        return p.copy()
    neg = np.asarray(sorted(neglected), dtype=int)
    if neg.size == 0:
        q = equivalent_q(p0_ii, k)
        ph = p[:, index]
        s = ph[index] + q
        return p - np.outer(ph, ph) / s
    est = np.setdiff1d(np.arange(p.shape[0]), neg)
    c = p[np.ix_(est, neg)]
    d_inv = np.linalg.inv(p[np.ix_(neg, neg)])
    out = p.copy()
    if index in neg:
        j = int(np.nonzero(neg == index)[0][0])
        cj = c[:, j]
        out[np.ix_(est, est)] += (k - 1.0) * np.outer(cj, cj) / p[index, index]
        out[est, index] *= k
        out[index, est] *= k
        out[index, index] *= k
        return out
    pe = p[np.ix_(est, est)] - c @ d_inv @ c.T
    i = int(np.nonzero(est == index)[0][0])
    s = pe[i, i] + equivalent_q(p0_ii, k)
    g = pe[:, i] / s
    pe2 = pe - np.outer(pe[:, i], g)
    c2 = c - np.outer(g, c[i, :])
    out[np.ix_(est, est)] = pe2 + c2 @ d_inv @ c2.T
    out[np.ix_(est, neg)] = c2
    out[np.ix_(neg, est)] = c2.T
    return 0.5 * (out + out.T)


def neglected_indices(ls) -> tuple:
    """Full-state indices of a case's neglected parameters."""
    return tuple(6 + i for i, p in enumerate(ls.params) if p.neglected)


def perfect_observation(p, indices, rcond: float = 1e-10) -> np.ndarray:
    """P after perfect observations (zero error variance) of state elements
    ``indices`` (2-40, 2-41; Section 6.4 for the six state components):
    P' = P - P_.i P_ii^+ P_i. (the Schur complement).

    Directions of the observed block that are already known (eigenvalues of
    its correlation matrix below ``rcond``) make the observation partly
    redundant; they are dropped (pseudo-inverse) instead of amplifying
    round-off, and the observed elements become exactly zero.
    """
    idx = np.atleast_1d(np.asarray(indices, dtype=int))
    pii = p[np.ix_(idx, idx)]
    d = np.sqrt(np.maximum(np.diag(pii), 0.0))
    if np.all(d == 0.0):
        return p.copy()
    dd = np.where(d > 0, d, 1.0)
    corr = pii / np.outer(dd, dd)
    w, v = np.linalg.eigh(0.5 * (corr + corr.T))
    keep = w > rcond * w.max()
    inv_corr = (v[:, keep] / w[keep]) @ v[:, keep].T
    pai = p[:, idx] / dd
    out = p - pai @ inv_corr @ pai.T
    out = 0.5 * (out + out.T)
    out[idx, :] = 0.0
    out[:, idx] = 0.0
    return out
