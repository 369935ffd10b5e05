"""The filtered history of the full-flight graph: the graph cut at every epoch.

At epoch k the marginal of (x_k, biases) given the factors up to k, the
real-time filter's covariance, in one forward pass over the arrays of
:class:`.chain.ChainSystem` (linear in the number of epochs):

* exact dynamics, nothing neglected: a square-root covariance (Potter)
  update of z = (x_0, biases) by each epoch's condensed rows, on the
  blocks of z the data touch (:mod:`.filtered_potter`);
* exact dynamics with neglected components: a square-root information
  update (LAPACK's triangular-pentagonal QR) and the consider terms;
* noisy dynamics: the forward square-root information filter on
  (x_k, biases), x_k eliminated into x_k+1 through the whitened dynamics.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dtpqrt as _TPQRT
from scipy.linalg.lapack import dtrtri as _TRTRI
from scipy.linalg.lapack import dtrtrs as _TRTRS

from ...errors import IllPosedError
from .chain import _RANK_TOL, ChainSystem, _bias_prior_rows, _check_rank, _condensed, _triangular, condensed_transition
from .filtered_potter import compiled, potter_history


@dataclass
class Filtered:
    """Covariances of the graph cut at every epoch k (factors up to k), in
    scaled units: ``p_x`` (K+1, 6, 6), ``var_b`` (K+1, n_b) and ``joint``
    epoch -> (6 + n_b, 6 + n_b) over [x_k | B] at the requested epochs."""

    p_x: np.ndarray
    var_b: np.ndarray
    joint: dict


def _inverse_parts(r: np.ndarray, n_e: int):
    """R^-1 of the estimated block and the consider sensitivity T_n = -R^-1 R_en."""
    rinv = _TRTRS(np.asfortranarray(r[:, :n_e]), np.eye(n_e, order="F"))[0]
    t_n = -rinv @ r[:, n_e:-1] if r.shape[1] - 1 > n_e else np.zeros((n_e, 0))
    return rinv, t_n


def _joint_from(rinv, t_n):
    """[[R^-1 R^-T + T_n T_n^T, T_n], [T_n^T, I]]."""
    ne, nn = t_n.shape
    p = np.zeros((ne + nn, ne + nn))
    p[:ne, :ne] = rinv @ rinv.T + t_n @ t_n.T
    p[:ne, ne:] = t_n
    p[ne:, :ne] = t_n.T
    p[ne:, ne:] = np.eye(nn)
    return 0.5 * (p + p.T)


def filtered_history(cs: ChainSystem, outputs=()) -> Filtered:
    """Covariances of the graph cut at every epoch (see :class:`Filtered`)."""
    outs = set(int(j) for j in outputs) | {cs.n_epochs - 1}
    if cs.noise_free and cs.n_b == cs.n_be:
        return _filtered_potter(cs, outs)
    if cs.noise_free:
        return _filtered_noise_free(cs, outs)
    return _filtered_noisy(cs, outs)


def _filtered_potter(cs: ChainSystem, outs) -> Filtered:
    """With exact dynamics and no neglected component: Potter's square-root
    covariance update of z = (x_0, B) by each epoch's condensed rows, on the
    blocks of z the data touch (:mod:`.filtered_potter`), then x_k = L_k z.
    The same covariances as the square-root information update of
    :func:`_filtered_noise_free` with matrix products instead of a QR and a
    triangular inverse per epoch.

    History of its speed (one BLAS thread, nominal case, per epoch of ~16
    rows): the update on all of z took 39 us with a solve of (S + L^T) X =
    V^T (LAPACK's ``dgesv`` slow on this shape), 27-30 us with an explicit
    16 x 16 inverse by LU and the read-out batched over a ring of epochs,
    22-24 us with every product a direct BLAS call on U^T in Fortran order,
    19-20 us restricted to the active blocks (39 of the 54 unknowns on
    average) with positional arguments to the f2py wrappers (keywords cost
    ~0.3 us a call), see :mod:`.filtered_potter`: the pass 0.73-0.78 of the
    one before this rework, measured side by side in one process (CPU time,
    1 and 10 Hz). Tried and dropped: each update on the leading
    block of z touched so far, in an order of first use (the permutation
    of all rows cost more than it saved at 10 Hz); two epochs per update
    with the first one's covariance read out as a difference (cancellation
    when one epoch's data shrink a variance by orders of magnitude), or as
    a second product from the leading block of the pair's Cholesky (more
    flops than the calls it saves: 0.96 of the one-epoch update); a
    square-root information update of the active triangle (LAPACK's
    ``dtpqrt`` takes 15 us for 39 columns and 15 rows, more than the whole
    Potter update); the local blocks eliminated in information form,
    vectorised over epochs (numpy's batched 5 x 5 inverses and solves
    alone cost more than the pass); the covariance form (1.5e-9 from a
    long-double reference on random_only, where this pass is 8e-13 and the
    sequential filter 1.5e-10: BENCHMARKS.md)."""
    nb = cs.n_b
    ob = 6 if cs.x0_free else 0
    nz = ob + nb
    ng = cs.g_cols.size
    if compiled() and cs.obs_slot_val is not None:   # the compiled loop forms the rows: no condensed stack
        got = cs.cache.get("condensed")
        m, rows = (got[0] if got else condensed_transition(cs)), None
    else:
        m, stack = _condensed(cs)
        rows = stack[nz:, :nz]                         # a strided view
    lk = m[:, :, (0 if cs.x0_free else 6):6 + ng]      # L_k on the columns ``sub`` of z
    sub = np.concatenate([np.arange(ob), ob + cs.g_cols]).astype(int)
    sigma_z = np.zeros(nz)
    sigma_z[ob:] = cs.prior_sigma
    u_g = np.zeros((sub.size, sub.size))
    if cs.x0_free:
        u_g[:6, :6] = np.linalg.inv(cs.w0)             # a square root of P0 (W0 = its inverse)
    u_g[np.arange(ob, sub.size), np.arange(ob, sub.size)] = sigma_z[sub[ob:]]
    p_x, var_z, pz = potter_history(cs, rows, m, sub, u_g, sigma_z, outs)
    joint = {}
    for k, p in pz.items():
        lz = np.zeros((6, nz))
        lz[:, sub] = lk[k]
        c = lz @ p
        j = np.zeros((6 + nb, 6 + nb))
        j[:6, :6] = p_x[k]
        j[:6, 6:] = c[:, ob:]
        j[6:, :6] = c[:, ob:].T
        j[6:, 6:] = p[ob:, ob:]
        joint[k] = j
    return Filtered(p_x, var_z[:, ob:], joint)


def _filtered_noise_free(cs: ChainSystem, outs) -> Filtered:
    """With exact dynamics the cut at k holds z = (x_0, estimated B) and the
    condensed rows of epochs 0..k: a square-root information update of z
    per epoch (no propagation; LAPACK's triangular-pentagonal QR of the
    triangular factor and the epoch's rows), then x_k = L_k [x_0 | B]."""
    k_ep = cs.n_epochs
    nb, nbe = cs.n_b, cs.n_be
    ob = 6 if cs.x0_free else 0
    nz = ob + nbe
    nq = ob + nb                                   # z and the neglected B, no rhs
    ng = cs.g_cols.size
    m, stack = _condensed(cs)
    n_pr = nz                                      # the stack starts with the prior rows
    rows = stack[n_pr:, :nq]
    bounds = cs.epoch_bounds()
    r = np.zeros((nq, nq), order="F")
    r[:nz] = _triangular(np.array(stack[:n_pr, :nq], order="F"), nz)
    # L_k on z and on the neglected B
    lk = m[:, :, (0 if cs.x0_free else 6):6 + ng]
    lfull = np.zeros((k_ep, 6, nq))
    lfull[:, :, :ob] = lk[:, :, :ob]
    lfull[:, :, ob + cs.g_cols] = lk[:, :, ob:]
    lz_all = np.ascontiguousarray(lfull[:, :, :nz])
    ln_all = np.ascontiguousarray(lfull[:, :, nz:])
    p_x = np.empty((k_ep, 6, 6))
    var_b = np.empty((k_ep, nb))
    var_b[:, nbe:] = 1.0
    joint = {}
    col_norm = np.sqrt(np.einsum("ij,ij->j", rows[:, :nz], rows[:, :nz])
                       + np.einsum("ij,ij->j", r[:, :nz], r[:, :nz]))
    nn = nq - nz
    for k in range(k_ep):
        a, b = bounds[k], bounds[k + 1]
        if b > a:
            r = _TPQRT(0, min(8, nq), r, rows[a:b], overwrite_a=1, overwrite_b=0)[0]
        r_zz = r[:nz, :nz]
        if k == 0 or k == k_ep - 1:
            _check_rank(r_zz, col_norm, cs.z_names(), cs.labels, ob)
        rinv = _TRTRI(r_zz)[0]
        y = lz_all[k] @ rinv
        pk = y @ y.T
        vb = np.einsum("ij,ij->i", rinv[ob:], rinv[ob:])
        if nn:
            t_n = -rinv @ r[:nz, nz:]
            v = lz_all[k] @ t_n + ln_all[k]
            pk += v @ v.T
            vb += np.einsum("ij,ij->i", t_n[ob:], t_n[ob:])
        p_x[k] = 0.5 * (pk + pk.T)
        var_b[k, :nbe] = vb
        if k in outs:
            t_n = -rinv @ r[:nz, nz:]
            pz = _joint_from(rinv, t_n)                  # over [x_0 | B]
            c = lfull[k] @ pz
            j = np.zeros((6 + nb, 6 + nb))
            j[:6, :6] = p_x[k]
            j[:6, 6:] = c[:, ob:]
            j[6:, :6] = c[:, ob:].T
            j[6:, 6:] = pz[ob:, ob:]
            joint[k] = j
    return Filtered(p_x, var_b, joint)


def _filtered_noisy(cs: ChainSystem, outs) -> Filtered:
    """Forward square-root information filter on [x_k | B]: add epoch k's
    radar rows, read the covariance, then eliminate x_k into x_k+1 through
    the whitened dynamics of interval k."""
    k_ep = cs.n_epochs
    nb, nbe = cs.n_b, cs.n_be
    ne = 6 + nbe
    w_c = 6 + nb + 1
    bounds = cs.epoch_bounds()
    p_x = np.empty((k_ep, 6, 6))
    var_b = np.empty((k_ep, nb))
    var_b[:, nbe:] = 1.0
    joint = {}
    bias_rows = _bias_prior_rows(cs)
    gcol = 12 + cs.g_cols
    carried = None
    for k in range(k_ep):
        a, b = bounds[k], bounds[k + 1]
        obs = np.zeros((b - a, w_c))
        obs[:, :6] = cs.obs_h[a:b]
        obs[:, 6:-1] = cs.obs_g[a:b]
        obs[:, -1] = cs.obs_rhs[a:b]
        fixed = k == 0 and not cs.x0_free          # x_0 = b0 exactly
        if k == 0:
            carried = np.zeros((nbe, w_c))
            carried[:, 6:] = bias_rows
            if cs.x0_free:
                pr = np.zeros((6, w_c))
                pr[:, :6] = cs.w0
                pr[:, -1] = cs.w0 @ cs.b0
                carried = np.vstack([pr, carried])
        st = np.asfortranarray(np.vstack([carried, obs]))
        if fixed:
            st[:, -1] -= st[:, :6] @ cs.b0
            st[:, :6] = 0.0
            rb = _triangular(np.asfortranarray(st[:, 6:]), nbe)
            rinv, t_n = _inverse_parts(rb, nbe)
            pz = _joint_from(rinv, t_n)
            p_x[k] = 0.0
            var_b[k] = np.diag(pz)
            if k in outs:
                j = np.zeros((6 + nb, 6 + nb))
                j[6:, 6:] = pz
                joint[k] = j
        else:
            r = _triangular(st, ne)
            if np.abs(np.diag(r[:6, :6])).min() <= _RANK_TOL * max(np.abs(r[:6, :6]).max(), 1e-300):
                raise IllPosedError(f"ill-posed estimation problem: the state at epoch {k} is not "
                                    "determined: check the initial-state prior and the dynamics noise")
            rinv, t_n = _inverse_parts(r, ne)
            pz = _joint_from(rinv, t_n)
            p_x[k] = pz[:6, :6]
            var_b[k] = np.diag(pz)[6:]
            if k in outs:
                joint[k] = pz
        if k == k_ep - 1:
            break
        # eliminate x_k through the dynamics of interval k: columns [x_k | x_k+1 | B | rhs]
        w = cs.wq[k]
        if fixed:                                  # columns [x_1 | B | rhs]
            st = np.zeros((nbe + 6, w_c), order="F")
            st[:nbe, 6:] = rb
            st[nbe:, :6] = w
            st[nbe:, 6 + cs.g_cols] = -w @ cs.gu[k]
            st[nbe:, -1] = w @ (cs.c[k] + cs.phi[k] @ cs.b0)
            carried = _triangular(st, ne)
            continue
        st = np.zeros((ne + 6, 6 + w_c), order="F")
        st[:ne, :6] = r[:, :6]
        st[:ne, 12:] = r[:, 6:]
        st[ne:, :6] = -w @ cs.phi[k]
        st[ne:, 6:12] = w
        st[ne:, gcol] = -w @ cs.gu[k]
        st[ne:, -1] = w @ cs.c[k]
        carried = _triangular(st, 6 + ne)[6:, 6:]
    return Filtered(p_x, var_b, joint)
