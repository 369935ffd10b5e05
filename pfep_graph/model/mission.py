"""Missions: a vehicle's reference trajectory, platform error model and tracking network.

A mission is read from a strict TOML file (schema in docs/schemas.md, "Mission file"; every
error names the file, the table and the key). Bundled missions live in
``datasets/missions/``: ``tr-da1569`` (the report's Saturn V-class ascent from Cape Kennedy
over the nine radars of Table 5-2; the default everywhere) and ``gnss-ascent`` (an
Electron-class two-stage ascent from Andøya, docs/design.md, "Mission gnss-ascent").

:func:`get_mission` takes a bundled name or a file path; a mission read from a file is
remembered under its name, so that cases (which carry the mission's name) find it again.
"""
from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..data.report_tables import (
    ERROR_TYPES,
    datasets_dir,
    load_error_sources,
    load_stations,
)
from ..errors import MissionError
from ..physics.constants import DEG_RAD
from .network import STATION_KINDS, TrackingStation, from_table_5_2

DEFAULT_MISSION = "tr-da1569"
BUNDLED = ("tr-da1569", "gnss-ascent")
_NAME = re.compile(r"[A-Za-z0-9_-]+")
_STATION_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,31}")
_TOP = {"mission", "launch", "trajectory", "platform", "network"}
_KEYS = {
    "mission": {"name", "description", "case"},
    "launch": {"latitude_deg", "longitude_deg", "height_m", "azimuth_deg"},
    "trajectory": {"nominal", "flight"},
    "platform": {"sources", "neglected", "sigma", "sigma_convention", "g_sensitive_scale",
                 "telemetry_quantum_m_s"},
    "network": {"report_table", "station_ids", "station", "gnss"},
    "station": {"id", "name", "latitude_deg", "longitude_deg", "height_m", "location_sigma_m",
                "clock_sigma_s", "elevation_mask_deg", "max_range_m", "observables"},
    "observable": {"random_sigma", "bias_sigma"},
    "gnss": {"id", "name", "rate_hz", "observables", "position_sigma_enu_m",
             "velocity_sigma_enu_m_s", "position_bias_sigma_m", "velocity_bias_sigma_m_s"},
}
_FRAME_TOL_DEG = 1e-9
# the stations of a mission other than the report's are numbered 10, 11, ... in file order
# (the numbers flight files give stations beyond the report's nine); codes 100 x number + type
FIRST_STATION_NUMBER = 10


@dataclass(frozen=True)
class Mission:
    """One mission (see the module docstring); SI inside.

    ``sources`` the platform error sources (program numbers) of the mission's case,
    ``neglected`` those of them handled with the neglect option, ``source_sigma`` per-source
    prior sigmas ((program, sigma SI) pairs, replacing the Section 3 value),
    ``stations`` the ground trackers, ``gnss`` the receivers, ``case`` the name of the
    mission's default case.
    """

    name: str
    description: str
    path: Path | None = field(compare=False)
    launch_lat_deg: float
    launch_lon_deg: float
    launch_h_m: float
    azimuth_deg: float
    nominal_path: Path
    sources: tuple
    neglected: tuple
    source_sigma: tuple
    sigma_convention: str
    g_sensitive_scale: object
    stations: tuple
    gnss: tuple
    case: str
    reference: str = "nominal"          # "nominal": a nominal-schema file; "flight": a flight's telemetry
    telemetry_quantum_m_s: float = 0.05  # the platform's velocity pulse (what flights are simulated with)

    @property
    def station_numbers(self) -> tuple:
        return tuple(s.number for s in self.stations)

    def station(self, key) -> TrackingStation:
        """A station by number or identifier."""
        for s in self.stations:
            if s.number == key or s.id == key:
                return s
        raise KeyError(f"mission {self.name!r} has no station {key!r}; its stations are "
                       f"{', '.join(s.id for s in self.stations) or 'none'}")

    @property
    def observables(self) -> tuple:
        """Every observable of the network (station kinds, then GNSS)."""
        out = [k for k in STATION_KINDS if any(k in s.kinds for s in self.stations)]
        for g in self.gnss:
            out += [k for k in g.kinds if k not in out]
        return tuple(out)

    def nominal(self):
        """The reference trajectory (schema ``nominal``)."""
        from ..data import nominal
        if self.reference == "flight":
            return nominal.from_flight(str(self.nominal_path))
        return nominal.load(str(self.nominal_path))


_REGISTRY: dict = {}


def bundled_path(name: str) -> Path:
    return datasets_dir() / "missions" / f"{name}.toml"


def get_mission(spec=None) -> Mission:
    """A mission by bundled name, by the name of one read before, or from a TOML file."""
    spec = DEFAULT_MISSION if spec is None else spec
    if isinstance(spec, Mission):
        return spec
    key = str(spec)
    if key in _REGISTRY:
        return _REGISTRY[key]
    if key in BUNDLED:
        m = load_mission_file(bundled_path(key))
        _REGISTRY[key] = m
        return m
    p = Path(key)
    if p.suffix == ".toml" or p.exists() or "/" in key:
        m = load_mission_file(p)
        if m.name in BUNDLED and m.name not in _REGISTRY:
            get_mission(m.name)
        old = _REGISTRY.get(m.name)
        if old is not None and old != m:
            raise MissionError(f"{p}: [mission] name = {m.name!r} is already the name of "
                               f"{'a bundled mission' if m.name in BUNDLED else 'another mission file'}; "
                               "choose another name")
        _REGISTRY[m.name] = m
        _REGISTRY[key] = m
        return m
    raise MissionError(f"unknown mission {key!r}; bundled missions: {', '.join(BUNDLED)} "
                       "(list them with 'pfep-graph missions'), or give the path of a TOML "
                       "mission file")


# ---------------------------------------------------------------------------
# the TOML reader
# ---------------------------------------------------------------------------
def _read_toml(path: Path) -> dict:
    if path.is_dir():
        raise MissionError(f"{path}: is a folder, not a mission file; give a TOML mission file")
    if not path.is_file():
        raise MissionError(f"{path}: mission file not found")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MissionError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise MissionError(f"{path}: cannot read the mission file ({exc.strerror or exc})") from None


class _Reader:
    """Typed access to one table of a mission file, with errors naming file, table, key."""

    def __init__(self, path: Path, table: str, tab, allowed: set):
        self.path, self.table = path, table
        if not isinstance(tab, dict):
            self.fail(None, "must be a table")
        unknown = set(tab) - allowed
        if unknown:
            self.fail(None, f"unknown key(s) {', '.join(sorted(unknown))}; allowed keys: "
                      f"{', '.join(sorted(allowed))}")
        self.tab = tab

    def fail(self, key, msg):
        where = f"{self.path}: [{self.table}]" + (f" {key}" if key else "")
        raise MissionError(f"{where} {msg}" if msg.startswith("= ") else f"{where}: {msg}")

    def has(self, key) -> bool:
        return key in self.tab

    def real(self, key, default=None, lo=None, hi=None, lo_open=False):
        if key not in self.tab:
            if default is None:
                self.fail(key, "is missing; give a number")
            return default
        v = self.tab[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(key, f"= {v!r} must be a finite number")
        v = float(v)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            self.fail(key, f"= {v!r} must be {'>' if lo_open else '>='} {lo:g}")
        if hi is not None and v > hi:
            self.fail(key, f"= {v!r} must be <= {hi:g}")
        return v

    def text(self, key, default=None, pattern=None, what="a string"):
        if key not in self.tab:
            if default is None:
                self.fail(key, f"is missing; give {what}")
            return default
        v = self.tab[key]
        if not isinstance(v, str) or not v.strip():
            self.fail(key, f"= {v!r} must be {what}")
        if pattern is not None and not pattern.fullmatch(v):
            self.fail(key, f"= {v!r} must be {what}")
        return v


def _launch(path, doc) -> dict:
    r = _Reader(path, "launch", doc.get("launch", {}), _KEYS["launch"])
    return {"launch_lat_deg": r.real("latitude_deg", lo=-90.0, hi=90.0),
            "launch_lon_deg": r.real("longitude_deg", lo=-180.0, hi=360.0),
            "launch_h_m": r.real("height_m", 0.0, lo=-1e4, hi=1e4),
            "azimuth_deg": r.real("azimuth_deg", lo=0.0, hi=360.0)}


def _resolve(path: Path, name: str) -> Path:
    """A file named in a mission file: relative to the mission file's folder."""
    return (path.parent / name).resolve()


def _trajectory(path, doc, launch) -> tuple:
    """(path, "nominal" | "flight") of the reference trajectory, checked against [launch]."""
    from ..data import nominal
    r = _Reader(path, "trajectory", doc.get("trajectory", {}), _KEYS["trajectory"])
    if r.has("nominal") == r.has("flight"):
        r.fail(None, "give one of nominal = \"FILE\" (a nominal-schema file) or flight = "
               "\"FILE\" (a flight file: the trajectory its telemetry implies)")
    kind = "nominal" if r.has("nominal") else "flight"
    rel = r.text(kind, what=f"the path of a {kind}-schema HDF5 file (relative to the mission "
                 "file's folder)")
    p = _resolve(path, rel)
    if not p.is_file():
        r.fail(kind, f"= {rel!r}: file {p} not found; give a file in the {kind} schema "
               "(docs/schemas.md)")
    try:
        nom = nominal.load(str(p)) if kind == "nominal" else nominal.from_flight(str(p))
    except MissionError:
        raise
    except Exception as exc:  # noqa: BLE001 - the reader's own message names the dataset
        r.fail(kind, f"= {rel!r}: {exc}")
    a = nom.attrs
    for key, attr in (("latitude_deg", "pad_lat_deg"), ("longitude_deg", "pad_lon_deg"),
                      ("height_m", "pad_h_m"), ("azimuth_deg", "azimuth_deg")):
        mine = launch[{"latitude_deg": "launch_lat_deg", "longitude_deg": "launch_lon_deg",
                       "height_m": "launch_h_m", "azimuth_deg": "azimuth_deg"}[key]]
        if abs(float(a[attr]) - mine) > _FRAME_TOL_DEG:
            raise MissionError(f"{path}: [launch] {key} = {mine!r} differs from the reference "
                               f"trajectory's {attr} = {float(a[attr])!r} ({p.name}); the launch "
                               "site and azimuth define the platform frame of that trajectory: "
                               "make them agree")
    return p, kind


def _source_key(r: _Reader, key, value_key):
    srcs = load_error_sources()
    for s in srcs:
        if str(s.program) == str(key) or s.name == key:
            return s.program
    r.fail(value_key, f"names source {key!r}: give a program number 1-30 or a source name "
           "such as 'acc_bias_x'")


def _platform(path, doc, n_default) -> dict:
    r = _Reader(path, "platform", doc.get("platform", {}), _KEYS["platform"])
    srcs = r.tab.get("sources", "nominal")
    if srcs == "nominal":
        srcs = list(n_default)
    elif srcs == "all":
        srcs = list(range(1, 31))
    if not isinstance(srcs, list) or not all(isinstance(p, int) and not isinstance(p, bool)
                                             and 1 <= p <= 30 for p in srcs):
        r.fail("sources", f"= {srcs!r} must be a list of program numbers 1-30, 'nominal' or 'all'")
    if len(set(srcs)) != len(srcs):
        r.fail("sources", "lists a source twice; name each once")
    neg = r.tab.get("neglected", [])
    if not isinstance(neg, list) or any(p not in srcs for p in neg) or len(set(neg)) != len(neg):
        r.fail("neglected", f"= {neg!r} must list sources of 'sources', each once")
    sig = r.tab.get("sigma", {})
    if not isinstance(sig, dict):
        r.fail("sigma", "must be a table of source = prior sigma (SI)")
    pairs = []
    for k, v in sig.items():
        prog = _source_key(r, k, f"sigma.{k}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            r.fail(f"sigma.{k}", f"= {v!r} must be a positive finite prior sigma in SI units")
        if prog not in srcs:
            r.fail(f"sigma.{k}", f"source {prog} is not in 'sources'")
        pairs.append((prog, float(v)))
    conv = r.text("sigma_convention", "report")
    if conv not in ("report", "physical"):
        r.fail("sigma_convention", f"= {conv!r}; use 'report' (tabulated values used as sigma) or "
               "'physical' (tabulated / 3)")
    g = r.tab.get("g_sensitive_scale", "inferred")
    if not (g == "inferred" or (isinstance(g, (int, float)) and not isinstance(g, bool)
                                and math.isfinite(g) and g > 0)):
        r.fail("g_sensitive_scale", f"= {g!r}; use 'inferred' or a positive number")
    return {"sources": tuple(srcs), "neglected": tuple(neg), "source_sigma": tuple(sorted(pairs)),
            "sigma_convention": conv, "g_sensitive_scale": g if g == "inferred" else float(g),
            "telemetry_quantum_m_s": r.real("telemetry_quantum_m_s", 0.05, lo=0.0, hi=1.0)}


def _report_network(path, r: _Reader) -> tuple:
    table = r.text("report_table", what="the bundled Table 5-2 file name")
    if table != "stations.csv":
        r.fail("report_table", f"= {table!r}: only the report's 'stations.csv' (Table 5-2) is "
               "read this way; define other stations as [[network.station]] tables")
    ids = r.tab.get("station_ids", {})
    stations = load_stations()
    if not isinstance(ids, dict) or set(ids) != {str(s.number) for s in stations}:
        r.fail("station_ids", "must map every Table 5-2 station number (\"1\" .. \"9\") to an id")
    out = []
    for s in stations:
        sid = ids[str(s.number)]
        if not isinstance(sid, str) or not _STATION_ID.fullmatch(sid):
            r.fail(f"station_ids.{s.number}", f"= {sid!r}: an id is 1-32 letters, digits, '-', "
                   "'_' or '.', starting with a letter or digit")
        out.append(from_table_5_2(s, sid))
    return tuple(out)


def _observables(path, table, st_reader, obs) -> tuple:
    if not isinstance(obs, dict) or not obs:
        st_reader.fail("observables", "must be a table with one sub-table per observable "
                       f"({', '.join(STATION_KINDS)})")
    rnd, bias = [], []
    for kind in obs:
        if kind not in STATION_KINDS:
            st_reader.fail(f"observables.{kind}", f"unknown observable; a station measures "
                           f"{', '.join(STATION_KINDS)} (GNSS fixes: [[network.gnss]])")
    for kind in STATION_KINDS:
        if kind not in obs:
            continue
        r = _Reader(path, f"{table}.observables.{kind}", obs[kind], _KEYS["observable"])
        rnd.append((kind, r.real("random_sigma", lo=0.0, lo_open=True)))
        bias.append((kind, r.real("bias_sigma", 0.0, lo=0.0)))
    return tuple(rnd), tuple(bias)


def _station(path, i, tab) -> TrackingStation:
    r = _Reader(path, f"network.station #{i + 1}", tab, _KEYS["station"])
    sid = r.text("id", pattern=_STATION_ID, what="a short id: 1-32 letters, digits, '-', '_' or "
                 "'.', starting with a letter or digit (e.g. 'AND-CBAND')")
    table = f"network.station {sid}"
    r.table = table
    loc = r.tab.get("location_sigma_m", [0.0, 0.0, 0.0])
    if (not isinstance(loc, list) or len(loc) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) and v >= 0 for v in loc)):
        r.fail("location_sigma_m", f"= {loc!r} must be [north, east, up] sigmas in m, each >= 0")
    rnd, bias = _observables(path, table, r, r.tab.get("observables"))
    mask = r.real("elevation_mask_deg", -1.0, lo=0.0, hi=89.999) if r.has("elevation_mask_deg") else None
    clock = r.real("clock_sigma_s", 0.0, lo=0.0)
    if clock > 0.0 and any(k == "range_rate" for k, _ in rnd):
        r.fail("clock_sigma_s", f"= {clock!r}: a clock (time-tag) bias on a station that measures "
               "range_rate is not supported (its partial needs the vehicle's acceleration); set "
               "clock_sigma_s = 0 for this station")
    return TrackingStation(
        number=FIRST_STATION_NUMBER + i, id=sid, name=r.text("name", sid), radar=r.text("name", sid),
        lat_rad=r.real("latitude_deg", lo=-90.0, hi=90.0) * DEG_RAD,
        lon_rad=r.real("longitude_deg", lo=-180.0, hi=360.0) * DEG_RAD,
        h_m=r.real("height_m", 0.0, lo=-1e4, hi=1e4), random_sigmas=rnd, bias_sigma_by_kind=bias,
        loc_north_m=float(loc[0]), loc_east_m=float(loc[1]), loc_up_m=float(loc[2]),
        clock_sigma_s=clock,
        max_range_m=r.real("max_range_m", lo=0.0, lo_open=True), elevation_mask_deg=mask,
        label_text=sid)


def _sigmas3(r: _Reader, key):
    v = r.tab.get(key)
    if v is None:
        return None
    if (not isinstance(v, list) or len(v) != 3
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                       and math.isfinite(x) and x > 0 for x in v)):
        r.fail(key, f"= {v!r} must be [east, north, up] sigmas, each > 0")
    return tuple(float(x) for x in v)


def _gnss(path, i, tab, number: int):
    """A [[network.gnss]] table as a :class:`pfep_graph.model.gnss.GnssReceiver`."""
    r = _Reader(path, f"network.gnss #{i + 1}", tab, _KEYS["gnss"])
    gid = r.text("id", pattern=_STATION_ID, what="a short id (e.g. 'GNSS-1')")
    r.table = f"network.gnss {gid}"
    rate = r.real("rate_hz", lo=0.0, lo_open=True)
    step = 10.0 / rate
    if abs(step - round(step)) > 1e-9 or round(step) < 1:
        r.fail("rate_hz", f"= {rate:g} must divide the 10 Hz telemetry rate (10, 5, 2, 1, 0.5 ...)")
    kinds = r.tab.get("observables", ["gnss_position", "gnss_velocity"])
    if (not isinstance(kinds, list) or not kinds or len(set(kinds)) != len(kinds)
            or any(k not in ("gnss_position", "gnss_velocity") for k in kinds)):
        r.fail("observables", f"= {kinds!r} must list gnss_position and / or gnss_velocity, once each")
    kw = {}
    for key, arg, kind in (("position_sigma_enu_m", "sigma_position_enu_m", "gnss_position"),
                           ("velocity_sigma_enu_m_s", "sigma_velocity_enu_m_s", "gnss_velocity")):
        v = _sigmas3(r, key)
        if kind in kinds and v is None:
            r.fail(key, f"is missing; {kind} fixes need their [east, north, up] sigmas")
        if v is not None:
            kw[arg] = v
    try:
        from .gnss import GnssReceiver
    except ImportError:
        r.fail(None, "GNSS receivers need the GNSS observables (gnss_position, gnss_velocity), "
               "which this build does not have; remove the [[network.gnss]] table")
    return GnssReceiver(number=number, ident=gid, name=r.text("name", gid), kinds=tuple(kinds),
                        rate_hz=rate, bias_position_sigma_m=r.real("position_bias_sigma_m", 0.0, lo=0.0),
                        bias_velocity_sigma_m_s=r.real("velocity_bias_sigma_m_s", 0.0, lo=0.0), **kw)


def _network(path, doc) -> tuple:
    r = _Reader(path, "network", doc.get("network", {}), _KEYS["network"])
    if r.has("report_table"):
        if r.has("station"):
            r.fail("station", "give either report_table (the report's Table 5-2) or "
                   "[[network.station]] tables, not both")
        stations = _report_network(path, r)
    else:
        tabs = r.tab.get("station", [])
        if not isinstance(tabs, list):
            r.fail("station", "must be an array of tables: write [[network.station]]")
        stations = tuple(_station(path, i, t) for i, t in enumerate(tabs))
    ids = [s.id for s in stations]
    dup = sorted({x for x in ids if ids.count(x) > 1})
    if dup:
        r.fail("station", f"id {dup[0]!r} is defined twice; give every station its own id")
    gtabs = r.tab.get("gnss", [])
    if not isinstance(gtabs, list):
        r.fail("gnss", "must be an array of tables: write [[network.gnss]]")
    first = FIRST_STATION_NUMBER + len(stations) if not r.has("report_table") else 10
    gnss = tuple(_gnss(path, i, t, first + i) for i, t in enumerate(gtabs))
    if len(gnss) > 1:
        r.fail("gnss", "one GNSS receiver per mission is supported; give one [[network.gnss]]")
    clash = sorted(set(ids) & {g.ident for g in gnss})
    if clash:
        r.fail("gnss", f"id {clash[0]!r} is also a station's id; give every tracker its own id")
    if not stations and not gnss:
        r.fail(None, "has no stations and no GNSS receiver; give [[network.station]] or "
               "[[network.gnss]] tables")
    return stations, gnss


def load_mission_file(path) -> Mission:
    """Read and check a mission file (docs/schemas.md, "Mission file")."""
    from ..data.report_tables import load_nominal_model
    path = Path(path)
    doc = _read_toml(path)
    unknown = set(doc) - _TOP
    if unknown:
        raise MissionError(f"{path}: unknown top-level key(s) {', '.join(sorted(unknown))}; the "
                           f"tables are [{'], ['.join(sorted(_TOP))}]")
    for t in _TOP:
        if t not in doc and t != "network":
            raise MissionError(f"{path}: the table [{t}] is missing")
    m = _Reader(path, "mission", doc["mission"], _KEYS["mission"])
    name = m.text("name", pattern=_NAME, what="a name of letters, digits, '_' and '-'")
    launch = _launch(path, doc)
    nom_path, reference = _trajectory(path, doc, launch)
    plat = _platform(path, doc, load_nominal_model()[0])
    stations, gnss = _network(path, doc)
    case = m.text("case", name, pattern=_NAME, what="the name of the mission's default case")
    return Mission(name=name, description=m.text("description", ""), path=path, **launch,
                   nominal_path=nom_path, **plat, stations=stations, gnss=gnss, case=case,
                   reference=reference)


def error_type_name(et: int) -> str:
    return ERROR_TYPES[et]


def flight_for_mission(flight, mission):
    """The flight with its stations and GNSS receivers numbered as the mission's, matched by
    identifier (so the mission's prior sigmas and codes apply); a station or receiver the
    mission does not define is refused, naming it and the mission's trackers."""
    from dataclasses import replace

    import numpy as np

    own = {s.id: s.number for s in mission.stations}
    own.update({g.ident: g.number for g in mission.gnss})
    ids = {n: flight.station_ids[n] for n in flight.stations}
    ids.update({n: r[0] for n, r in flight.receivers.items()})
    for what, table, pool in (("station", "[[network.station]]", flight.stations),
                              ("GNSS receiver", "[[network.gnss]]", flight.receivers)):
        unknown = sorted(ids[n] for n in pool if ids[n] not in own)
        if unknown:
            raise MissionError(f"the flight's {what} {unknown[0]!r} is not a tracker of mission "
                               f"{mission.name!r} (its trackers: {', '.join(own) or 'none'}); define "
                               f"it in the mission file ({table} with this id) or give the flight's "
                               "mission with --mission")
    new = {n: own[i] for n, i in ids.items()}
    if all(n == m for n, m in new.items()):
        return flight
    num = np.vectorize(lambda n: new[int(n)], otypes=[int])
    truth = flight.truth
    if truth is not None and len(truth.get("tracking_code", ())):
        codes = np.asarray(truth["tracking_code"])
        truth = dict(truth, tracking_code=np.array(
            [100 * new[int(c) // 100] + int(c) % 100 for c in codes], dtype=np.int64))
    gnss = flight.gnss
    if gnss is not None and len(gnss):
        gnss = replace(gnss, receiver=num(gnss.receiver))
    return replace(flight, radar_station=num(flight.radar_station) if flight.n_obs else flight.radar_station,
                   stations={new[n]: p for n, p in flight.stations.items()},
                   station_ids={new[n]: flight.station_ids[n] for n in flight.stations},
                   station_names={new[n]: flight.station_names.get(n, ids[n]) for n in flight.stations},
                   receivers={new[n]: r for n, r in flight.receivers.items()}, gnss=gnss, truth=truth)
