"""CCSDS interchange of flight files: radar data in and out as TDM.

* :func:`flight_with_tdm`: the radar data of a Tracking Data Message put into
  a flight file (replacing or adding to its radar group). Participant names
  map to pfep-graph station numbers (:func:`default_participants`, or the
  caller's map); time tags snap to the telemetry samples within a tolerance
  (the reconstruction needs measurement times on the telemetry grid); the
  random-error sigmas come from the station table (Table 5-2), since a TDM
  carries none, or from ``sigmas`` (the CLI's ``--sigma KIND=VALUE``; range
  rate has no Table 5-2 sigma). A flight's own stations (schema version 2,
  identifiers beyond the report's radars) are TDM participants named by
  their identifier.
* :func:`flight_to_tdm`: a flight's radar data written as a TDM.

The best-estimate trajectory leaves as a CCSDS OEM with covariance from
``pfep-graph reconstruct`` (:func:`.reconstruction_outputs.reconstruction_outputs`).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..data import ccsds
from ..data.flight import Flight, duplicate_message, duplicate_radar
from ..data.report_tables import REPORT_STATION_IDS, load_stations, station_by_number
from ..errors import InputError
from ..model.cases import get_case
from ..model.parameters import SIGMA_CONVENTION_FACTOR
from ..model.tracking_schedule import random_sigma


def participant_name(st) -> str:
    """Default TDM participant name of a bundled station, e.g. CAPE_KENNEDY_FPS-16."""
    return f"{st.name} {st.radar}".upper().replace(" ", "_")


def default_participants(flight: Flight | None = None) -> dict:
    """Participant name -> station number for the bundled radars (also accepts STATION_<n>)
    and, given a flight, its own stations by identifier (and their report identifiers)."""
    out = {}
    for st in load_stations():
        out[participant_name(st)] = st.number
        out[f"STATION_{st.number}"] = st.number
    if flight is not None:
        for n, ident in flight.station_ids.items():
            out.setdefault(ident, n)
    return out


def _participant_of(flight: Flight, n: int) -> str:
    """The TDM participant name of a flight's station number."""
    if n in {s.number for s in load_stations()} and flight.station_ids.get(n, REPORT_STATION_IDS.get(n)) \
            == REPORT_STATION_IDS.get(n):
        return participant_name(station_by_number(n))
    return flight.station_ids[n]


def _check_station_names(names: dict, own=()) -> None:
    """Participant name -> bundled (or the flight's ``own``) station number (InputError naming
    --station otherwise)."""
    known = sorted({s.number for s in load_stations()} | set(own))
    for name, num in names.items():
        if not isinstance(name, str) or not name.strip():
            raise InputError(f"--station {name!r}={num!r}: the participant name is empty; use "
                             "NAME=NUMBER, e.g. MILA=2")
        if isinstance(num, bool) or not isinstance(num, (int, np.integer)) or int(num) not in known:
            raise InputError(f"--station {name}={num!r}: station numbers are {known} (the bundled "
                             "radars, see 'pfep-graph cases' and datasets/stations.csv)")


def _merged_names(station_names: dict | None, extra: dict, flight: Flight | None = None) -> dict:
    """The participant map: ``station_names`` (default: the bundled names and the flight's
    own identifiers) with the user's ``extra`` names replacing any entry that is the same
    participant name."""
    names = default_participants(flight) if station_names is None else dict(station_names)
    own = () if flight is None else tuple(flight.stations)
    _check_station_names(names, own)
    _check_station_names(extra, own)
    keys = {ccsds.participant_key(n) for n in extra}
    return {**{n: v for n, v in names.items() if ccsds.participant_key(n) not in keys}, **extra}


def _check_extra_names_used(extra: dict, data, tdm_path) -> None:
    """Every user-given participant name must be a station of the TDM's records."""
    read = sorted(set(str(s) for s in data.station))
    keys = {ccsds.participant_key(s) for s in read}
    for name, num in extra.items():
        if ccsds.participant_key(name) not in keys:
            raise InputError(f"--station {name}={num}: {tdm_path} has no ground station named "
                             f"{name} (its stations: {', '.join(read) or 'none'}); give the "
                             "PARTICIPANT_n name of a station of the TDM")


def _sigmas(data, conv: float, sigmas: dict | None, tdm_path, flight: Flight) -> np.ndarray:
    """Random-error sigma of every record: ``sigmas[kind]`` (SI, as given), else Table 5-2's
    (times the sigma convention ``conv``), else the flight's own sigma of that station and
    observable (one value); InputError when none has one."""
    sigmas = dict(sigmas or {})
    for k, v in sigmas.items():
        if k not in ccsds.TDM_KINDS or isinstance(v, bool) or not isinstance(v, (int, float)) \
                or not math.isfinite(v) or v <= 0:
            raise InputError(f"--sigma {k}={v!r}: give KIND=SIGMA with KIND one of "
                             f"{', '.join(ccsds.TDM_KINDS)} and SIGMA > 0 in SI (m, rad, m/s)")
    out = np.zeros(len(data))
    for i, (n, kd) in enumerate(zip(data.station_number, data.kind)):
        kd, n = str(kd), int(n)
        if kd in sigmas:
            out[i] = sigmas[kd]
            continue
        try:
            out[i] = random_sigma(station_by_number(n), kd) * conv
            continue
        except (KeyError, ValueError):
            pass
        own = np.unique(flight.radar_sigma[(flight.radar_station == n) & (flight.radar_kind == kd)])
        if own.size != 1:
            raise InputError(f"{tdm_path}: {kd} records of {data.station[i]}: neither Table 5-2 nor "
                             f"the flight gives their random error; give --sigma {kd}=SIGMA (SI: "
                             f"{'m/s' if kd == 'range_rate' else 'm or rad'})")
        out[i] = own[0]
    return out


def flight_with_tdm(flight: Flight, tdm_path, epoch0_utc: str, station_names: dict | None = None,
                    snap_tolerance_s: float = 1e-3, append: bool = False, case: str = "reconstruction",
                    two_way_range: str = "round_trip", extra_station_names: dict | None = None,
                    sigmas: dict | None = None) -> Flight:
    """A copy of ``flight`` whose radar data come from a TDM (see module docstring).

    ``station_names`` maps TDM participant names to station numbers (default: the bundled
    names, :func:`default_participants`); ``extra_station_names`` (the CLI's ``--station``)
    adds to it, and each of its names must be a station of the TDM's records. Without
    ``append`` the flight's radar data are replaced and its ``/truth`` dropped (it described
    the replaced data's flight); with ``append`` both are kept.
    """
    extra = dict(extra_station_names or {})
    names = _merged_names(station_names, extra, flight)
    ccsds.check_epoch0(epoch0_utc, "--epoch0")
    if isinstance(snap_tolerance_s, bool) or not isinstance(snap_tolerance_s, (int, float)) \
            or not math.isfinite(snap_tolerance_s) or snap_tolerance_s < 0:
        raise InputError(f"--snap {snap_tolerance_s!r}: the largest distance from a radar record to a "
                         "telemetry sample must be a finite number of seconds >= 0 (default 0.001)")
    data = ccsds.read_tdm(tdm_path, epoch0_utc, names, two_way_range=two_way_range)
    _check_extra_names_used(extra, data, tdm_path)
    t = flight.telemetry.t_s
    # outside the telemetry first: a wrong --epoch0 must not read as a snapping problem
    if np.any(data.t_s < t[0] - snap_tolerance_s) or np.any(data.t_s > t[-1] + snap_tolerance_s):
        raise InputError(f"{tdm_path}: records from {data.t_s.min():.3f} to {data.t_s.max():.3f} s "
                         f"after --epoch0 {epoch0_utc} lie outside the telemetry ({t[0]}..{t[-1]} s); "
                         "check --epoch0 (the UTC of liftoff)")
    k = np.clip(np.searchsorted(t, data.t_s), 1, t.size - 1)
    k = np.where(np.abs(t[k - 1] - data.t_s) <= np.abs(t[k] - data.t_s), k - 1, k)
    off = np.abs(t[k] - data.t_s)
    if np.any(off > snap_tolerance_s):
        i = int(np.argmax(off > snap_tolerance_s))
        raise InputError(f"{tdm_path}: record at t = {data.t_s[i]:.6f} s (station {data.station[i]}, "
                         f"{data.kind[i]}) is {off[i]:.3g} s from the nearest telemetry sample; radar "
                         f"times must lie within {snap_tolerance_s} s of a telemetry sample "
                         "(raise --snap or resample the telemetry)")
    c = get_case(case)
    conv = SIGMA_CONVENTION_FACTOR[c.sigma_convention]
    sig = _sigmas(data, conv, sigmas, tdm_path, flight)
    stations = dict(flight.stations)
    for n in set(int(x) for x in data.station_number):
        if n not in stations:
            st = station_by_number(n)
            stations[n] = (st.lat_rad, st.lon_rad, st.h_m)
    rt, rs, rk, rv, rsig = t[k], data.station_number.astype(int), np.array([str(x) for x in data.kind]), \
        np.asarray(data.value, dtype=float), sig
    dup = duplicate_radar(rt, rs, rk)
    if dup is not None:
        raise InputError(f"{tdm_path}: " + duplicate_message(rt, rs, rk, dup, "the TDM repeats a record "
                         "(a repeated segment?): remove the repetition"))
    if append:
        dup = duplicate_radar(np.concatenate([flight.radar_t_s, rt]), np.concatenate([flight.radar_station, rs]),
                              np.concatenate([flight.radar_kind, rk]))
        if dup is not None:
            i = max(dup[1] - flight.n_obs, 0)
            raise InputError(f"{tdm_path}: record at t = {rt[i]:.6g} s (station {rs[i]} {rk[i]}) is already "
                             "in the flight, and --append would count it twice (was this TDM imported "
                             "already?); import without --append to replace the radar data")
        rt = np.concatenate([flight.radar_t_s, rt])
        rs = np.concatenate([flight.radar_station, rs])
        rk = np.concatenate([flight.radar_kind, rk])
        rv = np.concatenate([flight.radar_value, rv])
        rsig = np.concatenate([flight.radar_sigma, rsig])
    order = np.lexsort((rs, rt))
    attrs = dict(flight.attrs)
    attrs["epoch0_utc"] = epoch0_utc
    attrs["description"] = (attrs.get("description", "") + f"; radar data from {tdm_path}").strip("; ")
    return replace(flight, radar_t_s=rt[order], radar_station=rs[order], radar_kind=rk[order],
                   radar_value=rv[order], radar_sigma=rsig[order], stations=stations, truth=None
                   if not append else flight.truth, attrs=attrs, station_ids=dict(flight.station_ids),
                   station_names=dict(flight.station_names))


def flight_to_tdm(flight: Flight, path, epoch0_utc: str | None = None, spacecraft: str = "PFEP-GRAPH-VEHICLE"):
    """Write a flight's radar data as a TDM (participants named as :func:`participant_name`
    for the report's radars, by identifier for a flight's own stations). GNSS fixes have no
    TDM data type and are not written (use the flight file)."""
    epoch0 = epoch0_utc or flight.attrs.get("epoch0_utc")
    if not epoch0:
        raise InputError("the flight file has no epoch0_utc attribute: give --epoch0 (UTC of liftoff)")
    ccsds.check_epoch0(epoch0, "--epoch0" if epoch0_utc else "the flight's epoch0_utc")
    if flight.n_obs == 0:
        raise InputError(f"{path}: the flight holds no radar measurement (/radar is empty); a TDM "
                         "needs at least one record")
    names = np.array([_participant_of(flight, int(n)) for n in flight.radar_station])
    # a TDM COMMENT is one line of printable ASCII (CCSDS 503.0-B-2): replace anything else
    desc = "".join(c if 32 <= ord(c) < 127 else "?" for c in str(flight.attrs.get("description", "")))[:60]
    try:
        data = ccsds.TrackingData(t_s=flight.radar_t_s, station=names,
                                  station_number=flight.radar_station, kind=flight.radar_kind,
                                  value=flight.radar_value)
        ccsds.write_tdm(path, data, epoch0, spacecraft=spacecraft,
                        comments=["pfep-graph flight radar data", desc])
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        # ccsds checks its arguments with ValueError / TypeError naming the field
        raise InputError(f"{path}: cannot write the TDM: {exc} (check --spacecraft and the flight's "
                         "radar data)") from None
