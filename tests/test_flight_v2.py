"""Flight schema version 2: station identifiers and names, range rate, GNSS receivers and
fixes with covariances; version 1 files still read (as the report's stations 1-9); strict
readers (exit 2, one line naming the file, the dataset and the fix); simulate produces the new
observables when the stations / receivers ask for them; reconstruct uses them.
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import h5py
import numpy as np
import pytest

from pfep_graph import cli
from pfep_graph.analysis.simulate import simulate
from pfep_graph.data import flight
from pfep_graph.data.report_tables import REPORT_STATION_IDS, Station, station_by_number
from pfep_graph.errors import DataFileError
from pfep_graph.estimation.reconstruct import reconstruct, residual_statistics
from pfep_graph.model.gnss import GnssReceiver

RR_SIGMA_M_S = 0.02


@dataclass(frozen=True)
class OwnRadar:
    """A station that is not one of the report's: a C-band radar with range rate."""

    base: Station
    number: int = 11
    ident: str = "WLP-FPQ6"
    label: str = "Wallops FPQ-6"
    observables: tuple = ("range", "azimuth", "elevation", "range_rate")

    def __getattr__(self, name):
        return getattr(self.base, name)

    def random_sigma(self, kind):
        if kind == "range_rate":
            return RR_SIGMA_M_S
        return {"range": self.base.random_range_m, "azimuth": self.base.random_az_rad,
                "elevation": self.base.random_el_rad}[kind]

    def bias_sigma(self, et):
        return 0.01 if et == 2 else self.base.bias_sigma(et)


RECEIVER = GnssReceiver(20, "GNSS-1", "vehicle receiver", rate_hz=1.0, bias_position_sigma_m=2.0,
                        bias_velocity_sigma_m_s=0.02)


@pytest.fixture(scope="module")
def sim():
    """A flight tracked by three bundled radars, one own radar with range rate at the
    position of station 4, and a GNSS receiver."""
    sts = [station_by_number(1), station_by_number(3), OwnRadar(station_by_number(4))]
    return simulate(seed=7, stations=sts, receivers=(RECEIVER,))


@pytest.fixture(scope="module")
def sim_file(sim, tmp_path_factory):
    p = tmp_path_factory.mktemp("v2") / "flight_v2.h5"
    flight.write(sim, p)
    return p


def test_simulate_produces_the_new_observables(sim):
    assert set(sim.radar_kind[sim.radar_station == 11]) == {"range", "azimuth", "elevation",
                                                            "range_rate"}
    assert "range_rate" not in set(sim.radar_kind[sim.radar_station != 11])
    assert sim.n_fixes > 1000 and set(sim.gnss.kind) == {"gnss_position", "gnss_velocity"}
    assert sim.station_ids == {1: "CNV-FPS16", 3: "PAT-FPQ6", 11: "WLP-FPQ6"}
    # GNSS noise: whitened residuals of the fixes against the truth are unit normal
    from pfep_graph.physics.observables import observe_fix, whitening

    k = np.searchsorted(sim.telemetry.t_s, sim.gnss.t_s)
    z = []
    for kind in ("gnss_position", "gnss_velocity"):
        sel = sim.gnss.kind == kind
        codes = RECEIVER.bias_codes(kind)
        b = np.array([sim.truth["tracking_bias"][list(sim.truth["tracking_code"]).index(c)] for c in codes])
        y = observe_fix(kind, sim.gnss.t_s[sel], sim.truth["x_li"][k[sel]], sim.frame, bias=b,
                        jacobians=False).y
        z.append(np.einsum("fij,fj->fi", whitening(sim.gnss.covariance[sel]), sim.gnss.value[sel] - y))
    z = np.concatenate(z).reshape(-1)
    assert abs(z.mean()) < 4 / np.sqrt(z.size) and abs(z.std() - 1) < 4 / np.sqrt(2 * z.size)


def test_default_simulation_is_unchanged_in_kind():
    """Without a network or receivers: the report's radars, range / azimuth / elevation,
    no GNSS (so every existing flight, Monte Carlo and reproduction stays as it was)."""
    f = simulate(seed=0)
    assert set(f.radar_kind) == {"range", "azimuth", "elevation"} and f.gnss is None
    assert f.station_ids == {n: REPORT_STATION_IDS[n] for n in f.stations}


def test_v2_round_trip(sim, sim_file):
    """Written as version 2 and read back: the same data, numbers re-derived from the
    identifiers (the own radar and the receiver become 10 and 11), truth codes mapped."""
    with h5py.File(sim_file) as f:
        assert f.attrs["schema_version"] == 2
        assert [s.decode() for s in f["stations/id"][()]] == ["CNV-FPS16", "PAT-FPQ6", "WLP-FPQ6"]
        assert f["gnss/covariance"].shape == (sim.n_fixes, 3, 3)
        assert f["gnss/value"].attrs["units"] == "SI (m for gnss_position, m/s for gnss_velocity)"
    back = flight.read_file(sim_file)
    assert back.station_ids == {1: "CNV-FPS16", 3: "PAT-FPQ6", 10: "WLP-FPQ6"}
    assert back.station_names[10] == "Wallops FPQ-6"
    assert back.receivers == {11: ("GNSS-1", "vehicle receiver")}
    remap = {1: 1, 3: 3, 11: 10, 20: 11}
    order = np.lexsort(([remap[int(n)] for n in sim.radar_station], sim.radar_t_s))
    np.testing.assert_array_equal(back.radar_t_s, sim.radar_t_s[order])
    np.testing.assert_array_equal(back.radar_value, sim.radar_value[order])
    np.testing.assert_array_equal(back.radar_kind, sim.radar_kind[order])
    np.testing.assert_array_equal(back.gnss.value, sim.gnss.value)
    np.testing.assert_array_equal(back.gnss.covariance, sim.gnss.covariance)
    assert set(back.gnss.receiver) == {11}
    np.testing.assert_array_equal(back.truth["tracking_code"],
                                  [100 * remap[int(c) // 100] + int(c) % 100 for c in sim.truth["tracking_code"]])
    np.testing.assert_array_equal(back.truth["tracking_bias"], sim.truth["tracking_bias"])
    assert back.number_of("WLP-FPQ6") == 10 and back.station_id(11) == "GNSS-1"


def test_version_1_still_reads(tmp_path):
    """A version 1 file (station numbers) reads as the report's stations with their
    identifiers; writing it again as version 2 and reading gives the same flight."""
    f = simulate(seed=1)
    p1, p2 = tmp_path / "v1.h5", tmp_path / "v2.h5"
    flight.write(f, p1, version=1)
    with h5py.File(p1) as h:
        assert h.attrs["schema_version"] == 1 and "number" in h["stations"]
        assert h["radar/station"].dtype.kind == "i"
    a = flight.read_file(p1)
    assert a.station_ids == {n: REPORT_STATION_IDS[n] for n in f.stations}
    flight.write(a, p2)
    b = flight.read_file(p2)
    for name in ("radar_t_s", "radar_station", "radar_kind", "radar_value", "radar_sigma"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(a.truth["tracking_code"], b.truth["tracking_code"])
    with pytest.raises(ValueError, match="needs flight schema version 2"):
        flight.write(replace(a, radar_kind=np.where(a.radar_kind == "range", "range_rate", a.radar_kind)),
                     tmp_path / "x.h5", version=1)


def test_reconstruct_with_range_rate_and_gnss(sim_file):
    """The v2 flight reconstructs: chi2 / dof within 4 sigma of 1 (whitened GNSS rows,
    range rate with the quantisation term); the receiver biases within 4 sigma of the
    truth; the final-state NEES below the chi2(6) 99.9 % point (22.5)."""
    f = flight.read_file(sim_file)
    rec = reconstruct(f, receivers=(RECEIVER,))
    assert abs(rec.chi2 / rec.dof - 1) < 4 * np.sqrt(2 / rec.dof)
    ids = [p.id for p in rec.params]
    for code, val in zip(f.truth["tracking_code"], f.truth["tracking_bias"]):
        if code // 100 == 11:           # the receiver, renumbered 11 on reading
            i = ids.index(int(code))
            assert abs(rec.estimate[i] - val) < 4 * rec.sigma[i]
    e = rec.x_li[-1] - f.truth["x_li"][-1]
    nees = e @ np.linalg.solve(rec.p_x[-1], e)
    assert nees < 22.5
    kinds = {s["kind"] for s in residual_statistics(rec)}
    assert {"range_rate", "gnss_position", "gnss_velocity"} <= kinds


def test_reconstruct_gnss_only(sim):
    """GNSS alone (no radar): the final position within 4 sigma per axis of the truth."""
    f = replace(sim, radar_t_s=sim.radar_t_s[:0], radar_station=sim.radar_station[:0],
                radar_kind=sim.radar_kind[:0], radar_value=sim.radar_value[:0],
                radar_sigma=sim.radar_sigma[:0])
    rec = reconstruct(f, receivers=(RECEIVER,))
    e = rec.x_li[-1] - f.truth["x_li"][-1]
    assert np.all(np.abs(e) < 4 * np.sqrt(np.diag(rec.p_x[-1])))


# ---------------------------------------------------------------------------
# strict readers
# ---------------------------------------------------------------------------
def _edit(name, fn):
    def edit(f):
        attrs = dict(f[name].attrs)
        data = fn(f[name][()])
        del f[name]
        f[name] = data
        for k, v in attrs.items():
            f[name].attrs[k] = v
    return edit


def _at(i, v):
    def fn(a):
        a = a.astype(object) if isinstance(v, bytes) else a.copy()   # room for a longer text
        a[i] = v
        return a
    return fn


def _spd_broken(a):
    a = a.copy()
    a[2] = -a[2]
    return a


BAD = [
    (_edit("radar/station", _at(0, b"NOPE-1")), "/radar/station", "NOPE-1"),
    (_edit("stations/id", _at(0, b"bad id!")), "/stations/id[0]", "identifier"),
    (_edit("stations/id", _at(1, b"CNV-FPS16")), "/stations/id", "twice"),
    (_edit("gnss/receiver", _at(0, b"GNSS-9")), "/gnss/receiver", "GNSS-9"),
    (_edit("gnss/kind", _at(0, b"gnss_clock")), "/gnss/kind[0]", "gnss_position"),
    (_edit("gnss/covariance", _spd_broken), "/gnss/covariance", "positive definite"),
    (_edit("gnss/value", lambda a: a / 1000.0), "/gnss/value[0]", "ECEF position in m"),
    (_edit("gnss/t_s", _at(0, 0.05)), "/gnss/t_s[0]", "telemetry sample"),
    (_edit("gnss/covariance", lambda a: a[:, :2, :2]), "/gnss/covariance", "shape"),
    (_edit("receivers/id", _at(0, b"CNV-FPS16")), "/receivers/id", "also station"),
    (_edit("truth/tracking_station", _at(0, b"XYZ")), "/truth/tracking_station", "XYZ"),
    (lambda f: _edit("radar/value", _at(int(np.flatnonzero(f["radar/kind"][()] == b"range_rate")[0]),
                                         5e4))(f), "/radar/value[", "range rate is in m/s"),
]


@pytest.mark.parametrize("edit,where,hint", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_v2_file_is_refused(sim_file, tmp_path, capsys, edit, where, hint):
    """Each corruption: DataFileError naming the file, the dataset and the fix; through
    the CLI one line on stderr, exit 2, no output written."""
    p = tmp_path / "bad.h5"
    shutil.copy(sim_file, p)
    with h5py.File(p, "r+") as f:
        edit(f)
    with pytest.raises(DataFileError) as exc:
        flight.read_file(p)
    msg = str(exc.value)
    assert str(p) in msg and where in msg and hint in msg, msg
    out = tmp_path / "rec"
    rc = cli.main(["reconstruct", str(p), "--out", str(out), "--quiet"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and len(err) == 1 and where in err[0]
    assert not out.exists()


def test_range_rate_in_a_version_1_file_is_refused(tmp_path):
    f = simulate(seed=2)
    p = tmp_path / "v1.h5"
    flight.write(f, p, version=1)
    with h5py.File(p, "r+") as h:
        _edit("radar/kind", _at(0, b"range_rate"))(h)
    with pytest.raises(DataFileError, match=r"/radar/kind\[0\].*schema_version 2"):
        flight.read_file(p)


def test_schema_doc_lists_every_dataset(sim_file):
    """docs/schemas.md's flight section names every dataset a version 2 file holds."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "schemas.md").read_text()
    sec = text[text.index("## `flight` (version 2)"):text.index("### Version 1 (still read)")]
    names = []
    with h5py.File(sim_file) as f:
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
    assert len(names) == 25
    for n in names:
        group, _, name = n.partition("/")
        assert f"`{n}`" in sec or (f"`{group}/" in sec and f" `{name}`" in sec), n


def test_reconstruct_clock_with_range_rate():
    """Station 1 reports range rate and its clock is both in the truth (simulate applies it,
    y_dot from the true acceleration) and estimated (the default model estimates every
    station's clock): the rate's clock term (y + y_dot dt, y_dot from the telemetered
    acceleration and gravity) is in the fit; chi2 / dof within 4 sigma of 1 and the clock
    within 4 sigma of the truth."""
    sts = [OwnRadar(station_by_number(1), number=1, ident="CNV-FPS16", label="Cape Kennedy FPS-16"),
           station_by_number(3), station_by_number(4)]
    f = simulate(seed=4, stations=sts)
    truth = dict(zip(f.truth["tracking_code"].tolist(), f.truth["tracking_bias"].tolist()))
    assert 110 in truth and "range_rate" in set(f.radar_kind[f.radar_station == 1])
    rec = reconstruct(f)
    assert abs(rec.chi2 / rec.dof - 1) < 4 * np.sqrt(2 / rec.dof)
    i = [p.id for p in rec.params].index(110)
    assert abs(rec.estimate[i] - truth[110]) < 4 * rec.sigma[i]
