"""Rows of a reconstruction beyond the radar's scalar model (:mod:`.reconstruct`): GNSS fixes as
whitened rows (:func:`fix_model`), the clock term of rate observables (:func:`accel_li`), the
telemetry quantisation in velocity observables (:func:`velocity_quantisation`), the receivers'
bias parameters and the measurement-bias code of every row (docs/design.md, "Range rate and
GNSS fixes")."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..data.flight import Flight
from ..data.report_tables import station_by_number
from ..model.cases import Case
from ..model.gnss import receiver_params
from ..model.parameters import SIGMA_CONVENTION_FACTOR
from ..physics.gravity import gravity
from ..physics.observables import FIX_BIAS_TYPES, FIX_KINDS, KINDS, observe_fix
from .linear_system import fill_fix_columns


def receiver_bias_params(case: Case, flight: Flight, receivers=()) -> tuple:
    """Bias parameters of the flight's GNSS receivers that ``receivers`` give prior sigmas
    for (matched by identifier, renumbered as the flight numbers them)."""
    known = {r[0]: n for n, r in flight.receivers.items()}
    mine = [replace(rc, number=known[rc.ident]) for rc in receivers if rc.ident in known]
    conv = SIGMA_CONVENTION_FACTOR[case.sigma_convention]
    return tuple(receiver_params(mine, conv * case.tracking_sigma_factor))


def own_codes(flight: Flight) -> np.ndarray:
    """Measurement-bias code of every row (the x-axis bias of a GNSS fix's rows)."""
    et = np.array([FIX_BIAS_TYPES[k][0] if k in FIX_KINDS else KINDS[k][0] for k in flight.radar_kind],
                  dtype=int)
    return flight.radar_station * 100 + et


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
