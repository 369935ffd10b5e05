"""CCSDS interchange (pfep_graph.data.ccsds): TDM and OEM readers and writers.

References, all independent of the code under test:

* the example messages of the CCSDS blue books, transcribed into tests/data/ccsds/ (TDM:
  CCSDS 503.0-B-2 annex E, Figures E-8, E-9, E-12; OEM: CCSDS 502.0-B-3 annex G, Figures
  G-11/G-13); the expected numbers below are read off the file text by hand;
* the PyPI package ``oem`` (MIT licence, an independent OEM reader), used when installed;
* hand-written file text whose values follow from the standard's rules (two-way range,
  corrections, time systems);
* round trips, with tolerances set by the print resolution of the writers.
"""
from __future__ import annotations

import doctest
import math
import tempfile
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from pfep_graph.data import ccsds
from pfep_graph.data.ccsds import (
    TDM_KINDS, CcsdsError, TrackingData, read_oem, read_tdm, write_oem, write_tdm,
)
from pfep_graph.errors import InputError

DATA = Path(__file__).parent / "data" / "ccsds"

KM = 1000.0                  # m, exact
DEG = math.pi / 180.0        # rad
UM = 1.0e-6                  # m
US = 1.0e-6                  # s
EPOCH0 = "2025-03-14T13:25:00Z"
STATIONS = {"MILA": 1, "PATRICK": 2, "GBI": 3}

# Print resolution of the writers and the round-trip tolerances that follow from it.
T_TOL_S = 0.5 * US + 1e-9            # time tags written to 1 us: rounding <= 0.5 us, + float noise
# 2 r written to 1e-9 km: r off by <= 0.25 um, plus float noise of the km text and the
# halving: one ulp of 2 r ~ 8e4 km as a double is 1.5e-11 km = 1.5e-8 m (found by hypothesis:
# r = 31640097.91796875 m, an exact half-way case, came back 0.253 um off)
RANGE_TOL_M = 0.25 * UM + 2e-8
ANGLE_TOL_RAD = 0.5e-9 * DEG + 1e-13  # angles written to 1e-9 deg: rounding <= 0.5e-9 deg
RATE_TOL_M_S = 0.5e-9 + 1e-11        # range rate written to 1e-12 km/s = 1 nm/s; + km->m float noise
                                     # (a few ulp of 2e4 m/s = 3.6e-12 each; 5.02e-10 was seen)
POS_TOL_M = 0.5 * UM + 1e-9          # OEM position written to 1e-9 km = 1 um
VEL_TOL_M_S = 0.5e-9 + 1e-11         # OEM velocity written to 1e-12 km/s = 1 nm/s; + km->m float noise
COV_RTOL = 1e-14                     # 16 significant digits (5e-16) and two scalings by 1e6


def _wrap(a):
    """Angle difference folded into [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def _sorted(d: TrackingData):
    """Row order by station, kind, time: a canonical order to compare two TrackingData."""
    kind_index = np.array([TDM_KINDS.index(k) for k in d.kind])
    return np.lexsort((d.t_s, kind_index, d.station_number))


def _assert_same_tracking(a: TrackingData, b: TrackingData):
    assert len(a) == len(b)
    ia, ib = _sorted(a), _sorted(b)
    assert_array_equal(a.station[ia], b.station[ib])
    assert_array_equal(a.station_number[ia], b.station_number[ib])
    assert_array_equal(a.kind[ia], b.kind[ib])
    assert_array_equal(a.quality[ia], b.quality[ib])
    assert_allclose(a.t_s[ia], b.t_s[ib], rtol=0, atol=T_TOL_S)
    kind = a.kind[ia]
    va, vb = a.value[ia], b.value[ib]
    r = kind == "range"
    assert_allclose(va[r], vb[r], rtol=0, atol=RANGE_TOL_M)
    az = kind == "azimuth"
    assert_allclose(_wrap(va[az] - vb[az]), 0.0, atol=ANGLE_TOL_RAD)
    el = kind == "elevation"
    assert_allclose(va[el], vb[el], rtol=0, atol=ANGLE_TOL_RAD)
    rr = kind == "range_rate"
    assert_allclose(va[rr], vb[rr], rtol=0, atol=RATE_TOL_M_S)


def _random_tracking(rng, n_per_series: int) -> TrackingData:
    """Random measurements of three stations, every kind, distinct 1-us time tags per series."""
    t, station, number, kind, value, quality = [], [], [], [], [], []
    for name, k in STATIONS.items():
        for what in TDM_KINDS:
            ticks = np.unique(rng.integers(-60_000_000, 600_000_000, size=n_per_series))   # us
            t += (ticks * US).tolist()
            m = ticks.size
            station += [name] * m
            number += [k] * m
            kind += [what] * m
            if what == "range":
                value += rng.uniform(2.0e3, 3.0e6, m).tolist()               # m
            elif what == "azimuth":
                value += rng.uniform(-2.0 * math.pi, 4.0 * math.pi, m).tolist()   # any turn
            elif what == "range_rate":
                value += rng.uniform(-8.0e3, 8.0e3, m).tolist()               # m/s
            else:
                value += rng.uniform(-0.05, 0.5 * math.pi, m).tolist()
            quality += rng.choice(["RAW", "VALIDATED", "DEGRADED"], m).tolist()
    return TrackingData(t_s=t, station=station, station_number=number, kind=kind, value=value,
                        quality=quality)


# ==========================================================================================
# TDM round trips
# ==========================================================================================

def test_tdm_round_trip_random_pass(tmp_path):
    """write_tdm then read_tdm returns every measurement (seeded random data of three
    stations, mixed qualities, azimuths over three turns) within the print resolution:
    1 us in time, 0.25 um in one-way range, 0.5e-9 deg in angle; azimuths come back in
    [0, 2 pi), rows sorted by time, DEGRADED data reported."""
    rng = np.random.default_rng(20250314)
    d = _random_tracking(rng, 40)
    p = tmp_path / "flight.tdm"
    write_tdm(p, d, EPOCH0, spacecraft="AS-512", comments=["seeded round trip"],
              creation_date_utc="2025-03-14T12:00:00")
    back = read_tdm(p, EPOCH0, STATIONS)
    _assert_same_tracking(d, back)
    assert np.all(np.diff(back.t_s) >= 0.0)
    az = back.value[back.kind == "azimuth"]
    assert np.all((az >= 0.0) & (az < 2.0 * math.pi))
    # one segment per (station, quality): 3 stations x 3 qualities
    assert len(back.meta) == 9
    degraded = [w for w in back.warnings if "DEGRADED" in w]
    assert len(degraded) == 3


def test_write_tdm_text_follows_the_standard():
    """The written text holds the round-trip range 2 r in km (PATH = 1,2,1), the azimuth
    wrapped into [0, 360) deg, UTC time tags to 1 us and the segment keywords of CCSDS
    503.0-B-2 table 3-3; expected lines written out by hand."""
    d = TrackingData(t_s=[1.5, 1.5, 1.5], station=["MILA"] * 3, station_number=[1] * 3,
                     kind=["range", "azimuth", "elevation"],
                     value=[150.0 * KM, -90.0 * DEG, 30.0 * DEG], quality=["VALIDATED"] * 3)
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "one.tdm"
        write_tdm(p, d, EPOCH0, spacecraft="AS-512", creation_date_utc="2025-03-14T12:00:00")
        lines = p.read_text().splitlines()
    assert lines[0] == "CCSDS_TDM_VERS = 2.0"
    for expected in ("TIME_SYSTEM = UTC", "START_TIME = 2025-03-14T13:25:01.500000",
                     "STOP_TIME = 2025-03-14T13:25:01.500000", "PARTICIPANT_1 = MILA",
                     "PARTICIPANT_2 = AS-512", "MODE = SEQUENTIAL", "PATH = 1,2,1",
                     "RANGE_UNITS = km", "ANGLE_TYPE = AZEL", "DATA_QUALITY = VALIDATED",
                     "RANGE = 2025-03-14T13:25:01.500000 300.000000000",
                     "ANGLE_1 = 2025-03-14T13:25:01.500000 270.000000000",
                     "ANGLE_2 = 2025-03-14T13:25:01.500000 30.000000000"):
        assert expected in lines, expected
    assert lines.index("META_START") < lines.index("META_STOP") < lines.index("DATA_START") \
        < lines.index("DATA_STOP")


_SERIES = st.tuples(st.sampled_from(["MILA", "GBI"]), st.sampled_from(TDM_KINDS),
                    st.integers(-100_000_000, 1_000_000_000))     # time tag, us


@st.composite
def _tracking(draw):
    rows = draw(st.lists(_SERIES, min_size=1, max_size=30, unique_by=lambda r: r))
    values = []
    for _, kind, _ in rows:
        if kind == "range":
            values.append(draw(st.floats(1.0, 4.0e7)))                       # 1 m .. 40 000 km
        elif kind == "azimuth":
            values.append(draw(st.floats(-10.0, 10.0)))                      # rad, any turn
        elif kind == "range_rate":
            values.append(draw(st.floats(-2.0e4, 2.0e4)))                    # m/s
        else:
            values.append(draw(st.floats(-0.5 * math.pi, 0.5 * math.pi)))
    return TrackingData(t_s=[r[2] * US for r in rows], station=[r[0] for r in rows],
                        station_number=[STATIONS[r[0]] for r in rows], kind=[r[1] for r in rows],
                        value=values)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("ccsds")


@settings(max_examples=40, deadline=None)
@given(d=_tracking())
def test_tdm_round_trip_property(scratch, d):
    """For any measurements over physical ranges (range 1 m - 40 000 km, any azimuth,
    elevation in [-90, 90] deg, distinct 1-us time tags per station and kind), read_tdm
    inverts write_tdm within the print resolution."""
    p = scratch / "property.tdm"
    write_tdm(p, d, EPOCH0, spacecraft="AS-512")
    _assert_same_tracking(d, read_tdm(p, EPOCH0, STATIONS))


# ==========================================================================================
# TDM: blue-book examples and hand-written files
# ==========================================================================================

def test_blue_book_e8_azel_segment():
    """Figure E-8 of CCSDS 503.0-B-2, WHM1 segment (AZEL, two-way, km): 4 ranges, azimuths
    and elevations at the printed time tags; the default two-way rule halves RANGE, the
    'one_way' rule keeps it; the 4 DOPPLER_INTEGRATED records and the non-zero RANGE_MODULUS
    are reported. Parsing is exact, so tolerances are float rounding only."""
    p = DATA / "tdm_e8_azel_segment.tdm"
    d = read_tdm(p, "2007-08-29T06:00:02Z", {"WHM1": 4})
    # values read off the file text
    t_expected = np.array([0.0, 3600.0, 7200.0, 21600.0])       # 06, 07, 08, 12 h 00:02
    range_km = np.array([4.00165248953670E+04, 3.57238793591890E+04, 2.90270197047210E+04,
                         2.81439006334980E+04])
    az_deg = np.array([99.53204250, 103.33061750, 104.60635806, 240.89006194])
    el_deg = np.array([1.26724167, 4.77875278, 5.47492500, 6.71215556])
    for kind, expected in (("range", 0.5 * range_km * KM), ("azimuth", az_deg * DEG),
                           ("elevation", el_deg * DEG)):
        k = d.kind == kind
        assert_array_equal(d.t_s[k], t_expected)
        assert_allclose(d.value[k], expected, rtol=1e-15, atol=0)
    assert set(d.station) == {"WHM1"} and set(d.station_number) == {4}
    assert set(d.quality) == {"RAW"}
    assert ("ignored 4 DOPPLER_INTEGRATED records (pfep-graph reads RANGE, ANGLE_1, ANGLE_2, "
            "DOPPLER_INSTANTANEOUS)") in d.warnings
    assert any("RANGE_MODULUS = 1.000000E+07" in w for w in d.warnings)
    assert d.meta[0]["keywords"]["INTEGRATION_REF"] == "END"
    # DLR's 40 016 km to a geostationary satellite is already one-way: the ICD switch keeps it
    one_way = read_tdm(p, "2007-08-29T06:00:02Z", {"WHM1": 4}, two_way_range="one_way")
    assert_allclose(one_way.value[one_way.kind == "range"], range_km * KM, rtol=1e-15, atol=0)


def test_blue_book_e8_rejects_the_xsye_segment():
    """The whole Figure E-8 starts with an ANGLE_TYPE = XSYE segment (file line 17), which
    pfep-graph does not read: CcsdsError names the file, the line, the keyword and AZEL."""
    p = DATA / "tdm_e8_blue_book.tdm"
    with pytest.raises(CcsdsError) as info:
        read_tdm(p, "2007-08-29T06:00:02Z", {"HBSTK": 1, "WHM1": 4})
    e = info.value
    assert (e.line, e.keyword) == (17, "ANGLE_TYPE")
    assert p.name in str(e) and "line 17" in str(e) and "XSYE" in str(e) and "AZEL" in str(e)


def test_blue_book_e9_two_way_range_in_km():
    """Figure E-9 (JAXA, PATH = 2,1,2, RANGE_UNITS = km, CORRECTIONS_APPLIED = YES with
    CORRECTION_RANGE = 0.0): 41 ranges every 2 s at station USC1 (participant 2, the end
    of the two-way path), halved, quality VALIDATED, nothing added."""
    d = read_tdm(DATA / "tdm_e9_two_way_range.tdm", "2005-09-17T00:41:38Z", {"USC1": 7})
    assert len(d) == 41
    assert_array_equal(d.t_s, np.arange(0.0, 82.0, 2.0))        # 00:41:38 .. 00:42:58
    assert_allclose(d.value[[0, 20, 40]],                     # 00:41:38, 00:42:18, 00:42:58
                    0.5 * KM * np.array([3198.03679519614, 3234.03662303393, 3270.46440460551]),
                    rtol=1e-15, atol=0)
    assert set(d.station) == {"USC1"} and set(d.quality) == {"VALIDATED"}
    assert d.meta[0]["two_way_path"] is True and d.meta[0]["corrections_added"] == {}
    assert not any("CORRECTION" in w for w in d.warnings)


def test_blue_book_e12_corrections_not_applied_are_added():
    """Figure E-12 (day-of-year tags, CORRECTIONS_APPLIED = NO, CORRECTION_ANGLE_1 = -0.09,
    CORRECTION_ANGLE_2 = 0.18 deg), ANGLE_TYPE set to AZEL: the reader adds the corrections,
    wraps the azimuth into [0, 360) deg, assigns the angles to DSS-16 (last participant of
    PATH = 2,1) and records what it added. 2004-216 is 2004-08-03 (leap year)."""
    d = read_tdm(DATA / "tdm_e12_azel_corrections.tdm", "2004-08-03T07:44:00Z", {"dss-16": 5})
    az, el = d.kind == "azimuth", d.kind == "elevation"
    assert_array_equal(d.t_s[az], np.arange(0.0, 61.0, 10.0))
    # printed value + correction, by hand: -23.62012 - 0.09 + 360, -73.11035 + 0.18, ...
    assert_allclose(d.value[az][[0, 6]], np.array([336.28988, 337.82016]) * DEG, rtol=0, atol=1e-14)
    assert_allclose(d.value[el][[0, 6]], np.array([-72.93035, -71.75750]) * DEG, rtol=0, atol=1e-14)
    assert set(d.station) == {"DSS-16"} and set(d.station_number) == {5}
    assert d.meta[0]["corrections_added"] == {"CORRECTION_ANGLE_1": -0.09, "CORRECTION_ANGLE_2": 0.18}
    assert sum("CORRECTIONS_APPLIED = NO" in w and "7 ANGLE_" in w for w in d.warnings) == 2


BASE_TDM = """\
CCSDS_TDM_VERS = 2.0
COMMENT pfep-graph test file: one C-band pass of MILA
CREATION_DATE = 2025-03-14T12:00:00
ORIGINATOR = PFEP-GRAPH
META_START
TIME_SYSTEM = UTC
START_TIME = 2025-03-14T13:25:00.000
STOP_TIME = 2025-03-14T13:25:02.000
PARTICIPANT_1 = MILA
PARTICIPANT_2 = AS-512
MODE = SEQUENTIAL
PATH = 1,2,1
RANGE_UNITS = km
ANGLE_TYPE = AZEL
DATA_QUALITY = VALIDATED
META_STOP
DATA_START
RANGE = 2025-03-14T13:25:00.000 200.0
ANGLE_1 = 2025-03-14T13:25:00.000 90.0
ANGLE_2 = 2025-03-14T13:25:00.000 10.0
RANGE = 2025-03-14T13:25:01.000 210.0
DATA_STOP
"""


def _edit(text: str, **lines) -> str:
    """Replace 1-based lines (keyword L<n>) of ``text``; '' blanks a line (numbers kept)."""
    out = text.split("\n")
    for key, new in lines.items():
        out[int(key[1:]) - 1] = new
    return "\n".join(out)


def test_base_tdm_reads_as_written(tmp_path):
    """The hand-written base file of the bad-input cases is valid: two-way 200 km and 210 km
    give one-way 100 km and 105 km; azimuth 90 deg, elevation 10 deg; no warnings."""
    p = tmp_path / "base.tdm"
    p.write_text(BASE_TDM)
    d = read_tdm(p, EPOCH0, STATIONS)
    assert_array_equal(d.t_s, [0.0, 0.0, 0.0, 1.0])
    assert list(d.kind) == ["range", "azimuth", "elevation", "range"]
    assert_allclose(d.value, [100.0 * KM, 90.0 * DEG, 10.0 * DEG, 105.0 * KM], rtol=1e-15)
    assert d.warnings == ()


@pytest.mark.parametrize("applied, expected_m", [("NO", 0.5 * (200.0 + 0.0125) * KM),
                                                 ("YES", 0.5 * 200.0 * KM)])
def test_range_correction_added_only_when_not_applied(tmp_path, applied, expected_m):
    """CORRECTION_RANGE = 0.0125 km is added to the two-way RANGE before halving when
    CORRECTIONS_APPLIED = NO (CCSDS 503.0-B-2 3.4.15.3), and left alone when YES."""
    p = tmp_path / "corr.tdm"
    p.write_text(_edit(BASE_TDM, L15=f"CORRECTION_RANGE = 0.0125\nCORRECTIONS_APPLIED = {applied}"))
    d = read_tdm(p, EPOCH0, STATIONS)
    assert_allclose(d.value[0], expected_m, rtol=1e-15)
    assert any("CORRECTION_RANGE = 0.0125 km was added to 2 RANGE" in w for w in d.warnings) == (applied == "NO")


@pytest.mark.parametrize("scale, tag", [("GPS", "2025-03-14T13:25:18.000"),       # GPS - UTC = 18 s
                                        ("TAI", "2025-03-14T13:25:37.000"),       # TAI - UTC = 37 s
                                        ("TT", "2025-03-14T13:26:09.184")])       # TT = TAI + 32.184 s
def test_non_utc_time_tags_are_converted(tmp_path, scale, tag):
    """A record tagged 13:25:00 UTC written in GPS, TAI or TT time lands at t = 0 s, with the
    offsets of IERS Bulletin C (TAI - UTC = 37 s since 2017-01-01), GPS = TAI - 19 s and
    TT = TAI + 32.184 s; START_TIME/STOP_TIME stay UTC (CCSDS 503.0-B-2 4.3.10)."""
    text = _edit(BASE_TDM, L6=f"TIME_SYSTEM = {scale}", L18=f"RANGE = {tag} 200.0",
                 L19="", L20="", L21="")
    p = tmp_path / "scale.tdm"
    p.write_text(text)
    d = read_tdm(p, EPOCH0, STATIONS)
    assert_allclose(d.t_s, [0.0], atol=1e-9)


def test_participant_names_ignore_case_and_underscores(tmp_path):
    """Text values compare ignoring case, with '_' equal to a blank (CCSDS 503.0-B-2 4.3.7,
    4.3.8): PARTICIPANT_1 = Mila_C_Band is station 'MILA C BAND' of station_names."""
    p = tmp_path / "names.tdm"
    p.write_text(_edit(BASE_TDM, L9="PARTICIPANT_1 = Mila_C_Band"))
    d = read_tdm(p, EPOCH0, {"MILA C BAND": 6})
    assert set(d.station) == {"Mila_C_Band"} and set(d.station_number) == {6}


def test_degraded_segment_is_kept_and_reported(tmp_path):
    """DATA_QUALITY = DEGRADED: the measurements are returned with quality 'DEGRADED' (the
    caller decides) and the segment is named in the warnings."""
    p = tmp_path / "degraded.tdm"
    p.write_text(_edit(BASE_TDM, L15="DATA_QUALITY = DEGRADED"))
    d = read_tdm(p, EPOCH0, STATIONS)
    assert set(d.quality) == {"DEGRADED"} and len(d) == 4
    assert any("DEGRADED" in w and "MILA" in w for w in d.warnings)


# ==========================================================================================
# TDM: bad input
# ==========================================================================================

_BAD_TDM = [
    # id, file text, expected line (None: whole file), strings the message must contain
    ("missing DATA_STOP", _edit(BASE_TDM, L22=""), 17, ["DATA_STOP", "DATA_START"]),
    ("unknown META keyword", _edit(BASE_TDM, L15="SPIN_RATE = 3.0"), 15, ["SPIN_RATE"]),
    ("ANGLE_TYPE RADEC", _edit(BASE_TDM, L14="ANGLE_TYPE = RADEC"), 14, ["ANGLE_TYPE", "RADEC", "AZEL"]),
    ("RANGE_UNITS RU", _edit(BASE_TDM, L13="RANGE_UNITS = RU"), 13, ["RANGE_UNITS", "RU", "km"]),
    ("RANGE_UNITS s", _edit(BASE_TDM, L13="RANGE_UNITS = s"), 13, ["RANGE_UNITS = s", "not supported"]),
    ("bad epoch", _edit(BASE_TDM, L19="ANGLE_1 = 2025-03-14T25:00:00.000 90.0"), 19,
     ["ANGLE_1", "2025-03-14T25:00:00.000"]),
    ("bad day of year", _edit(BASE_TDM, L19="ANGLE_1 = 2025-366T13:25:00 90.0"), 19,
     ["2025-366T13:25:00", "366"]),
    ("epoch after STOP_TIME", _edit(BASE_TDM, L21="RANGE = 2025-03-14T13:25:03.000 210.0"), 21,
     ["STOP_TIME", "13:25:03"]),
    ("non-numeric value", _edit(BASE_TDM, L20="ANGLE_2 = 2025-03-14T13:25:00.000 ten"), 20,
     ["ANGLE_2", "'ten'"]),
    ("NaN value", _edit(BASE_TDM, L20="ANGLE_2 = 2025-03-14T13:25:00.000 NaN"), 20, ["ANGLE_2", "NaN"]),
    ("unknown participant", _edit(BASE_TDM, L9="PARTICIPANT_1 = KOUROU"), 9,
     ["PARTICIPANT_1", "KOUROU", "MILA, PATRICK"]),
    ("MODE not SEQUENTIAL", _edit(BASE_TDM, L11="MODE = SINGLE_DIFF"), 11, ["MODE", "SINGLE_DIFF"]),
    ("duplicate META keyword", _edit(BASE_TDM, L15="TIME_SYSTEM = UTC"), 15, ["TIME_SYSTEM", "line 6"]),
    ("missing META_STOP", _edit(BASE_TDM, L16=""), 17, ["META_STOP"]),
    ("unsupported TIME_SYSTEM", _edit(BASE_TDM, L6="TIME_SYSTEM = TDB"), 6, ["TIME_SYSTEM", "TDB"]),
    ("TAI before 2017", _edit(BASE_TDM.replace("2025-03-14T13", "2016-03-14T13"), L6="TIME_SYSTEM = TAI"),
     18, ["TAI", "2017", "2016-03-14T13:25:00.000"]),
    ("correction without CORRECTIONS_APPLIED", _edit(BASE_TDM, L15="CORRECTION_RANGE = 0.5"), 15,
     ["CORRECTION_RANGE", "CORRECTIONS_APPLIED"]),
    ("elevation above 90 deg", _edit(BASE_TDM, L20="ANGLE_2 = 2025-03-14T13:25:00.000 95.0"), 20,
     ["ANGLE_2", "95.0"]),
    ("negative range", _edit(BASE_TDM, L18="RANGE = 2025-03-14T13:25:00.000 -200.0"), 18, ["RANGE", "-200.0"]),
    ("unknown data keyword", _edit(BASE_TDM, L21="RANGE_RATE = 2025-03-14T13:25:01.000 1.0"), 21,
     ["RANGE_RATE"]),
    ("records out of order", _edit(BASE_TDM, L18="RANGE = 2025-03-14T13:25:01.500 200.0"), 21,
     ["RANGE", "line 18", "increasing"]),
    ("one-way range", _edit(BASE_TDM, L12="PATH = 2,1"), 12, ["PATH = 2,1", "one-way"]),
    ("lower-case keyword", _edit(BASE_TDM, L13="range_units = km"), 13, ["range_units", "upper case"]),
    ("three fields in a record", _edit(BASE_TDM, L19="ANGLE_1 = 2025-03-14T13:25:00.000 90.0 1.0"), 19,
     ["ANGLE_1", "two fields"]),
    ("empty data section", _edit(BASE_TDM, L18="", L19="", L20="", L21=""), 17, ["no", "record"]),
    ("unsupported version", _edit(BASE_TDM, L1="CCSDS_TDM_VERS = 3.0"), 1, ["CCSDS_TDM_VERS", "3.0"]),
    ("OEM given to read_tdm", _edit(BASE_TDM, L1="CCSDS_OEM_VERS = 3.0"), 1, ["read_oem"]),
    ("header lacks ORIGINATOR", _edit(BASE_TDM, L4=""), 5, ["ORIGINATOR"]),
    ("line too long", _edit(BASE_TDM, L2="COMMENT " + "x" * 300), 2, ["308 characters", "254"]),
    ("non-ASCII character", _edit(BASE_TDM, L2="COMMENT elevation mask 3\u00b0"), 2, ["0xC2", "ASCII"]),
    ("XML form", '<?xml version="1.0" encoding="UTF-8"?>\n<tdm id="CCSDS_TDM_VERS" version="2.0">\n', 1,
     ["XML", "KVN"]),
    ("empty file", "", None, ["empty", "CCSDS_TDM_VERS"]),
    ("blank file", "\n   \n\n", None, ["empty"]),
    ("binary garbage", b"CCSDS_TDM_VERS = 2.0\n" + bytes(range(256)), 2, ["binary", "NUL"]),
]


@pytest.mark.parametrize("text, line, needles", [c[1:] for c in _BAD_TDM], ids=[c[0] for c in _BAD_TDM])
def test_read_tdm_rejects_malformed_files(tmp_path, text, line, needles):
    """Each malformed or unsupported TDM raises CcsdsError (an InputError, a ValueError) whose
    message holds the file name, the line number where there is one, and the offending
    keyword or value."""
    p = tmp_path / "flight.tdm"
    p.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
    with pytest.raises(CcsdsError) as info:
        read_tdm(p, EPOCH0, STATIONS)
    e = info.value
    msg = str(e)
    assert isinstance(e, InputError) and isinstance(e, ValueError)
    assert "flight.tdm" in msg
    assert e.line == line
    if line is not None:
        assert f"line {line}:" in msg
    for needle in needles:
        assert needle in msg, (needle, msg)


def test_read_tdm_missing_file_and_bad_arguments(tmp_path):
    """A missing file is a CcsdsError naming it; a bad epoch0_utc, station number or
    two_way_range rule is a ValueError naming the argument."""
    with pytest.raises(CcsdsError, match="nowhere.tdm: file not found"):
        read_tdm(tmp_path / "nowhere.tdm", EPOCH0, STATIONS)
    p = tmp_path / "base.tdm"
    p.write_text(BASE_TDM)
    with pytest.raises(ValueError, match="epoch0_utc = '2025-03-14 13:25'"):
        read_tdm(p, "2025-03-14 13:25", STATIONS)
    # numbers from 10 are a flight's own stations (flight schema version 2): 0 is refused
    with pytest.raises(ValueError, match=r"station_names\['MILA'\] = 0"):
        read_tdm(p, EPOCH0, {"MILA": 0})
    with pytest.raises(ValueError, match="two_way_range = 'half'"):
        read_tdm(p, EPOCH0, STATIONS, two_way_range="half")


_PRINTABLE = st.characters(min_codepoint=32, max_codepoint=126)


@st.composite
def _mutated(draw, base: str):
    """A valid file with one to three lines replaced, deleted, inserted or spliced with junk."""
    lines = base.split("\n")
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        junk = draw(st.text(_PRINTABLE, max_size=40))
        op = draw(st.sampled_from(["replace", "delete", "insert", "splice"]))
        if op == "replace":
            lines[i] = junk
        elif op == "delete" and len(lines) > 1:
            del lines[i]
        elif op == "insert":
            lines.insert(i, junk)
        else:
            j = draw(st.integers(0, len(lines[i])))
            lines[i] = lines[i][:j] + junk + lines[i][j:]
    return "\n".join(lines)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=st.one_of(st.text(max_size=300), _mutated(BASE_TDM)))
def test_read_tdm_raises_only_ccsds_error_on_random_text(scratch, text):
    """On arbitrary text (any Unicode, and valid files with junk lines) read_tdm either returns
    TrackingData or raises CcsdsError: never another exception."""
    p = scratch / "fuzz.tdm"
    p.write_bytes(text.encode("utf-8"))
    try:
        d = read_tdm(p, EPOCH0, STATIONS)
    except CcsdsError:
        return
    assert isinstance(d, TrackingData)


@pytest.mark.parametrize("field, bad, needle", [
    ("station_number", [1, 2], "station_number must have shape (N,) = (3,)"),
    ("kind", ["range", "range", "doppler"], "kind[2] = 'doppler'"),
    ("value", [1.0, 2.0, -5.0], "value[2] = -5.0 m is a range <= 0"),
])
def test_tracking_data_checks_its_columns(field, bad, needle):
    """TrackingData refuses columns of the wrong shape, unknown kinds and negative ranges,
    naming the column and the row."""
    kw = dict(t_s=[0.0, 1.0, 2.0], station=["MILA"] * 3, station_number=[1, 1, 1],
              kind=["range"] * 3, value=[1.0, 2.0, 3.0])
    kw[field] = bad
    with pytest.raises(ValueError) as info:
        TrackingData(**kw)
    assert needle in str(info.value)


def test_write_tdm_rejects_two_records_at_one_time_tag(tmp_path):
    """Two azimuths of one station at the same microsecond cannot both be written (one record
    per keyword and time tag, CCSDS 503.0-B-2 3.4.11); the target file is not created."""
    d = TrackingData(t_s=[1.0, 1.0 + 0.2 * US], station=["MILA"] * 2, station_number=[1, 1],
                     kind=["azimuth"] * 2, value=[0.1, 0.2])
    p = tmp_path / "dup.tdm"
    with pytest.raises(ValueError, match="two azimuth measurements of MILA"):
        write_tdm(p, d, EPOCH0, spacecraft="AS-512")
    assert not p.exists()


# ==========================================================================================
# OEM
# ==========================================================================================

def _random_ephemeris(rng, n: int):
    """A seeded ascent-like ephemeris with symmetric positive-definite covariances (SI)."""
    t = np.cumsum(rng.uniform(0.1, 20.0, n)) - 5.0                              # s
    r = np.array([6378.137e3, 0.0, 0.0]) + rng.normal(0.0, 3.0e5, (n, 3))        # m
    v = rng.normal(0.0, 4.0e3, (n, 3))                                            # m/s
    a = rng.normal(size=(n, 6, 6))
    s = np.diag([30.0, 30.0, 30.0, 0.05, 0.05, 0.05])                            # m, m/s
    cov = s @ (a @ np.swapaxes(a, 1, 2) / 6.0 + 0.1 * np.eye(6)) @ s
    return t, r, v, cov


def test_oem_round_trip_states_and_covariances(tmp_path):
    """write_oem then read_oem returns the epochs (1 us), positions (1 um print resolution),
    velocities (1 nm/s) and every covariance (16 significant digits) of a seeded random
    ephemeris, relative to epoch0_utc when given and to the first epoch otherwise."""
    rng = np.random.default_rng(502)
    t, r, v, cov = _random_ephemeris(rng, 40)
    p = tmp_path / "ascent.oem"
    write_oem(p, t, r, v, cov, epoch0_utc=EPOCH0, object_name="AS-512", object_id="1972-096A",
              ref_frame="ITRF", comments=["seeded round trip"], useable_start_s=t[1],
              useable_stop_s=t[-2], interpolation="HERMITE", interpolation_degree=5,
              creation_date_utc="2025-03-14T12:00:00")
    back = read_oem(p, EPOCH0)
    assert_allclose(back.t_s, t, rtol=0, atol=T_TOL_S)
    assert_allclose(back.r_m, r, rtol=0, atol=POS_TOL_M)
    assert_allclose(back.v_m_s, v, rtol=0, atol=VEL_TOL_M_S)
    assert list(back.cov) == back.t_s.tolist()       # one covariance per state, same keys
    assert_allclose(np.array(list(back.cov.values())), cov, rtol=COV_RTOL, atol=0)
    kw = back.meta[0]["keywords"]
    assert (kw["OBJECT_NAME"], kw["OBJECT_ID"], kw["CENTER_NAME"], kw["REF_FRAME"], kw["TIME_SYSTEM"]) \
        == ("AS-512", "1972-096A", "EARTH", "ITRF", "UTC")
    relative = read_oem(p)
    assert relative.t_s[0] == 0.0
    assert_allclose(relative.t_s, t - t[0], rtol=0, atol=2 * T_TOL_S)


def test_oem_covariance_at_some_epochs_and_in_tai(tmp_path):
    """cov given as {state index: 6x6} writes covariances only there; with TIME_SYSTEM = TAI
    the epochs are written 37 s ahead of UTC and read back to the same UTC seconds."""
    rng = np.random.default_rng(503)
    t, r, v, cov = _random_ephemeris(rng, 12)
    p = tmp_path / "some.oem"
    write_oem(p, t, r, v, {0: cov[0], 7: cov[7], 11: cov[11]}, epoch0_utc=EPOCH0,
              object_name="AS-512", object_id="1972-096A", ref_frame="EME2000", time_system="TAI")
    text = p.read_text()
    assert "TIME_SYSTEM = TAI" in text and text.count("EPOCH = ") == 3
    # 13:25:00 UTC = 13:25:37 TAI; the first epoch is t[0] later, written to 1 us
    tai_first = datetime(2025, 3, 14, 13, 25, 37) + timedelta(microseconds=round(t[0] * 1e6))
    assert f"START_TIME = {tai_first.strftime('%Y-%m-%dT%H:%M:%S.%f')}" in text
    back = read_oem(p, EPOCH0)
    assert_allclose(back.t_s, t, rtol=0, atol=T_TOL_S)
    keys = list(back.cov)
    assert keys == [back.t_s[0], back.t_s[7], back.t_s[11]]
    for k, key in zip((0, 7, 11), keys):
        assert_allclose(back.cov[key], cov[k], rtol=COV_RTOL, atol=0)


def test_blue_book_g13_oem_with_covariance():
    """Figures G-11/G-13 of CCSDS 502.0-B-3: 4 states of Mars Global Surveyor (km, km/s)
    and 2 covariances (km**2...), read to SI at the printed epochs; the lower triangle is
    mirrored. Parsing is exact, so tolerances are float rounding only."""
    o = read_oem(DATA / "oem_g13_covariance.oem")
    # 21:29:07.267, 21:59:02.267, 22:00:02.267, next day 01:28:02.267 (+1 d 3 h 58 min 55 s)
    assert_array_equal(o.t_s, [0.0, 1795.0, 1855.0, 100735.0])
    assert_allclose(o.r_m[0], np.array([-2432.166, -63.042, 1742.754]) * KM, rtol=1e-15)
    assert_allclose(o.v_m_s[3], np.array([-3.53328, -2.88452, 0.88535]) * KM, rtol=1e-15)
    keys = list(o.cov)
    # second EPOCH = 2019-12-29T21:00:00: 23 h 30 min 52.733 s after the first state
    assert_allclose(keys, [0.0, 84652.733], rtol=0, atol=1e-9)
    c0, c1 = o.cov[keys[0]], o.cov[keys[1]]
    km2 = KM * KM
    assert_allclose([c0[0, 0], c0[1, 0], c0[0, 1], c0[3, 0], c0[5, 5]],
                    np.array([3.3313494e-04, 4.6189273e-04, 4.6189273e-04, -3.3493650e-07,
                              6.2244443e-10]) * km2, rtol=1e-15)
    assert_allclose([c1[0, 0], c1[4, 4], c1[5, 3]],
                    np.array([3.4424505e-04, 1.8786258e-10, 1.7581520e-10]) * km2, rtol=1e-15)
    assert_array_equal(c0, c0.T)
    assert o.meta[0]["keywords"]["CENTER_NAME"] == "MARS BARYCENTER"
    # with an explicit epoch0: 21:00:00 UTC is 29 min 7.267 s before the first state
    assert_allclose(read_oem(DATA / "oem_g13_covariance.oem", "2019-12-28T21:00:00Z").t_s[0],
                    1747.267, rtol=0, atol=1e-9)


def test_oem_package_reads_our_files(tmp_path):
    """The independent PyPI reader ``oem`` (MIT) reads our written OEM to the same states and
    covariances (km units), and the blue-book G-13 file to the values our reader returns."""
    oem = pytest.importorskip("oem")
    from astropy.time import Time

    rng = np.random.default_rng(504)
    t, r, v, cov = _random_ephemeris(rng, 10)
    p = tmp_path / "cross.oem"
    write_oem(p, t, r, v, cov, epoch0_utc=EPOCH0, object_name="AS-512", object_id="1972-096A",
              ref_frame="ITRF")
    ref = oem.OrbitEphemerisMessage.open(p)
    t_ref = np.array([(s.epoch - Time("2025-03-14T13:25:00", scale="utc")).sec for s in ref.states])
    assert_allclose(t_ref, t, rtol=0, atol=T_TOL_S + 1e-6)    # astropy epoch arithmetic ~ 1 ns
    assert_allclose(np.array([s.position for s in ref.states]) * KM, r, rtol=0, atol=POS_TOL_M)
    assert_allclose(np.array([s.velocity for s in ref.states]) * KM, v, rtol=0, atol=VEL_TOL_M_S)
    assert_allclose(np.array([c.matrix for c in ref.covariances]) * KM**2, cov, rtol=COV_RTOL, atol=0)

    ours = read_oem(DATA / "oem_g13_covariance.oem")
    ref = oem.OrbitEphemerisMessage.open(DATA / "oem_g13_covariance.oem")
    assert_allclose(np.array([s.position for s in ref.states]) * KM, ours.r_m, rtol=1e-15)
    assert_allclose(np.array([c.matrix for c in ref.covariances]) * KM**2, np.array(list(ours.cov.values())),
                    rtol=1e-15)


BASE_OEM = """\
CCSDS_OEM_VERS = 3.0
CREATION_DATE = 2025-03-14T12:00:00
ORIGINATOR = PFEP-GRAPH
META_START
OBJECT_NAME = AS-512
OBJECT_ID = 1972-096A
CENTER_NAME = EARTH
REF_FRAME = ITRF
TIME_SYSTEM = UTC
START_TIME = 2025-03-14T13:25:00.000
STOP_TIME = 2025-03-14T13:25:02.000
META_STOP
2025-03-14T13:25:00.000 6378.137 0.0 0.0 0.0 0.4 0.0
2025-03-14T13:25:02.000 6378.138 0.0 0.0 0.0 0.4 0.0
COVARIANCE_START
EPOCH = 2025-03-14T13:25:02.000
COV_REF_FRAME = ITRF
1.0e-6
0.0 1.0e-6
0.0 0.0 1.0e-6
0.0 0.0 0.0 1.0e-12
0.0 0.0 0.0 0.0 1.0e-12
0.0 0.0 0.0 0.0 0.0 1.0e-12
COVARIANCE_STOP
"""

_BAD_OEM = [
    ("covariance row with 4 entries", _edit(BASE_OEM, L20="0.0 0.0 1.0e-6 0.0"), 20,
     ["covariance row 3", "4 values", "expected 3"]),
    ("covariance with 5 rows", _edit(BASE_OEM, L23=""), 16, ["5 rows", "15 values", "21 values"]),
    ("non-numeric covariance", _edit(BASE_OEM, L18="1.0e-6x"), 18, ["covariance", "1.0e-6x"]),
    ("COV_REF_FRAME differs", _edit(BASE_OEM, L17="COV_REF_FRAME = RTN"), 16, ["COV_REF_FRAME = RTN", "ITRF"]),
    ("missing COVARIANCE_STOP", _edit(BASE_OEM, L24=""), 15, ["COVARIANCE_STOP"]),
    ("short ephemeris line", _edit(BASE_OEM, L14="2025-03-14T13:25:02.000 6378.138 0.0 0.0 0.0 0.4"), 14,
     ["7 or 10", "6 fields"]),
    ("unknown OEM META keyword", _edit(BASE_OEM, L8="FRAME = ITRF"), 8, ["FRAME"]),
    ("duplicate OEM META keyword", _edit(BASE_OEM, L7="OBJECT_ID = 1972-096B"), 7, ["OBJECT_ID", "line 6"]),
    ("missing STOP_TIME", _edit(BASE_OEM, L11=""), 12, ["STOP_TIME"]),
    ("epoch after STOP_TIME", _edit(BASE_OEM, L14="2025-03-14T13:25:03.000 6378.138 0.0 0.0 0.0 0.4 0.0"),
     14, ["2025-03-14T13:25:03.000", "STOP_TIME"]),
    ("bad ephemeris epoch", _edit(BASE_OEM, L13="2025-02-30T13:25:00.000 6378.137 0.0 0.0 0.0 0.4 0.0"),
     13, ["2025-02-30T13:25:00.000", "day is out of range"]),
    ("unsupported TIME_SYSTEM", _edit(BASE_OEM, L9="TIME_SYSTEM = TDB"), 9, ["TIME_SYSTEM", "TDB"]),
    ("TDM given to read_oem", _edit(BASE_OEM, L1="CCSDS_TDM_VERS = 2.0"), 1, ["read_tdm"]),
    ("empty OEM", "", None, ["empty", "CCSDS_OEM_VERS"]),
]


@pytest.mark.parametrize("text, line, needles", [c[1:] for c in _BAD_OEM], ids=[c[0] for c in _BAD_OEM])
def test_read_oem_rejects_malformed_files(tmp_path, text, line, needles):
    """Each malformed OEM raises CcsdsError whose message holds the file name, the line number
    where there is one, and the offending keyword or value."""
    p = tmp_path / "ascent.oem"
    p.write_text(text)
    with pytest.raises(CcsdsError) as info:
        read_oem(p)
    e = info.value
    msg = str(e)
    assert "ascent.oem" in msg
    assert e.line == line
    if line is not None:
        assert f"line {line}:" in msg
    for needle in needles:
        assert needle in msg, (needle, msg)


def test_base_oem_reads_as_written(tmp_path):
    """The base file of the OEM bad-input cases is valid: 2 states, one diagonal covariance
    of 1 m (1e-6 km**2) and 1 mm/s (1e-12 km**2/s**2) at t = 2 s."""
    p = tmp_path / "base.oem"
    p.write_text(BASE_OEM)
    o = read_oem(p, EPOCH0)
    assert_array_equal(o.t_s, [0.0, 2.0])
    assert_allclose(o.r_m[:, 0], [6378137.0, 6378138.0], rtol=1e-15)
    assert list(o.cov) == [2.0]
    assert_allclose(o.cov[2.0], np.diag([1.0, 1.0, 1.0, 1e-6, 1e-6, 1e-6]), rtol=1e-15, atol=0)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=st.one_of(st.text(max_size=300), _mutated(BASE_OEM)))
def test_read_oem_raises_only_ccsds_error_on_random_text(scratch, text):
    """On arbitrary text read_oem either returns an OemEphemeris or raises CcsdsError."""
    p = scratch / "fuzz.oem"
    p.write_bytes(text.encode("utf-8"))
    try:
        o = read_oem(p)
    except CcsdsError:
        return
    assert o.t_s.shape == (o.r_m.shape[0],)


@pytest.mark.parametrize("change, needle", [
    (dict(r_m="transposed"), "r_m must have shape (N, 3) = (5, 3) matching t_s; got (3, 5)"),
    (dict(v_m_s="short"), "v_m_s must have shape (N, 3) = (5, 3)"),
    (dict(cov="wrong"), "cov must have shape (N, 6, 6) = (5, 6, 6)"),
    (dict(cov="bad key"), "cov key 5 is not a state index 0..4"),
    (dict(cov="asymmetric"), "cov[2] is not symmetric"),
    (dict(t_s="repeated"), "t_s must be strictly increasing"),
    (dict(ref_frame="LI"), "ref_frame = 'LI'"),
    (dict(useable_start_s=-1.0), "useable_start_s = -1.0 s must lie inside"),
])
def test_write_oem_validates_its_arguments(tmp_path, change, needle):
    """write_oem checks shapes, covariance keys and symmetry, epoch order, frame and useable
    span once at entry, naming the argument, and writes nothing on error."""
    rng = np.random.default_rng(505)
    t, r, v, cov = _random_ephemeris(rng, 5)
    kw = dict(epoch0_utc=EPOCH0, object_name="AS-512", object_id="1972-096A", ref_frame="ITRF")
    args = [t, r, v, cov]
    special = {"transposed": r.T, "short": v[:4], "wrong": cov[:, :3, :3], "bad key": {5: cov[0]},
               "repeated": np.r_[t[:2], t[1], t[3:]]}
    for name, what in change.items():
        if name in ("r_m", "v_m_s", "cov", "t_s"):
            i = ("t_s", "r_m", "v_m_s", "cov").index(name)
            if what == "asymmetric":
                c = cov.copy()
                c[2, 0, 1] += 1.0
                args[i] = c
            else:
                args[i] = special[what]
        else:
            kw[name] = what
    p = tmp_path / "bad.oem"
    with pytest.raises(ValueError) as info:
        write_oem(p, *args, **kw)
    assert needle in str(info.value)
    assert not p.exists()


def test_module_doctests():
    """The examples in pfep_graph.data.ccsds docstrings run."""
    result = doctest.testmod(ccsds)
    assert result.attempted > 0 and result.failed == 0
