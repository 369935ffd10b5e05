"""Our TDMs read by an independent library: ``ccsds-ndm-py`` (PyPI; MPL-2.0; import name
``ccsds_ndm``, a parser of every CCSDS Navigation Data Message in KVN and XML).

Every TDM the package writes (:func:`pfep_graph.data.ccsds.write_tdm`, and ``tdm-export`` of a
flight through :func:`pfep_graph.analysis.tdm_interchange.flight_to_tdm`), with every observable
it writes (two-way RANGE in km, ANGLE_1 azimuth and ANGLE_2 elevation in deg, AZEL,
DOPPLER_INSTANTANEOUS range rate in km/s) and every
DATA_QUALITY, is parsed by ccsds_ndm; its records are turned into SI one-way range, radians and
seconds here with the standard library only (datetime for the epochs, the standard's rules for
the two-way range) and compared with what was written and with what our reader returns, to the
print resolution of the writer (tolerances of tests/test_ccsds.py). The blue book's example
TDMs (tests/data/ccsds/) are read by both to the same records.
"""
from __future__ import annotations

import math
from datetime import datetime, timezone

import ccsds_ndm  # the test extra installs it: a missing reference fails, it does not skip
import numpy as np
import pytest
from numpy.testing import assert_allclose

from pfep_graph.data.ccsds import TrackingData, read_tdm, write_tdm
from test_ccsds import DATA, EPOCH0, STATIONS, _assert_same_tracking, _random_tracking

KIND_OF = {"RANGE": "range", "ANGLE_1": "azimuth", "ANGLE_2": "elevation",
           "DOPPLER_INSTANTANEOUS": "range_rate"}


def _utc(text: str) -> datetime:
    """A CCSDS ASCII time code A or B (``YYYY-MM-DDThh:mm:ss[.ffffff][Z]``,
    ``YYYY-DDDThh:mm:ss[.ffffff][Z]``) as an aware datetime."""
    text = text.rstrip("Z")
    date = "%Y-%m-%d" if text.count("-") == 2 else "%Y-%j"
    fmt = f"{date}T%H:%M:%S" + (".%f" if "." in text else "")
    return datetime.strptime(text, fmt).replace(tzinfo=timezone.utc)


def _theirs(path, epoch0_utc: str, numbers: dict, spacecraft: str) -> TrackingData:
    """The TDM as ccsds_ndm parses it, in SI: one-way range (two-way RANGE / 2, km -> m),
    angles deg -> rad, time tags in s from ``epoch0_utc``; checks the segment metadata our
    writer promises."""
    tdm = ccsds_ndm.Tdm.from_file(str(path))
    assert str(tdm.version) == "2.0"
    origin = _utc(epoch0_utc)
    t, station, number, kind, value, quality = [], [], [], [], [], []
    for seg in tdm.body.segments:
        m = seg.metadata
        assert (m.time_system, m.mode, m.path) == ("UTC", "SEQUENTIAL", "1,2,1")
        assert m.participant_2 == spacecraft
        keys = {o.keyword for o in seg.data.observations}
        assert keys <= set(KIND_OF)
        if "RANGE" in keys:
            assert m.range_units == "km"
        if keys & {"ANGLE_1", "ANGLE_2"}:
            assert m.angle_type == "AZEL"
        for o in seg.data.observations:
            t.append((_utc(o.epoch) - origin).total_seconds())
            station.append(m.participant_1)          # PATH 1,2,1: participant 1 is the radar
            number.append(numbers[m.participant_1])
            kind.append(KIND_OF[o.keyword])
            x = float(o.value)
            if o.keyword == "RANGE":
                value.append(0.5 * x * 1000.0)                 # two-way km -> one-way m
            elif o.keyword == "DOPPLER_INSTANTANEOUS":
                value.append(x * 1000.0)                       # km/s -> m/s
            else:
                value.append(math.radians(x))
            quality.append(m.data_quality or "RAW")
    return TrackingData(t_s=t, station=station, station_number=number, kind=kind, value=value,
                        quality=quality)


@pytest.mark.parametrize("seed", [503, 20250314, 7])
def test_ccsds_ndm_reads_our_tdm(tmp_path, seed):
    """Seeded measurements of three stations (every kind, every quality, azimuths over three
    turns, tags before and after the epoch) written by write_tdm: ccsds_ndm reads the same
    records as were written and as our reader returns."""
    d = _random_tracking(np.random.default_rng(seed), 25)
    p = tmp_path / "ours.tdm"
    write_tdm(p, d, EPOCH0, spacecraft="AS-512", comments=["ccsds-ndm cross-check"])
    theirs = _theirs(p, EPOCH0, STATIONS, "AS-512")
    _assert_same_tracking(d, theirs)
    _assert_same_tracking(read_tdm(p, EPOCH0, STATIONS), theirs)


@pytest.mark.parametrize("kinds", [("range",), ("azimuth", "elevation"), ("elevation",)])
def test_ccsds_ndm_reads_segments_of_one_kind(tmp_path, kinds):
    """Segments with range only (no ANGLE_TYPE) or angles only (no RANGE_UNITS) read alike."""
    d = _random_tracking(np.random.default_rng(11), 10)
    keep = np.isin(d.kind, kinds)
    d = TrackingData(t_s=d.t_s[keep], station=d.station[keep], station_number=d.station_number[keep],
                     kind=d.kind[keep], value=d.value[keep], quality=d.quality[keep])
    p = tmp_path / "one_kind.tdm"
    write_tdm(p, d, EPOCH0, spacecraft="AS-512")
    theirs = _theirs(p, EPOCH0, STATIONS, "AS-512")
    _assert_same_tracking(d, theirs)
    _assert_same_tracking(read_tdm(p, EPOCH0, STATIONS), theirs)


def test_ccsds_ndm_reads_tdm_export_of_a_flight(tmp_path):
    """`tdm-export` of a simulated flight (nine radars, range and angles): ccsds_ndm reads
    every measurement of the flight file, station by station, and the same as tdm-import's
    reader does."""
    from pfep_graph.analysis import simulate, tdm_interchange

    fl = simulate.simulate(seed=3)
    p = tmp_path / "flight.tdm"
    tdm_interchange.flight_to_tdm(fl, p)
    names = tdm_interchange.default_participants()
    epoch0 = fl.attrs["epoch0_utc"]
    theirs = _theirs(p, epoch0, names, "PFEP-GRAPH-VEHICLE")
    flown = TrackingData(t_s=fl.radar_t_s, station=[tdm_interchange.participant_name(
        _station(n)) for n in fl.radar_station], station_number=fl.radar_station,
        kind=fl.radar_kind, value=fl.radar_value)
    assert len(theirs) == fl.n_obs and set(theirs.station_number.tolist()) == set(range(1, 10))
    _assert_same_tracking(flown, theirs)
    _assert_same_tracking(read_tdm(p, epoch0, names), theirs)


def _station(number: int):
    from pfep_graph.data.report_tables import station_by_number
    return station_by_number(int(number))


@pytest.mark.parametrize("name, epoch0, stations", [
    ("tdm_e8_azel_segment.tdm", "2007-08-29T06:00:02Z", {"WHM1": 4}),
    ("tdm_e9_two_way_range.tdm", "2005-09-17T00:41:38Z", {"USC1": 7}),
    ("tdm_e12_azel_corrections.tdm", "2004-08-03T07:44:00Z", {"dss-16": 5}),
])
def test_blue_book_examples_read_alike(name, epoch0, stations):
    """The blue book's examples (two-way range in km, AZEL, corrections not applied,
    day-of-year tags): ccsds_ndm's records, with the standard's rules applied here (two-way
    RANGE halved; CORRECTION_* added when CORRECTIONS_APPLIED = NO; azimuth in [0, 360) deg),
    are our reader's, to float rounding (1e-12 relative)."""
    tdm = ccsds_ndm.Tdm.from_file(str(DATA / name))
    origin = _utc(epoch0)
    ref = {"range": [], "azimuth": [], "elevation": []}
    for seg in tdm.body.segments:
        m = seg.metadata
        add = str(m.corrections_applied or "YES").upper() == "NO"
        corr = {"RANGE": m.correction_range, "ANGLE_1": m.correction_angle_1,
                "ANGLE_2": m.correction_angle_2}
        path = [int(i) for i in m.path.split(",")]
        for o in seg.data.observations:
            if o.keyword not in KIND_OF:
                continue
            x = float(o.value) + (float(corr[o.keyword] or 0.0) if add else 0.0)
            if o.keyword == "RANGE":
                x = 0.5 * x * 1000.0 if path[0] == path[-1] else x * 1000.0
            elif o.keyword == "ANGLE_1":
                x = math.radians(x % 360.0)
            else:
                x = math.radians(x)
            ref[KIND_OF[o.keyword]].append(((_utc(o.epoch) - origin).total_seconds(), x))
    ours = read_tdm(DATA / name, epoch0, stations)
    assert len(ours) == sum(len(v) for v in ref.values())
    for kind, rows in ref.items():
        k = ours.kind == kind
        if not rows:
            assert not k.any()
            continue
        rows.sort()
        i = np.argsort(ours.t_s[k], kind="stable")
        assert_allclose(ours.t_s[k][i], [r[0] for r in rows], rtol=0, atol=1e-9)
        assert_allclose(ours.value[k][i], [r[1] for r in rows], rtol=1e-12, atol=0)
