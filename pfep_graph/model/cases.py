"""Named cases: the report's studies as documented configurations.

A :class:`Case` says which error sources are in the model (estimated or
neglected), their prior sigmas, the tracking (stations, observables, rate,
accuracy) and the telemetry. The report's cases are defined here; users
define more in a TOML file (schema below; unknown keys are errors)::

    [case.my_study]                  # a table per case under [case]
    base = "nominal"                 # start from a named case (optional)
    description = "..."
    guidance = [1, 2, 3]             # program numbers in the model
    guidance_neglected = []          # subset handled with the neglect option
    tracking = [101, 104]            # Appendix A codes in the model, or "all"
    tracking_model = "case"          # "case": the tracking list; "data": from the flight's data
                                     # (reconstruct: every bias, location and clock of every
                                     # station the flight holds); a file that sets tracking gets
                                     # "case" (docs/design.md, "The estimation model from the data")
    tracking_neglected = []          # subset neglected, or "measurement" / "location"
    drop_guidance = [2, 3, 6]        # remove from the base case's list
    guidance_sigma_factor = 1.0      # multiplies every guidance prior sigma
    tracking_sigma_factor = 1.0      # multiplies every tracking sigma (random, bias, location)
    random_sigma_factor = 1.0        # further multiplies the random errors only
    stations = [1, 2, 3, 4, 5, 6, 7, 8, 9]
    observables = ["range", "azimuth", "elevation"]
    rate_hz = 1.0                    # must divide the 10 Hz telemetry rate (0.5, 1, 2, 5, 10)
    elevation_mask_deg = 3.0
    telemetry = true                 # false: tracking only (thrust unknown)
    telemetry_psd_m2_s3 = 0.0        # telemetry noise (velocity random walk)
    thrust_psd_m2_s3 = 1.0           # unknown-thrust process noise when telemetry = false
    initial_position_sigma_m = 0.0   # with the velocity sigma: both 0 (known) or both > 0
    initial_velocity_sigma_m_s = 0.0
    guidance_sigma = { acc_bias_x = 1e-4 }   # per-source prior sigma (SI, the tabulated value
                                     # before the sigma convention and factors), by program
                                     # number or name; replaces the Section 3 value
    tracking_sigma = { "308" = 5.0 } # per-bias prior sigma (SI) by tracking code
    sigma_convention = "report"      # "report": tabulated 3-sigma used as sigma; "physical": /3
    g_sensitive_scale = "inferred"   # or a number; scales the coefficients of sources 22-30
    output_times_s = [420.0]         # extra times for tables, epochs of the case (multiples of
                                     # 1 / rate_hz within the flight); the end is always included
    perfect_endpoint = false         # six perfect observations of the final state (Section 6.4)

A case belongs to a mission (docs/schemas.md, "Mission file"; default ``tr-da1569``,
the report's). The report's named cases are those of ``tr-da1569``; any other mission has one
named case, its own (named after the mission, or its ``[mission] case``): its platform
sources and every bias of every station with a nonzero prior sigma. ``stations`` are the
mission's station numbers (a case file may also give station ids), tracking codes are
``100 * station number + error type`` (the Appendix A codes for ``tr-da1569``).

Case names (the NAME of ``[case.NAME]``) are letters, digits, ``_`` and ``-``:
they become part of output file names. A file cannot redefine a built-in case;
``base`` names a built-in case or any case of the same file (before or after
it). Every list names each entry once.
"""
from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from ..data.report_tables import (
    LOCATION_TYPES,
    MEASUREMENT_BIAS_TYPES,
    all_tracking_codes,
    load_nominal_model,
    load_stations,
    split_code,
)
from ..errors import CaseError
from ..physics.observables import KINDS
from .case_checks import TRACKING_MODELS, _is_int, _is_real, validate  # noqa: F401
from .mission import DEFAULT_MISSION, get_mission
from .tracking_schedule import DEFAULT_KINDS, ELEVATION_MASK_DEG

ALL_STATIONS = (1, 2, 3, 4, 5, 6, 7, 8, 9)
# Section 6.2: the three accelerometer misalignments calibrated before flight
CALIBRATED_MISALIGNMENTS = (2, 3, 6)
# Tracking-only process noise (docs/design.md, "Tracking only"): with no telemetry the
# thrust acceleration is unknown; it is modelled as white noise of 1 m^2/s^3
# per axis (a 1 m/s^2 one-second acceleration uncertainty), with a 1 km /
# 10 m/s initial uncertainty ("a large initial uncertainty", Section 6.1).
TRACKING_ONLY_PSD_M2_S3 = 1.0
TRACKING_ONLY_P0 = (1000.0, 10.0)


@dataclass(frozen=True)
class Case:
    """One analysis configuration (see the module docstring for the fields)."""

    name: str
    description: str = ""
    guidance: tuple = ()
    guidance_neglected: tuple = ()
    tracking: tuple = ()
    tracking_neglected: tuple = ()
    tracking_model: str = "case"
    guidance_sigma_factor: float = 1.0
    tracking_sigma_factor: float = 1.0
    random_sigma_factor: float = 1.0
    stations: tuple = ALL_STATIONS
    observables: tuple = DEFAULT_KINDS
    rate_hz: float = 1.0
    elevation_mask_deg: float = ELEVATION_MASK_DEG
    telemetry: bool = True
    telemetry_psd_m2_s3: float = 0.0
    thrust_psd_m2_s3: float = TRACKING_ONLY_PSD_M2_S3
    initial_position_sigma_m: float = 0.0
    initial_velocity_sigma_m_s: float = 0.0
    sigma_convention: str = "report"
    g_sensitive_scale: object = "inferred"
    output_times_s: tuple = ()
    perfect_endpoint: bool = False
    mission: str = DEFAULT_MISSION
    guidance_sigma: tuple = ()       # ((program, sigma SI), ...) replacing the Section 3 value
    tracking_sigma: tuple = ()       # ((code, sigma SI), ...) replacing the station's value
    report_refs: tuple = field(default=(), compare=False)

    def __post_init__(self):
        validate(self)


def _nominal_lists():
    g, t = load_nominal_model()
    return tuple(g), tuple(t)


def _codes_of_types(codes, types):
    return tuple(c for c in codes if split_code(c)[1] in types)


def _section_5_and_6_1_cases(g20, t34, t51) -> list:
    """The no-tracking run (Section 5.1), the nominal and tracking-only runs
    (Section 6.1) and the two neglect runs of Section 5.2."""
    cases = [
        Case("nominal", "Section 6.1: the nominal 20 + 34 model (Figs 6-1, 6-2, Table 6-1, "
             "Appendix A)", guidance=g20, tracking=t34,
             report_refs=("Table 6-1", "Appendix A", "Fig. 6-1", "Fig. 6-2")),
        Case("no_tracking", "Section 5.1: the 30 platform error sources propagated without "
             "tracking (Figs 5-1..5-8, Table 5-1)", guidance=tuple(range(1, 31)), tracking=(),
             stations=(), report_refs=("Table 5-1", "Figs 5-1..5-8")),
        Case("tracking_only", "Section 6.1: tracking only, no telemetry (Fig. 6-3); unknown "
             "thrust as white acceleration noise, large initial uncertainty",
             guidance=(), tracking=t34, telemetry=False,
             initial_position_sigma_m=TRACKING_ONLY_P0[0],
             initial_velocity_sigma_m_s=TRACKING_ONLY_P0[1], report_refs=("Fig. 6-3",)),
    ]
    # Section 5.2's two runs. Each holds the 20 guidance errors and one class of
    # tracking biases, all neglected; the other class is absent. The text
    # allows both that and "the other class estimated"; we ran both readings
    # and the report's Tables 5-3 and 5-4 match this one (docs/design.md,
    # "Section 5.2's neglect runs").
    meas = _codes_of_types(t51, MEASUREMENT_BIAS_TYPES)
    loc = _codes_of_types(t51, LOCATION_TYPES)
    cases.append(Case("measurement_biases_neglected", "Section 5.2: 20 guidance errors and the 27 "
                      "measurement biases, all neglected (Tables 5-3, 5-4)", guidance=g20,
                      tracking=meas, tracking_neglected=meas, report_refs=("Table 5-3", "Table 5-4")))
    cases.append(Case("station_locations_neglected", "Section 5.2: 20 guidance errors and the 24 "
                      "station-location errors, all neglected (Tables 5-3, 5-4)", guidance=g20,
                      tracking=loc, tracking_neglected=loc, report_refs=("Table 5-3", "Table 5-4")))
    return cases


def _section_6_2_to_6_7_cases(g20, g17, t34) -> list:
    """The studies of Sections 6.2 to 6.7 (calibrated misalignments, better
    tracking, a perfect end point, large initial sigmas, observation rate,
    kinds of tracking)."""
    cases = [Case("misalignments_calibrated", "Section 6.2: the three accelerometer misalignments "
                  "2, 3, 6 calibrated before flight (Figs 6-7..6-10 curve 2)", guidance=g17,
                  tracking=t34, report_refs=("Figs 6-7..6-10",))]
    for f in (10, 100, 1000):
        cases.append(Case(f"tracking_{f}x_better", f"Section 6.3: all tracking sigmas (random, bias, "
                          f"location) / {f}, misalignments 2, 3, 6 calibrated (Figs 6-7..6-20)",
                          guidance=g17, tracking=t34, tracking_sigma_factor=1.0 / f,
                          report_refs=("Figs 6-7..6-20",)))
    cases.append(Case("random_only", "Section 6.3: random tracking errors / 1000 and no bias errors, "
                      "misalignments calibrated (Figs 6-7..6-20)", guidance=g17, tracking=(),
                      random_sigma_factor=1e-3, report_refs=("Figs 6-7..6-20",)))
    # Table 6-2's "nominal" column matches the 20-source nominal (docs/design.md,
    # "Table 6-2's nominal column")
    cases.append(Case("perfect_endpoint", "Section 6.4: six perfect observations of the final position "
                      "and velocity (Table 6-2) on the nominal 20 + 34 model", guidance=g20, tracking=t34,
                      perfect_endpoint=True, report_refs=("Table 6-2",)))
    for f in (10, 100):
        cases.append(Case(f"guidance_{f}x", f"Section 6.5: initial guidance sigmas x {f}, misalignments "
                          f"calibrated (Figs 6-21..6-32)", guidance=g17, tracking=t34,
                          guidance_sigma_factor=float(f), report_refs=("Figs 6-21..6-32",)))
    cases.append(Case("rate_1hz_7min", "Section 6.6: one observation per second, output at 7 min "
                      "(Table 6-3), misalignments calibrated", guidance=g17, tracking=t34,
                      output_times_s=(420.0,), report_refs=("Table 6-3",)))
    cases.append(Case("rate_10hz", "Section 6.6: ten observations per second, output at 7 min "
                      "(Table 6-3), misalignments calibrated", guidance=g17, tracking=t34, rate_hz=10.0,
                      output_times_s=(420.0,), report_refs=("Table 6-3",)))
    cases.append(Case("range_only", "Section 6.7: range observations only (Table 6-4, Figs 6-33, "
                      "6-34), misalignments calibrated", guidance=g17,
                      tracking=_codes_of_types(t34, (1, 7, 8, 9)), observables=("range",),
                      report_refs=("Table 6-4", "Figs 6-33, 6-34")))
    cases.append(Case("azel_only", "Section 6.7: azimuth and elevation only (Table 6-4, Figs 6-33, "
                      "6-34), misalignments calibrated", guidance=g17,
                      tracking=_codes_of_types(t34, (3, 4, 7, 8, 9)), observables=("azimuth", "elevation"),
                      report_refs=("Table 6-4", "Figs 6-33, 6-34")))
    return cases


def _reconstruction_cases(g20, g17, t34) -> list:
    """The models of post-flight reconstruction from data."""
    # Post-flight reconstruction: the nominal model with the literal (physical)
    # g-sensitive coefficients, without the Z threshold (15). The report's
    # threshold rule keys on the nominal acceleration; from data only the
    # telemetered one is known, which the other platform errors (and the pulse
    # quantisation) keep far above the 2e-5 m/s^2 threshold, and where the rule
    # does act, 15 is exactly the Z bias 12 (the separability group {12, 15}):
    # the reconstruction absorbs it into 12 (docs/design.md, "Threshold").
    g19 = tuple(p for p in g20 if p != 15)
    g16 = tuple(p for p in g17 if p != 15)
    return [
        Case("reconstruction", "Reconstruction from data: the estimation model from the flight's "
             "data (for every station it holds, a bias of each observable the station reports, its "
             "location and its clock), the nominal platform model (Z threshold absorbed into the Z "
             "bias), physical g-sensitive coefficients", guidance=g19,
             tracking=data_model_codes(ALL_STATIONS, DEFAULT_KINDS), tracking_model="data",
             g_sensitive_scale=1.0),
        Case("reconstruction_report", "Reconstruction with the report's pruned 34-bias tracking "
             "model (Appendix A), the nominal platform model (Z threshold absorbed into the Z bias), "
             "physical g-sensitive coefficients", guidance=g19, tracking=t34, g_sensitive_scale=1.0),
        Case("reconstruction_calibrated", "Reconstruction: misalignments 2, 3, 6 calibrated, physical "
             "coefficients (the truth model of the malfunction study)", guidance=g16, tracking=t34,
             g_sensitive_scale=1.0),
        Case("malfunction_search", "Section 6.5 post-flight malfunction search: misalignments "
             "calibrated, guidance priors x 10, physical coefficients", guidance=g16, tracking=t34,
             guidance_sigma_factor=10.0, g_sensitive_scale=1.0),
    ]


def data_model_codes(stations, observables) -> tuple:
    """The tracking codes of the estimation model from the data, for stations
    reporting the given observables: each observable's measurement bias, the
    station's location (north, east, up) and its clock, where Table 5-2 gives
    a nonzero prior sigma (the clock's is 1 ms, docs/design.md, "Clock bias").
    ``reconstruct`` derives the same from the stations and observables a
    flight actually holds (:mod:`.data_model`); without a flight (simulation,
    covariance analysis) this is the model."""
    by_number = {s.number: s for s in load_stations()}
    out = []
    for st in stations:
        types = sorted({KINDS[k][0] for k in observables} | {7, 8, 9, 10})
        for et in types:
            try:
                sig = by_number[st].bias_sigma(et)
            except KeyError:
                continue
            if sig > 0.0:
                out.append(100 * st + et)
    return tuple(out)


def _named() -> dict:
    """Every named case, by name, in the order ``pfep-graph cases`` lists them."""
    g20, t34 = _nominal_lists()
    g17 = tuple(p for p in g20 if p not in CALIBRATED_MISALIGNMENTS)
    t51 = all_tracking_codes()
    cases = (_section_5_and_6_1_cases(g20, t34, t51) + _section_6_2_to_6_7_cases(g20, g17, t34)
             + _reconstruction_cases(g20, g17, t34))
    return {c.name: c for c in cases}


_CACHE: dict = {}


def named_cases() -> dict:
    """All named cases, by name."""
    if not _CACHE:
        _CACHE.update(_named())
    return dict(_CACHE)


def mission_case(mission) -> Case:
    """The default case of a mission other than the report's: its platform sources (with
    their per-source sigmas) and every bias of every station with a nonzero prior sigma."""
    codes = tuple(100 * st.number + et for st in mission.stations for et in st.error_types())
    return Case(mission.case, mission.description or f"mission {mission.name}",
                guidance=mission.sources, guidance_neglected=mission.neglected,
                tracking=codes, stations=mission.station_numbers,
                observables=mission.observables, sigma_convention=mission.sigma_convention,
                g_sensitive_scale=mission.g_sensitive_scale, mission=mission.name,
                guidance_sigma=mission.source_sigma)


def cases_of(mission=None) -> dict:
    """The named cases of a mission, by name (the report's for ``tr-da1569``)."""
    m = get_mission(mission)
    if m.name == DEFAULT_MISSION:
        return named_cases()
    return {m.case: mission_case(m)}


def default_case_name(mission=None) -> str:
    """The case a command runs when none is named: the mission's own."""
    return get_mission(mission).case


def get_case(name: str | None, case_file=None, mission=None) -> Case:
    """A named case of the mission (default ``tr-da1569``), or one defined in a TOML case file."""
    m = get_mission(mission)
    name = m.case if name is None else name
    cases = cases_of(m)
    if case_file is not None:
        cases.update(load_case_file(case_file, m))
    if name not in cases:
        other = "" if m.name == DEFAULT_MISSION or name not in named_cases() else (
            f"; {name!r} is a case of mission {DEFAULT_MISSION!r}, not of {m.name!r}")
        raise CaseError(f"unknown case {name!r} of mission {m.name!r}{other}; known cases: "
                        f"{', '.join(sorted(cases))} (list them with 'pfep-graph cases')")
    return cases[name]


_FIELD_NAMES = {f.name for f in fields(Case)} - {"name", "report_refs", "mission"}
_TOML_ONLY = {"base", "drop_guidance"}
_CASE_NAME = re.compile(r"[A-Za-z0-9_-]+")      # TOML bare keys; safe in file names


def _check_grid(where: str, c: Case) -> None:
    """rate_hz and output_times_s against the nominal's telemetry grid (what
    linearize.build and the printout need), as CaseError naming the field."""
    from .tracking_schedule import epoch_grid

    nom = get_mission(c.mission).nominal()
    try:
        ep = epoch_grid(nom, c.rate_hz)
    except ValueError as exc:
        raise CaseError(f"{where}: rate_hz = {c.rate_hz!r}: {exc}") from None
    t_ep = nom.t_s[ep]
    if len(c.output_times_s) > t_ep.size:
        raise CaseError(f"{where}: output_times_s has {len(c.output_times_s)} times, more than the "
                        f"case's {t_ep.size} epochs; give at most one time per epoch")
    for t in c.output_times_s:
        if not t_ep[0] <= t <= t_ep[-1] + 1e-3:
            raise CaseError(f"{where}: output_times_s has {t!r} s, outside the flight "
                            f"({t_ep[0]:g}..{t_ep[-1]:g} s)")
        if np.min(np.abs(t_ep - t)) > 1e-3:
            raise CaseError(f"{where}: output_times_s has {t!r} s, which is not an epoch of the case "
                            f"(every {1.0 / c.rate_hz:g} s at rate_hz = {c.rate_hz:g}, and the end)")


def _read_case_toml(path: Path) -> dict:
    """The parsed TOML of a case file, or CaseError saying what the path is."""
    if path.is_dir():
        raise CaseError(f"{path}: is a folder, not a case file; give the path of a TOML case file")
    if not path.exists():
        raise CaseError(f"{path}: case file not found")
    if not path.is_file():
        raise CaseError(f"{path}: is not a regular file (a device, pipe or socket); give the path "
                        "of a TOML case file")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise CaseError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise CaseError(f"{path}: cannot read the case file ({exc.strerror or exc})") from None
    unknown_top = set(doc) - {"case"}
    if unknown_top:
        raise CaseError(f"{path}: unknown top-level key(s) {', '.join(sorted(unknown_top))}; "
                        "define cases as [case.NAME] tables")
    tables = doc.get("case", {})
    if not isinstance(tables, dict) or not tables:
        raise CaseError(f"{path}: no [case.NAME] tables found")
    return tables


def _check_table(path: Path, name: str, tab, built_in: dict) -> None:
    """The name and keys of one [case.NAME] table."""
    where = f"{path}: [case.{name}]"
    if not _CASE_NAME.fullmatch(name):
        raise CaseError(f"{path}: case name {name!r}: use letters, digits, '_' and '-' only "
                        "(the name becomes part of output file names)")
    if name in built_in:
        raise CaseError(f"{where}: {name!r} is a built-in case and a case file cannot redefine it; "
                        f"choose another name (start from it with base = {name!r})")
    if not isinstance(tab, dict):
        raise CaseError(f"{where}: must be a table")
    unknown = set(tab) - _FIELD_NAMES - _TOML_ONLY
    if unknown:
        raise CaseError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; allowed keys: "
                        f"{', '.join(sorted(_FIELD_NAMES | _TOML_ONLY))}")
    base_name = tab.get("base")
    if base_name is not None and not isinstance(base_name, str):
        raise CaseError(f"{where}: base = {base_name!r} must be the name of a case (a string)")


def load_case_file(path, mission=None) -> dict:
    """Cases defined in a TOML file (see the module docstring for the schema).

    A ``base`` may name a built-in case or any case of the same file, defined
    before or after it; a circle of bases is refused, as is a table that
    redefines a built-in case.
    """
    path = Path(path)
    tables = _read_case_toml(path)
    m = get_mission(mission)
    built_in = cases_of(m)
    for name, tab in tables.items():
        _check_table(path, name, tab, built_in)
    out = {}
    pending = list(tables)
    while pending:
        ready = [n for n in pending if tables[n].get("base") in (None, *built_in, *out)]
        if not ready:
            name = pending[0]
            base_name = tables[name]["base"]
            if base_name in tables:
                raise CaseError(f"{path}: [case.{name}]: base = {base_name!r}: the bases of "
                                f"{', '.join(sorted(pending))} form a circle; start one of them "
                                "from a built-in case or from no base")
            raise CaseError(f"{path}: [case.{name}]: base = {base_name!r} is not a named case nor "
                            "a case of this file (list the named cases with 'pfep-graph cases')")
        for name in ready:
            tab = tables[name]
            base_name = tab.get("base")
            base = _blank_case(name, m) if base_name is None else {**built_in, **out}[base_name]
            out[name] = _case_from_table(path, name, tab, base, m)
            pending.remove(name)
    return {name: out[name] for name in tables}


def _blank_case(name: str, mission) -> Case:
    """A case file's case without a base: nothing estimated, the mission's network."""
    if mission.name == DEFAULT_MISSION:
        return Case(name)
    return Case(name, stations=mission.station_numbers, observables=mission.observables,
                mission=mission.name)


def _sigma_table(where: str, key: str, v, keyer) -> tuple:
    """``guidance_sigma`` / ``tracking_sigma`` of a case file: {id = sigma} as pairs."""
    if not isinstance(v, dict):
        raise CaseError(f"{where}: {key} = {v!r} must be a table of id = prior sigma (SI), e.g. "
                        f"{key} = {{ 1 = 1e-4 }}")
    out = []
    for k, sig in v.items():
        ident = keyer(k)
        if ident is None:
            raise CaseError(f"{where}: {key}.{k}: unknown id; give a program number or source "
                            "name (guidance_sigma) or a tracking code (tracking_sigma)")
        if not _is_real(sig) or sig <= 0:
            raise CaseError(f"{where}: {key}.{k} = {sig!r} must be a positive finite sigma (SI)")
        out.append((ident, float(sig)))
    return tuple(sorted(out))


def _program_of(k):
    from ..data.report_tables import load_error_sources
    for s in load_error_sources():
        if str(s.program) == str(k) or s.name == k:
            return s.program
    return None


def _code_of(k):
    return int(k) if str(k).isdigit() else None


def _station_numbers(where: str, v, mission) -> tuple:
    """``stations`` of a case file: numbers or station ids of the mission."""
    out = []
    for s in v:
        if isinstance(s, str):
            try:
                s = mission.station(s).number
            except KeyError as exc:
                raise CaseError(f"{where}: stations: {str(exc).strip(chr(34))}") from None
        out.append(s)
    return tuple(out)


def _case_from_table(path: Path, name: str, tab: dict, base: Case, mission=None) -> Case:
    """One case of a case file: the base case with the table's keys applied."""
    where = f"{path}: [case.{name}]"
    mission = get_mission(mission)
    drop = tab.get("drop_guidance", [])
    if not isinstance(drop, list) or not all(_is_int(p) and 1 <= p <= 30 for p in drop):
        raise CaseError(f"{where}: drop_guidance = {drop!r} must be a list of program numbers 1-30")
    if len(set(drop)) != len(drop):
        raise CaseError(f"{where}: drop_guidance lists a source twice")
    kw = {}
    # tracking before tracking_neglected: "measurement" / "location" select from this case's list
    for k, v in sorted(tab.items(), key=lambda kv: kv[0] == "tracking_neglected"):
        if k in _TOML_ONLY:
            continue
        if k == "tracking" and v == "all":
            v = all_tracking_codes()
        if k == "tracking_neglected" and v in ("measurement", "location"):
            trk = kw.get("tracking", base.tracking)
            v = _codes_of_types(tuple(trk), MEASUREMENT_BIAS_TYPES if v == "measurement"
                                else LOCATION_TYPES)
        if k in ("guidance_sigma", "tracking_sigma"):
            v = _sigma_table(where, k, v, _program_of if k == "guidance_sigma" else _code_of)
        if k == "stations" and isinstance(v, list):
            v = _station_numbers(where, v, mission)
        if isinstance(v, list):
            v = tuple(v)
        expected = type(getattr(base, k))
        if expected is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if k != "g_sensitive_scale" and not isinstance(v, expected) and not (
                expected is tuple and isinstance(v, tuple)):
            raise CaseError(f"{where}: {k} = {v!r} has the wrong type; expected "
                            f"{expected.__name__}")
        kw[k] = v
    if "tracking" in tab and "tracking_model" not in tab:
        kw["tracking_model"] = "case"       # an explicit tracking list is the model
    if drop:
        gl = kw.get("guidance", base.guidance)
        kw["guidance"] = tuple(p for p in gl if p not in drop)
        kw["guidance_neglected"] = tuple(p for p in kw.get("guidance_neglected",
                                                           base.guidance_neglected)
                                         if p not in drop)
    # a file's case is not one of the report's: it keeps no report references, and without
    # a description of its own it says which case it starts from
    kw["report_refs"] = ()
    if "description" not in kw and tab.get("base") is not None:
        kw["description"] = f"from {base.name}: {base.description}"
    try:
        case = replace(base, name=name, **kw)
    except CaseError as exc:
        raise CaseError(f"{path}: {exc}") from None
    _check_grid(where, case)
    return case


def receivers_for(case: Case) -> tuple:
    """The GNSS receivers of the case's mission, each with the fixes the case asks for."""
    from dataclasses import replace as _replace
    out = []
    for rc in get_mission(case.mission).gnss:
        kinds = tuple(k for k in rc.kinds if k in case.observables)
        if kinds:
            out.append(_replace(rc, kinds=kinds))
    return tuple(out)


def stations_for(case: Case):
    """Station objects of a case (in station order), from the case's mission."""
    return tuple(s for s in get_mission(case.mission).stations if s.number in case.stations)
