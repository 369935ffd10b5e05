"""The solved covariance-mode graph and its queries (per error source), and the filtered history."""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from ..linear_system import LinearSystem
from ..sequential import (
    FilterResult,
    equivalent_observation,
    neglected_indices,
    perfect_observation,
)
from ..threads import small_matrix_threads
from . import filtered
from .covariances import Smoothed, _recover_single, recover_covariances
from .elimination import _ill_posed, eliminate, make_eliminate_state
from .keys import STATE_COMPONENTS, KeyLayout, X, block_dims
from .linear_graph import LinearGraph, build_linear_graph


@dataclass
class GraphSolution:
    """A solved covariance-mode graph: every query is per error source."""

    ls: LinearSystem
    layout: KeyLayout
    smoothed: Smoothed
    lg: LinearGraph | None = None
    bn: object = None
    timings: dict = field(default_factory=dict)

    # --- conversions --------------------------------------------------------
    @property
    def _scale_b(self):
        """Prior sigma of each B-space component (SI)."""
        s = np.zeros(self.layout.n_b)
        for i, bi in self.layout.b_index.items():
            s[bi] = self.ls.prior_sigma[i]
        return s

    def _perm(self):
        """B-space index of each ls parameter."""
        return np.array([self.layout.b_index[i] for i in range(len(self.ls.params))], dtype=int)

    def full_covariance(self, epoch: int = -1) -> np.ndarray:
        """Joint covariance (SI, ls state order) of x_k and every parameter."""
        k = self.ls.n_epochs - 1 if epoch == -1 else int(epoch)
        sm = self.smoothed
        perm = self._perm()
        sig = self.ls.prior_sigma
        n = self.ls.n_state
        p = np.zeros((n, n))
        p[:6, :6] = sm.p_x[k]
        p[:6, 6:] = sm.c_xb[k][:, perm] * sig
        p[6:, :6] = p[:6, 6:].T
        p[6:, 6:] = sm.p_bb[np.ix_(perm, perm)] * np.outer(sig, sig)
        return p

    def joint_bias_covariance(self) -> np.ndarray:
        """Joint covariance (SI, ls parameter order) of all biases."""
        perm = self._perm()
        sig = self.ls.prior_sigma
        return self.smoothed.p_bb[np.ix_(perm, perm)] * np.outer(sig, sig)

    def marginal(self, key, epoch: int = -1) -> float:
        """Standard deviation (SI) of one error source, tracking bias, or
        state component ('x', 'y', 'z', 'vx', 'vy', 'vz') at an epoch."""
        return float(np.sqrt(self.joint([key], epoch)[0, 0]))

    def joint(self, keys, epoch: int = -1) -> np.ndarray:
        """Joint marginal covariance (SI) of any set of sources / state components."""
        idx = self.indices(keys)
        p = self.full_covariance(epoch)
        return p[np.ix_(idx, idx)]

    def history(self, output_epochs=()) -> FilterResult:
        """The smoothed history in the filter's result format (sigmas of the
        state and of every source at every epoch; full P at the end and at
        ``output_epochs``)."""
        sm = self.smoothed
        perm = self._perm()
        sig_p = self.ls.prior_sigma
        diag_b = np.sqrt(np.maximum(np.diag(sm.p_bb)[perm], 0.0)) * sig_p
        k_ep = self.ls.n_epochs
        sigma = np.empty((k_ep, self.ls.n_state))
        sigma[:, :6] = np.sqrt(np.maximum(np.diagonal(sm.p_x, axis1=1, axis2=2), 0.0))
        sigma[:, 6:] = diag_b
        p_full = {j: self.full_covariance(j) for j in set(output_epochs) | {k_ep - 1}}
        return FilterResult(ls=self.ls, sigma=sigma, p_xx=sm.p_x.copy(), p_full=p_full,
                            info={"estimator": "graph (smoothed)"})

    def error_budget(self, epoch: int = -1) -> dict:
        """Each source's share of the position and velocity uncertainty at
        an epoch: |Cov(x, b_j)| / sigma_j over position and over velocity
        (Tables 5-1, 5-3 in the smoothed sense)."""
        p = self.full_covariance(epoch)
        out = {}
        for i, par in enumerate(self.ls.params):
            s = np.sqrt(p[6 + i, 6 + i])
            col = p[:6, 6 + i] / s if s > 0 else np.zeros(6)
            out[par.label] = {"rmspp_m": float(np.linalg.norm(col[:3])),
                              "rmsvp_m_s": float(np.linalg.norm(col[3:]))}
        return out

    # --- equivalent and perfect observations -----------------------------------
    def equivalent_sweep(self, sources, ks, epoch: int = -1) -> dict:
        """Final covariances for many (source, k) from this one solve:
        rank-one updates of the joint marginal (2-38), no rebuild."""
        p = self.full_covariance(epoch)
        neg = neglected_indices(self.ls)
        out = {}
        for key in sources:
            i = 6 + self.ls.param_index(key)
            p0 = self.ls.params[i - 6].sigma ** 2
            for k in ks:
                out[(key, float(k))] = equivalent_observation(p, i, p0, float(k), neg)
        return out

    def perfect(self, keys, epoch: int = -1) -> np.ndarray:
        """Covariance after perfect observations of sources / state components."""
        return perfect_observation(self.full_covariance(epoch), self.indices(keys))

    def indices(self, keys) -> list:
        """Full-state indices of sources / tracking codes / state components."""
        return [STATE_COMPONENTS.index(k) if k in STATE_COMPONENTS else 6 + self.ls.param_index(k)
                for k in keys]

    # --- the filtered history (the graph cut at every epoch) -------------------
    def filtered_history(self, output_epochs=()) -> FilterResult:
        """Filtered covariances: at each epoch k the marginal of the graph cut
        at k (only factors up to k), one update per epoch (:mod:`.filtered`;
        by GTSAM partial eliminations if the GaussianFactorGraph was changed)."""
        if self.lg is None:
            raise ValueError("solve with keep_graph=True to compute the filtered history")
        return _filtered(self.ls, self.lg, output_epochs)


def filtered_covariance(ls: LinearSystem, output_epochs=(), prior_scale=None) -> FilterResult:
    """The graph's filtered history (the graph cut at every epoch, as the
    real-time filter sees it) straight from the linear system, without the
    smoothed solve: one update per epoch (:mod:`.filtered`)."""
    with small_matrix_threads():
        layout = KeyLayout(ls, per_station=False)
        lg = build_linear_graph(ls, layout, prior_scale=prior_scale)
        return _filtered(ls, lg, output_epochs)


def _filtered(ls, lg: LinearGraph, output_epochs=()):
    """The filtered history from the arrays, or by GTSAM partial
    eliminations when the GaussianFactorGraph was changed."""
    if not lg.pristine:
        with small_matrix_threads():
            return _filtered_gtsam(ls, lg, output_epochs)
    layout = lg.layout
    with small_matrix_threads():
        fh = filtered.filtered_history(lg.system, output_epochs)
    perm = np.array([layout.b_index[i] for i in range(len(ls.params))], dtype=int)
    sig_p = ls.prior_sigma
    scale = np.concatenate([np.ones(6), sig_p])
    full_perm = np.concatenate([np.arange(6), 6 + perm])
    sigma = np.empty((ls.n_epochs, ls.n_state))
    sigma[:, :6] = np.sqrt(np.maximum(np.diagonal(fh.p_x, axis1=1, axis2=2), 0.0))
    sigma[:, 6:] = np.sqrt(np.maximum(fh.var_b[:, perm], 0.0)) * sig_p
    p_full = {k: j[np.ix_(full_perm, full_perm)] * np.outer(scale, scale) for k, j in fh.joint.items()}
    return FilterResult(ls=ls, sigma=sigma, p_xx=fh.p_x, p_full=p_full,
                        info={"estimator": "graph (filtered)"})


def _filtered_gtsam(ls, lg: LinearGraph, output_epochs=()):
    """The filtered history by a forward pass of GTSAM partial eliminations."""
    layout = lg.layout
    k_ep = ls.n_epochs
    n = ls.n_state
    running = gtsam.GaussianFactorGraph()
    for f in lg.prior_factors:
        running.push_back(f)
    for f in lg.obs_factors[0]:
        running.push_back(f)
    sigma = np.zeros((k_ep, n))
    p_xx = np.zeros((k_ep, 6, 6))
    p_full = {}
    outs = set(output_epochs) | {k_ep - 1}
    perm = np.array([layout.b_index[i] for i in range(len(ls.params))], dtype=int)
    sig_p = ls.prior_sigma
    est_keys = [b.key for b in layout.estimated]
    eliminate_state = make_eliminate_state(block_dims(layout))
    for k in range(k_ep):
        # covariance of (x_k, biases) given the data up to k
        o = gtsam.Ordering()
        o.push_back(X(k))
        for key in est_keys:
            o.push_back(key)
        try:
            if layout.neglected:
                bn, _ = running.eliminatePartialSequential(o, eliminate_state)
            else:
                bn = running.eliminateSequential(o, eliminate_state)
        except RuntimeError as exc:
            raise _ill_posed(exc, ls, layout) from None
        sm = _recover_single(bn, layout, X(k))
        p = np.zeros((n, n))
        p[:6, :6] = sm[0]
        p[:6, 6:] = sm[1][:, perm] * sig_p
        p[6:, :6] = p[:6, 6:].T
        p[6:, 6:] = sm[2][np.ix_(perm, perm)] * np.outer(sig_p, sig_p)
        sigma[k] = np.sqrt(np.maximum(np.diag(p), 0.0))
        p_xx[k] = p[:6, :6]
        if k in outs:
            p_full[k] = p
        if k == k_ep - 1:
            break
        running.push_back(lg.dyn_factors[k])
        for f in lg.obs_factors[k + 1]:
            running.push_back(f)
        oo = gtsam.Ordering()
        oo.push_back(X(k))
        try:
            _, running = running.eliminatePartialSequential(oo, eliminate_state)
        except RuntimeError as exc:
            raise _ill_posed(exc, ls, layout) from None
    return FilterResult(ls=ls, sigma=sigma, p_xx=p_xx, p_full=p_full,
                        info={"estimator": "graph (filtered)"})


def solve_covariance(ls: LinearSystem, keep_graph: bool = True, prior_scale=None,
                     per_station: bool = False) -> GraphSolution:
    """Covariance mode: build the graph at the nominal, eliminate, recover
    every epoch's smoothed marginal and the joint of all biases."""
    import time
    t0 = time.perf_counter()
    with small_matrix_threads():
        layout = KeyLayout(ls, per_station=per_station)
        lg = build_linear_graph(ls, layout, prior_scale=prior_scale)
        t1 = time.perf_counter()
        bn = eliminate(lg, ls)
        t2 = time.perf_counter()
        sm = recover_covariances(bn, ls, layout)
        t3 = time.perf_counter()
    return GraphSolution(ls=ls, layout=layout, smoothed=sm, lg=lg if keep_graph else None,
                         bn=bn if keep_graph else None,
                         timings={"build_s": t1 - t0, "eliminate_s": t2 - t1, "recover_s": t3 - t2})
