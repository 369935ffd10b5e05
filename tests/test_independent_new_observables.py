"""Range rate and GNSS fixes computed by code that shares nothing with pfep-graph's physics
(tests/independent: its own ascent, WGS-84 frame and pymap3d geodesy), brought in through the
documented interchange formats alone (a hand-written TDM with DOPPLER_INSTANTANEOUS records and
a GNSS fixes CSV written with the csv module), then reconstructed.

On a clean flight (no platform error, no noise) the fit must explain the independent range
rates and fixes: their normalised residuals stay below 0.01 sigma (a missing Earth rotation of
the station would leave ~500 sigma in range rate, a wrong ECEF rotation metres in the fixes),
and the trajectory stays within a few centimetres of the truth, as with radar alone.
"""
from __future__ import annotations

import csv
from datetime import datetime, timedelta, timezone

import numpy as np
import pymap3d
import pytest

from independent import flightgen, radar, wgs84
from pfep_graph import cli
from pfep_graph.data import flight
from pfep_graph.estimation.reconstruct import reconstruct

EPOCH0_UTC = "1972-12-07T05:33:00Z"
EPOCH0 = datetime(1972, 12, 7, 5, 33, 0, tzinfo=timezone.utc)
RR_SIGMA = 0.02                       # m/s
SIG_POS_ENU = np.array([3.0, 3.0, 6.0])
SIG_VEL_ENU = np.array([0.05, 0.05, 0.1])


def _ecef_states(fl):
    """Independent ECEF position and Earth-relative velocity at every telemetry sample."""
    fr = fl.cfg.frame
    r_eci = fl.x_li[:, :3] @ fr.eci_R_li.T
    v_eci = fl.x_li[:, 3:] @ fr.eci_R_li.T
    rot = wgs84.ecef_R_eci(fl.t_s)
    r = np.einsum("nij,nj->ni", rot, r_eci)
    v = np.einsum("nij,nj->ni", rot, v_eci - np.cross(fr.omega_eci_rad_s, r_eci))
    return r, v


def _utc(t_s) -> str:
    return (EPOCH0 + timedelta(seconds=float(t_s))).strftime("%Y-%m-%dT%H:%M:%S.%f")


def _doppler_tdm(path, fl, r, v, st):
    """DOPPLER_INSTANTANEOUS (km/s) of one station at its radar times: the line-of-sight
    projection of the Earth-relative velocity, station fixed in ECEF (pymap3d)."""
    k_all = np.searchsorted(fl.t_s, fl.radar_t_s[(fl.radar_station == st.number)
                                                  & (fl.radar_kind == "range")] - 1e-7)
    s = np.array(pymap3d.geodetic2ecef(st.lat_deg, st.lon_deg, st.h_m, ell=wgs84.WGS84))
    d = r[k_all] - s
    rr = np.sum(d * v[k_all], axis=1) / np.linalg.norm(d, axis=1)
    name = f"{st.name} {st.radar}".upper().replace(" ", "_")
    lines = ["CCSDS_TDM_VERS = 2.0", "CREATION_DATE = 2026-01-01T00:00:00", "ORIGINATOR = INDEPENDENT", "",
             "META_START", "TIME_SYSTEM = UTC", f"PARTICIPANT_1 = {name}", "PARTICIPANT_2 = VEHICLE",
             "MODE = SEQUENTIAL", "PATH = 1,2,1", "META_STOP", "DATA_START"]
    lines += [f"DOPPLER_INSTANTANEOUS = {_utc(fl.t_s[k])} {x / 1000.0:.12f}" for k, x in zip(k_all, rr)]
    lines += ["DATA_STOP", ""]
    path.write_text("\n".join(lines))
    return rr.size


def _enu_axes(r):
    lat, lon, _ = pymap3d.ecef2geodetic(r[0], r[1], r[2], ell=wgs84.WGS84, deg=False)
    return np.array([pymap3d.enu2uvw(*e, lat, lon, deg=False) for e in np.eye(3)])    # rows e, n, u


def _gnss_csv(path, fl, r, v, every=10):
    """Noise-free position and velocity fixes every second with an ENU sigma model."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["utc", "receiver", "kind", "x", "y", "z", "cov_xx", "cov_xy", "cov_xz", "cov_yy",
                    "cov_yz", "cov_zz"])
        n = 0
        for k in range(every, fl.t_s.size, every):
            a = _enu_axes(r[k])
            for kind, val, sig in (("gnss_position", r[k], SIG_POS_ENU), ("gnss_velocity", v[k], SIG_VEL_ENU)):
                c = a.T @ np.diag(sig**2) @ a
                w.writerow([_utc(fl.t_s[k]) + "Z", "GNSS-1", kind, *map(repr, map(float, val)),
                            *(repr(float(c[i, j])) for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)))])
                n += 1
    return n


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    d = tmp_path_factory.mktemp("indep_new_obs")
    fl = flightgen.generate(0, errors=flightgen.ErrorConfig.clean())
    h5 = flightgen.write(fl, d / "clean.h5", epoch0_utc=EPOCH0_UTC)
    r, v = _ecef_states(fl)
    tdm = d / "doppler.tdm"
    n_rr = _doppler_tdm(tdm, fl, r, v, radar.STATIONS[0])
    fixes = d / "fixes.csv"
    n_fx = _gnss_csv(fixes, fl, r, v)
    a, b = d / "a.h5", d / "b.h5"
    assert cli.main(["tdm-import", str(h5), str(tdm), "--out", str(a), "--append", "--sigma",
                     f"range_rate={RR_SIGMA}", "--quiet"]) == 0
    assert cli.main(["gnss-import", str(a), str(fixes), "--out", str(b), "--append", "--quiet"]) == 0
    return fl, flight.read_file(b), n_rr, n_fx


def test_independent_range_rate_and_fixes_are_explained(imported):
    fl, f, n_rr, n_fx = imported
    assert n_rr > 100 and f.n_fixes == n_fx > 1000
    assert int(np.sum(f.radar_kind == "range_rate")) == n_rr
    rec = reconstruct(f)
    z = rec.residuals["normalized"]
    kind = rec.residuals["kind"]
    # measured: RMS 1.0e-3 (range rate, 465), 7.9e-4 (1698 position and 1698 velocity rows);
    # trajectory within 1.8 cm and 0.17 mm/s
    for k in ("range_rate", "gnss_position", "gnss_velocity"):
        rms = float(np.sqrt(np.mean(z[kind == k] ** 2)))
        assert rms < 0.01, (k, rms)
    err = rec.x_li - fl.x_li[rec.ls.epoch_sample]
    assert np.linalg.norm(err[:, :3], axis=1).max() < 0.05          # m
    assert np.linalg.norm(err[:, 3:], axis=1).max() < 1e-3          # m/s
