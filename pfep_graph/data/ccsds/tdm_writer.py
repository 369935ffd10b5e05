"""The Tracking Data Message writer (KVN, CCSDS 503.0-B-2 version 2.0)."""
from __future__ import annotations

import math

import numpy as np

from ...physics.constants import DEG_RAD, KM_M
from ..h5io import atomic_write_text
from .kvn import _TWO_PI, _epoch0, _format_epoch, _participant_key
from .kvn import _check_comments, _check_text, _fixed, _now_utc, _parse_epoch
from .tracking_data import TrackingData

_KEYWORD = {"range": "RANGE", "azimuth": "ANGLE_1", "elevation": "ANGLE_2",
            "range_rate": "DOPPLER_INSTANTANEOUS"}


def _check_station_names(data: TrackingData, spacecraft: str) -> None:
    """Station names: printable text, distinct TDM participants, not the spacecraft."""
    keys: dict[str, str] = {}
    for s in np.unique(data.station).tolist():
        _check_text(s, "data.station")
        if _participant_key(s) == _participant_key(spacecraft):
            raise ValueError(f"spacecraft = {spacecraft!r} is also a station name in data.station")
        if keys.setdefault(_participant_key(s), s) != s:
            raise ValueError(f"data.station holds {keys[_participant_key(s)]!r} and {s!r}, which a TDM "
                             "reader takes for one participant (case and '_' are not significant)")


def _records(data: TrackingData, idx, origin, station: str) -> list:
    """The data lines of one segment, [(epoch text, line)]: round-trip range in
    km, angles in deg, one record per keyword and time tag."""
    records, seen = [], {}
    for i in idx:
        kind = str(data.kind[i])
        epoch, tick = _format_epoch(origin, data.t_s[i])
        if (kind, tick) in seen:
            raise ValueError(f"data rows {seen[(kind, tick)]} and {i}: two {kind} measurements of "
                             f"{station} at {epoch} (to 1 us); a TDM allows one record per keyword "
                             "and time tag")
        seen[(kind, tick)] = i
        v = float(data.value[i])
        if kind == "range":
            text = _fixed(2.0 * v / KM_M, 9)
        elif kind == "azimuth":
            text = _fixed(math.fmod(math.fmod(v, _TWO_PI) + _TWO_PI, _TWO_PI) / DEG_RAD, 9)
            if text == "360.000000000":
                text = "0.000000000"
        elif kind == "range_rate":
            text = _fixed(v / KM_M, 12)
        else:
            text = _fixed(v / DEG_RAD, 9)
        records.append((epoch, f"{_KEYWORD[kind]} = {epoch} {text}"))
    return records


def _segment(station: str, quality: str, records: list, kinds: set, spacecraft: str) -> list:
    """META_START ... DATA_STOP of one (station, quality) segment."""
    out = ["META_START",
           "COMMENT RANGE is the round-trip (two-way) range in km: twice the one-way range",
           "TIME_SYSTEM = UTC",
           f"START_TIME = {records[0][0]}",
           f"STOP_TIME = {records[-1][0]}",
           f"PARTICIPANT_1 = {station}",
           f"PARTICIPANT_2 = {spacecraft}",
           "MODE = SEQUENTIAL",
           "PATH = 1,2,1"]
    if "range" in kinds:
        out.append("RANGE_UNITS = km")
    if kinds & {"azimuth", "elevation"}:
        out.append("ANGLE_TYPE = AZEL")
    out += [f"DATA_QUALITY = {quality}", "META_STOP", "DATA_START"]
    out += [r[1] for r in records]
    out += ["DATA_STOP", ""]
    return out


def write_tdm(path, data: TrackingData, epoch0_utc: str, *, spacecraft: str,
              originator: str = "PFEP-GRAPH", comments=(), creation_date_utc: str | None = None):
    """Write tracking data as a TDM (KVN, CCSDS 503.0-B-2 version 2.0), atomically.

    One segment per (station, quality) in order of first appearance: TIME_SYSTEM = UTC,
    PARTICIPANT_1 = the station, PARTICIPANT_2 = ``spacecraft``, MODE = SEQUENTIAL,
    PATH = 1,2,1, RANGE_UNITS = km, ANGLE_TYPE = AZEL, DATA_QUALITY from ``data.quality``.

    Parameters
    ----------
    path : str or Path
        Destination; written through a temporary file renamed into place.
    data : TrackingData
        Measurements (one-way range in m, angles in rad).
    epoch0_utc : str
        UTC epoch of t = 0.
    spacecraft : str
        TDM participant name of the vehicle.
    originator, comments, creation_date_utc
        Header ORIGINATOR, COMMENT lines and CREATION_DATE (default: now, UTC).

    Notes
    -----
    RANGE is written as the round-trip range 2 r in km with 9 decimals (1 um), so the one-way
    range read back by :func:`read_tdm` (default ``two_way_range="round_trip"``) is within
    0.25 um; angles in deg with 9 decimals (1e-9 deg), azimuth wrapped to [0, 360); range
    rate as DOPPLER_INSTANTANEOUS in km/s with 12 decimals (1 nm/s; the rate of the one-way
    range, positive receding); time tags to 1 us. A metadata COMMENT states the round-trip convention for other readers.

    Raises
    ------
    TypeError, ValueError
        Bad arguments, or two measurements of the same kind and station at one time tag
        (503.0-B-2 3.4.11 allows one record per keyword and time tag).
    """
    if not isinstance(data, TrackingData):
        raise TypeError(f"data must be a TrackingData; got {type(data).__name__}")
    origin = _epoch0(epoch0_utc)
    spacecraft = _check_text(spacecraft, "spacecraft")
    originator = _check_text(originator, "originator")
    comments = _check_comments(comments)
    creation = _now_utc() if creation_date_utc is None else creation_date_utc
    try:
        _parse_epoch(creation)
    except ValueError as exc:
        raise ValueError(f"creation_date_utc: {exc}") from None
    if len(data) == 0:
        raise ValueError("data holds no measurement; a TDM needs at least one tracking data record")
    _check_station_names(data, spacecraft)

    order = np.argsort(data.t_s, kind="stable")
    groups: dict[tuple[str, str], list[int]] = {}
    for i in order.tolist():
        groups.setdefault((str(data.station[i]), str(data.quality[i])), []).append(i)

    out = ["CCSDS_TDM_VERS = 2.0"]
    out += [f"COMMENT {c}".rstrip() for c in comments]
    out += [f"CREATION_DATE = {creation}", f"ORIGINATOR = {originator}", ""]
    for (station, quality), idx in groups.items():
        records = _records(data, idx, origin, station)
        kinds = {str(data.kind[i]) for i in idx}
        out += _segment(station, quality, records, kinds, spacecraft)
    atomic_write_text(path, "\n".join(out))
