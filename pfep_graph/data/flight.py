"""The flight file: platform telemetry, radar tracking and GNSS fixes of one ascent.

The same HDF5 format holds a simulated flight (``pfep-graph simulate``) and
real data a user fills in (or imports from CCSDS TDM and a GNSS CSV). Schema
``flight``, version 2 (written), every dataset with a ``units`` attribute
(docs/schemas.md, "flight"):

======================  ===========  ===========================================
dataset                 units        content
======================  ===========  ===========================================
telemetry/t_s           s            (N+1,) telemetry sample times from liftoff,
                                     strictly increasing, first 0
telemetry/dv_pi_m_s     m/s          (N, 3) sensed velocity increment over each
                                     interval on the ideal platform axes (li)
radar/t_s               s            (M,) measurement times, each on a telemetry
                                     sample (within 1e-6 s)
radar/station           -            (M,) station identifier (one of /stations/id)
radar/kind              -            (M,) observable: range, azimuth, elevation,
                                     range_rate
radar/value             SI           (M,) m for range (> 0), m/s for range rate,
                                     rad for angles (azimuth from north toward
                                     east, |az| <= 2 pi; |elevation| <= pi/2)
radar/sigma             SI           (M,) random-error standard deviation (> 0)
stations/id             -            (S,) station identifiers (e.g. CNV-FPS16)
stations/name           -            (S,) station names
stations/lat_deg        deg          (S,) catalogue geodetic latitude
stations/lon_deg        deg          (S,) catalogue longitude, east positive
stations/h_m            m            (S,) catalogue height above the ellipsoid
receivers/id            -            (R,) GNSS receiver identifiers (optional group)
receivers/name          -            (R,) receiver names
gnss/t_s                s            (F,) fix times, on telemetry samples
gnss/receiver           -            (F,) receiver identifier (one of /receivers/id)
gnss/kind               -            (F,) gnss_position or gnss_velocity
gnss/value              SI           (F, 3) ECEF position (m) or ECEF velocity
                                     relative to the Earth (m/s)
gnss/covariance         SI^2         (F, 3, 3) random-error covariance of the fix
                                     (ECEF, symmetric positive definite)
truth/x_li              m, m/s       (N+1, 6) true state (simulated flights only)
truth/guidance_program  -            (G,) program numbers of truth/guidance_error
truth/guidance_error    SI           (G,) true error-source values
truth/tracking_station  -            (T,) station / receiver identifier of each bias
truth/tracking_type     -            (T,) error type (Appendix A, 19-24 GNSS)
truth/tracking_bias     SI           (T,) true tracking biases
======================  ===========  ===========================================

Version 1 files (still read) number stations 1-9 in ``/stations/number`` and
``/radar/station`` (the report's radars, whose identifiers are
:data:`.report_tables.REPORT_STATION_IDS`), have no ``/gnss``, and give the truth's
tracking biases by Appendix A code (``truth/tracking_code``).

In memory every station and receiver has a number: the report's radars their Appendix
A numbers 1-9, any other identifier 10, 11, ... in file order (stations, then
receivers); tracking codes are ``100 * number + error type``.

File attributes: ``schema``, ``schema_version``, ``launch_lat_deg``,
``launch_lon_deg``, ``launch_h_m``, ``launch_azimuth_deg`` (the platform's
launch-inertial frame), ``telemetry_quantum_m_s`` (0 when unquantised, at
most 1 m/s), optional ``epoch0_utc`` (a CCSDS UTC time code) and
``description``. Station positions lie within the launch attributes' ranges
(latitude -90..90 deg, longitude -180..360 deg, height -1e4..1e4 m).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import h5py
import numpy as np

from ..errors import DataFileError
from ..physics.constants import DEG_RAD
from ..physics.dynamics import Telemetry
from ..physics.frames import LaunchFrame
from .flight_parts import (  # noqa: F401  (re-exported: the schema's constants and GnssFixes)
    _COV_UNITS,
    _FIX_UNITS,
    _VALUE_UNITS,
    _VALUE_UNITS_V2,
    FIRST_OWN_NUMBER,
    MAX_QUANTUM_M_S,
    ON_GRID_TOLERANCE_S,
    RADAR_KINDS,
    SCHEMA,
    SCHEMA_DOC,
    SCHEMA_VERSION,
    STATION_NUMBERS,
    GnssFixes,
    _attr,
    _read_gnss,
    _read_network,
    _read_radar,
    _read_telemetry,
    _read_truth,
    duplicate_message,
    duplicate_radar,
    number_identifiers,
    telemetry_beyond_limit,
)
from .h5io import atomic_h5, open_h5, put, put_strings
from .report_tables import REPORT_STATION_IDS, load_stations


@dataclass
class Flight:
    """One flight's data (SI inside). ``truth`` is present for simulations.

    ``stations`` maps a station number to its catalogue (lat_rad, lon_rad, h_m);
    ``station_ids`` / ``station_names`` map numbers to identifiers and names (default:
    the report's radars for numbers 1-9); ``receivers`` maps a GNSS receiver number to
    (identifier, name); ``gnss`` holds the fixes (None: none).
    """

    frame: LaunchFrame
    telemetry: Telemetry
    radar_t_s: np.ndarray
    radar_station: np.ndarray
    radar_kind: np.ndarray          # array of str
    radar_value: np.ndarray
    radar_sigma: np.ndarray
    stations: dict                  # number -> (lat_rad, lon_rad, h_m)
    quantum_m_s: float = 0.0
    truth: dict | None = None
    attrs: dict = field(default_factory=dict)
    station_ids: dict = field(default_factory=dict)
    station_names: dict = field(default_factory=dict)
    receivers: dict = field(default_factory=dict)
    gnss: GnssFixes | None = None
    radar_w: np.ndarray | None = None    # (M, 3) whitening rows: see :func:`with_fix_rows`

    def __post_init__(self):
        report = {s.number: s for s in load_stations()}
        for n in self.stations:
            if n not in self.station_ids:
                if n not in REPORT_STATION_IDS:
                    raise ValueError(f"station number {n} has no identifier; give "
                                     "Flight.station_ids[{n}]")
                self.station_ids[n] = REPORT_STATION_IDS[n]
            if n not in self.station_names:
                self.station_names[n] = report[n].label if n in report else self.station_ids[n]

    @property
    def n_obs(self) -> int:
        return int(self.radar_t_s.size)

    @property
    def n_fixes(self) -> int:
        return 0 if self.gnss is None else len(self.gnss)

    def station_id(self, number: int) -> str:
        """Identifier of a station or receiver number."""
        if number in self.station_ids:
            return self.station_ids[number]
        return self.receivers[number][0]

    def number_of(self, ident: str) -> int:
        """Number of a station or receiver identifier (KeyError naming the known ones)."""
        for n, i in list(self.station_ids.items()) + [(n, r[0]) for n, r in self.receivers.items()]:
            if i == ident:
                return n
        raise KeyError(f"no station or receiver {ident!r} in the flight; it has "
                       f"{', '.join(list(self.station_ids.values()) + [r[0] for r in self.receivers.values()])}")


def with_fix_rows(flight: Flight) -> Flight:
    """The flight with its GNSS fixes as scalar rows for the estimators: each fix (value
    y, covariance C) becomes three rows of the radar arrays (time, receiver number, kind)
    with value (W y)_c and sigma 1, W = L^-1 the whitening of C (W C W^T = I); ``radar_w``
    (M, 3) holds row c of W for those rows and zeros for the radar's. ``gnss`` becomes
    None (its fixes are in the rows). In memory only: :func:`write` refuses such a flight."""
    from ..physics.observables import whitening

    if flight.radar_w is not None or flight.gnss is None or len(flight.gnss) == 0:
        return flight
    fx = flight.gnss
    w = whitening(fx.covariance)                                  # (F, 3, 3)
    z = np.einsum("fij,fj->fi", w, fx.value).reshape(-1)
    rep = lambda a: np.repeat(np.asarray(a), 3)  # noqa: E731
    t = np.concatenate([flight.radar_t_s, rep(fx.t_s)])
    st = np.concatenate([flight.radar_station, rep(fx.receiver)])
    order = np.argsort(t, kind="stable")
    return replace(flight, radar_t_s=t[order], radar_station=st[order],
                   radar_kind=np.concatenate([flight.radar_kind, rep(fx.kind)]).astype(str)[order],
                   radar_value=np.concatenate([flight.radar_value, z])[order],
                   radar_sigma=np.concatenate([flight.radar_sigma, np.ones(z.size)])[order],
                   radar_w=np.concatenate([np.zeros((flight.n_obs, 3)), w.reshape(-1, 3)])[order],
                   gnss=None)


def _write_truth(f, flight: Flight, version: int) -> None:
    g = f.create_group("truth")
    t = flight.truth
    put(g, "x_li", t["x_li"], "m, m/s")
    put(g, "guidance_program", np.asarray(t["guidance_program"], dtype=np.int64), "-")
    put(g, "guidance_error", np.asarray(t["guidance_error"], dtype=float), "SI")
    codes = np.asarray(t["tracking_code"], dtype=np.int64)
    if version == 1:
        put(g, "tracking_code", codes, "-")
    else:
        put_strings(g, "tracking_station", [flight.station_id(int(c) // 100) for c in codes])
        put(g, "tracking_type", codes % 100, "-")
    put(g, "tracking_bias", np.asarray(t["tracking_bias"], dtype=float), "SI")


def _write_gnss(f, flight: Flight) -> None:
    g = f.create_group("receivers")
    nums = sorted(flight.receivers)
    put_strings(g, "id", [flight.receivers[n][0] for n in nums])
    put_strings(g, "name", [flight.receivers[n][1] for n in nums])
    if flight.gnss is None:
        return
    fx = flight.gnss
    g = f.create_group("gnss")
    put(g, "t_s", fx.t_s, "s")
    put_strings(g, "receiver", [flight.receivers[int(n)][0] for n in fx.receiver])
    put_strings(g, "kind", fx.kind)
    put(g, "value", np.asarray(fx.value, dtype=float).reshape(-1, 3), _FIX_UNITS)
    put(g, "covariance", np.asarray(fx.covariance, dtype=float).reshape(-1, 3, 3), _COV_UNITS)


def _check_version_1(flight: Flight, version: int) -> None:
    """A flight written as version 1 must fit it: the report's stations 1-9, range,
    azimuth and elevation only, no GNSS."""
    if version not in (1, SCHEMA_VERSION):
        raise ValueError(f"flight schema version {version}: write version 1 or {SCHEMA_VERSION}")
    if version == 2:
        return
    extra = sorted(set(flight.radar_kind.tolist()) - set(RADAR_KINDS[:3]))
    own = sorted(n for n in flight.stations if n not in REPORT_STATION_IDS
                 or flight.station_ids.get(n) != REPORT_STATION_IDS[n])
    if extra or own or flight.receivers or flight.gnss is not None:
        raise ValueError("a flight with range rate, GNSS fixes or stations other than the report's "
                         "radars 1-9 needs flight schema version 2")


def write(flight: Flight, path, version: int = SCHEMA_VERSION) -> None:
    """Write a flight file atomically (schema ``flight`` v2; ``version=1`` writes the
    version 1 layout, for a flight that fits it)."""
    _check_version_1(flight, version)
    if flight.radar_w is not None:
        raise ValueError("this flight holds GNSS fixes as whitened rows (with_fix_rows, for the "
                         "estimators); write the flight as read")
    fr = flight.frame
    with atomic_h5(path, SCHEMA, version) as f:
        f.attrs["launch_lat_deg"] = fr.lat_rad / DEG_RAD
        f.attrs["launch_lon_deg"] = fr.lon_rad / DEG_RAD
        f.attrs["launch_h_m"] = fr.h_m
        f.attrs["launch_azimuth_deg"] = fr.azimuth_rad / DEG_RAD
        f.attrs["telemetry_quantum_m_s"] = float(flight.quantum_m_s)
        for k, v in flight.attrs.items():
            f.attrs[k] = v
        g = f.create_group("telemetry")
        put(g, "t_s", flight.telemetry.t_s, "s", "telemetry sample times from liftoff")
        put(g, "dv_pi_m_s", flight.telemetry.dv_pi_m_s, "m/s",
            "sensed velocity increment per interval, ideal platform axes")
        units = _VALUE_UNITS if version == 1 else _VALUE_UNITS_V2
        g = f.create_group("radar")
        put(g, "t_s", flight.radar_t_s, "s")
        if version == 1:
            put(g, "station", flight.radar_station.astype(np.int64), "-")
        else:
            put_strings(g, "station", [flight.station_ids[int(n)] for n in flight.radar_station])
        put_strings(g, "kind", flight.radar_kind)
        put(g, "value", flight.radar_value, units)
        put(g, "sigma", flight.radar_sigma, units)
        g = f.create_group("stations")
        nums = sorted(flight.stations)
        if version == 1:
            put(g, "number", np.array(nums, dtype=np.int64), "-")
        else:
            put_strings(g, "id", [flight.station_ids[n] for n in nums])
            put_strings(g, "name", [flight.station_names[n] for n in nums])
        put(g, "lat_deg", np.array([flight.stations[n][0] for n in nums]) / DEG_RAD, "deg")
        put(g, "lon_deg", np.array([flight.stations[n][1] for n in nums]) / DEG_RAD, "deg")
        put(g, "h_m", np.array([flight.stations[n][2] for n in nums]), "m")
        if flight.receivers or flight.gnss is not None:
            _write_gnss(f, flight)
        if flight.truth is not None:
            _write_truth(f, flight, version)


def read_file(path) -> Flight:
    """Read and validate a flight file (schema versions 1 and 2); every problem names the
    file, the dataset and the fix."""
    path = Path(path)
    with open_h5(path, SCHEMA, 1, SCHEMA_VERSION) as f:
        version = int(f.attrs["schema_version"])
        lat = _attr(f, path, "launch_lat_deg", -90, 90)
        lon = _attr(f, path, "launch_lon_deg", -180, 360)
        h = _attr(f, path, "launch_h_m", -1e4, 1e4)
        az = _attr(f, path, "launch_azimuth_deg", -360, 360)
        quantum = _attr(f, path, "telemetry_quantum_m_s", 0.0, MAX_QUANTUM_M_S, default=0.0)
        for grp in ("telemetry", "radar", "stations"):
            if grp not in f or not isinstance(f[grp], h5py.Group):
                raise DataFileError(f"{path}: required group /{grp} is missing (the flight schema: "
                                    f"{SCHEMA_DOC})")
        if version == 1 and ("gnss" in f or "receivers" in f):
            raise DataFileError(f"{path}: /gnss and /receivers need schema_version 2 (this file "
                                "says 1); write the file with schema_version 2")
        t, dv = _read_telemetry(f, path)
        rt, st, kinds, val, sig = _read_radar(f, path, t, version)
        stations, sids, snames, receivers, id_num, st = _read_network(f, path, version, st)
        gnss = None if version == 1 else _read_gnss(f, path, t, {r[0]: n for n, r in receivers.items()})
        dup = duplicate_radar(rt, st, kinds)
        if dup is not None:
            raise DataFileError(f"{path}:/radar: " + duplicate_message(
                rt, st, kinds, dup, "keep one of each (a TDM imported twice with tdm-import --append adds "
                "its records again)"))
        truth = _read_truth(f, path, t, id_num)
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()
                 if k in ("description", "epoch0_utc", "seed", "malfunction", "truth_model", "object_name",
                          "object_id")}
        for k in ("object_name", "object_id", "truth_model"):
            v = attrs.get(k)
            if v is not None and not (isinstance(v, str) and v.strip() and v.isascii() and v.isprintable()):
                raise DataFileError(f"{path}: file attribute {k!r} = {v!r}: give printable ASCII text "
                                    f"({SCHEMA_DOC})")
        if "epoch0_utc" in attrs:
            from .ccsds import check_epoch0  # the CCSDS time-code parser tdm-import/export use
            check_epoch0(attrs["epoch0_utc"], f"{path}: file attribute 'epoch0_utc'", DataFileError)
    order = np.lexsort((st, rt))
    return Flight(frame=LaunchFrame(lat * DEG_RAD, lon * DEG_RAD, h, az * DEG_RAD),
                  telemetry=Telemetry(t, dv), radar_t_s=rt[order], radar_station=st[order],
                  radar_kind=kinds[order], radar_value=val[order], radar_sigma=sig[order],
                  stations=stations, quantum_m_s=quantum, truth=truth, attrs=attrs,
                  station_ids=sids, station_names=snames, receivers=receivers, gnss=gnss)
