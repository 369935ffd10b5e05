"""The estimation model from the data (issue 10 item 1; docs/design.md, "The estimation model
from the data").

A case with ``tracking_model = "data"`` does not fix its tracking parameters in advance: for
every station present in a flight's data it estimates a bias of each observable that station
reports, the station's location (north, east, up) and its clock (time-tag) bias, since every
observable of a ground station moving relative to the vehicle changes with time (its partial
with respect to the clock is its rate). What a station reports is read from the data
(:func:`observed_channels`), never from a fixed list, so observables and stations added later
slot in; a parameter whose prior sigma is zero or unknown is left out, and the reason is
reported. Every parameter carries the sentence saying why it is estimated.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..data.report_tables import ERROR_TYPES, station_by_number
from ..physics.observables import FIX_KINDS, KINDS
from .cases import Case
from .gnss import receiver_params
from .parameters import SIGMA_CONVENTION_FACTOR, Param, guidance_prior_sigmas, tracking_params

LOCATION_AXES = {7: "north", 8: "east", 9: "up"}
CLOCK_TYPE = 10


def observed_channels(flight) -> dict:
    """Station -> {observable: number of measurements} of a flight's radar data."""
    out: dict = {}
    stations, s_inv = np.unique(np.asarray(flight.radar_station), return_inverse=True)
    kinds, k_inv = np.unique(np.asarray(flight.radar_kind), return_inverse=True)
    codes, n = np.unique(s_inv.reshape(-1) * kinds.size + k_inv.reshape(-1), return_counts=True)
    for c, cnt in zip(codes.tolist(), n.tolist()):          # station order, then observable order
        out.setdefault(int(stations[c // kinds.size]), {})[str(kinds[c % kinds.size])] = int(cnt)
    return out


def _label(station) -> str:
    try:
        return station_by_number(station).label
    except KeyError:
        return f"station {station}"


def _prior_sigma(station, error_type) -> float | None:
    """The station's prior sigma of an error type (SI), None when none is known."""
    try:
        return float(station_by_number(station).bias_sigma(error_type))
    except KeyError:
        return None


def _candidates(station, kinds: dict):
    """(code, reason) of every tracking parameter the data of one station call for. GNSS
    fixes (a receiver on the vehicle, not a ground station: no location, its biases need the
    receiver's priors) call for none here."""
    kinds = {k: n for k, n in kinds.items() if k in KINDS}
    if not kinds:
        return []
    label = _label(station)
    out = []
    for kind in sorted(kinds, key=lambda k: KINDS[k][0]):
        out.append((100 * station + KINDS[kind][0],
                     f"{label} reports {kinds[kind]} {kind} measurements: a bias of each observable "
                     "a station reports"))
    for et, axis in LOCATION_AXES.items():
        out.append((100 * station + et, f"{label}: its location ({axis}) enters every observable of "
                    "the station"))
    out.append((100 * station + CLOCK_TYPE,
                f"{label}: time-tag (clock) bias; its {', '.join(sorted(kinds))} change with time "
                "(the partial is their rate)"))
    return out


def tracking_from_data(case: Case, channels: dict):
    """The tracking parameters a ``tracking_model = "data"`` case estimates
    for the given station -> {observable: count} channels.

    Returns
    -------
    codes : tuple of int
        The Appendix A codes estimated, in code order.
    reasons : dict
        Code -> the sentence saying why it is estimated.
    left_out : list of dict
        ``{"code", "reason"}`` of the parameters the data call for but that
        have no usable prior sigma (zero or unknown): held at zero.
    """
    codes, reasons, left_out = [], {}, []
    for st in sorted(channels):
        for code, why in _candidates(st, channels[st]):
            et = code % 100
            sig = _prior_sigma(st, et)
            if sig is None or sig <= 0.0:
                left_out.append({"code": int(code), "reason": f"{_label(st)} {ERROR_TYPES[et]}: "
                                 f"{'no' if sig is None else 'a zero'} prior sigma in Table 5-2; held "
                                 "at zero (give one in a case file to estimate it)"})
                continue
            codes.append(int(code))
            reasons[int(code)] = why
    return tuple(sorted(codes)), reasons, left_out


def receiver_biases(case: Case, flight, receivers=()):
    """The bias parameters of every GNSS receiver present in a flight's data: a position /
    velocity bias (ECEF x, y, z) of each fix kind the receiver reports, with the prior sigma
    of its error model in ``receivers`` (:class:`.gnss.GnssReceiver`, matched by identifier);
    a receiver without one is held at zero and reported. Returns (params, reasons, left_out)."""
    given = {rc.ident: rc for rc in receivers}
    chans = observed_channels(flight)
    factor = SIGMA_CONVENTION_FACTOR[case.sigma_convention] * case.tracking_sigma_factor
    params, reasons, left_out = [], [], []
    for num in sorted(flight.receivers):
        rid = flight.receivers[num][0]
        kinds = {k: n for k, n in chans.get(num, {}).items() if k in FIX_KINDS}
        if not kinds and flight.gnss is not None:
            ks, n = np.unique(flight.gnss.kind[flight.gnss.receiver == num], return_counts=True)
            kinds = {str(k): int(c) for k, c in zip(ks, n)}
        rc = given.get(rid)
        for kind in sorted(kinds):
            if rc is None or kind not in rc.kinds or rc.bias_sigma(kind) <= 0:
                for et in (19, 20, 21) if kind == "gnss_position" else (22, 23, 24):
                    left_out.append({"code": 100 * num + et, "reason": f"{rid} {ERROR_TYPES[et]}: no prior "
                                     "sigma of the receiver's bias; held at zero (give the receiver's "
                                     "error model: reconstruct(..., receivers=), a mission)"})
                continue
            mine = receiver_params([replace(rc, number=num, kinds=(kind,))], factor)
            params += mine
            reasons += [f"{rid} reports {kinds[kind]} {kind} fixes: a bias of each fix kind a "
                        "receiver reports" for _ in mine]
    return params, reasons, left_out


def estimation_model(case: Case, flight, receivers=()):
    """Every parameter a reconstruction of ``flight`` with ``case`` estimates
    or considers, with why.

    Returns
    -------
    params : tuple of Param
        Guidance sources (program order), then tracking parameters (code
        order) of stations present in the flight, then the biases of its GNSS
        receivers that ``receivers`` give priors for (:func:`receiver_biases`).
    reasons : tuple of str
        One sentence per parameter, aligned with ``params``.
    left_out : list of dict
        Parameters the data call for that are held at zero, with why.
    """
    guidance = guidance_prior_sigmas(case)
    g_reason = [f"platform error source {p.id} ({p.name}) of the platform model of case "
                f"{case.name!r}" + (" (neglected: considered, not estimated)" if p.neglected else "")
                for p in guidance]
    if case.tracking_model == "data":
        codes, why, left_out = tracking_from_data(case, observed_channels(flight))
        tracking = tracking_params(replace(case, tracking=codes, tracking_neglected=(),
                                           tracking_model="case"))
        t_reason = [why[p.id] for p in tracking]
    else:
        tracking = [p for p in tracking_params(case) if p.station in flight.stations]
        t_reason = [f"in the tracking list of case {case.name!r}"
                    + (" (neglected: considered, not estimated)" if p.neglected else "")
                    for p in tracking]
        left_out = []
    r_params, r_reason, r_left = receiver_biases(case, flight, receivers)
    params: tuple[Param, ...] = tuple(guidance) + tuple(tracking) + tuple(r_params)
    return params, tuple(g_reason + t_reason + r_reason), list(left_out) + r_left
