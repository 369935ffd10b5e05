"""GNSS fixes in and out of flight files as CSV (docs/schemas.md, "GNSS fixes CSV").

* :func:`flight_with_gnss`: the fixes of a CSV put into a flight file (replacing or adding
  to its ``/gnss``); time tags snap to the telemetry samples within a tolerance (the
  estimators need fix times on the telemetry grid); receivers are named by the CSV's
  identifiers (numbered after the flight's stations and receivers).
* :func:`flight_to_gnss_csv`: a flight's fixes written as that CSV.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..data import gnss_csv
from ..data.flight import FIRST_OWN_NUMBER, Flight, GnssFixes
from ..errors import InputError


def _numbers(flight: Flight, ids) -> dict:
    """Receiver identifier -> number: the flight's own, new ones after every number in use."""
    known = {r[0]: n for n, r in flight.receivers.items()}
    clash = sorted(set(ids) & set(flight.station_ids.values()))
    if clash:
        raise InputError(f"GNSS receiver(s) {clash} carry the identifier of a station of the flight; "
                         "give each receiver an identifier of its own")
    nxt = max([FIRST_OWN_NUMBER - 1, *flight.stations, *flight.receivers]) + 1
    for i in sorted(set(ids) - set(known)):
        known[i] = nxt
        nxt += 1
    return known


def _snap(t_tel, t, path, lines, tol):
    """Telemetry sample of every fix time (InputError naming the line when too far)."""
    if np.any(t < t_tel[0] - tol) or np.any(t > t_tel[-1] + tol):
        i = int(np.argmax((t < t_tel[0] - tol) | (t > t_tel[-1] + tol)))
        raise InputError(f"{path}: line {lines[i]}: fix at t = {t[i]:.6f} s lies outside the telemetry "
                         f"({t_tel[0]}..{t_tel[-1]} s); check the time origin (--epoch0, liftoff)")
    k = np.clip(np.searchsorted(t_tel, t), 1, t_tel.size - 1)
    k = np.where(np.abs(t_tel[k - 1] - t) <= np.abs(t_tel[k] - t), k - 1, k)
    off = np.abs(t_tel[k] - t)
    if np.any(off > tol):
        i = int(np.argmax(off > tol))
        raise InputError(f"{path}: line {lines[i]}: fix at t = {t[i]:.6f} s is {off[i]:.3g} s from the "
                         f"nearest telemetry sample; fix times must lie within {tol} s of one (raise "
                         "--snap or resample the fixes)")
    return k


def flight_with_gnss(flight: Flight, csv_path, epoch0_utc: str | None = None,
                     snap_tolerance_s: float = 1e-3, append: bool = False) -> Flight:
    """A copy of ``flight`` with the GNSS fixes of a CSV (see the module docstring).

    Without ``append`` the flight's fixes are replaced and its ``/truth`` dropped (it
    described the replaced data's flight); with ``append`` both are kept. A fix of the same
    receiver, kind and time as another (in the CSV or, with ``append``, in the flight) is
    refused: counted twice it would shrink the stated uncertainty.
    """
    if isinstance(snap_tolerance_s, bool) or not isinstance(snap_tolerance_s, (int, float)) \
            or not math.isfinite(snap_tolerance_s) or snap_tolerance_s < 0:
        raise InputError(f"--snap {snap_tolerance_s!r}: the largest distance from a fix to a telemetry "
                         "sample must be a finite number of seconds >= 0 (default 0.001)")
    data = gnss_csv.read(csv_path, epoch0_utc)
    t_tel = flight.telemetry.t_s
    k = _snap(t_tel, data.t_s, csv_path, data.line, snap_tolerance_s)
    num = _numbers(flight, data.receiver)
    rcv = np.array([num[r] for r in data.receiver], dtype=np.int64)
    t, kind, val, cov = t_tel[k], data.kind, data.value, data.covariance
    lines = list(data.line)
    old = flight.gnss if append else None
    if old is not None and len(old):
        t = np.concatenate([old.t_s, t])
        rcv = np.concatenate([old.receiver, rcv])
        kind = np.concatenate([old.kind, kind])
        val = np.concatenate([old.value, val])
        cov = np.concatenate([old.covariance, cov])
        lines = ["(in the flight)"] * len(old) + lines
    seen = {}
    for i, key in enumerate(zip(rcv.tolist(), kind.tolist(), np.round(t, 6).tolist())):
        if key in seen:
            rid = {n: r for r, n in num.items()}[key[0]]
            raise InputError(f"{csv_path}: line {lines[i]}: a second {key[1]} fix of {rid} at "
                             f"t = {key[2]} s (first: line {lines[seen[key]]}); give each fix once")
        seen[key] = i
    order = np.lexsort((rcv, t))
    receivers = dict(flight.receivers)
    for r, n in num.items():
        receivers.setdefault(n, (r, r))
    attrs = dict(flight.attrs)
    if epoch0_utc is not None:        # the UTC of liftoff the fixes were converted with
        attrs["epoch0_utc"] = epoch0_utc
    attrs["description"] = (attrs.get("description", "") + f"; GNSS fixes from {csv_path}").strip("; ")
    return replace(flight, gnss=GnssFixes(t[order], rcv[order], np.array(kind)[order], val[order],
                                          cov[order]),
                   receivers=receivers, truth=flight.truth if append else None, attrs=attrs,
                   station_ids=dict(flight.station_ids), station_names=dict(flight.station_names))


def flight_to_gnss_csv(flight: Flight, path) -> int:
    """Write a flight's GNSS fixes as CSV; returns the number of fixes."""
    if flight.n_fixes == 0:
        raise InputError(f"{path}: the flight holds no GNSS fix (/gnss is empty or absent)")
    fx = flight.gnss
    gnss_csv.write(path, fx.t_s, [flight.receivers[int(n)][0] for n in fx.receiver], fx.kind, fx.value,
                   fx.covariance)
    return len(fx)
