"""Readers of the flight file's groups, each checked (file, dataset and fix in every
message): the telemetry, radar, stations, receivers, GNSS fixes and truth of schema
``flight`` versions 1 and 2 (:mod:`.flight` documents the layout; docs/schemas.md,
"flight")."""
from __future__ import annotations

import re
from dataclasses import dataclass

import h5py
import numpy as np

from ..errors import DataFileError
from ..physics.constants import DEG_RAD
from ..physics.observables import FIX_KINDS, whitening
from .h5io import check_time, dataset, read, read_strings
from .report_tables import REPORT_STATION_IDS

SCHEMA = "flight"
SCHEMA_VERSION = 2
RADAR_KINDS = ("range", "azimuth", "elevation", "range_rate")
_VALUE_UNITS = "SI (m for range, rad for angles)"
_VALUE_UNITS_V2 = "SI (m for range, m/s for range_rate, rad for angles)"
_FIX_UNITS = "SI (m for gnss_position, m/s for gnss_velocity)"
_COV_UNITS = "SI^2 (m^2 for gnss_position, m^2/s^2 for gnss_velocity)"
_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.:-]{0,31}")     # station / receiver identifiers
FIRST_OWN_NUMBER = 10             # numbers of identifiers that are not the report's radars
STATION_NUMBERS = range(1, 10)     # one digit of the Appendix A tracking code
MAX_QUANTUM_M_S = 1.0              # largest pulse weight pfep-graph simulates (cli --quantum)
ON_GRID_TOLERANCE_S = 1e-6         # radar time to telemetry sample (reconstruct._epochs)
MAX_SENSED_ACCEL_M_S2 = 200.0      # 20 g: a larger telemetered acceleration is a unit error
_LAT_DEG, _LON_DEG, _H_M = (-90.0, 90.0), (-180.0, 360.0), (-1e4, 1e4)


SCHEMA_DOC = "docs/schemas.md, section 'flight'"


@dataclass
class GnssFixes:
    """GNSS fixes of a flight (SI, ECEF), time along axis 0.

    ``t_s`` (F,) fix times from liftoff; ``receiver`` (F,) receiver numbers (keys of
    :attr:`Flight.receivers`); ``kind`` (F,) ``gnss_position`` / ``gnss_velocity``;
    ``value`` (F, 3) ECEF position (m) or Earth-relative velocity (m/s); ``covariance``
    (F, 3, 3) its random-error covariance.
    """

    t_s: np.ndarray
    receiver: np.ndarray
    kind: np.ndarray
    value: np.ndarray
    covariance: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.size)


def _attr(f, path, name, lo=None, hi=None, default=None):
    """A numeric file attribute (a real number stored as a number, not text or complex)."""
    if name not in f.attrs and default is not None:
        return default
    if name not in f.attrs:
        raise DataFileError(f"{path}: file attribute {name!r} is missing; it defines the launch "
                            f"frame (the flight schema: {SCHEMA_DOC})")
    raw = f.attrs[name]
    kind = np.asarray(raw).dtype.kind
    if kind not in "iuf" or np.ndim(raw) != 0:
        raise DataFileError(f"{path}: file attribute {name!r} = {raw!r} is not a real number (stored "
                            f"as {np.asarray(raw).dtype}); write it as a float (the flight schema: "
                            f"{SCHEMA_DOC})")
    v = float(raw)
    if not np.isfinite(v) or (lo is not None and v < lo) or (hi is not None and v > hi):
        raise DataFileError(f"{path}: file attribute {name!r} = {v} outside [{lo}, {hi}] "
                            f"(the flight schema: {SCHEMA_DOC})")
    return v


def _check_range(arr, lo, hi, where, unit, fix):
    """Every value of ``arr`` in [lo, hi]; DataFileError naming the first row outside."""
    bad = (arr < lo) | (arr > hi)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise DataFileError(f"{where}[{i}] = {float(arr[i])!r} {unit} outside [{lo}, {hi}] {unit}; {fix}")


def _strings(group, name, m, path):
    """A (m,) dataset of strings (bytes or str) as an array of str."""
    ds, where = dataset(group, name, path)
    if ds.dtype.kind not in "SUO" or ds.shape != (m,):
        raise DataFileError(f"{where}: dtype {ds.dtype} shape {ds.shape}, expected ({m},) strings "
                            f"(one of {', '.join(RADAR_KINDS)} per row of {group.name}/t_s)")
    try:
        return np.array([k.decode() if isinstance(k, bytes) else str(k) for k in ds[()]], dtype=str)
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{where}: not ASCII text ({exc})") from None


def _read_telemetry(f, path):
    """/telemetry: sample times (from liftoff) and the sensed velocity increments."""
    tg = f["telemetry"]
    t = read(tg, "t_s", "s", shape=(None,), path=path)
    check_time(t, f"{path}:/telemetry/t_s")
    if t[0] != 0.0:
        raise DataFileError(f"{path}:/telemetry/t_s starts at {t[0]} s; the first sample must "
                            "be liftoff, t = 0")
    dv = read(tg, "dv_pi_m_s", "m/s", shape=(t.size - 1, 3), path=path)
    bad = telemetry_beyond_limit(t, dv)
    if bad is not None:
        raise DataFileError(f"{path}:/telemetry/dv_pi_m_s: interval {bad[0]} implies "
                            f"{bad[1]:.3g} m/s^2 (> 20 g); are the increments in m/s?")
    return t, dv


def telemetry_beyond_limit(t_s, dv_pi_m_s):
    """The first interval whose sensed acceleration on some axis exceeds
    :data:`MAX_SENSED_ACCEL_M_S2` (20 g), as (interval, |a| m/s^2), or None. The
    rule of the flight reader; ``simulate`` applies it to what it writes."""
    acc = np.abs(np.asarray(dv_pi_m_s, dtype=float)) / np.diff(np.asarray(t_s, dtype=float))[:, None]
    if not np.any(acc > MAX_SENSED_ACCEL_M_S2):
        return None
    k = int(np.argmax(acc.max(axis=1) > MAX_SENSED_ACCEL_M_S2))
    return k, float(acc[k].max())


def duplicate_radar(t_s, station, kind):
    """The first pair of measurements of the same station and observable at the
    same time (within :data:`ON_GRID_TOLERANCE_S`), as row indices (i, j), or None.
    A measurement present twice would count twice and shrink the stated
    uncertainty: every reader and ``reconstruct`` refuse it."""
    t = np.asarray(t_s, dtype=float)
    if t.size < 2:
        return None
    _, kind_i = np.unique(np.asarray(kind).astype(str), return_inverse=True)
    st = np.asarray(station)
    order = np.lexsort((t, kind_i, st))
    same = ((st[order][1:] == st[order][:-1]) & (kind_i[order][1:] == kind_i[order][:-1])
            & (np.diff(t[order]) <= ON_GRID_TOLERANCE_S))
    if not np.any(same):
        return None
    n = int(np.argmax(same))
    return tuple(sorted((int(order[n]), int(order[n + 1]))))


def duplicate_message(t_s, station, kind, pair, fix: str) -> str:
    """One line naming a duplicated measurement (see :func:`duplicate_radar`)."""
    i, j = pair
    return (f"station {station[i]} {kind[i]} at t = {float(t_s[i]):.6g} s appears more than once (rows "
            f"{i} and {j}): a measurement counted twice shrinks the stated uncertainty; {fix}")


def _check_times(path, name, rt, t):
    """Measurement times inside the telemetry span and on its samples."""
    m = rt.size
    if m and (rt.min() < t[0] or rt.max() > t[-1]):
        i = int(np.argmax((rt < t[0]) | (rt > t[-1])))
        raise DataFileError(f"{path}:{name}[{i}] = {float(rt[i])!r} s: measurements from "
                            f"{rt.min()} to {rt.max()} s lie outside the telemetry "
                            f"({t[0]}..{t[-1]} s); drop them or check the time origin "
                            "(liftoff, t = 0)")
    if m:
        k = np.clip(np.searchsorted(t, rt), 1, t.size - 1)
        off = np.minimum(np.abs(t[k] - rt), np.abs(t[k - 1] - rt))
        if np.any(off > ON_GRID_TOLERANCE_S):
            i = int(np.argmax(off > ON_GRID_TOLERANCE_S))
            raise DataFileError(f"{path}:{name}[{i}] = {float(rt[i])!r} s is not at a telemetry "
                                f"sample (nearest is {off[i]:.3g} s away); measurement times must lie "
                                "on /telemetry/t_s: resample them onto the telemetry grid "
                                "(tdm-import --snap does this for a TDM)")


def _check_radar_values(path, kinds, val):
    """Every range, range rate, azimuth and elevation is a possible one (units checked by range)."""
    for kind, lo, hi, unit, fix in (
            ("range", 0.0, np.inf, "m", "a range is a one-way distance > 0 m"),
            ("range_rate", -2e4, 2e4, "m/s", "a range rate is in m/s (|value| <= 20 km/s)"),
            ("azimuth", -2.0 * np.pi, 2.0 * np.pi, "rad", "are the angles in radians?"),
            ("elevation", -np.pi / 2, np.pi / 2, "rad", "are the angles in radians?")):
        sel = np.flatnonzero(kinds == kind)
        bad = (val[sel] <= lo) if kind == "range" else (val[sel] < lo) | (val[sel] > hi)
        if np.any(bad):
            i = int(sel[np.argmax(bad)])
            allowed = "> 0" if kind == "range" else f"within [{lo:.6g}, {hi:.6g}]"
            raise DataFileError(f"{path}:/radar/value[{i}] = {float(val[i])!r} {unit} is not a possible "
                                f"{kind} (must be {allowed} {unit}); {fix}")


def _identifiers(group, name, n, path, what):
    """(n,) identifiers (strings matching :data:`_ID`, each once when ``n`` is None)."""
    ids = read_strings(group, name, shape=(n,) if n is not None else (None,), path=path)
    where = f"{path}:{group.name}/{name}"
    for i, x in enumerate(ids):
        if not _ID.fullmatch(x):
            raise DataFileError(f"{where}[{i}] = {x!r}: a {what} identifier is 1-32 characters, "
                                "letters, digits and '_.:-', starting with a letter or digit "
                                "(e.g. CNV-FPS16)")
    if n is None and len(set(ids)) != len(ids):
        dup = next(x for x in ids if ids.count(x) > 1)
        raise DataFileError(f"{where}: identifier {dup!r} is given twice; give each {what} once")
    return ids


def _read_radar(f, path, t, version):
    """/radar: times, station numbers (v1) or identifiers (v2), observables, values, sigmas."""
    rg = f["radar"]
    rt = read(rg, "t_s", "s", shape=(None,), path=path)
    m = rt.size
    if version == 1:
        st = read(rg, "station", "-", shape=(m,), path=path, dtype=np.int64)
    else:
        st = np.array(_identifiers(rg, "station", m, path, "station"), dtype=object)
    kinds = _strings(rg, "kind", m, path)
    allowed = RADAR_KINDS if version > 1 else RADAR_KINDS[:3]
    bad = sorted(set(kinds) - set(allowed))
    if bad:
        i = int(np.argmax(~np.isin(kinds, allowed)))
        raise DataFileError(f"{path}:/radar/kind[{i}] = {str(kinds[i])!r}: unknown observable(s) "
                            f"{[str(b) for b in bad]}; use {', '.join(allowed)}"
                            + (" (range_rate needs schema_version 2)" if "range_rate" in bad else ""))
    units = _VALUE_UNITS if version == 1 else _VALUE_UNITS_V2
    val = read(rg, "value", units, shape=(m,), path=path)
    sig = read(rg, "sigma", units, shape=(m,), path=path)
    if np.any(sig <= 0):
        i = int(np.argmax(sig <= 0))
        raise DataFileError(f"{path}:/radar/sigma[{i}] = {float(sig[i])!r}: every random-error "
                            "sigma must be > 0")
    _check_times(path, "/radar/t_s", rt, t)
    _check_radar_values(path, kinds, val)
    return rt, st, kinds, val, sig


def _station_positions(sg, path, n):
    s_lat = read(sg, "lat_deg", "deg", shape=(n,), path=path)
    s_lon = read(sg, "lon_deg", "deg", shape=(n,), path=path)
    s_h = read(sg, "h_m", "m", shape=(n,), path=path)
    _check_range(s_lat, *_LAT_DEG, f"{path}:/stations/lat_deg", "deg", "geodetic latitude in degrees")
    _check_range(s_lon, *_LON_DEG, f"{path}:/stations/lon_deg", "deg",
                 "longitude in degrees, east positive")
    _check_range(s_h, *_H_M, f"{path}:/stations/h_m", "m", "height above the ellipsoid in metres")
    return [(float(a) * DEG_RAD, float(b) * DEG_RAD, float(c)) for a, b, c in zip(s_lat, s_lon, s_h)]


def _read_stations_v1(f, path, st):
    """/stations of a version 1 file: number -> catalogue position; every radar station listed."""
    sg = f["stations"]
    num = read(sg, "number", "-", shape=(None,), path=path, dtype=np.int64)
    if len(set(num.tolist())) != num.size:
        raise DataFileError(f"{path}:/stations/number: station numbers repeat; give each "
                            "station once")
    if not np.all(np.isin(num, STATION_NUMBERS)):
        i = int(np.argmax(~np.isin(num, STATION_NUMBERS)))
        raise DataFileError(f"{path}:/stations/number[{i}] = {num[i]}: stations are numbered 1-9 "
                            "(one digit of the Appendix A tracking code; schema_version 2 names "
                            "stations by identifier)")
    pos = _station_positions(sg, path, num.size)
    unknown = sorted(set(st.tolist()) - set(num.tolist()))
    if unknown:
        raise DataFileError(f"{path}:/radar/station: station(s) {unknown} are not in "
                            f"/stations/number {num.tolist()}; add them to /stations")
    return {int(n): p for n, p in zip(num, pos)}, {}, {}


def _read_stations_v2(f, path):
    """/stations of a version 2 file: identifiers, names, positions (in file order)."""
    sg = f["stations"]
    ids = _identifiers(sg, "id", None, path, "station")
    names = read_strings(sg, "name", shape=(len(ids),), path=path)
    pos = _station_positions(sg, path, len(ids))
    return ids, names, pos


def _read_receivers(f, path):
    """/receivers of a version 2 file: identifiers and names (none without the group)."""
    if "receivers" not in f:
        return [], []
    rg = f["receivers"]
    if not isinstance(rg, h5py.Group):
        raise DataFileError(f"{path}:/receivers: expected a group, found a dataset")
    ids = _identifiers(rg, "id", None, path, "receiver")
    return ids, read_strings(rg, "name", shape=(len(ids),), path=path)


def _read_gnss(f, path, t, rid_num):
    """/gnss of a version 2 file (None without the group), checked."""
    if "gnss" not in f:
        return None
    g = f["gnss"]
    if not isinstance(g, h5py.Group):
        raise DataFileError(f"{path}:/gnss: expected a group, found a dataset")
    ft = read(g, "t_s", "s", shape=(None,), path=path)
    n = ft.size
    rc = _identifiers(g, "receiver", n, path, "receiver")
    unknown = sorted(set(rc) - set(rid_num))
    if unknown:
        raise DataFileError(f"{path}:/gnss/receiver: receiver(s) {unknown} are not in /receivers/id "
                            f"{list(rid_num)}; add them to /receivers")
    kinds = np.array(read_strings(g, "kind", shape=(n,), path=path), dtype=str)
    if n and not np.all(np.isin(kinds, FIX_KINDS)):
        i = int(np.argmax(~np.isin(kinds, FIX_KINDS)))
        raise DataFileError(f"{path}:/gnss/kind[{i}] = {str(kinds[i])!r}: use "
                            f"{' or '.join(FIX_KINDS)}")
    val = read(g, "value", _FIX_UNITS, shape=(n, 3), path=path)
    cov = read(g, "covariance", _COV_UNITS, shape=(n, 3, 3), path=path)
    _check_times(path, "/gnss/t_s", ft, t)
    norm = np.linalg.norm(val, axis=1)
    pos = kinds == "gnss_position"
    bad = (pos & ((norm < 6.2e6) | (norm > 1e8))) | (~pos & (norm > 2e4))
    if np.any(bad):
        i = int(np.argmax(bad))
        raise DataFileError(f"{path}:/gnss/value[{i}] has norm {norm[i]:.6g}: a {kinds[i]} fix is "
                            + ("an ECEF position in m (6.2e6..1e8 m from the Earth's centre)" if pos[i]
                               else "an ECEF velocity in m/s (at most 2e4 m/s)"))
    if n:
        try:
            whitening(cov)
        except ValueError as exc:
            raise DataFileError(f"{path}:/gnss/covariance: {exc}; give each fix's 3 x 3 covariance "
                                "(symmetric, positive definite, SI^2)") from None
    rnum = np.array([rid_num[r] for r in rc], dtype=np.int64)
    order = np.lexsort((rnum, ft))
    return GnssFixes(ft[order], rnum[order], kinds[order], val[order], cov[order])


def _read_truth(f, path, t, id_num):
    """/truth of a simulated flight, or None; tracking biases keyed by code (v1) or by
    station identifier and error type (v2, mapped to codes with ``id_num``)."""
    if "truth" not in f:
        return None
    tr = f["truth"]
    if not isinstance(tr, h5py.Group):
        raise DataFileError(f"{path}:/truth: expected a group, found a dataset; remove it "
                            "(only simulated flights carry /truth)")
    truth = {"x_li": read(tr, "x_li", "m, m/s", shape=(t.size, 6), path=path),
             "guidance_program": read(tr, "guidance_program", "-", shape=(None,), path=path,
                                      dtype=np.int64),
             "guidance_error": read(tr, "guidance_error", "SI", shape=(None,), path=path),
             "tracking_bias": read(tr, "tracking_bias", "SI", shape=(None,), path=path)}
    if id_num is None:
        truth["tracking_code"] = read(tr, "tracking_code", "-", shape=(None,), path=path,
                                      dtype=np.int64)
    else:
        n = truth["tracking_bias"].size
        sts = _identifiers(tr, "tracking_station", n, path, "station")
        et = read(tr, "tracking_type", "-", shape=(n,), path=path, dtype=np.int64)
        unknown = sorted(set(sts) - set(id_num))
        if unknown:
            raise DataFileError(f"{path}:/truth/tracking_station: {unknown} are neither stations nor "
                                "receivers of the flight; add them to /stations or /receivers")
        if np.any((et < 1) | (et > 99)):
            i = int(np.argmax((et < 1) | (et > 99)))
            raise DataFileError(f"{path}:/truth/tracking_type[{i}] = {et[i]}: an error type is 1-99 "
                                "(Appendix A types, 19-24 GNSS receiver biases)")
        truth["tracking_code"] = np.array([100 * id_num[s_] + int(e) for s_, e in zip(sts, et)],
                                          dtype=np.int64)
    for a, b in (("guidance_program", "guidance_error"), ("tracking_code", "tracking_bias")):
        if truth[a].size != truth[b].size:
            raise DataFileError(f"{path}:/truth/{b}: {truth[b].size} values for "
                                f"{truth[a].size} entries of /truth/{a}; give one per entry")
    return truth


def number_identifiers(station_ids, receiver_ids=()) -> dict:
    """Identifier -> number: the report's radars keep 1-9, others 10, 11, ... in order."""
    report = {v: k for k, v in REPORT_STATION_IDS.items()}
    out = {}
    nxt = FIRST_OWN_NUMBER
    for ident in list(station_ids) + list(receiver_ids):
        if ident in report and ident in station_ids:
            out[ident] = report[ident]
        else:
            out[ident] = nxt
            nxt += 1
    return out

def _read_network(f, path, version, st):
    """Stations and receivers: (stations, station_ids, station_names, receivers, id -> number,
    radar station numbers)."""
    if version == 1:
        stations, _, _ = _read_stations_v1(f, path, st)
        return stations, {}, {}, {}, None, st
    ids, names, pos = _read_stations_v2(f, path)
    rids, rnames = _read_receivers(f, path)
    both = sorted(set(ids) & set(rids))
    if both:
        raise DataFileError(f"{path}:/receivers/id: {both} are also station identifiers; give a "
                            "receiver an identifier of its own")
    id_num = number_identifiers(ids, rids)
    unknown = sorted(set(st.tolist()) - set(ids))
    if unknown:
        raise DataFileError(f"{path}:/radar/station: station(s) {unknown} are not in /stations/id "
                            f"{ids}; add them to /stations")
    stations = {id_num[i]: p_ for i, p_ in zip(ids, pos)}
    return (stations, {id_num[i]: i for i in ids}, {id_num[i]: n for i, n in zip(ids, names)},
            {id_num[i]: (i, n) for i, n in zip(rids, rnames)}, id_num,
            np.array([id_num[x] for x in st], dtype=np.int64))
