"""The Tracking Data Message reader (KVN, CCSDS 503.0-B-2): range, AZEL angles and range rate."""
from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Mapping

import numpy as np

from ...physics.constants import DEG_RAD, KM_M
from .kvn import (
    _KVN,
    _SCALE_MINUS_UTC_S,
    _TWO_PI,
    CcsdsError,
    _epoch0,
    _integer,
    _is_comment,
    _Line,
    _number,
    _parse_epoch,
    _participant_key,
    _read_lines,
    _seconds,
    _show,
    _split_kvn,
    _to_utc_seconds,
)
from .tracking_data import _QUALITIES, TrackingData

_TDM_STD = "CCSDS 503.0-B-2"
_TDM_HEADER_KEYS = ("CCSDS_TDM_VERS", "CREATION_DATE", "ORIGINATOR", "MESSAGE_ID")
_TDM_CORRECTIONS = ("CORRECTION_ANGLE_1", "CORRECTION_ANGLE_2", "CORRECTION_DOPPLER", "CORRECTION_MAG",
                    "CORRECTION_RANGE", "CORRECTION_RCS", "CORRECTION_RECEIVE", "CORRECTION_TRANSMIT",
                    "CORRECTION_ABERRATION_YEARLY", "CORRECTION_ABERRATION_DIURNAL")
# Table 3-3 of CCSDS 503.0-B-2 (the only keywords allowed in a TDM metadata section, 3.3.1.7).
_TDM_META_KEYS = frozenset(
    ["TRACK_ID", "DATA_TYPES", "TIME_SYSTEM", "START_TIME", "STOP_TIME", "MODE", "PATH", "PATH_1",
     "PATH_2", "TRANSMIT_BAND", "RECEIVE_BAND", "TURNAROUND_NUMERATOR", "TURNAROUND_DENOMINATOR",
     "TIMETAG_REF", "INTEGRATION_INTERVAL", "INTEGRATION_REF", "FREQ_OFFSET", "RANGE_MODE",
     "RANGE_MODULUS", "RANGE_UNITS", "ANGLE_TYPE", "REFERENCE_FRAME", "INTERPOLATION",
     "INTERPOLATION_DEGREE", "DOPPLER_COUNT_BIAS", "DOPPLER_COUNT_SCALE", "DOPPLER_COUNT_ROLLOVER",
     "DATA_QUALITY", "CORRECTIONS_APPLIED", *_TDM_CORRECTIONS]
    + [f"{k}_{n}" for k in ("PARTICIPANT", "EPHEMERIS_NAME", "TRANSMIT_DELAY", "RECEIVE_DELAY")
       for n in range(1, 6)])
# Table 3-5 of CCSDS 503.0-B-2 (data section keywords).
_TDM_DATA_KEYS = frozenset(
    ["ANGLE_1", "ANGLE_2", "CARRIER_POWER", "CLOCK_BIAS", "CLOCK_DRIFT", "DOPPLER_COUNT",
     "DOPPLER_INSTANTANEOUS", "DOPPLER_INTEGRATED", "DOR", "MAG", "PC_N0", "PR_N0", "PRESSURE", "RANGE",
     "RCS", "RECEIVE_FREQ", "RHUMIDITY", "STEC", "TEMPERATURE", "TROPO_DRY", "TROPO_WET", "VLBI_DELAY"]
    + [f"{k}_{n}" for k in ("RECEIVE_FREQ", "RECEIVE_PHASE_CT", "TRANSMIT_FREQ", "TRANSMIT_FREQ_RATE",
                            "TRANSMIT_PHASE_CT") for n in range(1, 6)])
_TDM_USED = {"RANGE": "range", "ANGLE_1": "azimuth", "ANGLE_2": "elevation", "DOPPLER_INSTANTANEOUS": "range_rate"}
_TDM_CORRECTION_OF = {"RANGE": "CORRECTION_RANGE", "ANGLE_1": "CORRECTION_ANGLE_1",
                      "ANGLE_2": "CORRECTION_ANGLE_2", "DOPPLER_INSTANTANEOUS": "CORRECTION_DOPPLER"}
_TDM_READS = "RANGE, ANGLE_1, ANGLE_2, DOPPLER_INSTANTANEOUS"
_TDM_ENUMS = {
    "TIMETAG_REF": ("TRANSMIT", "RECEIVE"),
    "INTEGRATION_REF": ("START", "MIDDLE", "END"),
    "DATA_QUALITY": _QUALITIES,
    "CORRECTIONS_APPLIED": ("YES", "NO"),
    "DOPPLER_COUNT_ROLLOVER": ("YES", "NO"),
}
_TDM_FLOATS = {"INTEGRATION_INTERVAL": "> 0", "RANGE_MODULUS": ">= 0", "FREQ_OFFSET": "",
               "DOPPLER_COUNT_BIAS": "",
               **{k: "" for k in _TDM_CORRECTIONS},
               **{f"{k}_{n}": ">= 0" for k in ("TRANSMIT_DELAY", "RECEIVE_DELAY") for n in range(1, 6)}}
_TDM_INTS = {"TURNAROUND_NUMERATOR": "", "TURNAROUND_DENOMINATOR": "", "INTERPOLATION_DEGREE": "> 0",
             "DOPPLER_COUNT_SCALE": "> 0"}
_TWO_WAY_RULES = ("round_trip", "one_way")


class _Segment:
    """One TDM segment while it is being read."""

    def __init__(self, index: int, line: int):
        self.index = index
        self.line = line                 # META_START line
        self.keywords: dict[str, str] = {}
        self.key_line: dict[str, int] = {}
        self.comments: list[str] = []
        self.data_line: int | None = None
        self.time_system = "UTC"
        self.start_s: float | None = None
        self.stop_s: float | None = None
        self.participants: dict[int, str] = {}
        self.path: tuple[int, ...] | None = None
        self.records: list[tuple[int, str, float, float]] = []   # (line, keyword, t_s, value)
        self.ignored: Counter = Counter()
        self.last_t: dict[str, tuple[float, int]] = {}
        self.n_records = 0

    def where(self) -> str:
        return f"segment {self.index + 1} (META_START at line {self.line})"


class _TdmReader:
    def __init__(self, path, origin, station_names, two_way_range):
        self.path = path
        self.origin = origin
        self.two_way_range = two_way_range
        self.stations: dict[str, tuple[str, int]] = {}
        for name, number in station_names.items():
            if not isinstance(name, str) or not name.strip():
                raise TypeError(f"station_names keys must be TDM participant names (str); got {name!r}")
            if isinstance(number, bool) or not isinstance(number, (int, np.integer)) or not 1 <= number:
                raise ValueError(f"station_names[{name!r}] = {number!r}; pfep-graph stations are "
                                 "numbered from 1 (1-9 the report's radars)")
            key = _participant_key(name)
            if key in self.stations:
                raise ValueError(f"station_names has {self.stations[key][0]!r} and {name!r}, which "
                                 "are the same TDM participant name (case and '_' are not significant)")
            self.stations[key] = (name, int(number))
        self.header: dict[str, str] = {}
        self.header_comments: list[str] = []
        self.segments: list[_Segment] = []
        self.ignored: Counter = Counter()

    def error(self, line, message, keyword=None):
        return CcsdsError(self.path, line, message, keyword)

    # --- parsing ---------------------------------------------------------------------
    def parse(self) -> TrackingData:
        lines = _read_lines(self.path, "TDM", _TDM_STD)
        state, seg = "start", None
        for ln in lines:
            text = ln.text
            if not text:
                continue
            if state == "start":
                self.first_line(ln)
                state = "header"
                continue
            if _is_comment(text):
                (self.header_comments if state == "header" else seg.comments).append(text[8:])
                continue
            if state == "header":
                if text == "META_START":
                    self.check_header(ln)
                    seg = _Segment(len(self.segments), ln.number)
                    state = "meta"
                elif text in ("META_STOP", "DATA_START", "DATA_STOP"):
                    raise self.error(ln.number, f"{text} before any META_START", text)
                else:
                    self.header_line(ln)
            elif state == "meta":
                if text == "META_STOP":
                    self.finish_meta(seg, ln)
                    state = "after_meta"
                elif text in ("META_START", "DATA_START", "DATA_STOP"):
                    raise self.error(ln.number, f"{text} inside the metadata section of {seg.where()}: "
                                                "META_STOP is missing", "META_STOP")
                else:
                    self.meta_line(seg, ln)
            elif state == "after_meta":
                if text != "DATA_START":
                    raise self.error(ln.number, f"expected DATA_START after META_STOP of {seg.where()}, "
                                                f"got {_show(text)}", "DATA_START")
                seg.data_line = ln.number
                state = "data"
            elif state == "data":
                if text == "DATA_STOP":
                    if seg.n_records == 0:
                        raise self.error(seg.data_line, f"the data section of {seg.where()} holds no "
                                         f"tracking data record ({_TDM_STD} 3.1.3 requires one)",
                                         "DATA_START")
                    self.segments.append(seg)
                    state = "body"
                elif text in ("META_START", "META_STOP", "DATA_START"):
                    raise self.error(ln.number, f"{text} inside the data section that starts at line "
                                                f"{seg.data_line}: DATA_STOP is missing", "DATA_STOP")
                else:
                    self.data_line(seg, ln)
            else:   # body: between segments
                if text != "META_START":
                    raise self.error(ln.number, f"expected META_START or the end of the file after "
                                                f"DATA_STOP, got {_show(text)}")
                seg = _Segment(len(self.segments), ln.number)
                state = "meta"
        last = lines[-1].number
        if state == "start":
            raise self.error(None, "file holds only blank lines; expected a TDM")
        if state == "header":
            raise self.error(last, "the file ends before any segment (META_START ... DATA_STOP)",
                             "META_START")
        if state == "meta":
            raise self.error(seg.line, f"META_START at line {seg.line} has no META_STOP before the end "
                                       f"of the file (line {last})", "META_STOP")
        if state == "after_meta":
            raise self.error(last, f"the file ends after META_STOP of {seg.where()}; DATA_START ... "
                                   "DATA_STOP is missing", "DATA_START")
        if state == "data":
            raise self.error(seg.data_line, f"DATA_START at line {seg.data_line} has no DATA_STOP before "
                                            f"the end of the file (line {last}); the file may be "
                                            "truncated", "DATA_STOP")
        return self.assemble()

    def first_line(self, ln: _Line):
        if ln.text.startswith("<"):
            raise self.error(ln.number, "this looks like an XML TDM; pfep-graph reads the KVN form "
                                        "(export the TDM as KVN)")
        m = _KVN.fullmatch(ln.text)
        key = m.group(1) if m else None
        if key != "CCSDS_TDM_VERS":
            hint = " (this is an OEM: use read_oem)" if key == "CCSDS_OEM_VERS" else ""
            raise self.error(ln.number, f"the first line must be 'CCSDS_TDM_VERS = 2.0' (or 1.0), got "
                                        f"{_show(ln.text)}{hint}", "CCSDS_TDM_VERS")
        value = " ".join(m.group(2).split())
        if value not in ("1.0", "2.0"):
            raise self.error(ln.number, f"CCSDS_TDM_VERS = {value} is not supported; pfep-graph reads "
                                        "TDM versions 1.0 and 2.0", "CCSDS_TDM_VERS")
        self.header["CCSDS_TDM_VERS"] = value

    def header_line(self, ln: _Line):
        key, value = _split_kvn(self.path, ln, _TDM_STD)
        if key not in _TDM_HEADER_KEYS[1:]:
            where = " (a metadata keyword: it belongs between META_START and META_STOP)" \
                if key in _TDM_META_KEYS else ""
            raise self.error(ln.number, f"unknown TDM header keyword {key}{where}; the header holds "
                                        f"{', '.join(_TDM_HEADER_KEYS)} and COMMENT", key)
        if key in self.header:
            raise self.error(ln.number, f"duplicate header keyword {key}", key)
        if key == "CREATION_DATE":
            try:
                _parse_epoch(value)
            except ValueError as exc:
                raise self.error(ln.number, f"CREATION_DATE = {value}: {exc}", key) from None
        self.header[key] = value

    def check_header(self, ln: _Line):
        for key in ("CREATION_DATE", "ORIGINATOR"):
            if key not in self.header:
                raise self.error(ln.number, f"the header lacks the mandatory {key} (before META_START)", key)

    def meta_line(self, seg: _Segment, ln: _Line):
        key, value = _split_kvn(self.path, ln, _TDM_STD)
        if key not in _TDM_META_KEYS:
            hint = ""
            if key in _TDM_DATA_KEYS:
                hint = " (a data keyword: it belongs between DATA_START and DATA_STOP)"
            elif key.startswith("PARTICIPANT_"):
                hint = " (participants are numbered 1-5)"
            raise self.error(ln.number, f"unknown TDM metadata keyword {key}{hint}; only the keywords "
                                        f"of {_TDM_STD} table 3-3 may appear between META_START and "
                                        "META_STOP", key)
        if key in seg.keywords:
            raise self.error(ln.number, f"duplicate metadata keyword {key} (first at line "
                                        f"{seg.key_line[key]})", key)
        seg.keywords[key] = value
        seg.key_line[key] = ln.number
        self.check_meta_value(seg, key, value, ln.number)

    def check_meta_value(self, seg: _Segment, key: str, value: str, line: int):
        up = value.upper()

        def bad(msg):
            return self.error(line, f"{key} = {value}: {msg}", key)

        if key == "TIME_SYSTEM":
            if up not in _SCALE_MINUS_UTC_S:
                raise bad(f"not supported; pfep-graph converts {', '.join(_SCALE_MINUS_UTC_S)} "
                          "(convert the time tags or re-export the TDM)")
            seg.time_system = up
        elif key in ("START_TIME", "STOP_TIME"):
            try:   # always UTC (CCSDS 503.0-B-2 4.3.10)
                t = _seconds(_parse_epoch(value), self.origin)
            except ValueError as exc:
                raise bad(str(exc)) from None
            if key == "START_TIME":
                seg.start_s = t
            else:
                seg.stop_s = t
        elif key.startswith("PARTICIPANT_"):
            seg.participants[int(key[-1])] = value
        elif key == "MODE":
            if up == "SINGLE_DIFF":
                raise bad("differenced data are not supported; pfep-graph reads MODE = SEQUENTIAL "
                          "range and angles")
            if up != "SEQUENTIAL":
                raise bad("MODE is SEQUENTIAL or SINGLE_DIFF; pfep-graph reads SEQUENTIAL")
        elif key == "PATH":
            if re.fullmatch(r"[1-5](,[1-5])+", value) is None:
                raise bad("PATH lists participant indices 1-5 separated by commas without blanks, "
                          "e.g. 1,2,1")
            path = tuple(int(c) for c in value.split(","))
            if any(a == b for a, b in zip(path, path[1:])):
                raise bad("a signal path cannot go from a participant to itself")
            seg.path = path
        elif key in ("PATH_1", "PATH_2"):
            raise bad("PATH_1/PATH_2 describe MODE = SINGLE_DIFF data, which pfep-graph does not "
                      "read; use MODE = SEQUENTIAL with PATH")
        elif key == "ANGLE_TYPE":
            if up != "AZEL":
                raise bad("not supported; pfep-graph reads AZEL angles (convert or re-export the TDM)")
        elif key == "RANGE_UNITS":
            if value in ("s", "RU") or up in ("S", "RU"):
                raise bad("not supported; pfep-graph reads RANGE in km (convert the ranges to km "
                          "and set RANGE_UNITS = km)")
            if value.lower() != "km":
                raise bad("RANGE_UNITS is km, s or RU; pfep-graph reads km")
        elif key == "RANGE_MODE":
            if up == "ONE_WAY":
                raise bad("one-way (Delta-DOR) range is not supported; pfep-graph reads "
                          "COHERENT or CONSTANT radar range")
            if up not in ("COHERENT", "CONSTANT"):
                raise bad("RANGE_MODE is COHERENT, CONSTANT or ONE_WAY")
        elif key in _TDM_ENUMS:
            if up not in _TDM_ENUMS[key]:
                raise bad(f"expected one of {', '.join(_TDM_ENUMS[key])}")
        elif key in _TDM_FLOATS or key in _TDM_INTS:
            try:
                x = _number(value) if key in _TDM_FLOATS else _integer(value)
            except ValueError as exc:
                raise bad(str(exc)) from None
            rule = _TDM_FLOATS.get(key) or _TDM_INTS.get(key)
            if (rule == "> 0" and not x > 0) or (rule == ">= 0" and not x >= 0):
                raise bad(f"must be {rule}")

    def finish_meta(self, seg: _Segment, ln: _Line):
        kw = seg.keywords
        if "TIME_SYSTEM" not in kw:
            raise self.error(ln.number, f"the metadata of {seg.where()} lacks the mandatory TIME_SYSTEM",
                             "TIME_SYSTEM")
        if not seg.participants:
            raise self.error(ln.number, f"the metadata of {seg.where()} names no PARTICIPANT_n",
                             "PARTICIPANT_1")
        if seg.path is not None:
            if "MODE" not in kw:
                raise self.error(seg.key_line["PATH"], "PATH needs MODE = SEQUENTIAL in the same "
                                                       "metadata section", "MODE")
            for i in seg.path:
                if i not in seg.participants:
                    raise self.error(seg.key_line["PATH"], f"PATH = {kw['PATH']} uses participant {i} "
                                     f"but PARTICIPANT_{i} is not defined", "PATH")
        if any(k in kw for k in _TDM_CORRECTIONS) and "CORRECTIONS_APPLIED" not in kw:
            k = next(k for k in _TDM_CORRECTIONS if k in kw)
            raise self.error(seg.key_line[k], f"{k} is given without CORRECTIONS_APPLIED = YES or NO "
                                              f"({_TDM_STD} 3.4.15.3); say whether the correction is "
                                              "already in the data", "CORRECTIONS_APPLIED")
        if seg.start_s is not None and seg.stop_s is not None and seg.stop_s < seg.start_s:
            raise self.error(seg.key_line["STOP_TIME"], f"STOP_TIME = {kw['STOP_TIME']} is before "
                                                        f"START_TIME = {kw['START_TIME']}", "STOP_TIME")

    def data_line(self, seg: _Segment, ln: _Line):
        key, value = _split_kvn(self.path, ln, _TDM_STD)
        if key not in _TDM_DATA_KEYS:
            hint = " (a metadata keyword: it belongs between META_START and META_STOP)" \
                if key in _TDM_META_KEYS else ""
            raise self.error(ln.number, f"unknown TDM data keyword {key}{hint}; only the keywords of "
                                        f"{_TDM_STD} table 3-5 may appear between DATA_START and "
                                        "DATA_STOP", key)
        parts = value.split(" ")
        if len(parts) != 2:
            raise self.error(ln.number, f"{key} = {value}: expected 'keyword = timetag value' with "
                                        "exactly two fields", key)
        try:
            t = _to_utc_seconds(_parse_epoch(parts[0]), seg.time_system, self.origin)
        except ValueError as exc:
            raise self.error(ln.number, f"{key} time tag {parts[0]}: {exc}", key) from None
        try:
            x = _number(parts[1])
        except ValueError as exc:
            raise self.error(ln.number, f"{key} = {value}: the measurement {exc}", key) from None
        prev = seg.last_t.get(key)
        if prev is not None and t <= prev[0]:
            what = "repeats the time tag of" if t == prev[0] else "is earlier than"
            raise self.error(ln.number, f"{key} at {parts[0]} {what} the {key} record at line {prev[1]}; "
                                        f"the records of one keyword must be in increasing time order "
                                        f"({_TDM_STD} 3.4.10, 3.4.11)", key)
        seg.last_t[key] = (t, ln.number)
        tol = 1e-9   # s, float noise only: START/STOP and time tags are parsed alike
        for bound, name in ((seg.start_s, "START_TIME"), (seg.stop_s, "STOP_TIME")):
            if bound is not None and ((name == "START_TIME" and t < bound - tol)
                                      or (name == "STOP_TIME" and t > bound + tol)):
                side = "before" if name == "START_TIME" else "after"
                raise self.error(ln.number, f"{key} at {parts[0]} ({seg.time_system}) is {side} "
                                            f"{name} = {seg.keywords[name]} (UTC, line "
                                            f"{seg.key_line[name]}) of {seg.where()}; fix the time tag "
                                            f"or {name}", key)
        seg.n_records += 1
        if key in _TDM_USED:
            seg.records.append((ln.number, key, t, x))
        else:
            seg.ignored[key] += 1
            self.ignored[key] += 1

    # --- interpretation --------------------------------------------------------------
    def station_of(self, seg: _Segment, index: int, other: int, key: str, line: int):
        name = seg.participants[index]
        found = self.stations.get(_participant_key(name))
        if found is None:
            known = ", ".join(sorted(v[0] for v in self.stations.values())) or "none"
            hint = ""
            if _participant_key(seg.participants[other]) in self.stations:
                hint = (f"; PARTICIPANT_{other} = {seg.participants[other]} is a known station: is "
                        f"PATH = {seg.keywords['PATH']} reversed?")
            raise self.error(seg.key_line[f"PARTICIPANT_{index}"],
                             f"PARTICIPANT_{index} = {name}, the receiving station of the {key} records "
                             f"(line {line}), is not in station_names (known: {known}){hint}; add it "
                             "to station_names or correct the TDM", f"PARTICIPANT_{index}")
        return name, found[1]

    def segment_station(self, seg: _Segment, used) -> tuple:
        """The receiving station of a segment's records and whether its range is
        two-way: (name, number, two_way)."""
        kw = seg.keywords
        first = seg.records[0]
        if "MODE" not in kw or seg.path is None:
            raise self.error(first[0], f"{first[1]} records need MODE = SEQUENTIAL and PATH in "
                                       f"the metadata of {seg.where()}", "PATH")
        if ("ANGLE_1" in used or "ANGLE_2" in used) and "ANGLE_TYPE" not in kw:
            line = next(r[0] for r in seg.records if r[1] in ("ANGLE_1", "ANGLE_2"))
            raise self.error(line, f"angle records need ANGLE_TYPE = AZEL in the metadata of "
                                   f"{seg.where()}", "ANGLE_TYPE")
        path = seg.path
        two_way = None
        if "RANGE" in used:
            line = next(r[0] for r in seg.records if r[1] == "RANGE")
            if len(path) == 3 and path[0] == path[2]:
                two_way = True
                station_index, other = path[0], path[1]
            elif len(path) == 2:
                raise self.error(seg.key_line["PATH"], f"RANGE records (line {line}) with a "
                                 f"one-way PATH = {kw['PATH']} are not supported; pfep-graph "
                                 "reads two-way radar range (PATH = 1,2,1)", "PATH")
            else:
                raise self.error(seg.key_line["PATH"], f"RANGE records (line {line}) with the "
                                 f"{len(path) - 1}-leg PATH = {kw['PATH']} are not supported; "
                                 "pfep-graph reads two-way radar range (PATH = 1,2,1)", "PATH")
            name, number = self.station_of(seg, station_index, other, "RANGE", line)
        else:
            line = seg.records[0][0]
            # angles and Doppler: the receiving antenna, the last participant of PATH (3.3.2.6)
            name, number = self.station_of(seg, path[-1], path[-2], seg.records[0][1], line)
        return name, number, two_way

    def segment_corrections(self, seg: _Segment, used, meta: dict, warnings: list) -> dict:
        """The correction to add to each used keyword's records (only with
        CORRECTIONS_APPLIED = NO), recorded in ``meta`` and ``warnings``."""
        kw = seg.keywords
        applied = kw.get("CORRECTIONS_APPLIED", "YES").upper() == "YES"
        corr = {k: (0.0 if applied else _number(kw.get(c, "0"))) for k, c in _TDM_CORRECTION_OF.items()}
        for k in used:
            if corr[k] != 0.0:
                unit = {"RANGE": "km", "DOPPLER_INSTANTANEOUS": "km/s"}.get(k, "deg")
                meta["corrections_added"][_TDM_CORRECTION_OF[k]] = corr[k]
                warnings.append(f"{seg.where()}: CORRECTIONS_APPLIED = NO, so "
                                f"{_TDM_CORRECTION_OF[k]} = {kw[_TDM_CORRECTION_OF[k]]} {unit} was "
                                f"added to {used[k]} {k} records")
        return corr

    def assemble(self) -> TrackingData:
        cols = {k: [] for k in ("t_s", "station", "station_number", "kind", "value", "quality")}
        warnings, metas = [], []
        first_of = {}          # station number -> (participant key, name, segment) that first used it
        for seg in self.segments:
            kw = seg.keywords
            quality = kw.get("DATA_QUALITY", "RAW").upper()
            used = Counter(r[1] for r in seg.records)
            meta = {"segment": seg.index + 1, "line": seg.line, "keywords": dict(kw),
                    "keyword_lines": dict(seg.key_line), "comments": list(seg.comments),
                    "header": dict(self.header), "header_comments": list(self.header_comments),
                    "station": None, "station_number": None,
                    "two_way_path": None, "n_records": {_TDM_USED[k]: n for k, n in used.items()},
                    "n_ignored": dict(seg.ignored), "corrections_added": {}}
            if seg.records:
                name, number, two_way = self.segment_station(seg, used)
                name = self.one_station_per_number(first_of, seg, name, number)
                meta.update(station=name, station_number=number, two_way_path=two_way)
                corr = self.segment_corrections(seg, used, meta, warnings)
                halve = two_way and self.two_way_range == "round_trip"
                for line, key, t, x in seg.records:
                    cols["t_s"].append(t)
                    cols["station"].append(name)
                    cols["station_number"].append(number)
                    cols["kind"].append(_TDM_USED[key])
                    cols["quality"].append(quality)
                    cols["value"].append(self.convert(key, x, corr[key], halve, line))
                if quality == "DEGRADED":
                    warnings.append(f"{seg.where()}: DATA_QUALITY = DEGRADED; {len(seg.records)} "
                                    f"measurements of {name} kept with quality 'DEGRADED'")
                if _number(kw.get("RANGE_MODULUS", "0")) > 0.0 and "RANGE" in used:
                    warnings.append(f"{seg.where()}: RANGE_MODULUS = {kw['RANGE_MODULUS']} km; ranges "
                                    "taken as unambiguous (k = 0)")
            metas.append(meta)
        for key in sorted(self.ignored):
            warnings.append(f"ignored {self.ignored[key]} {key} records (pfep-graph reads {_TDM_READS})")
        if not cols["t_s"]:
            warnings.append("no RANGE, ANGLE_1, ANGLE_2 or DOPPLER_INSTANTANEOUS records in the file")
        t = np.array(cols["t_s"], dtype=float)
        order = np.argsort(t, kind="stable")
        return TrackingData(
            t_s=t[order],
            station=np.array(cols["station"], dtype=str)[order],
            station_number=np.array(cols["station_number"], dtype=np.int64)[order],
            kind=np.array(cols["kind"], dtype=str)[order],
            value=np.array(cols["value"], dtype=float)[order],
            quality=np.array(cols["quality"], dtype=str)[order],
            warnings=tuple(warnings), meta=tuple(metas))

    def one_station_per_number(self, first_of: dict, seg: _Segment, name: str, number: int) -> str:
        """The participant name of a segment's station as first spelled in the file; a station
        number that two different participants map to is refused."""
        key = _participant_key(name)
        prev = first_of.setdefault(number, (key, name, seg))
        if prev[0] != key:
            line = next(seg.key_line[k] for k, v in seg.keywords.items()
                        if k.startswith("PARTICIPANT_") and v == name)
            raise self.error(line, f"{name} and {prev[1]} (in {prev[2].where()}) both map to "
                                   f"station {number}; give each ground station its own station "
                                   "number (station_names; tdm-import --station NAME=NUMBER)")
        return prev[1]

    def convert(self, key: str, x: float, corr: float, halve: bool, line: int) -> float:
        if key == "RANGE":
            r_km = x + corr
            if not r_km > 0.0:
                raise self.error(line, f"RANGE = {x!r} km (after corrections {r_km!r} km) is not "
                                       "positive; pfep-graph reads unambiguous radar range", key)
            return (0.5 * r_km if halve else r_km) * KM_M
        if key == "DOPPLER_INSTANTANEOUS":
            if not abs(x + corr) <= 20.0:
                raise self.error(line, f"{key} = {x!r} km/s is beyond 20 km/s; it is the range rate in km/s", key)
            return (x + corr) * KM_M
        if not -180.0 <= x < 360.0:
            raise self.error(line, f"{key} = {x!r} deg is outside -180 <= {key} < 360 "
                                   f"({_TDM_STD} 3.5.4)", key)
        a_deg = x + corr
        if key == "ANGLE_1":
            az = math.fmod(a_deg * DEG_RAD, _TWO_PI)
            az = az + _TWO_PI if az < 0.0 else az
            return 0.0 if az >= _TWO_PI else az
        if not -90.0 <= a_deg <= 90.0:
            raise self.error(line, f"ANGLE_2 = {x!r} deg (after corrections {a_deg!r} deg) is not an "
                                   "elevation in [-90, 90] deg", key)
        return a_deg * DEG_RAD


def read_tdm(path, epoch0_utc: str, station_names: Mapping[str, int], *,
             two_way_range: str = "round_trip") -> TrackingData:
    """Read range, AZEL angles and range rate from a Tracking Data Message (KVN, CCSDS 503.0-B-2).

    Parameters
    ----------
    path : str or Path
        The TDM file (KVN form, versions 1.0 and 2.0).
    epoch0_utc : str
        Reference epoch (liftoff, t = 0) in UTC, ``YYYY-MM-DDThh:mm:ss[.d][Z]`` or
        ``YYYY-DDDThh:mm:ss[.d][Z]``.
    station_names : mapping str -> int
        TDM participant name of each ground station -> pfep-graph station number (>= 1). Names
        compare ignoring case and '_' versus blank (503.0-B-2 4.3.7-4.3.8). The receiving
        station of every RANGE / ANGLE record must be in it.
    two_way_range : {"round_trip", "one_way"}
        How to read RANGE of a two-way segment (PATH = a,b,a). pfep-graph uses one-way range.
        ``"round_trip"`` (default): the TDM RANGE is the round-trip range, one-way = RANGE / 2.
        ``"one_way"``: the producer already halved it (503.0-B-2 3.5.2.7 leaves this to the
        ICD), one-way = RANGE.

    Returns
    -------
    TrackingData
        One row per RANGE / ANGLE_1 / ANGLE_2 / DOPPLER_INSTANTANEOUS record, sorted by time
        (stable): range in m (one-way), azimuth in rad in [0, 2 pi), elevation in rad, range
        rate in m/s.

    Notes
    -----
    * Segments need MODE = SEQUENTIAL and a PATH. Range must be two-way (PATH = a,b,a; the
      station is participant a); angles belong to the last participant of PATH (3.3.2.6).
    * RANGE_UNITS must be km (s and RU are rejected) and ANGLE_TYPE AZEL; RANGE_MODE
      COHERENT or CONSTANT. A non-zero RANGE_MODULUS is reported in ``warnings`` and the
      range is taken as unambiguous.
    * Corrections: with CORRECTIONS_APPLIED = NO the reader adds CORRECTION_RANGE (km, before
      halving), CORRECTION_ANGLE_1/2 (deg), CORRECTION_DOPPLER (km/s) and says so in
      ``warnings`` and ``meta``; with YES (or none given) the values are taken as they are.
    * TIME_SYSTEM UTC, TAI, GPS or TT; non-UTC tags are converted with the offsets of the
      module docstring (epochs before 2017 rejected). START_TIME / STOP_TIME are UTC (4.3.10)
      and every record must lie inside them.
    * DOPPLER_INSTANTANEOUS: range rate in km/s (positive receding), the rate of the one-way
      range whatever the PATH (not doubled like RANGE); station: the last participant of PATH.
    * Other data keywords (integrated Doppler, frequencies...) are counted in ``warnings``;
      DATA_QUALITY is kept per row, DEGRADED segments are reported.
    * Time tags are not moved for TIMETAG_REF / INTEGRATION_REF / delays; those keywords
      are returned in ``meta``. COMMENT lines are accepted anywhere and kept in ``meta``.

    Raises
    ------
    CcsdsError
        For any malformed or unsupported content, with file, line, keyword and fix.
    """
    origin = _epoch0(epoch0_utc)
    if two_way_range not in _TWO_WAY_RULES:
        raise ValueError(f"two_way_range = {two_way_range!r}; expected one of {_TWO_WAY_RULES}")
    if not isinstance(station_names, Mapping):
        raise TypeError("station_names must map TDM participant names to station numbers, e.g. "
                        "{'MILA': 1}")
    return _TdmReader(path, origin, station_names, two_way_range).parse()
