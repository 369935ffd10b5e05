"""The information form of a case: who carries the information, and what removing it costs.

With noise-free dynamics (telemetry cases: Q = 0) every state is a linear function of the
parameters theta = (x0 when it is uncertain, guidance sources, tracking biases):
x_j = S_j theta, with S_0 = [I | 0] and S_{j+1} = Phi_j S_j + Phi_u,j E_g (the propagation
of :mod:`.sequential`, accumulated). Observation m is then the row a_m = h_m S_{e(m)} + g_m
over theta, and the posterior information is the dense

    J = Lambda_0 + sum_m a_m^T a_m / r_m = Lambda_0 + sum_k J_k,

one term J_k per group k of observations (a station's observable, docs/design.md,
"Information shares"). From it, without rerunning anything:

* the posterior covariance P = J^-1 of the parameters, and of the final state
  S_N P S_N^T (the filter's and the graph's, a test holds it to 1e-9);
* the **information share** of group k in source i: (P J_k P)_ii / sum_k' (P J_k' P)_ii.
  Since P J P = P, P_ii = (P Lambda_0 P)_ii + sum_k (P J_k P)_ii exactly: each group's term is
  the part of the posterior variance its information fixed (non-negative; the shares sum to 1);
* **leave-one-out**: (J - J_k)^-1, the uncertainty with group k (or a station, or a kind of
  tracking) removed; and the uncertainty with only some groups kept;
* the **consider** (neglect) covariance of a case with neglected parameters, for checks of
  the filter's neglect option and of equivalent observations.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import EstimationError
from .linear_system import LinearSystem


@dataclass
class InformationForm:
    """Dense information form of a noise-free case (see the module docstring).

    ``names`` the theta components (``x0_*`` when x0 is uncertain, then the parameters'
    labels); ``lam0`` (n,) prior information (diagonal); ``rows`` (M, n) observation rows
    a_m over theta, each divided by its sigma; ``s_end`` (6, n) the final-state map;
    ``group`` (M,) the group index of each observation and ``groups`` their (tracker, kind)
    labels.
    """

    ls: LinearSystem
    names: tuple
    lam0: np.ndarray
    rows: np.ndarray
    s_end: np.ndarray
    group: np.ndarray
    groups: tuple
    n_x0: int

    def info(self, keep=None) -> np.ndarray:
        """J over theta from the observations of the groups ``keep`` (default all)."""
        sel = np.ones(self.group.size, bool) if keep is None else np.isin(self.group, list(keep))
        a = self.rows[sel]
        return np.diag(self.lam0) + a.T @ a

    def group_info(self, k: int) -> np.ndarray:
        a = self.rows[self.group == k]
        return a.T @ a

    def covariance(self, keep=None) -> np.ndarray:
        """Posterior covariance of theta (groups ``keep`` only, default all)."""
        return _inverse(self.info(keep))

    def full_covariance(self, keep=None) -> np.ndarray:
        """Covariance of (final state, parameters) in the state order of ``ls``, (n_state, n_state)."""
        p = self.covariance(keep)
        t = np.vstack([self.s_end, np.eye(p.shape[0])[self.n_x0:]])
        return t @ p @ t.T


def _inverse(j: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.diag(j))
    c = j / np.outer(d, d)
    try:
        lc = np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        raise EstimationError("the information matrix is singular: a parameter has neither a "
                              "prior nor information from the observations") from None
    inv = np.linalg.inv(lc)
    return (inv.T @ inv) / np.outer(d, d)


def _group_labels(ls: LinearSystem, tracker_id) -> tuple:
    labels = [(tracker_id(int(s)), str(k)) for s, k in zip(ls.obs_station, ls.obs_kind)]
    uniq = list(dict.fromkeys(labels))
    index = {g: i for i, g in enumerate(uniq)}
    return np.array([index[g] for g in labels], dtype=int), tuple(uniq)


def build(ls: LinearSystem, tracker_id=None) -> InformationForm:
    """The information form of a noise-free case (refused with process noise)."""
    if np.any(ls.q):
        raise EstimationError(f"case {ls.case.name!r} has process noise (telemetry noise or no "
                              "telemetry): its states are not a function of the parameters alone, "
                              "so the information shares and leave-one-out table need a case with "
                              "noise-free telemetry (telemetry_psd_m2_s3 = 0)")
    n_g, n_p = ls.n_guidance, len(ls.params)
    p0 = np.diag(ls.p0_x)
    n_x0 = 6 if np.any(p0 > 0) else 0
    n = n_x0 + n_p
    sig = ls.prior_sigma
    lam0 = np.concatenate([1.0 / p0 if n_x0 else np.zeros(0), 1.0 / sig**2])
    s = np.zeros((6, n))
    if n_x0:
        s[:, :6] = np.eye(6)
    rows = np.zeros((ls.obs_t.size, n))
    full = np.array([ls.obs_row(m) for m in range(ls.obs_t.size)]).reshape(-1, ls.n_state)
    order = np.argsort(ls.obs_epoch, kind="stable")
    bounds = np.searchsorted(ls.obs_epoch[order], np.arange(ls.n_epochs + 1))
    for j in range(ls.n_epochs):
        if j > 0:
            s = ls.phi[j - 1] @ s
            s[:, n_x0:n_x0 + n_g] += ls.phi_u[j - 1]
        idx = order[bounds[j]:bounds[j + 1]]
        if idx.size:
            rows[idx] = full[idx, :6] @ s
            rows[idx, n_x0:] += full[idx, 6:]
    rows /= np.sqrt(ls.obs_r)[:, None]
    tracker_id = tracker_id or (lambda num: str(num))
    group, groups = _group_labels(ls, tracker_id)
    names = tuple([f"x0_{c}" for c in ("x", "y", "z", "vx", "vy", "vz")][:n_x0]
                  + [p.label for p in ls.params])
    return InformationForm(ls=ls, names=names, lam0=lam0, rows=rows, s_end=s, group=group,
                           groups=groups, n_x0=n_x0)


NO_INFORMATION = 1e-6      # data's share of a component's posterior variance below which it has none


def shares(form: InformationForm) -> np.ndarray:
    """Information share (G, n_theta) of each group in each theta component.

    Columns sum to 1 where the observations carry information, and are 0 where the data's
    part of the posterior variance, sum_k (P J_k P)_ii / P_ii, is below :data:`NO_INFORMATION`
    (the posterior equals the prior: a share there would be noise divided by noise)."""
    p = form.covariance()
    out = np.zeros((len(form.groups), p.shape[0]))
    for k in range(len(form.groups)):
        a = form.rows[form.group == k] @ p          # (m_k, n): rows of a_m P
        out[k] = np.sum(a * a, axis=0)              # diag(P J_k P)
    tot = out.sum(axis=0)
    informed = tot > NO_INFORMATION * np.diag(p)
    return np.divide(out, tot, out=np.zeros_like(out), where=informed)


def consider_covariance(ls: LinearSystem, tracker_id=None) -> np.ndarray:
    """The total covariance (final state, parameters) of a case with neglected parameters,
    from the dense information form: the estimated block's P_e = J_ee^-1, the error's
    sensitivity S = -P_e J_en to the neglected ones, P_T = P_e + S D S^T (2-32)."""
    form = build(ls, tracker_id)
    j = form.info()
    neg = np.array([False] * form.n_x0 + [p.neglected for p in ls.params])
    e, nn = np.nonzero(~neg)[0], np.nonzero(neg)[0]
    pe = _inverse(j[np.ix_(e, e)])
    sens = np.zeros((j.shape[0], nn.size))
    sens[e] = -pe @ j[np.ix_(e, nn)]
    sens[nn] = np.eye(nn.size)
    p = np.zeros_like(j)
    p[np.ix_(e, e)] = pe
    d = np.diag(1.0 / form.lam0[nn])
    p += sens @ d @ sens.T
    t = np.vstack([form.s_end, np.eye(j.shape[0])[form.n_x0:]])
    return t @ p @ t.T
