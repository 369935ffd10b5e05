"""The measurement rows of a reconstruction (:mod:`.reconstruct`): the radar model of every
row at the current estimate (:func:`radar_model`, :class:`RadarGroups`), GNSS fixes as
whitened rows (:func:`fix_model`), the clock term of rate observables (:func:`accel_li`), the
telemetry quantisation in velocity observables (:func:`velocity_quantisation`) and the
measurement-bias code of every row (docs/design.md, "Range rate and
GNSS fixes")."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..data.flight import Flight
from ..data.report_tables import station_by_number
from ..physics.gravity import gravity
from ..physics.observables import (
    ANGLE_KINDS,
    FIX_BIAS_TYPES,
    FIX_KINDS,
    KINDS,
    Site,
    StationGeometry,
    observe,
    observe_fix,
    wrap_angle,
)
from .linear_system import MAX_G, fill_bias_columns, fill_fix_columns


def channel_kinds(flight: Flight) -> np.ndarray:
    """The observable of every row as the model-adequacy tests see channels: a GNSS fix's
    rows as ``gnss_position:c`` / ``gnss_velocity:c``, c = 0, 1, 2 its whitened component
    (row c of W = L^-1 ends in column c), so each component is a channel of its own;
    the radar's rows as their kind."""
    kind = np.asarray(flight.radar_kind).astype(object)
    if flight.radar_w is None:
        return kind.astype(str)
    fix = np.isin(kind.astype(str), FIX_KINDS)
    comp = np.array([int(np.max(np.nonzero(w)[0])) if f else 0 for w, f in zip(flight.radar_w, fix)])
    kind[fix] = [f"{k}:{c}" for k, c in zip(kind[fix], comp[fix])]
    return kind.astype(str)


def own_codes(flight: Flight) -> np.ndarray:
    """Measurement-bias code of every row (the x-axis bias of a GNSS fix's rows)."""
    kinds, inv = np.unique(np.asarray(flight.radar_kind), return_inverse=True)
    et = np.array([FIX_BIAS_TYPES[k][0] if k in FIX_KINDS else KINDS[k][0] for k in kinds.tolist()],
                  dtype=int)
    return flight.radar_station * 100 + et[inv.reshape(-1)]


def velocity_quantisation(flight: Flight) -> Flight:
    """The flight with the telemetry quantisation in the random error of its velocity
    observables: the velocity integrated from quantised increments is off by that sample's
    rounding error (uniform over one pulse q: variance q^2 / 12 per axis, independent from
    sample to sample, see :func:`quantisation_covariance`), which the dynamics factors do
    not carry. A range rate (velocity partial: the unit line of sight) gets sigma^2 + q^2 /
    12, a GNSS velocity fix C + q^2 / 12 I; position-type observables see only the
    integrated error (variance t h q^2 / 12, centimetres), left out. Measured on a
    simulated flight (q = 0.05 m/s, range-rate sigma 0.02 m/s): normalised range-rate RMS
    1.2 without the term, 0.97 with it (1.0 with q = 0)."""
    q = float(flight.quantum_m_s)
    if q <= 0:
        return flight
    v = q * q / 12.0
    sig = flight.radar_sigma.copy()
    rr = flight.radar_kind == "range_rate"
    sig[rr] = np.sqrt(sig[rr] ** 2 + v)
    gnss = flight.gnss
    if gnss is not None:
        cov = np.array(gnss.covariance, dtype=float)
        cov[gnss.kind == "gnss_velocity"] += v * np.eye(3)
        gnss = replace(gnss, covariance=cov)
    return replace(flight, radar_sigma=sig, gnss=gnss)


def accel_li(flight, x_rows, sel):
    """The vehicle's acceleration (li, (n, 3)) at rows ``sel``: the telemetered sensed
    acceleration of the interval from the row's sample (the last interval at the end) plus
    gravity at the state; the clock partial of a rate observable (a first-order term)."""
    tel = flight.telemetry
    k = np.clip(np.searchsorted(tel.t_s, flight.radar_t_s[sel] - 1e-7), 0, tel.h_s.size - 1)
    return tel.dv_pi_m_s[k] / tel.h_s[k][:, None] + gravity(x_rows[:, :3], flight.frame.pole_li)


def fix_model(flight, x, value, kind, rcv, sel, obs_epoch, frame, groups, trk_index, resid, jac):
    """Whitened residuals (and rows, into ``jac`` = (h_rows, g_idx, g_val)) of the GNSS fix
    rows ``sel`` of receiver ``rcv``: model W (f(x) + b), the bias (and clock) at their
    current values."""
    codes = [100 * rcv + et for et in FIX_BIAS_TYPES[kind]]
    bias = np.array([value(c) for c in codes])
    clock = value(100 * rcv + 10) if 100 * rcv + 10 in trk_index else None
    rate = kind == "gnss_velocity" and clock is not None
    ob = observe_fix(kind, flight.radar_t_s[sel], x[obs_epoch[sel]], frame, bias=bias,
                     clock_s=None if rate else clock, jacobians=jac is not None, ecef_R_li=groups.rot[sel],
                     accel_li_m_s2=accel_li(flight, x[obs_epoch[sel]], sel) if rate else None)
    if rate:
        ob.y = ob.y + ob.g_clock * clock
    w = groups.w[sel]
    resid[sel] = np.sum(w * ob.y, axis=1) - flight.radar_value[sel]
    if jac is not None:
        h_rows, g_idx, g_val = jac
        h_rows[sel] = np.einsum("mi,mij->mj", w, ob.h)
        fill_fix_columns(g_idx, g_val, sel, rcv, kind, w, ob.g_clock, trk_index)


def station_label(flight, num: int) -> str:
    """Readable name of a station or receiver of the flight."""
    if num in flight.receivers:
        return flight.receivers[num][1] or flight.receivers[num][0]
    names = getattr(flight, "station_names", {}) or {}
    return names.get(num) or station_by_number(num).label


class RadarGroups:
    """What the radar model needs that does not change between iterations:
    the measurements of each (station, observable) and the rotation li ->
    ECEF at every radar time (computed once per reconstruction)."""

    def __init__(self, flight, frame):
        self.rot = np.swapaxes(frame.li_R_ecef(flight.radar_t_s), -1, -2)
        self.w = flight.radar_w           # whitening rows of GNSS fix rows (None: no fix)
        kinds, k_inv = np.unique(np.asarray(flight.radar_kind), return_inverse=True)
        stations, s_inv = np.unique(flight.radar_station, return_inverse=True)
        code = s_inv.reshape(-1) * kinds.size + k_inv.reshape(-1)    # station, then observable order
        order = np.argsort(code, kind="stable")
        codes, start = np.unique(code[order], return_index=True)
        self.groups = [(int(stations[c // kinds.size]), str(kinds[c % kinds.size]), order[a:b])
                       for c, a, b in zip(codes.tolist(), start, list(start[1:]) + [order.size])]


def radar_model(flight, x, b, ng, sig, trk_index, obs_epoch, frame, jacobians: bool,
                 groups: RadarGroups | None = None):
    """Model minus measured for every radar measurement at (x, b) (angles
    wrapped to (-pi, pi]) and, with ``jacobians``, the rows of the linear
    system: state partials ``h`` (m, 6) and the bias columns ``g_idx`` /
    ``g_val`` (m, MAX_G) in the tracking-parameter order of ``trk_index``,
    filled as :func:`.linear_system.fill_bias_columns` fills them for the
    covariance analysis (measurement bias, location errors, clock)."""
    groups = groups or RadarGroups(flight, frame)
    m = flight.n_obs
    resid = np.zeros(m)
    if jacobians:
        h_rows = np.zeros((m, 6))
        g_idx = -np.ones((m, MAX_G), dtype=int)
        g_val = np.zeros((m, MAX_G))

    def value(code):          # a tracking parameter's current value (SI), 0 if not in the case
        return b[ng + trk_index[code]] * sig[ng + trk_index[code]] if code in trk_index else 0.0

    shared = (None, None, None)           # (station, times, StationGeometry) of the last group
    for st, kind, sel in groups.groups:
        if kind in FIX_KINDS:
            fix_model(flight, x, value, kind, st, sel, obs_epoch, frame, groups, trk_index, resid,
                       (h_rows, g_idx, g_val) if jacobians else None)
            continue
        site = Site(*flight.stations[st])
        loc = np.array([value(100 * st + lt) for lt in (7, 8, 9)])
        clock = value(100 * st + 10) if 100 * st + 10 in trk_index else None
        rate = KINDS[kind][2] and clock is not None     # a rate's clock term needs the acceleration
        t_sel = flight.radar_t_s[sel]
        if shared[0] != st or not np.array_equal(shared[1], t_sel):   # its observables at the
            x_sel = x[obs_epoch[sel]]                                   # same times share it
            shared = (st, t_sel, StationGeometry(t_sel, x_sel, site, frame, loc_err_m=loc,
                                                 ecef_R_li=groups.rot[sel]))
        ob = observe(kind, t_sel, x_sel, site, frame, loc_err_m=loc,
                     bias=value(100 * st + KINDS[kind][0]), clock_s=None if rate else clock,
                     jacobians=jacobians, geometry=shared[2],
                     accel_li_m_s2=accel_li(flight, x_sel, sel) if rate else None)
        if rate:          # y + y_dot dt; partials at dt = 0 (dt's own terms are second order)
            ob.y = ob.y + ob.g_clock * clock
        r = ob.y - flight.radar_value[sel]
        resid[sel] = wrap_angle(r) if kind in ANGLE_KINDS else r
        if jacobians:
            h_rows[sel] = ob.h
            fill_bias_columns(g_idx, g_val, sel, st, kind, ob, trk_index)
    if jacobians:
        return resid, h_rows, g_idx, g_val
    return resid
