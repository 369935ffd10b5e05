"""Tracking geometry: visibility and the observation schedule.

Settled choices (docs/design.md, "Visibility and observations"):

* a radar tracks while the vehicle is above a 3 deg elevation mask and
  within the radar's maximum range (FPS-16 5000 n mi with the vehicle's
  C-band beacon, FPQ-6 / TPQ-18 32 000 n mi; docs/references.md, "Platform and
  tracking facts");
* each visible radar gives one range, one azimuth and one elevation
  measurement per second (report Section 3), processed as three scalar
  observations; another rate or set of observables is a case setting.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..physics.constants import DEG_RAD
from ..physics.frames import enu_R_ecef, enu_to_razel, geodetic_to_ecef
from ..physics.observables import KINDS, Site

ELEVATION_MASK_DEG = 3.0
DEFAULT_KINDS = ("range", "azimuth", "elevation")


def station_site(st) -> Site:
    return Site(st.lat_rad, st.lon_rad, st.h_m)


def station_kinds(st, kinds) -> tuple:
    """The observables a station reports: its own ``observables`` (a mission's
    station) among ``kinds``, else ``kinds``."""
    own = getattr(st, "observables", None)
    return tuple(kinds) if own is None else tuple(k for k in kinds if k in own)


def station_mask_deg(st, mask_deg: float) -> float:
    """A station's elevation mask: its own where the mission gives one, else ``mask_deg``."""
    own = getattr(st, "elevation_mask_deg", None)
    return mask_deg if own is None else own


def random_sigma(st, kind: str) -> float:
    """White-noise sigma (SI) of a radar's observable: the station's own
    ``random_sigma(kind)`` when it has one (a mission's station, which may report
    range rate), else Table 5-2 (range, azimuth, elevation)."""
    own = getattr(st, "random_sigma", None)
    if callable(own):
        return float(own(kind))
    if kind == "range":
        return st.random_range_m
    if kind == "azimuth":
        return st.random_az_rad
    if kind == "elevation":
        return st.random_el_rad
    raise ValueError(f"Table 5-2 gives no random error for {kind!r}; the bundled radars "
                     "measure range, azimuth and elevation")


def visibility_mask(nom, stations, mask_deg: float = ELEVATION_MASK_DEG, samples=None):
    """Boolean (S, N+1) (or (S, len(samples))): station s sees the vehicle at
    nominal sample k: elevation above the mask and range within the radar's
    limit, from the nominal's ECEF track (the same geometry as
    :func:`physics.observables.visible`, which a test checks)."""
    idx = np.arange(nom.t_s.size) if samples is None else np.asarray(samples)
    r = nom.r_ecef_m[idx]
    out = np.zeros((len(stations), idx.size), dtype=bool)
    for i, st in enumerate(stations):
        p = (r - geodetic_to_ecef(st.lat_rad, st.lon_rad, st.h_m)) @ enu_R_ecef(st.lat_rad, st.lon_rad).T
        rng, _, el = enu_to_razel(p)
        out[i] = (el > station_mask_deg(st, mask_deg) * DEG_RAD) & (rng < st.max_range_m)
    return out


def visibility_seconds(nom, stations, mask_deg: float = ELEVATION_MASK_DEG) -> dict:
    """Seconds of track above the mask, by station label."""
    vis = visibility_mask(nom, stations, mask_deg)
    h = np.diff(nom.t_s)
    # an interval counts when the vehicle is visible at both its ends
    sec = ((vis[:, :-1] & vis[:, 1:]) * h[None, :]).sum(axis=1)
    return {st.label: float(round(s, 6)) for st, s in zip(stations, sec)}


def epoch_grid(nom, rate_hz: float) -> np.ndarray:
    """Indices into the nominal grid of the estimation epochs.

    Epochs every 1 / rate_hz seconds from liftoff on the telemetry grid, and
    the final time. ``rate_hz`` must divide the telemetry rate (10 Hz).
    """
    h0 = float(nom.t_s[1] - nom.t_s[0])
    step = 1.0 / rate_hz / h0
    if rate_hz <= 0 or abs(step - round(step)) > 1e-9:
        raise ValueError(f"observation rate {rate_hz} Hz must divide the telemetry rate "
                         f"{1.0 / h0:g} Hz (e.g. 0.5, 1, 2, 5, 10)")
    step = int(round(step))
    n = nom.t_s.size - 1
    idx = list(range(0, n + 1, step))
    if idx[-1] != n:
        idx.append(n)
    return np.array(idx)


@dataclass(frozen=True)
class Schedule:
    """Scalar observations, in processing order (time, then station, kind).

    ``epoch`` indexes the epoch grid, ``sample`` the nominal grid.
    """

    t_s: np.ndarray
    epoch: np.ndarray
    sample: np.ndarray
    station: np.ndarray
    kind: tuple
    sigma: np.ndarray

    def __len__(self):
        return self.t_s.size


def station_kinds(st, kinds) -> tuple:
    """The observables a station reports: its own ``observables`` (a mission's
    station) among ``kinds``, else ``kinds``."""
    own = getattr(st, "observables", None)
    return tuple(kinds) if own is None else tuple(k for k in kinds if k in own)


def schedule(nom, stations, rate_hz: float = 1.0, kinds=DEFAULT_KINDS,
             mask_deg: float = ELEVATION_MASK_DEG, epochs=None,
             t_min_s: float = 0.0, t_max_s: float | None = None) -> Schedule:
    """Observation schedule: every epoch (except liftoff and a final epoch off
    the rate grid) at which a station sees the vehicle, ``kinds`` each (those
    of ``kinds`` the station reports, :func:`station_kinds`)."""
    for k in kinds:
        if k not in KINDS:
            raise ValueError(f"unknown observable {k!r}; choose from {', '.join(KINDS)}")
        if stations and not any(station_kinds(st, (k,)) for st in stations):
            raise ValueError(f"observable {k!r}: none of the stations "
                             f"({', '.join(st.label for st in stations)}) reports it; give "
                             "stations that do (a mission's, with its random sigma) or leave it out")
    ep = epoch_grid(nom, rate_hz) if epochs is None else np.asarray(epochs)
    vis = visibility_mask(nom, stations, mask_deg, samples=ep)
    period = 1.0 / rate_hz
    t_max = nom.t_s[-1] if t_max_s is None else t_max_s
    rows = []
    for j, k in enumerate(ep):
        t = nom.t_s[k]
        on_cadence = abs(t / period - round(t / period)) < 1e-6
        if k == 0 or not on_cadence or t < t_min_s or t > t_max + 1e-9:
            continue
        for i, st in enumerate(stations):
            if vis[i, j]:
                for kind in station_kinds(st, kinds):
                    rows.append((t, j, k, st.number, kind, random_sigma(st, kind)))
    if not rows:
        return Schedule(np.zeros(0), np.zeros(0, int), np.zeros(0, int), np.zeros(0, int), (), np.zeros(0))
    t, j, k, s, kind, sig = zip(*rows)
    return Schedule(np.array(t), np.array(j), np.array(k), np.array(s), tuple(kind), np.array(sig))
