"""The rules a case obeys (:func:`validate`), against the stations of its mission.

Every error names the case, the field and the fix (:class:`pfep_graph.errors.CaseError`).
"""
from __future__ import annotations

import math

from ..data.report_tables import ERROR_TYPES, split_code
from ..errors import CaseError, InputError
from ..physics.observables import FIX_KINDS, KINDS
from .mission import DEFAULT_MISSION, get_mission
from .tracking_schedule import DEFAULT_KINDS, station_kinds

KIND_OF_CODE = {v[0]: k for k, v in KINDS.items()}
TRACKING_MODELS = ("case", "data")


def _is_int(x) -> bool:
    """An integer that is not a bool (TOML ``true`` must not pass for 1)."""
    return isinstance(x, int) and not isinstance(x, bool)


def _is_real(x) -> bool:
    """A finite int or float that is not a bool."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _mission_of(c):
    try:
        return get_mission(c.mission)
    except InputError as exc:
        raise CaseError(f"case {c.name!r}: mission {c.mission!r}: {exc}") from None


def _check_tracking_code(where: str, code, mission) -> None:
    if not _is_int(code):
        raise CaseError(f"{where}: tracking code {code!r} is not an integer; give codes "
                        "100 x station number + error type, such as 101 or 308")
    try:
        st, et = split_code(code)
    except (ValueError, TypeError) as exc:
        raise CaseError(f"{where}: tracking: {exc}") from None
    nums = mission.station_numbers
    if st not in nums:
        raise CaseError(f"{where}: tracking code {code}: unknown station {st}; stations are "
                        f"{_span(nums)}" + ("" if mission.name == DEFAULT_MISSION else
                                            f" in mission {mission.name!r}"))
    station = mission.station(st)
    if mission.name == DEFAULT_MISSION:
        # range rate (02): for radars given with their own range-rate sigma (linearize's
        # ``stations``); the bundled ones have none, which the linearisation says
        if et not in (1, 2, 3, 4, 7, 8, 9, 10):
            raise CaseError(f"{where}: tracking code {code}: error type {et:02d} "
                            f"({ERROR_TYPES[et]}) has no bias sigma in Table 5-2")
        return
    try:
        sig = station.bias_sigma(et)
    except KeyError:
        sig = 0.0
    if et not in (7, 8, 9, 10) and KIND_OF_CODE.get(et) not in station.kinds:
        raise CaseError(f"{where}: tracking code {code}: station {station.id} does not measure "
                        f"{ERROR_TYPES.get(et, '?')}; it measures {', '.join(station.kinds)}")
    if sig <= 0.0:
        raise CaseError(f"{where}: tracking code {code}: station {station.id} has no prior sigma "
                        f"for its {ERROR_TYPES.get(et, '?')} bias in mission {mission.name!r}; "
                        "give one in the mission file or leave the code out")


def _span(nums) -> str:
    nums = sorted(nums)
    if nums and nums == list(range(nums[0], nums[-1] + 1)):
        return f"{nums[0]}-{nums[-1]}"
    return ", ".join(map(str, nums))


def _check_tracking(where: str, c, mission) -> None:
    for code in c.tracking:
        _check_tracking_code(where, code, mission)
    if len(set(c.tracking)) != len(c.tracking):
        raise CaseError(f"{where}: tracking lists a code twice")
    for code in c.tracking_neglected:
        if code not in c.tracking:
            raise CaseError(f"{where}: tracking_neglected {code} is not in tracking")


def _check_observables(where: str, c, mission) -> None:
    """Observables against the stations of the case's mission."""
    measured = set()
    for st in mission.stations:
        if st.number in c.stations:
            measured.update(station_kinds(st, KINDS))
    for rc in mission.gnss:
        measured.update(rc.kinds)
    for k in c.observables:
        if k not in KINDS and k not in FIX_KINDS:
            raise CaseError(f"{where}: observable {k!r} unknown; choose from "
                            f"{', '.join((*KINDS, *FIX_KINDS))}")
        if k in FIX_KINDS:
            if k not in measured:
                raise CaseError(f"{where}: observable {k!r}: mission {mission.name!r} has no GNSS "
                                "receiver reporting it ([[network.gnss]])")
            continue
        if mission.name == DEFAULT_MISSION:
            if k not in DEFAULT_KINDS + ("range_rate",):
                raise CaseError(f"{where}: observable {k!r}: Table 5-2 gives random errors only "
                                "for range, azimuth and elevation (range_rate: for stations that "
                                "give its sigma, a mission's)")
            continue
        if k not in measured and (c.stations or k in FIX_KINDS):
            raise CaseError(f"{where}: observable {k!r}: no station of the case measures it in "
                            f"mission {mission.name!r} (they measure {', '.join(sorted(measured))})")
    if not c.observables:
        raise CaseError(f"{where}: observables is empty")


def _check_own_sigmas(where: str, c) -> None:
    for prog, sig in c.guidance_sigma:
        if prog not in c.guidance or not _is_real(sig) or sig <= 0:
            raise CaseError(f"{where}: guidance_sigma {prog} = {sig!r}: give a positive sigma for a "
                            "source of the case's guidance list")
    for code, sig in c.tracking_sigma:
        if code not in c.tracking or not _is_real(sig) or sig <= 0:
            raise CaseError(f"{where}: tracking_sigma {code} = {sig!r}: give a positive sigma for "
                            "a code of the case's tracking list")


def _validate_tracking_model(where: str, c) -> None:
    if c.tracking_model not in TRACKING_MODELS:
        raise CaseError(f"{where}: tracking_model = {c.tracking_model!r}; use 'case' (the tracking "
                        "list) or 'data' (every bias, location and clock of every station in the "
                        "flight's data)")
    if c.tracking_model == "data" and c.tracking_neglected:
        raise CaseError(f"{where}: tracking_model = 'data' estimates every tracking parameter the "
                        "data hold; tracking_neglected must be empty (use tracking_model = 'case' "
                        "to neglect some)")


def validate(c) -> None:
    """Check a case; raise CaseError naming the case, field and fix."""
    where = f"case {c.name!r}"
    mission = _mission_of(c)
    for p in c.guidance:
        if not _is_int(p) or not 1 <= p <= 30:
            raise CaseError(f"{where}: guidance source {p!r} is not a program number 1-30")
    if len(set(c.guidance)) != len(c.guidance):
        raise CaseError(f"{where}: guidance lists a source twice")
    for p in c.guidance_neglected:
        if p not in c.guidance:
            raise CaseError(f"{where}: guidance_neglected {p} is not in guidance")
    _check_tracking(where, c, mission)
    _validate_tracking_model(where, c)
    for name in ("guidance_sigma_factor", "tracking_sigma_factor", "random_sigma_factor", "rate_hz"):
        v = getattr(c, name)
        if not _is_real(v) or not v > 0:
            raise CaseError(f"{where}: {name} = {v!r} must be a positive finite number")
    for name in ("telemetry_psd_m2_s3", "thrust_psd_m2_s3", "initial_position_sigma_m",
                 "initial_velocity_sigma_m_s"):
        v = getattr(c, name)
        if not _is_real(v) or v < 0:
            raise CaseError(f"{where}: {name} = {v!r} must be a finite number >= 0")
    if (c.initial_position_sigma_m > 0) != (c.initial_velocity_sigma_m_s > 0):
        raise CaseError(f"{where}: initial_position_sigma_m = {c.initial_position_sigma_m} and "
                        f"initial_velocity_sigma_m_s = {c.initial_velocity_sigma_m_s}: give both > 0 "
                        "(an uncertain state at liftoff) or both 0 (the report's known state); a state "
                        "known exactly in one half only is not supported by the factor graph's "
                        "exact elimination")
    if not _is_real(c.elevation_mask_deg) or not 0.0 <= c.elevation_mask_deg < 90.0:
        raise CaseError(f"{where}: elevation_mask_deg = {c.elevation_mask_deg} outside [0, 90)")
    nums = mission.station_numbers
    for s in c.stations:
        if not _is_int(s) or s not in nums:
            raise CaseError(f"{where}: station {s!r} unknown; stations are {_span(nums)}"
                            + ("" if mission.name == DEFAULT_MISSION else
                               f" (mission {mission.name!r}: "
                               f"{', '.join(f'{x.number} = {x.id}' for x in mission.stations)})"))
    # every list names each item once: that also bounds its length (30 sources, 63 codes,
    # 9 stations, 3 observables; output times: the case's epochs, checked with the grid)
    for name in ("guidance_neglected", "tracking_neglected", "stations", "observables"):
        v = getattr(c, name)
        try:
            twice = len(set(v)) != len(v)
        except TypeError:
            raise CaseError(f"{where}: {name} = {list(v)!r}: an entry is a list or table; give "
                            f"plain {'names' if name == 'observables' else 'numbers'}") from None
        if twice:
            raise CaseError(f"{where}: {name} lists an entry twice; name each once")
    _check_observables(where, c, mission)
    _check_own_sigmas(where, c)
    if c.sigma_convention not in ("report", "physical"):
        raise CaseError(f"{where}: sigma_convention = {c.sigma_convention!r}; use 'report' "
                        "(tabulated 3-sigma values used as sigma, as the 1967 program did) or "
                        "'physical' (tabulated / 3)")
    g = c.g_sensitive_scale
    if not (g == "inferred" or (_is_real(g) and g > 0)):
        raise CaseError(f"{where}: g_sensitive_scale = {g!r}; use 'inferred' or a positive number")
    for t in c.output_times_s:
        if not _is_real(t) or t < 0:
            raise CaseError(f"{where}: output_times_s has {t!r}; give finite times >= 0 in s from "
                            "liftoff")
    if len(set(c.output_times_s)) != len(c.output_times_s):
        raise CaseError(f"{where}: output_times_s lists a time twice; name each time once")
    if not c.telemetry and c.guidance:
        raise CaseError(f"{where}: a tracking-only case (telemetry = false) has no platform "
                        "error sources; set guidance = []")
