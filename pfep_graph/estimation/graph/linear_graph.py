"""The vectorised linear graph of a case: covariance mode (at the nominal) or a Gauss-Newton step.

The whole flight's Jacobians are computed in numpy: as the arrays of
:class:`.chain.ChainSystem`, which the solvers eliminate, and (on first use)
as ``JacobianFactor``s with diagonal, unit or constrained noise in a
``gtsam.GaussianFactorGraph`` (docs/design.md, "Measured gtsam facts").
"""
from __future__ import annotations

import gtsam
import numpy as np

from factors.noise import noise_free_model

from ...errors import IllPosedError
from ..linear_system import LinearSystem
from .chain import ChainSystem
from .keys import KeyLayout, X


def _jacobian_factor(terms, b, sigmas):
    """JacobianFactor over any number of keys with diagonal (or constrained,
    None = unit) noise. GTSAM's Python constructors take up to three keys;
    wider rows go through a linear CustomFactor linearised once."""
    model = sigmas if isinstance(sigmas, gtsam.noiseModel.Base) else (
        gtsam.noiseModel.Unit.Create(len(b)) if sigmas is None else gtsam.noiseModel.Diagonal.Sigmas(sigmas))
    if len(terms) <= 3:
        args = []
        for k, a in terms:
            args += [k, a]
        return gtsam.JacobianFactor(*args, b, model)
    # a GaussianConditional accepts any number of (key, matrix) terms and
    # converts to a plain JacobianFactor over all of them
    return gtsam.JacobianFactor(gtsam.GaussianConditional(list(terms), 1, np.asarray(b, dtype=float),
                                                          model))


class LinearGraph:
    """The case's linear graph: the arrays of :class:`.chain.ChainSystem`
    (what the solvers eliminate) and, built on first use, the same graph as
    a ``gtsam.GaussianFactorGraph`` (``gfg``) with its per-epoch factor lists
    (``prior_factors``, ``dyn_factors`` (K,), ``obs_factors`` (K+1,)). A
    ``gfg`` that was changed (factors added, or replaced) is eliminated
    through GTSAM with :func:`.elimination.make_eliminate_state` instead of
    the arrays (:attr:`pristine`)."""

    def __init__(self, layout: KeyLayout, system: ChainSystem, build_gtsam):
        self.layout = layout
        self.system = system
        self._build_gtsam = build_gtsam
        self._gfg = None
        self._n_built = None
        self._replaced = False

    def _ensure(self):
        if self._gfg is None:
            self._gfg, self.prior_factors, self.dyn_factors, self.obs_factors = self._build_gtsam()
            self._n_built = self._gfg.size()

    @property
    def gfg(self) -> gtsam.GaussianFactorGraph:
        self._ensure()
        return self._gfg

    @gfg.setter
    def gfg(self, value):
        self._ensure()
        self._gfg = value
        self._replaced = True

    def __getattr__(self, name):
        if name in ("prior_factors", "dyn_factors", "obs_factors"):
            self._ensure()
            return self.__dict__[name]
        raise AttributeError(name)

    @property
    def pristine(self) -> bool:
        """True while the GTSAM graph (if built) is still the arrays' graph."""
        return self._gfg is None or (not self._replaced and self._gfg.size() == self._n_built)


def _whiten(q, what: str = "the process-noise covariance of an epoch interval",
            fix: str = "give telemetry_psd_m2_s3 (thrust_psd_m2_s3 without telemetry) > 0 or 0 exactly"):
    """Cholesky whitening matrix W (W Q W^T = I) of a positive definite Q."""
    try:
        l_mat = np.linalg.cholesky(q)
    except np.linalg.LinAlgError:
        raise IllPosedError(f"{what} is not positive definite; {fix}") from None
    return np.linalg.inv(l_mat)


def _prior_factors(ls: LinearSystem, layout: KeyLayout, prior_residual, x0_residual,
                   prior_scale) -> list:
    """The initial-state prior and the priors of the estimated bias blocks."""
    priors = []
    # initial state
    b0 = np.zeros(6) if x0_residual is None else -np.asarray(x0_residual, dtype=float)
    if not np.any(ls.p0_x):
        f0 = gtsam.JacobianFactor(X(0), np.eye(6), b0, noise_free_model(6))
    else:
        w = _whiten(ls.p0_x, "the initial-state covariance P0",
                    "give initial_position_sigma_m and initial_velocity_sigma_m_s both > 0 or both 0")
        f0 = gtsam.JacobianFactor(X(0), w, w @ b0, gtsam.noiseModel.Unit.Create(6))
    priors.append(f0)
    # bias priors (estimated blocks only; neglected ones are never inverted)
    for blk in layout.estimated:
        d = len(blk.params)
        s = np.ones(d) if prior_scale is None else np.asarray(prior_scale)[blk.params]
        rb = np.zeros(d) if prior_residual is None else -np.asarray(prior_residual)[blk.params]
        priors.append(gtsam.JacobianFactor(blk.key, np.eye(d), rb, gtsam.noiseModel.Diagonal.Sigmas(s)))
    return priors


def _dynamics_factors(ls: LinearSystem, layout: KeyLayout, dyn_residual) -> list:
    """One platform dynamics factor per epoch interval (constrained, or whitened by Q)."""
    sig = ls.prior_sigma
    g_blocks = [b for b in layout.blocks if b.params and ls.params[b.params[0]].kind == "guidance"]
    noise_free = not np.any(ls.q)
    con6 = noise_free_model(6)
    unit6 = gtsam.noiseModel.Unit.Create(6)
    dyn = []
    eye6 = np.eye(6)
    for k in range(ls.n_epochs - 1):
        b = np.zeros(6) if dyn_residual is None else -dyn_residual[k]
        terms = [(X(k + 1), eye6), (X(k), -ls.phi[k])]
        for blk in g_blocks:
            terms.append((blk.key, -ls.phi_u[k][:, blk.params] * sig[blk.params]))
        if noise_free:
            f = _jacobian_factor(terms, b, con6)
        else:
            w = _whiten(ls.q[k])
            f = _jacobian_factor([(kk, w @ a) for kk, a in terms], w @ b, unit6)
        dyn.append(f)
    return dyn


def _station_blocks(ls: LinearSystem, layout: KeyLayout) -> dict:
    """The blocks holding each station's biases: station -> [(key, tracking
    columns, block columns, block width)]."""
    ng = ls.n_guidance
    st_blocks = {}
    for blk in layout.blocks:
        if ls.params[blk.params[0]].kind != "tracking":
            continue
        for stn in sorted({ls.params[i].station for i in blk.params}):
            js = [j for j, i in enumerate(blk.params) if ls.params[i].station == stn]
            st_blocks.setdefault(stn, []).append(
                (blk.key, np.array([blk.params[j] - ng for j in js]), np.array(js), len(blk.params)))
    return st_blocks


def _radar_factors(ls: LinearSystem, layout: KeyLayout, obs_residual) -> list:
    """The radar observations, one factor per epoch over the state and the
    blocks of every station seen: (K+1,) lists of factors."""
    obs = [[] for _ in range(ls.n_epochs)]
    m_all = ls.obs_t.size
    if m_all:
        g_scaled = ls.obs_g_dense * ls.prior_sigma[ls.n_guidance:]   # (M, n_tracking), scaled units
        st_blocks = _station_blocks(ls, layout)
        order = np.lexsort((ls.obs_station, ls.obs_epoch))
        ep = ls.obs_epoch[order]
        cut = np.nonzero(np.diff(ep) != 0)[0] + 1
        res = None if obs_residual is None else np.asarray(obs_residual)
        sd_all = np.sqrt(ls.obs_r)
        # one factor per epoch: the state and the blocks of every station seen
        for rows in np.split(order, cut):
            e = int(ls.obs_epoch[rows[0]])
            g_rows = g_scaled[rows]
            acc = {}
            for stn in np.unique(ls.obs_station[rows]):
                for key, cols, bcols, width in st_blocks.get(int(stn), ()):
                    a = acc.get(key)
                    if a is None:
                        a = acc[key] = np.zeros((rows.size, width))
                    a[:, bcols] += g_rows[:, cols]
            terms = [(X(e), ls.obs_h[rows])] + list(acc.items())
            b = np.zeros(rows.size) if res is None else -res[rows]
            obs[e].append(_jacobian_factor(terms, b, sd_all[rows]))
    return obs


def build_linear_graph(ls: LinearSystem, layout: KeyLayout | None = None, dyn_residual=None,
                       obs_residual=None, prior_residual=None, x0_residual=None,
                       prior_scale=None) -> LinearGraph:
    """The case's linear graph. Residuals default to zero (covariance mode:
    linearised at the nominal); in a Gauss-Newton step they are the current
    nonlinear residuals ``e`` (factors minimise |J dx + e|, so b = -e).

    ``prior_scale`` (n_params,) multiplies the scaled prior sigmas (an
    equivalent observation with k > 1 folded into the prior: sqrt(k)).
    """
    layout = layout or KeyLayout(ls)
    args = (ls, layout, dyn_residual, obs_residual, prior_residual, x0_residual, prior_scale)
    return LinearGraph(layout, chain_system(*args), lambda: _gtsam_graph(*args))


def _gtsam_graph(ls, layout, dyn_residual, obs_residual, prior_residual, x0_residual, prior_scale):
    """The linear graph as GTSAM factors: (gfg, priors, dynamics, per-epoch radar factors)."""
    gfg = gtsam.GaussianFactorGraph()
    priors = _prior_factors(ls, layout, prior_residual, x0_residual, prior_scale)
    dyn = _dynamics_factors(ls, layout, dyn_residual)
    obs = _radar_factors(ls, layout, obs_residual)
    for f in priors:
        gfg.push_back(f)
    for f in dyn:
        gfg.push_back(f)
    for lst in obs:
        for f in lst:
            gfg.push_back(f)
    return gfg, priors, dyn, obs


def _obs_bias_columns(ls: LinearSystem, layout: KeyLayout, order, sd):
    """The whitened bias part of the observations in B-space as slots (one
    tracking parameter per slot and row): the B-space column of each slot
    (M, s; -1: none) and its whitened value (M, s; 0 for none).
    :attr:`.chain.ChainSystem.obs_g` forms the dense (M, n_b) rows from them."""
    ng = ls.n_guidance
    sig = ls.prior_sigma
    g_idx = ls.obs_g_idx[order]
    slots = np.full(g_idx.shape, -1, dtype=np.int64)
    vals = np.zeros(g_idx.shape)
    if order.size and ls.n_tracking:
        tcols = np.array([layout.b_index[ng + j] for j in range(ls.n_tracking)], dtype=np.int64)
        g_val = ls.obs_g_val[order]
        for slot in range(g_idx.shape[1]):
            rows = np.nonzero(g_idx[:, slot] >= 0)[0]
            j = g_idx[rows, slot]
            vals[rows, slot] = g_val[rows, slot] * sig[ng + j] / sd[rows]
            slots[rows, slot] = tcols[j]
    return vals, slots


def chain_system(ls: LinearSystem, layout: KeyLayout, dyn_residual=None, obs_residual=None,
                 prior_residual=None, x0_residual=None, prior_scale=None) -> ChainSystem:
    """The arrays of the linear graph (scaled units, B-space of ``layout``)."""
    ng = ls.n_guidance
    sig = ls.prior_sigma
    bidx = layout.b_index
    k_ep = ls.n_epochs
    g_cols = np.array([bidx[i] for i in range(ng)], dtype=int)
    gu = ls.phi_u[:, :, :ng] * sig[:ng] if ng else np.zeros((k_ep - 1, 6, 0))
    c = np.zeros((k_ep - 1, 6)) if dyn_residual is None else -np.asarray(dyn_residual, dtype=float)
    wq = np.array([_whiten(q) for q in ls.q]) if np.any(ls.q) else None
    b0 = np.zeros(6) if x0_residual is None else -np.asarray(x0_residual, dtype=float)
    w0 = None
    if np.any(ls.p0_x):
        w0 = _whiten(ls.p0_x, "the initial-state covariance P0",
                     "give initial_position_sigma_m and initial_velocity_sigma_m_s both > 0 or both 0")
    order_b = sorted((i for b in layout.estimated for i in b.params), key=lambda i: bidx[i])
    ps = np.ones(len(order_b)) if prior_scale is None else np.asarray(prior_scale, dtype=float)[order_b]
    pr = np.zeros(len(order_b)) if prior_residual is None else -np.asarray(prior_residual)[order_b]
    order = np.argsort(ls.obs_epoch, kind="stable")
    sd = np.sqrt(ls.obs_r[order])
    rhs = (np.zeros(order.size) if obs_residual is None
           else -np.asarray(obs_residual, dtype=float)[order] / sd)
    labels = [None] * layout.n_b
    for i, bi in bidx.items():
        labels[bi] = ls.params[i].label
    vals, slots = _obs_bias_columns(ls, layout, order, sd)
    return ChainSystem(
        n_epochs=k_ep, n_b=layout.n_b, n_be=layout.n_b_est, phi=ls.phi, gu=gu, g_cols=g_cols, c=c,
        wq=wq, b0=b0, w0=w0, prior_sigma=ps, prior_rhs=pr, obs_epoch=ls.obs_epoch[order],
        obs_h=ls.obs_h[order] / sd[:, None], obs_rhs=rhs, labels=tuple(labels),
        obs_slots=slots, obs_slot_val=vals)
