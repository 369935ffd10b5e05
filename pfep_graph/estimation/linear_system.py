"""The linear system of a case: transitions, sensitivities, observation rows.

State order of every matrix (docs/design.md, "Identifiers"): position (3, li), velocity
(3, li), guidance error sources by program number, tracking biases by Appendix A code.
Assembled at the nominal from :func:`pfep_graph.physics.dynamics.propagate_spans` and
:func:`pfep_graph.physics.observables.observe`, the functions the factor graph's factors
call; :func:`assemble` takes the g-sensitive coefficient scale, :func:`.linearize.build`
resolves the case's own.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CaseError
from ..model.cases import Case, stations_for
from ..model.gnss import fix_schedule, receiver_params
from ..model.parameters import (
    SIGMA_CONVENTION_FACTOR,
    coefficient_scale,
    guidance_prior_sigmas,
    initial_state_covariance,
    process_noise_psd,
    tracking_params,
)
from ..model.tracking_schedule import epoch_grid, schedule, station_site
from ..physics.dynamics import propagate_spans
from ..physics.observables import KINDS, observe, observe_fix, whitening

MAX_G = 5   # own bias + 3 location errors + clock


@dataclass
class LinearSystem:
    """Everything the estimators need for one case (see module docstring).

    Epochs j = 0..K at ``t_epoch``; interval j goes from epoch j to j+1.
    ``phi`` (K, 6, 6), ``phi_u`` (K, 6, n_guidance), ``q`` (K, 6, 6) process
    noise (zero without telemetry noise). Observations m = 0..M-1 at epoch
    ``obs_epoch[m]`` (processing order), rows ``obs_h`` (M, 6) on the state
    and sparse ``obs_g_idx`` / ``obs_g_val`` (M, 5) on the tracking
    parameters (index into the tracking block; -1 = none), variance ``obs_r``.

    A GNSS fix (kind ``gnss_position`` / ``gnss_velocity``, station = the
    receiver's number) is three consecutive whitened rows: ``obs_w`` (M, 3)
    holds row c of the fix's whitening matrix W (W C W^T = I) for those rows
    (zeros on scalar rows; None when there is no fix), their ``obs_h`` is
    W H, their bias columns W and their variance 1.
    """

    case: Case
    t_epoch: np.ndarray
    epoch_sample: np.ndarray
    x_nom: np.ndarray
    params: tuple
    phi: np.ndarray
    phi_u: np.ndarray
    q: np.ndarray
    p0_x: np.ndarray
    obs_t: np.ndarray
    obs_epoch: np.ndarray
    obs_station: np.ndarray
    obs_kind: tuple
    obs_code: np.ndarray
    obs_h: np.ndarray
    obs_g_idx: np.ndarray
    obs_g_val: np.ndarray
    obs_r: np.ndarray
    g_sensitive_scale: float = 1.0
    coef_scale: np.ndarray | None = None   # (n_guidance,) effective sensitivity multipliers
    obs_w: np.ndarray | None = None        # (M, 3) whitening rows of GNSS fix rows
    sites: dict | None = None              # station number -> Site of the stations observed

    @property
    def n_epochs(self) -> int:
        return self.t_epoch.size

    @property
    def guidance(self) -> tuple:
        return tuple(p for p in self.params if p.kind == "guidance")

    @property
    def tracking(self) -> tuple:
        return tuple(p for p in self.params if p.kind == "tracking")

    @property
    def n_guidance(self) -> int:
        return len(self.guidance)

    @property
    def n_tracking(self) -> int:
        return len(self.tracking)

    @property
    def n_state(self) -> int:
        return 6 + len(self.params)

    @property
    def prior_sigma(self) -> np.ndarray:
        return np.array([p.sigma for p in self.params])

    @property
    def obs_g_dense(self) -> np.ndarray:
        """G rows over the tracking block, (M, n_tracking)."""
        g = np.zeros((self.obs_t.size, self.n_tracking))
        rows = np.repeat(np.arange(self.obs_t.size), MAX_G)
        idx = self.obs_g_idx.reshape(-1)
        ok = idx >= 0
        np.add.at(g, (rows[ok], idx[ok]), self.obs_g_val.reshape(-1)[ok])
        return g

    def obs_row(self, m: int) -> np.ndarray:
        """Full row h_z (2-25) of observation m over the whole state."""
        row = np.zeros(self.n_state)
        row[:6] = self.obs_h[m]
        off = 6 + self.n_guidance
        for i, v in zip(self.obs_g_idx[m], self.obs_g_val[m]):
            if i >= 0:
                row[off + i] += v
        return row

    def param_index(self, key) -> int:
        """Index (into ``params``) of a program number, code or name."""
        for i, p in enumerate(self.params):
            if p.id == key or p.name == key or str(p.id) == str(key):
                return i
        raise KeyError(f"{key!r} is not in case {self.case.name!r}; its parameters are "
                       f"{', '.join(p.label for p in self.params)}")

    def epoch_index(self, t_s: float) -> int:
        """Index of the epoch at time t (nearest, must be within 1 ms)."""
        j = int(np.argmin(np.abs(self.t_epoch - t_s)))
        if abs(self.t_epoch[j] - t_s) > 1e-3:
            raise KeyError(f"t = {t_s} s is not an epoch of case {self.case.name!r} "
                           f"(epochs every {1.0 / self.case.rate_hz:g} s to {self.t_epoch[-1]} s)")
        return j


def fill_bias_columns(g_idx, g_val, sel, station: int, kind: str, ob, trk_index) -> int:
    """Write the tracking-bias columns of observation rows ``sel`` of one
    station and observable: slot 0 the measurement bias (partial 1), 1-3 the
    station's latitude, longitude and altitude errors (``ob.g_loc``), 4 its
    clock error (``ob.g_clock``), each only if the case has that code
    (``trk_index``: code -> tracking-parameter index). Returns the code of the
    measurement bias."""
    own = 100 * station + KINDS[kind][0]
    if own in trk_index:
        g_idx[sel, 0] = trk_index[own]
        g_val[sel, 0] = 1.0
    for j, ltype in enumerate((7, 8, 9)):
        c = 100 * station + ltype
        if c in trk_index:
            g_idx[sel, 1 + j] = trk_index[c]
            g_val[sel, 1 + j] = ob.g_loc[:, j]
    c = 100 * station + 10
    if c in trk_index:
        g_idx[sel, 4] = trk_index[c]
        g_val[sel, 4] = ob.g_clock
    return own


def fill_fix_columns(g_idx, g_val, sel, receiver: int, kind: str, w_rows, g_clock, trk_index) -> int:
    """Bias columns of the whitened rows ``sel`` of GNSS fixes of one receiver: slots 0-2
    the receiver bias (x, y, z; partial ``w_rows`` (n, 3), the whitening rows), slot 4 its
    clock (``w_rows . g_clock``), each only if the case has that code. Returns the code of
    the x bias."""
    from ..physics.observables import FIX_BIAS_TYPES

    codes = [100 * receiver + et for et in FIX_BIAS_TYPES[kind]]
    for j, c in enumerate(codes):
        if c in trk_index:
            g_idx[sel, j] = trk_index[c]
            g_val[sel, j] = w_rows[:, j]
    c = 100 * receiver + 10
    if c in trk_index and g_clock is not None:
        g_idx[sel, 4] = trk_index[c]
        g_val[sel, 4] = np.sum(w_rows * g_clock, axis=1)
    return codes[0]


def whitened_fix_rows(fix, w):
    """Whitened rows of F fixes: ``fix`` a :class:`FixObservation` with partials, ``w``
    (F, 3, 3) whitening matrices. Returns (h (3F, 6), w_rows (3F, 3), g_clock (3F, 3) or
    None), rows ordered fix by fix, component 0, 1, 2."""
    h = np.einsum("fij,fjk->fik", w, fix.h).reshape(-1, 6)
    w_rows = w.reshape(-1, 3)
    g_clock = None if fix.g_clock is None else np.repeat(fix.g_clock, 3, axis=0)
    return h, w_rows, g_clock


def _fix_rows(receivers, nom, ep, sigma_factor: float, trk_index: dict):
    """The GNSS fixes of ``receivers`` at epochs ``ep`` as whitened scalar rows:
    (t, epoch, receiver, kinds, h, g_idx, g_val, code, r, w_rows)."""
    fs = fix_schedule(nom, receivers, ep)
    n = 3 * len(fs)
    h = np.zeros((n, 6))
    g_idx = -np.ones((n, MAX_G), dtype=int)
    g_val = np.zeros((n, MAX_G))
    code = np.zeros(n, dtype=int)
    w_all = np.zeros((n, 3))
    kinds = np.array(fs.kind, dtype=object)
    for rc in receivers:
        for kind in rc.kinds:
            sel = np.nonzero((fs.receiver == rc.number) & (kinds == kind))[0]
            if sel.size == 0:
                continue
            ob = observe_fix(kind, fs.t_s[sel], nom.x_li[fs.sample[sel]], nom.frame)
            w = whitening(fs.cov[sel] * sigma_factor**2)
            rows = (3 * sel[:, None] + np.arange(3)[None]).reshape(-1)
            h[rows], w_all[rows], gc = whitened_fix_rows(ob, w)
            code[rows] = fill_fix_columns(g_idx, g_val, rows, int(rc.number), kind, w_all[rows], gc,
                                          trk_index)
    rep = lambda a: np.repeat(np.asarray(a), 3)  # noqa: E731
    return (rep(fs.t_s), rep(fs.epoch), rep(fs.receiver), tuple(np.repeat(np.array(fs.kind, dtype=object), 3)),
            h, g_idx, g_val, code, np.ones(n), w_all)


def _radar_rows(case, nom, stations, ep, trk_index):
    """The scheduled radar observations: (schedule, h, g_idx, g_val, code)."""
    try:
        sch = schedule(nom, stations, case.rate_hz, tuple(k for k in case.observables if k in KINDS),
                       case.elevation_mask_deg, epochs=ep)
    except ValueError as exc:
        raise CaseError(f"case {case.name!r}: {exc}") from None
    m = len(sch)
    obs_h = np.zeros((m, 6))
    g_idx = -np.ones((m, MAX_G), dtype=int)
    g_val = np.zeros((m, MAX_G))
    code = np.zeros(m, dtype=int)
    kinds = np.array(sch.kind, dtype=object)
    for st in stations:
        site = station_site(st)
        for kind in case.observables:
            sel = np.nonzero((sch.station == st.number) & (kinds == kind))[0]
            if sel.size == 0:
                continue
            ob = observe(kind, sch.t_s[sel], nom.x_li[sch.sample[sel]], site, nom.frame)
            obs_h[sel] = ob.h
            code[sel] = fill_bias_columns(g_idx, g_val, sel, st.number, kind, ob, trk_index)
    return sch, obs_h, g_idx, g_val, code


def assemble(case: Case, nom, g_scale: float, epochs=None, stations=None,
             receivers=()) -> LinearSystem:
    """Linearise a case at the nominal ascent, with the coefficients of the
    g-sensitive sources scaled by ``g_scale`` (:func:`.linearize.build`
    resolves the case's own scale).

    ``epochs`` (optional) are the nominal-grid indices of the epochs (default:
    every 1 / rate_hz from liftoff, and the end). ``stations`` (optional)
    replace the case's bundled radars (station objects as
    :func:`.model.tracking_schedule.schedule` takes, e.g. a mission's, which may
    report range rate); ``receivers`` (:class:`.model.gnss.GnssReceiver`) add GNSS
    fixes and their bias parameters (after the case's tracking codes).
    """
    stations = stations_for(case) if stations is None else tuple(stations)
    clash = {int(s.number) for s in stations} & {int(r.number) for r in receivers}
    if clash:
        raise CaseError(f"case {case.name!r}: number(s) {sorted(clash)} name both a station and a "
                        "GNSS receiver; give each receiver a number of its own")
    conv = SIGMA_CONVENTION_FACTOR[case.sigma_convention]
    trk_factor = conv * case.tracking_sigma_factor
    params = (tuple(guidance_prior_sigmas(case)) + tuple(tracking_params(case, stations))
              + tuple(receiver_params(receivers, trk_factor)))
    ep = epoch_grid(nom, case.rate_hz) if epochs is None else np.asarray(epochs)
    programs = tuple(case.guidance)
    coef = coefficient_scale(case, g_scale)
    psd = process_noise_psd(case)
    x0 = nom.x_li[ep[:-1]]
    _, phi, phi_u, q = propagate_spans(x0, nom.telemetry, ep[:-1], ep[1:], nom.pole_li,
                                       programs=programs, psd_m2_s3=psd, coef_scale=coef)
    p0 = initial_state_covariance(case)
    trk_index = {p.id: i for i, p in enumerate(q for q in params if q.kind == "tracking")}
    sch, obs_h, g_idx, g_val, code = _radar_rows(case, nom, stations, ep, trk_index)
    rand_f = trk_factor * case.random_sigma_factor
    obs_r = (sch.sigma * rand_f) ** 2
    cols = [sch.t_s, sch.epoch, sch.station, tuple(sch.kind), obs_h, g_idx, g_val, code, obs_r]
    obs_w = None
    if receivers:
        fx = _fix_rows(receivers, nom, ep, rand_f, trk_index)
        order = np.argsort(np.concatenate([sch.t_s, fx[0]]), kind="stable")
        cols = [np.concatenate([a, b])[order] if not isinstance(a, tuple)
                else tuple(np.array(a + b, dtype=object)[order]) for a, b in zip(cols, fx[:9])]
        obs_w = np.concatenate([np.zeros((len(sch), 3)), fx[9]])[order]
    t_o, ep_o, st_o, kind_o, obs_h, g_idx, g_val, code, obs_r = cols
    return LinearSystem(case=case, t_epoch=nom.t_s[ep], epoch_sample=ep, x_nom=nom.x_li[ep],
                        params=params, phi=phi, phi_u=phi_u, q=q, p0_x=p0, obs_t=t_o,
                        obs_epoch=ep_o, obs_station=st_o, obs_kind=tuple(str(k) for k in kind_o),
                        obs_code=code, obs_h=obs_h, obs_g_idx=g_idx, obs_g_val=g_val, obs_r=obs_r,
                        g_sensitive_scale=g_scale, coef_scale=coef, obs_w=obs_w,
                        sites={int(st.number): station_site(st) for st in stations})


# ---------------------------------------------------------------------------
# export
# ---------------------------------------------------------------------------
