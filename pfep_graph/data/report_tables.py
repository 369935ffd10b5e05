"""Readers of the bundled data files (the report's tables) with validation.

The files live in ``datasets/`` of the checkout and are installed as the
package ``pfep_graph.datasets``. Values are stored in the report's units
with a unit column; the readers convert to SI and check every field, and
fail with :class:`DataFileError` naming the file, row and field.
"""
from __future__ import annotations

import csv
import importlib.resources
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from ..errors import DataFileError
from ..physics.constants import DEG_RAD, FT_M, MRAD_RAD, NMI_M, report_to_si

# Tracking-bias error types (Appendix A code = station * 100 + type)
ERROR_TYPES = {
    1: "range",
    2: "range_rate",
    3: "azimuth",
    4: "elevation",
    5: "azimuth_rate",
    6: "elevation_rate",
    7: "latitude",
    8: "longitude",
    9: "altitude",
    10: "clock",
    # beyond Appendix A: a GNSS receiver's position and velocity biases, ECEF axes
    19: "gnss_position_x",
    20: "gnss_position_y",
    21: "gnss_position_z",
    22: "gnss_velocity_x",
    23: "gnss_velocity_y",
    24: "gnss_velocity_z",
}
ERROR_TYPE_UNITS_SI = {1: "m", 2: "m/s", 3: "rad", 4: "rad", 5: "rad/s", 6: "rad/s",
                       7: "m", 8: "m", 9: "m", 10: "s", 19: "m", 20: "m", 21: "m",
                       22: "m/s", 23: "m/s", 24: "m/s"}
GNSS_BIAS_TYPES = (19, 20, 21, 22, 23, 24)
# Station identifiers of the report's nine radars (flight files of schema version 2 name
# stations by identifier; version 1 files number them 1-9, read as these): the Eastern Range
# site abbreviation and the radar type.
REPORT_STATION_IDS = {1: "CNV-FPS16", 2: "MLA-TPQ18", 3: "PAT-FPQ6", 4: "GBI-FPS16",
                      5: "GBI-TPQ18", 6: "BDA-FPS16", 7: "BDA-FPQ6", 8: "GTK-TPQ18",
                      9: "ANT-FPQ6"}
MEASUREMENT_BIAS_TYPES = (1, 2, 3, 4, 5, 6)
LOCATION_TYPES = (7, 8, 9)
# Clock (time-tag) bias sigma when a case estimates it: 1 ms, the per-pass
# time-tag uncertainty of the public radar facts [A] (docs/references.md, "Platform
# and tracking facts"; docs/design.md, "Clock bias"); the report has no value and
# its nominal model has no clock term.
DEFAULT_CLOCK_SIGMA_S = 1.0e-3


def datasets_dir() -> Path:
    """Folder of the bundled data files (installed package data)."""
    try:
        return Path(str(importlib.resources.files("pfep_graph.datasets")))
    except ModuleNotFoundError:  # running from a checkout without install
        return Path(__file__).resolve().parents[2] / "datasets"


def dataset_path(name: str) -> Path:
    """Path of one bundled data file; raises DataFileError when missing."""
    p = datasets_dir() / name
    if not p.is_file():
        raise DataFileError(f"{p}: bundled data file is missing; reinstall pfep-graph "
                            "(pip install .) or regenerate it with the scripts in scripts/")
    return p


def _read_csv(path: Path, required: tuple[str, ...]):
    if not path.is_file():
        raise DataFileError(f"{path}: data file not found")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            header = reader.fieldnames or []
            missing = [c for c in required if c not in header]
            if missing:
                raise DataFileError(f"{path}: missing column(s) {', '.join(missing)}; "
                                    f"the header must contain {', '.join(required)}")
            rows = list(reader)
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{path}: not a UTF-8 CSV file ({exc})") from None
    except csv.Error as exc:     # NUL bytes, an over-long field, a bad quote
        raise DataFileError(f"{path}: line {reader.line_num}: not a readable CSV row ({exc}); "
                            "fix or regenerate the file") from None
    if not rows:
        raise DataFileError(f"{path}: no data rows")
    for i, row in enumerate(rows, start=2):
        if None in row:
            raise DataFileError(f"{path}: row {i} has more fields than the header")
        short = [k for k, v in row.items() if v is None]
        if short:
            raise DataFileError(f"{path}: row {i} is truncated (no value for "
                                f"{', '.join(short)}); give every column")
    return rows


def _num(path, i, row, field, *, positive=False, nonnegative=False, optional=False):
    raw = (row.get(field) or "").strip()
    if raw == "":
        if optional:
            return None
        raise DataFileError(f"{path}: row {i}, field {field!r} is empty; give a number")
    try:
        x = float(raw)
    except ValueError:
        raise DataFileError(f"{path}: row {i}, field {field!r} = {raw!r} is not a number") from None
    if not math.isfinite(x):
        raise DataFileError(f"{path}: row {i}, field {field!r} = {raw!r} is not finite")
    if positive and x <= 0.0:
        raise DataFileError(f"{path}: row {i}, field {field!r} = {x} must be > 0")
    if nonnegative and x < 0.0:
        raise DataFileError(f"{path}: row {i}, field {field!r} = {x} must be >= 0")
    return x


def _int(path, i, row, field):
    x = _num(path, i, row, field)
    if x != int(x):
        raise DataFileError(f"{path}: row {i}, field {field!r} = {x} must be an integer")
    return int(x)


def _bool(path, i, row, field):
    raw = (row.get(field) or "").strip().lower()
    if raw in ("true", "1", "yes"):
        return True
    if raw in ("false", "0", "no"):
        return False
    raise DataFileError(f"{path}: row {i}, field {field!r} = {raw!r}; use true or false")


# ---------------------------------------------------------------------------
# guidance error sources
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ErrorSource:
    """One of the 30 platform error sources (report Section 3 list).

    ``sigma`` is in SI (``unit_si``); ``sigma_report`` in the report's unit.
    """

    program: int
    name: str
    symbol: str
    kind: str
    axis: str
    unit_report: str
    sigma_report: float
    sigma: float
    in_nominal: bool
    provenance: str

    @property
    def unit_si(self) -> str:
        return si_unit_of(self.unit_report)

    @property
    def g_sensitive(self) -> bool:
        return 22 <= self.program <= 30


def si_unit_of(unit: str) -> str:
    """The SI unit a report unit converts to (km -> m, ft -> m, mrad -> rad)."""
    u = unit.replace("km", "m").replace("ft", "m")
    return u.replace("mrad", "rad").replace("deg", "rad")


@lru_cache(maxsize=None)
def load_error_sources(path: str | None = None) -> tuple[ErrorSource, ...]:
    """The 30 guidance error sources, ordered by program number."""
    p = Path(path) if path else dataset_path("error_sources.csv")
    req = ("program", "name", "symbol", "kind", "axis", "unit", "sigma", "in_nominal", "provenance")
    rows = _read_csv(p, req)
    out = []
    for i, row in enumerate(rows, start=2):
        prog = _int(p, i, row, "program")
        unit = row["unit"].strip()
        sig = _num(p, i, row, "sigma", positive=True)
        try:
            sig_si = report_to_si(sig, unit)
        except ValueError as exc:
            raise DataFileError(f"{p}: row {i}, field 'unit': {exc}") from None
        if not math.isfinite(sig_si):
            raise DataFileError(f"{p}: row {i}, field 'sigma' = {sig} {unit} overflows in SI; "
                                "give a finite sigma")
        for fld in ("name", "kind"):
            if not row[fld].strip():
                raise DataFileError(f"{p}: row {i}, field {fld!r} is empty")
        out.append(ErrorSource(prog, row["name"].strip(), row["symbol"].strip(),
                               row["kind"].strip(), row["axis"].strip(), unit, sig, sig_si,
                               _bool(p, i, row, "in_nominal"), row["provenance"].strip()))
    progs = [s.program for s in out]
    if progs != list(range(1, 31)):
        raise DataFileError(f"{p}: program numbers must be 1..30 in order, found {progs}")
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        raise DataFileError(f"{p}: source names must be unique")
    return tuple(out)


def source_by_key(key) -> ErrorSource:
    """Look up a guidance error source by program number or name."""
    srcs = load_error_sources()
    if isinstance(key, str) and key.isdigit():
        key = int(key)
    for s in srcs:
        if s.program == key or s.name == key:
            return s
    raise KeyError(f"unknown guidance error source {key!r}; use a program number 1-30 "
                   "or a name such as 'acc_scale_x'")


# ---------------------------------------------------------------------------
# radars
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Station:
    """One C-band radar of Table 5-2 (SI inside).

    Sigmas: ``random_*`` of the white measurement noise, ``bias_*`` of the
    constant measurement biases, ``loc_*`` of the station-location errors
    (north, east, up displacements in m).
    """

    number: int
    name: str
    radar: str
    etr_id: str
    lat_rad: float
    lon_rad: float
    h_m: float
    random_range_m: float
    random_az_rad: float
    random_el_rad: float
    bias_range_m: float
    bias_az_rad: float
    bias_el_rad: float
    loc_north_m: float
    loc_east_m: float
    loc_up_m: float
    max_range_m: float
    provenance: str

    @property
    def label(self) -> str:
        return f"{self.name} {self.radar}"

    @property
    def ident(self) -> str:
        """Station identifier (flight schema version 2), e.g. ``CNV-FPS16``."""
        return REPORT_STATION_IDS[self.number]

    def bias_sigma(self, error_type: int) -> float:
        """Prior sigma (SI) of the tracking bias of this type at this station."""
        table = {1: self.bias_range_m, 3: self.bias_az_rad, 4: self.bias_el_rad,
                 7: self.loc_north_m, 8: self.loc_east_m, 9: self.loc_up_m,
                 10: DEFAULT_CLOCK_SIGMA_S}
        if error_type not in table:
            raise KeyError(f"Table 5-2 gives no sigma for error type {error_type:02d} "
                           f"({ERROR_TYPES.get(error_type, '?')}) at station {self.number}; "
                           "set it in the case file")
        return table[error_type]


@lru_cache(maxsize=None)
def load_stations(path: str | None = None) -> tuple[Station, ...]:
    """The nine radars of Table 5-2, numbered as in Appendix A."""
    p = Path(path) if path else dataset_path("stations.csv")
    req = ("station", "name", "radar", "etr_id", "lat_deg_n", "lon_deg_w", "alt_ft",
           "random_range_ft", "random_az_mrad", "random_el_mrad", "loc_lat_ft", "loc_lon_ft",
           "loc_alt_ft", "bias_range_ft", "bias_az_mrad", "bias_el_mrad", "max_range_nmi",
           "provenance")
    rows = _read_csv(p, req)
    out = []
    for i, row in enumerate(rows, start=2):
        n = _int(p, i, row, "station")
        if not 1 <= n <= 9:
            raise DataFileError(f"{p}: row {i}, field 'station' = {n}: stations are 1-9 "
                                "(one digit of the Appendix A tracking code)")
        lat = _num(p, i, row, "lat_deg_n")
        lon_w = _num(p, i, row, "lon_deg_w")
        if not -90.0 <= lat <= 90.0:
            raise DataFileError(f"{p}: row {i}, field 'lat_deg_n' = {lat} outside [-90, 90]")
        if not -180.0 <= lon_w <= 180.0:
            raise DataFileError(f"{p}: row {i}, field 'lon_deg_w' = {lon_w} outside [-180, 180] "
                                "(degrees west; east longitudes are negative)")
        for fld in ("name", "radar"):
            if not row[fld].strip():
                raise DataFileError(f"{p}: row {i}, field {fld!r} is empty; it names the TDM "
                                    "participant of the station")
        out.append(Station(
            number=n, name=row["name"].strip(), radar=row["radar"].strip(),
            etr_id=row["etr_id"].strip(), lat_rad=lat * DEG_RAD, lon_rad=-lon_w * DEG_RAD,
            h_m=_num(p, i, row, "alt_ft") * FT_M,
            random_range_m=_num(p, i, row, "random_range_ft", positive=True) * FT_M,
            random_az_rad=_num(p, i, row, "random_az_mrad", positive=True) * MRAD_RAD,
            random_el_rad=_num(p, i, row, "random_el_mrad", positive=True) * MRAD_RAD,
            bias_range_m=_num(p, i, row, "bias_range_ft", nonnegative=True) * FT_M,
            bias_az_rad=_num(p, i, row, "bias_az_mrad", nonnegative=True) * MRAD_RAD,
            bias_el_rad=_num(p, i, row, "bias_el_mrad", nonnegative=True) * MRAD_RAD,
            loc_north_m=_num(p, i, row, "loc_lat_ft", nonnegative=True) * FT_M,
            loc_east_m=_num(p, i, row, "loc_lon_ft", nonnegative=True) * FT_M,
            loc_up_m=_num(p, i, row, "loc_alt_ft", nonnegative=True) * FT_M,
            max_range_m=_num(p, i, row, "max_range_nmi", positive=True) * NMI_M,
            provenance=row["provenance"].strip()))
    nums = [s.number for s in out]
    if sorted(nums) != nums or len(set(nums)) != len(nums):
        raise DataFileError(f"{p}: station numbers must be unique and increasing, found {nums}")
    return tuple(out)


def station_by_number(n: int) -> Station:
    for s in load_stations():
        if s.number == n:
            return s
    raise KeyError(f"unknown station {n}; the bundled radars are numbered "
                   f"{[s.number for s in load_stations()]}")


def split_code(code: int) -> tuple[int, int]:
    """Appendix A tracking code -> (station, error type); e.g. 308 -> (3, 8)."""
    code = int(code)
    st, et = divmod(code, 100)
    if st < 1 or et not in ERROR_TYPES:
        raise ValueError(f"{code} is not a tracking code: station digit x 100 + error type "
                         f"({', '.join(f'{k:02d} {v}' for k, v in ERROR_TYPES.items())})")
    return st, et


def tracking_sigma(code: int) -> float:
    """Prior sigma (SI) of a tracking bias from its Appendix A code."""
    st, et = split_code(code)
    return station_by_number(st).bias_sigma(et)


def all_tracking_codes() -> tuple[int, ...]:
    """Every tracking bias with a nonzero Table 5-2 sigma (R, A, E, La, Lo, Al)."""
    out = []
    for s in load_stations():
        for et in (1, 3, 4, 7, 8, 9):
            if s.bias_sigma(et) > 0.0:
                out.append(100 * s.number + et)
    return tuple(out)


@lru_cache(maxsize=None)
def load_nominal_model(path: str | None = None) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(guidance program numbers, tracking codes) of the 20 + 34 model."""
    p = Path(path) if path else dataset_path("nominal_model.csv")
    rows = _read_csv(p, ("code", "kind", "provenance"))
    g, t = [], []
    for i, row in enumerate(rows, start=2):
        c = _int(p, i, row, "code")
        kind = row["kind"].strip()
        if kind not in ("guidance", "tracking"):
            raise DataFileError(f"{p}: row {i}, field 'kind' = {kind!r}; use guidance or tracking")
        if kind == "guidance":
            if not 1 <= c <= 30:
                raise DataFileError(f"{p}: row {i}, field 'code': guidance program {c} outside 1..30")
            g.append(c)
        elif kind == "tracking":
            try:
                split_code(c)
            except ValueError as exc:
                raise DataFileError(f"{p}: row {i}, field 'code': {exc}") from None
            t.append(c)
        else:
            raise DataFileError(f"{p}: row {i}, field 'kind' = {kind!r}; use guidance or tracking")
    return tuple(g), tuple(t)


# ---------------------------------------------------------------------------
# published results
# ---------------------------------------------------------------------------
REPORT_TABLES = ("table_5_1", "table_5_3", "table_5_4", "table_6_1", "table_6_2",
                 "table_6_3", "table_6_4", "appendix_a_end")


@lru_cache(maxsize=None)
def load_report_table(name: str) -> tuple[dict, ...]:
    """Rows of one table of published results, numbers parsed to float.

    Values stay in the report's units (the files' ``unit`` columns or the
    unit in the column name); convert with :func:`constants.report_to_si`.
    """
    if name not in REPORT_TABLES:
        raise KeyError(f"unknown report table {name!r}; choose one of {', '.join(REPORT_TABLES)}")
    p = dataset_path(f"report_results/{name}.csv")
    rows = _read_csv(p, ("provenance",))
    text_fields = {"item", "station_label", "error_label", "symbol", "source", "unit",
                   "provenance", "note", "eliminated"}
    out = []
    for i, row in enumerate(rows, start=2):
        rec = {}
        for k, v in row.items():
            v = (v or "").strip()
            if k in text_fields or v == "":
                rec[k] = v if v != "" else None
            else:
                try:
                    rec[k] = float(v)
                except ValueError:
                    raise DataFileError(f"{p}: row {i}, field {k!r} = {v!r} is not a number") from None
        out.append(rec)
    return tuple(out)
