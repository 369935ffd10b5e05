"""The filtered history with exact dynamics and nothing neglected: Potter's
square-root covariance update on the blocks of z that the data touch.

z = (x_0 if free, B). The columns that L_k (x_k = L_k z) touches, x_0 and
the guidance components, are the *global* part z_G; every other bias
column belongs to a *local block*: the connected components of the bias
columns that share an observation row (a station's tracking biases). No row
ties two local blocks together and the priors are independent, so, given
z_G, the local blocks are independent at every epoch, and rows that touch
only block b and z_G leave every other block's conditional on z_G unchanged.

So the pass keeps the joint square root U_a (P_a = U_a U_a^T) only over the
*active* blocks (those with rows in the current stretch of epochs) and z_G,
and each *parked* block as its conditional on z_G: z_b = W_b z_G + T_b e_b
(e_b ~ N(0, I), independent of everything else). A block is activated when
its rows start (rows [W_b U_G, T_b] appended to U_a, exact) and parked when
it has had no rows for :data:`_GAP` epochs (W_b, T_b from an orthogonal
factorisation of U_a's rows, U_a re-compressed to a square triangle by QR).
On the nominal case the active set changes 7 times in the flight at 1 Hz, 10
times at 10 Hz (stations entering and leaving view, changes less than
:data:`_MERGE` epochs apart made at once) and holds 39 of the 54 unknowns on
average (20 to 49).

Per epoch the update is the one of :func:`_potter_segment` on U_a: the
three products with V = U_a^T J^T cost 6 m n_a^2 instead of 6 m n_z^2. That
halves the flops but not the time: the update is nine BLAS/LAPACK calls on
matrices of 15 to 50 rows, where each call's overhead (1 to 2 us through
f2py) weighs as much as its arithmetic; measured per epoch (one BLAS thread,
shared machine) 18.7 us at 1 Hz and 19.7 us at 10 Hz in the loop, against
22-24 us for the same update on all of z.
Read-out (batched over a ring of epochs): x_k = L_k z_G, so P_x = (L_k U_G)
(L_k U_G)^T; active variances diag(U_a U_a^T); parked ones
diag(T_b T_b^T) + diag((W_b U_G)(W_b U_G)^T). Every covariance is a sum of
squares of square-root entries (no subtraction of large terms).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg.blas import dgemm as _GEMM
from scipy.linalg.blas import dtrsm as _TRSM
from scipy.linalg.lapack import dgeqrf as _GEQRF
from scipy.linalg.lapack import dpotrf as _POTRF
from scipy.linalg.lapack import dtrtrs as _TRTRS

from ...errors import IllPosedError
from .chain import _triu

try:              # the compiled per-epoch loop (setup.py; optional: without it the same loop in Python)
    from . import _potter  # noqa: I001 (a C module: no import of this package)
except ImportError:                                   # pragma: no cover - a build without a compiler
    _potter = None

_RING = 16    # epochs whose square roots are kept for one batched read-out (16 x 54 x 54: in L2)
_GAP = 64     # epochs without a block's rows after which the block is parked
_MERGE = 16   # epochs within which changes of the active set are made at once
_CHUNK = 64   # epochs whose rows are gathered at once (64 x 16 rows x 54 x 8 B: in L2)


def local_blocks(cs, ob: int):
    """The local blocks of z (list of z-index arrays) and the block of every
    observation row (M,; -1 for rows on z_G only)."""
    nz = ob + cs.n_b
    is_g = np.zeros(nz + 1, dtype=bool)
    is_g[:ob] = True
    is_g[ob + cs.g_cols] = True
    is_g[nz] = True                                   # the sentinel "no column"
    slots = cs.obs_slots
    if slots is None:                                 # from the nonzero pattern of the bias rows
        nzr = cs.obs_g != 0
        width = max(int(nzr.sum(axis=1).max()) if nzr.size else 0, 1)
        slots = np.full((cs.obs_g.shape[0], width), -1, dtype=int)
        r, c = np.nonzero(nzr)
        pos = np.arange(r.size) - np.searchsorted(r, r)
        slots[r, pos] = c
    zs = np.where(slots >= 0, slots + ob, nz)
    zs = np.where(is_g[zs], nz, zs)                   # local columns only
    first = np.full(zs.shape[0], nz)
    for c in range(zs.shape[1]):
        np.minimum(first, zs[:, c], out=first)
    pairs = np.bincount((first[:, None] * (nz + 1) + zs).ravel(), minlength=(nz + 1) ** 2)
    reach = pairs.reshape(nz + 1, nz + 1)[:nz, :nz] > 0
    reach = (reach | reach.T | np.eye(nz, dtype=bool)).astype(float)
    while True:                                       # transitive closure by squaring
        nxt = (reach @ reach > 0).astype(float)
        if np.array_equal(nxt, reach):
            break
        reach = nxt
    loc = np.flatnonzero(~is_g[:nz])
    if not loc.size:
        return [], np.full(zs.shape[0], -1)
    lab = np.argmax(reach[loc][:, loc] > 0, axis=1)   # first column of each column's block
    ids, inv = np.unique(lab, return_inverse=True)
    comp = np.full(nz + 1, -1)
    comp[loc] = inv
    blocks = [loc[inv == i] for i in range(ids.size)]
    return blocks, comp[first]


def _events(cs, row_block, n_blocks: int):
    """{epoch: ([blocks to park], [blocks to activate])}. Each block is active
    over the runs of epochs with its rows (runs less than :data:`_GAP` apart
    merged) and parked after a run only if :data:`_GAP` epochs or more
    without its rows follow. An activation less than :data:`_MERGE` epochs
    after the previous change moves back to it (a block active before its
    rows costs a few flops, a change of the active set a few QRs); a park
    that close waits for the next change."""
    k_ep = cs.n_epochs
    seen = np.zeros((k_ep, n_blocks + 1), dtype=bool)
    seen[cs.obs_epoch, row_block] = True              # -1 (no block) lands in the last column
    raw = {}
    for b in range(n_blocks):
        e = np.flatnonzero(seen[:, b])
        if not e.size:
            continue
        cut = np.flatnonzero(np.diff(e) > _GAP)
        for s, t in zip(np.r_[e[0], e[cut + 1]], np.r_[e[cut], e[-1]]):
            raw.setdefault(int(s), ([], []))[1].append(b)
            if k_ep - 1 - t >= _GAP:
                raw.setdefault(int(t) + 1, ([], []))[0].append(b)
    ev, last, pending = {0: ([], [])}, 0, []
    for k in sorted(raw):
        leave, enter = raw[k]
        if k - last >= _MERGE:
            last = k
            ev[k] = (pending + leave, [])
            pending = []
        else:
            pending += leave
        ev[last][1].extend(enter)
    for k, (leave, enter) in ev.items():             # parked and back at one change: stays
        both = set(leave) & set(enter)
        ev[k] = ([b for b in leave if b not in both], [b for b in enter if b not in both])
    return ev


def _park(ua: np.ndarray, nl: int, rows_b: np.ndarray):
    """Block rows ``rows_b`` (of the ``nl`` local rows of U_a) as their
    conditional on z_G (the last rows of U_a): (W_b, T_b, U_a without them).
    One QR of [U_G; U_b]^T = Q R gives z_G = R11^T w1, z_b = R12^T w1 + R22^T w2:
    W_b = R12^T R11^-T, T_b = R22^T; a second QR squares up the rest."""
    n_a = ua.shape[0]
    ng = n_a - nl
    nb = rows_b.size
    st = np.asfortranarray(ua[np.concatenate([np.arange(nl, n_a), rows_b])].T)
    r = _triu(_GEQRF(st, overwrite_a=1)[0][:ng + nb])
    w = _TRTRS(r[:ng, :ng], r[:ng, ng:])[0].T if ng else np.zeros((nb, 0))
    t = np.ascontiguousarray(r[ng:, ng:].T)
    keep = np.ones(n_a, dtype=bool)
    keep[rows_b] = False
    rk = _GEQRF(np.asfortranarray(ua[keep].T), overwrite_a=1)[0][:n_a - nb]
    return np.ascontiguousarray(w), t, np.ascontiguousarray(_triu(rk).T)


def _activate(ua: np.ndarray, nl: int, w: np.ndarray, t: np.ndarray) -> np.ndarray:
    """U_a with a parked block's rows [W_b U_G, T_b] inserted before z_G."""
    n_a, n_b = ua.shape[0], t.shape[0]
    out = np.zeros((n_a + n_b, n_a + n_b))
    out[:nl, :n_a] = ua[:nl]
    out[nl:nl + n_b, :n_a] = w @ ua[nl:]
    out[nl:nl + n_b, n_a:] = t
    out[nl + n_b:, :n_a] = ua[nl:]
    return out


def compiled() -> bool:
    """Whether the compiled per-epoch loop (``_potter.c``) is built."""
    return _potter is not None


def potter_history(cs, rows, trans, sub, u_g, prior_sigma, outs):
    """The pass over every epoch: P_x (K+1, 6, 6), diag(P_z) (K+1, n_z) and
    P_z at the epochs in ``outs`` (z order). ``rows`` (M, n_z) the condensed
    rows on z, or None for the compiled loop, which forms each epoch's rows
    from the ChainSystem's observation rows and ``trans`` (M_k, (K+1, 6, W));
    L_k on ``sub`` (the z_G columns) is ``trans[:, :, c0:c0 + n_G]``;
    ``u_g`` a square root of z_G's prior, ``prior_sigma`` (n_z,) the prior
    sigma of every column (used for the local ones)."""
    k_ep, nz = cs.n_epochs, (6 if cs.x0_free else 0) + cs.n_b
    if rows is None and _potter is None:
        raise RuntimeError("potter_history: rows=None needs the compiled loop (_potter)")
    lk = trans[:, :, (0 if cs.x0_free else 6):6 + cs.g_cols.size]
    blocks, row_block = local_blocks(cs, nz - cs.n_b)
    events = _events(cs, row_block, len(blocks))
    bounds = cs.epoch_bounds()
    parked = {b: (np.zeros((c.size, sub.size)), np.diag(prior_sigma[c])) for b, c in enumerate(blocks)}
    act: list = []
    ua = np.array(u_g, dtype=float)
    p_x = np.empty((k_ep, 6, 6))
    var_z = np.empty((k_ep, nz))
    pz = {}
    eyes = None
    if rows is not None:                              # the Python loop's identities, by row count
        eyes = [np.eye(m, order="F") for m in range(max(int(np.diff(bounds).max()), 1) + 1)]
    cuts = sorted(set(events) | {0, k_ep})
    for k0, k1 in zip(cuts[:-1], cuts[1:]):
        leave, enter = events.get(k0, ([], []))
        for b in leave:
            pos = act.index(b)
            off = sum(blocks[a].size for a in act[:pos])
            nl = sum(blocks[a].size for a in act)
            w, t, ua = _park(ua, nl, np.arange(off, off + blocks[b].size))
            parked[b] = (w, t)
            act.remove(b)
        for b in enter:
            nl = sum(blocks[a].size for a in act)
            ua = _activate(ua, nl, *parked.pop(b))
            act.append(b)
        seg = _Segment(blocks, act, parked, sub, lk, p_x, nz, (k0, k1), compiled_loop=rows is None)
        if rows is None:                              # the compiled loop forms the rows itself
            ua = _compiled_segment(cs, trans, bounds[k0:k1 + 1], ua, seg, outs, pz)
            seg.store(var_z, p_x_done=True)
            continue
        for c0 in range(k0, k1, _CHUNK):              # rows gathered by chunks (in L2)
            c1 = min(c0 + _CHUNK, k1)
            jseg = rows[bounds[c0]:bounds[c1]][:, seg.cols]         # a C-ordered copy
            rb = (bounds[c0:c1 + 1] - bounds[c0]).tolist()
            ua = _potter_segment(jseg, rb, ua, seg, c0 - k0, eyes, outs, pz)
        seg.store(var_z)
    return p_x, var_z, pz


class _Segment:
    """The read-out of a stretch of epochs k0..k1-1 with one active set:
    the variances kept in the segment's own order, scattered into z order
    once at the end."""

    def __init__(self, blocks, act, parked, sub, lk, p_x, nz: int, span, compiled_loop: bool):
        k0, k1 = span
        loc = [blocks[b] for b in act]
        self.nl = sum(c.size for c in loc)
        self.cols = np.concatenate(loc + [sub]).astype(int)
        pb = sorted(parked)
        self.pcols = np.concatenate([blocks[b] for b in pb]).astype(int) if pb else np.zeros(0, int)
        self.w = np.vstack([parked[b][0] for b in pb]) if pb else np.zeros((0, sub.size))
        self.t = [parked[b][1] for b in pb]
        self.c = np.concatenate([np.einsum("ij,ij->i", t, t) for t in self.t]) if pb else np.zeros(0)
        self.lk, self.p_x, self.k0, self.nz = lk, p_x, k0, nz
        # the compiled loop writes P_x itself; the Python loop reads out y = L_k U_G
        self.y = None if compiled_loop else np.empty((k1 - k0, 6, self.cols.size))
        self.va = np.empty((k1 - k0, self.cols.size))
        self.vp = np.empty((k1 - k0, self.pcols.size))

    def read(self, i0: int, i1: int, blk: np.ndarray):
        """Epochs k0 + i0 .. k0 + i1 - 1 from their square roots ``blk``."""
        ug = blk[:, self.nl:, :]
        np.matmul(self.lk[self.k0 + i0:self.k0 + i1], ug, out=self.y[i0:i1])
        np.einsum("kij,kij->ki", blk, blk, out=self.va[i0:i1])
        if self.pcols.size:
            s = np.matmul(self.w, ug)
            self.vp[i0:i1] = np.einsum("kij,kij->ki", s, s)

    def store(self, var_z: np.ndarray, p_x_done: bool = False):
        k0, k1 = self.k0, self.k0 + self.va.shape[0]
        if not p_x_done:
            np.matmul(self.y, np.swapaxes(self.y, 1, 2), out=self.p_x[k0:k1])     # exactly symmetric
        var_z[k0:k1, self.cols] = self.va
        if self.pcols.size:
            var_z[k0:k1, self.pcols] = self.vp + self.c

    def joint(self, ua: np.ndarray) -> np.ndarray:
        """P_z over all of z from U_a and the parked blocks."""
        nz = self.nz
        n_a, n_p = ua.shape[0], self.pcols.size
        sq = np.zeros((n_a + n_p, n_a + n_p))
        sq[:n_a, :n_a] = ua
        sq[n_a:, :n_a] = self.w @ ua[self.nl:]
        o = n_a
        for t in self.t:
            sq[o:o + t.shape[0], o:o + t.shape[1]] = t
            o += t.shape[0]
        idx = np.concatenate([self.cols, self.pcols])
        pz = np.zeros((nz, nz))
        part = sq @ sq.T
        pz[np.ix_(idx, idx)] = 0.5 * (part + part.T)
        return pz


def _potter_segment(jseg, bounds: list, ua, seg: _Segment, i0: int, eyes: list, outs, joint):
    """Potter's update of U_a by each epoch's rows (``jseg`` on the segment's
    columns, epoch i's rows at bounds[i]:bounds[i+1]): V = U^T J^T,
    L L^T = V^T V + I, U <- U - (U V) L^-T (L + I)^-1 V^T, so that
    U U^T = P - P J^T S^-1 J P. U is kept as U^T in Fortran order (the same
    memory as U in C order): every product is one BLAS call on contiguous
    operands (``dgemm`` for V, S, U V and the update in place, two
    ``dtrsm``). Epochs i0.. of the segment; returns U_a after them (C order)."""
    n_ep, n_a = len(bounds) - 1, ua.shape[0]
    k0 = seg.k0 + i0
    ring = np.empty((_RING, n_a, n_a))
    ut = ua.T if ua.flags.c_contiguous else np.array(ua.T, order="F")   # U^T, Fortran order
    u = ut.T                                           # U, C order (a view)
    gemm, trsm, potrf = _GEMM, _TRSM, _POTRF
    start = j = 0
    for i in range(n_ep):
        a, b = bounds[i], bounds[i + 1]
        if b > a:
            # positional arguments: f2py parses keywords at ~0.3 us a call (measured)
            v = gemm(1.0, ut, jseg[a:b].T)                            # V (n_a, m)
            eye = eyes[b - a]
            chol, info = potrf(gemm(1.0, v, v, 1.0, eye, 1), 1, 1, 1)  # L L^T = V^T V + I
            if info != 0:
                raise IllPosedError(f"innovation covariance at epoch {k0 + i} is not positive definite")
            uv = gemm(1.0, ut, v, 0.0, None, 1)                      # U V (n_a, m)
            xt = trsm(1.0, chol + eye, v, 1, 1, 1)                   # V (L + I)^-T
            xt = trsm(1.0, chol, xt, 1, 1, 0, 0, 1)                  # X^T = V (L + I)^-T L^-1
            gemm(-1.0, xt, uv, 1.0, ut, 0, 1, 1)                     # U^T -= X^T (U V)^T, in place
        ring[j] = u
        if k0 + i in outs:
            joint[k0 + i] = seg.joint(u)
        j += 1
        if j == _RING or i == n_ep - 1:
            seg.read(i0 + start, i0 + i + 1, ring[:j])
            start, j = i + 1, 0
    return u


def _compiled_segment(cs, trans, bounds, ua, seg: _Segment, outs, joint):
    """The epochs of a segment by the compiled loop (``_potter.c``: the calls of
    :func:`_potter_segment`, in the same order, each epoch's rows on the active
    columns formed from ``cs.obs_h``, the bias slots (``cs.obs_slots``,
    ``cs.obs_slot_val``: the dense ``cs.obs_g`` is never formed) and ``trans`` as
    :func:`.chain.condensed_rows` forms them, and the read-out of
    :meth:`_Segment.read` after each epoch, into the segment's arrays and P_x);
    one call for the segment, or more where a joint is asked for (U then).
    ``bounds`` the segment's epoch bounds in the observation rows (n_ep + 1,);
    returns U_a after it."""
    n_ep, n_a = bounds.size - 1, ua.shape[0]
    k0 = seg.k0
    ob = 6 if cs.x0_free else 0
    ut = np.array(ua.T, order="F")                     # U^T, Fortran order (its own memory)
    bpos = np.full(cs.n_b, -1, dtype=np.int64)        # active column of each B-space column
    on_b = seg.cols >= ob
    bpos[seg.cols[on_b] - ob] = np.flatnonzero(on_b)
    c0 = 0 if cs.x0_free else 6
    h = np.ascontiguousarray(cs.obs_h, dtype=float)
    slots = np.ascontiguousarray(cs.obs_slots, dtype=np.int64)
    vals = np.ascontiguousarray(cs.obs_slot_val, dtype=float)
    m = np.ascontiguousarray(trans, dtype=float)
    w = np.ascontiguousarray(seg.w, dtype=float)
    bnd = np.asarray(bounds, dtype=np.int64)
    cuts = sorted({k - k0 + 1 for k in outs if k0 <= k < k0 + n_ep} | {n_ep})
    i = 0
    for j in cuts:
        bad = _potter.potter_epochs(ut, h, slots, vals, m, c0, bpos, seg.nl, k0 + i, bnd[i:j + 1], w,
                                    seg.p_x[k0 + i:k0 + j], seg.va[i:j], seg.vp[i:j], n_a, j - i)
        if bad >= 0:
            raise IllPosedError(f"innovation covariance at epoch {k0 + i + bad} is not positive definite")
        if k0 + j - 1 in outs:
            joint[k0 + j - 1] = seg.joint(ut.T)
        i = j
    return np.ascontiguousarray(ut.T)
