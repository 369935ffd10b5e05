"""Range rate through CCSDS TDM (DOPPLER_INSTANTANEOUS, km/s) and a flight's own stations
(identifiers) as TDM participants: tdm-export then tdm-import gives back the flight's radar
data to the print resolution; ccsds-ndm-py reads the exported Doppler records to the same
values; a range-rate record without a sigma is refused (exit 2, one line naming --sigma).
"""
from __future__ import annotations

from dataclasses import replace

import ccsds_ndm
import numpy as np
import pytest

from pfep_graph import cli
from pfep_graph.analysis import tdm_interchange
from pfep_graph.data import flight
from test_flight_v2 import RECEIVER, OwnRadar, simulate, station_by_number

EPOCH0 = "1972-12-07T05:33:00Z"


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    sts = [station_by_number(1), OwnRadar(station_by_number(4))]
    f = simulate(seed=11, stations=sts, receivers=(RECEIVER,))
    p = tmp_path_factory.mktemp("tdm_rr") / "flight.h5"
    flight.write(f, p)
    return flight.read_file(p), p


def test_export_import_round_trip_with_range_rate(sim, tmp_path, capsys):
    """tdm-export, then tdm-import into the same flight with --sigma range_rate: every radar
    row comes back (time, station, kind), range rate within 1 nm/s, range within 0.25 um,
    angles within 0.5e-9 deg, sigmas as the flight's (Table 5-2 and the given 0.02 m/s);
    the GNSS fixes are kept."""
    f, p = sim
    tdm = tmp_path / "f.tdm"
    assert cli.main(["tdm-export", str(p), "--out", str(tdm), "--quiet"]) == 0
    text = tdm.read_text()
    assert "DOPPLER_INSTANTANEOUS = " in text and "PARTICIPANT_1 = WLP-FPQ6" in text
    out = tmp_path / "back.h5"
    assert cli.main(["tdm-import", str(p), str(tdm), "--out", str(out), "--sigma", "range_rate=0.02",
                     "--quiet"]) == 0
    b = flight.read_file(out)
    np.testing.assert_array_equal(b.radar_t_s, f.radar_t_s)
    np.testing.assert_array_equal(b.radar_station, f.radar_station)
    np.testing.assert_array_equal(b.radar_kind, f.radar_kind)
    for kind, tol in (("range", 0.25e-6 + 2e-8), ("range_rate", 0.5e-9 + 1e-12),
                      ("azimuth", 0.5e-9 * np.pi / 180 + 1e-13), ("elevation", 0.5e-9 * np.pi / 180 + 1e-13)):
        k = f.radar_kind == kind
        d = b.radar_value[k] - f.radar_value[k]
        if kind == "azimuth":
            d = (d + np.pi) % (2 * np.pi) - np.pi
        assert np.abs(d).max() <= tol, kind
    np.testing.assert_allclose(b.radar_sigma, f.radar_sigma, rtol=1e-12)
    assert b.n_fixes == f.n_fixes


def test_ccsds_ndm_reads_the_doppler_records(sim, tmp_path):
    """The independent parser reads every DOPPLER_INSTANTANEOUS record of the export as the
    flight's range rate (km/s -> m/s) within 1 nm/s, with the station as participant 1 of
    PATH 1,2,1."""
    f, _ = sim
    tdm = tmp_path / "f.tdm"
    tdm_interchange.flight_to_tdm(f, tdm, EPOCH0)
    doc = ccsds_ndm.Tdm.from_file(str(tdm))
    got = []
    for seg in doc.body.segments:
        for o in seg.data.observations:
            if o.keyword == "DOPPLER_INSTANTANEOUS":
                got.append((seg.metadata.participant_1, float(o.value) * 1000.0))
    rr = f.radar_kind == "range_rate"
    assert len(got) == rr.sum() and {g[0] for g in got} == {"WLP-FPQ6"}
    np.testing.assert_allclose([g[1] for g in got], f.radar_value[rr], rtol=0, atol=0.5e-9 + 1e-12)


def test_range_rate_without_sigma_is_refused(sim, tmp_path, capsys):
    """Range rate of a report station (Table 5-2 has no range-rate sigma) into a flight that
    has none of its own: exit 2, one line naming --sigma and the TDM."""
    f, _ = sim
    k = f.radar_kind == "range_rate"               # the own radar's range rates, given to station 1
    g = replace(f, radar_t_s=f.radar_t_s[k], radar_station=np.ones(k.sum(), dtype=int),
                radar_kind=f.radar_kind[k], radar_value=f.radar_value[k], radar_sigma=f.radar_sigma[k])
    tdm = tmp_path / "f.tdm"
    tdm_interchange.flight_to_tdm(g, tdm, EPOCH0)
    p = tmp_path / "plain.h5"
    flight.write(simulate(seed=3), p)
    out = tmp_path / "back.h5"
    rc = cli.main(["tdm-import", str(p), str(tdm), "--out", str(out), "--quiet"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and len(err) == 1 and "--sigma range_rate=" in err[0] and "f.tdm" in err[0]
    assert not out.exists()


def test_station_by_identifier(sim, tmp_path):
    """--station NAME=IDENTIFIER maps a participant to a station by identifier."""
    f, p = sim
    g = replace(f, radar_kind=f.radar_kind)
    tdm = tmp_path / "f.tdm"
    tdm_interchange.flight_to_tdm(g, tdm, EPOCH0)
    tdm.write_text(tdm.read_text().replace("WLP-FPQ6", "WALLOPS"))
    out = tmp_path / "back.h5"
    assert cli.main(["tdm-import", str(p), str(tdm), "--out", str(out), "--sigma", "range_rate=0.02",
                     "--station", "WALLOPS=WLP-FPQ6", "--quiet"]) == 0
    b = flight.read_file(out)
    np.testing.assert_array_equal(b.radar_station, f.radar_station)
