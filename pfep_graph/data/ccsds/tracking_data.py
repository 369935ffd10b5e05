"""Scalar radar measurements as read from or written to a TDM (:class:`TrackingData`)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TDM_KINDS = ("range", "azimuth", "elevation", "range_rate")
MAX_RANGE_RATE_M_S = 2.0e4        # |range rate| a TDM record may give (20 km/s)
_QUALITIES = ("RAW", "VALIDATED", "DEGRADED")


@dataclass(frozen=True)
class TrackingData:
    """Scalar radar measurements, one row each, time along axis 0.

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Time tag, s from the reference epoch (liftoff). :func:`read_tdm` returns rows sorted by
        time (stable: file order among equal times).
    station : array_like of str, shape (N,)
        TDM participant name of the ground station that made the measurement.
    station_number : array_like of int, shape (N,)
        pfep-graph station number >= 1 (1-9 the report's radars, 10 on a flight's own
        stations; the same name always carries the same number).
    kind : array_like of str, shape (N,)
        ``"range"``, ``"azimuth"``, ``"elevation"`` or ``"range_rate"`` (:data:`TDM_KINDS`).
    value : array_like of float, shape (N,)
        One-way range in m (> 0), azimuth in rad (any value on input; :func:`read_tdm`
        returns [0, 2 pi)), elevation in rad in [-pi/2, pi/2], range rate in m/s (the time
        derivative of the one-way range, positive receding; |value| <= 20 km/s).
    quality : array_like of str, shape (N,), optional
        TDM DATA_QUALITY of the segment, ``"RAW"`` (default), ``"VALIDATED"`` or
        ``"DEGRADED"``. Kept, not acted on: the caller decides.
    warnings : tuple of str
        What the reader ignored, applied or found degraded.
    meta : tuple of dict
        One dict per TDM segment: metadata keywords as read (``"keywords"``), their line
        numbers, the station, record counts and the corrections added.
    """

    t_s: np.ndarray
    station: np.ndarray
    station_number: np.ndarray
    kind: np.ndarray
    value: np.ndarray
    quality: np.ndarray | None = None
    warnings: tuple = ()
    meta: tuple = ()

    def __post_init__(self):
        t = np.array(self.t_s, dtype=float)
        if t.ndim != 1:
            raise ValueError(f"TrackingData.t_s must have shape (N,); got {t.shape}")
        n = t.size

        def column(name, raw, dtype):
            a = np.array(raw, dtype=dtype)
            if a.shape != (n,):
                raise ValueError(f"TrackingData.{name} must have shape (N,) = ({n},) like t_s; "
                                 f"got {a.shape}")
            return a

        station = column("station", self.station, str)
        raw_number = np.asarray(self.station_number)
        if raw_number.dtype.kind == "f" and np.any(raw_number != np.round(raw_number)):
            raise ValueError("TrackingData.station_number must hold integers >= 1")
        number = column("station_number", self.station_number, np.int64)
        kind = column("kind", self.kind, str)
        value = column("value", self.value, float)
        quality = column("quality", ["RAW"] * n if self.quality is None else self.quality, str)
        if not np.all(np.isfinite(t)):
            raise ValueError(f"TrackingData.t_s must be finite; row {int(np.argmin(np.isfinite(t)))} is not")
        if not np.all(np.isfinite(value)):
            raise ValueError("TrackingData.value must be finite; row "
                             f"{int(np.argmin(np.isfinite(value)))} is not")
        kind_l, quality_l, number_l = kind.tolist(), quality.tolist(), number.tolist()
        for i in range(n):
            if kind_l[i] not in TDM_KINDS:
                raise ValueError(f"TrackingData.kind[{i}] = {kind_l[i]!r}; expected one of {TDM_KINDS}")
            if quality_l[i] not in _QUALITIES:
                raise ValueError(f"TrackingData.quality[{i}] = {quality_l[i]!r}; expected one of "
                                 f"{_QUALITIES}")
            if not 1 <= number_l[i]:
                raise ValueError(f"TrackingData.station_number[{i}] = {number_l[i]}; pfep-graph "
                                 "stations are numbered from 1")
            if not station[i].strip():
                raise ValueError(f"TrackingData.station[{i}] is empty; give the TDM participant name")
        rng = kind == "range"
        if np.any(value[rng] <= 0.0):
            i = int(np.flatnonzero(rng & (value <= 0.0))[0])
            raise ValueError(f"TrackingData.value[{i}] = {float(value[i])!r} m is a range <= 0")
        rr = kind == "range_rate"
        if np.any(np.abs(value[rr]) > MAX_RANGE_RATE_M_S):
            i = int(np.flatnonzero(rr & (np.abs(value) > MAX_RANGE_RATE_M_S))[0])
            raise ValueError(f"TrackingData.value[{i}] = {float(value[i])!r} m/s is a range rate beyond "
                             "20 km/s; range rates are in m/s")
        el = kind == "elevation"
        if np.any(np.abs(value[el]) > 0.5 * math.pi):
            i = int(np.flatnonzero(el & (np.abs(value) > 0.5 * math.pi))[0])
            raise ValueError(f"TrackingData.value[{i}] = {float(value[i])!r} rad is an elevation outside "
                             "[-pi/2, pi/2]; angles are in rad")
        by_name, by_number = {}, {}
        for s, k in zip(station.tolist(), number.tolist()):
            if by_name.setdefault(s, k) != k:
                raise ValueError(f"TrackingData: station {s!r} carries numbers {by_name[s]} and {k}")
            if by_number.setdefault(k, s) != s:
                raise ValueError(f"TrackingData: station number {k} is used by {by_number[k]!r} and {s!r}")
        for name, a in (("t_s", t), ("station", station), ("station_number", number), ("kind", kind),
                        ("value", value), ("quality", quality)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "warnings", tuple(str(w) for w in self.warnings))
        object.__setattr__(self, "meta", tuple(self.meta))

    def __len__(self) -> int:
        return int(self.t_s.size)
