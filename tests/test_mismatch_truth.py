"""The mismatch truth (issue 10 item 3): a truth richer than any estimation case.

Checked against references that do not share the code under test: the continuous
trajectory against scipy's DOP853 with the independent J2 gravity of tests/independent;
the telemetry against a dense quadrature of the true sensed acceleration; the clock
against pymap3d's range of the true trajectory; the drawn error classes against the
Table 5-2 file read with the csv module. The study over 200 flights is
scripts/validate_mismatch.py; a few flights here.
"""
from __future__ import annotations

import csv
import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymap3d
import pytest
from scipy.integrate import solve_ivp

from independent import wgs84 as iwgs84
from pfep_graph.analysis import mismatch as mm
from pfep_graph.analysis import simulate
from pfep_graph.analysis.mismatch import MismatchConfig
from pfep_graph.data import nominal
from pfep_graph.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
QUIET = MismatchConfig(channel_biases=False, station_locations=False, clock_sigma_s=0.0, jitter_sigma_s=0.0,
                       thrust_dispersion=0.0, thrust_drift=0.0, left_out_sources=())


@pytest.fixture(scope="module")
def nom():
    return nominal.load()


def _table_5_2():
    with open(ROOT / "datasets" / "stations.csv", newline="") as f:
        return {int(r["station"]): r for r in csv.DictReader(f)}


def test_every_channel_of_every_station_carries_a_bias_a_location_and_a_clock_error():
    fl = simulate.simulate(seed=5, truth="mismatch")
    codes = set(fl.truth["tracking_code"].tolist())
    rows = _table_5_2()
    expected = set()
    for n in fl.stations:
        expected |= {100 * n + 1, 100 * n + 3, 100 * n + 4, 100 * n + 10}
        for et, col in ((7, "loc_lat_ft"), (8, "loc_lon_ft"), (9, "loc_alt_ft")):
            if float(rows[n][col]) > 0:
                expected.add(100 * n + et)
    assert codes == expected
    assert len(fl.stations) == 9
    # more than the report's pruned 34 biases, and none zero
    assert len(codes) > 34 and np.all(fl.truth["tracking_bias"] != 0.0)
    # the left-out guidance sources are flown too
    progs = set(fl.truth["guidance_program"].tolist())
    assert set(mm.PRUNED_SOURCES) <= progs


def test_bias_draws_have_the_table_5_2_spread():
    # 60 flights x 9 stations: azimuth biases in units of the Table 5-2 sigma (0.3 mrad)
    z = []
    for seed in range(60):
        rng = np.random.default_rng(seed)
        from pfep_graph.data.report_tables import load_stations
        from pfep_graph.model.cases import get_case
        st = {s.number: s for s in load_stations()}
        _, bias, _, _, _ = mm.station_truth(get_case("reconstruction"), st, MismatchConfig(), rng)
        z += [bias[(n, 3)] / (0.3e-3) for n in st]
    z = np.array(z)
    assert abs(z.mean()) < 4 / np.sqrt(z.size) and 0.9 < z.std() < 1.1, (z.mean(), z.std())


def _pole_frame(pole):
    """A rotation whose third row is the Earth's axis in the launch-inertial frame."""
    p = np.asarray(pole, float) / np.linalg.norm(pole)
    a = np.cross(p, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    return np.vstack([a, np.cross(p, a), p])


def _true_accel(nom, disp, t, t_phase):
    """The mismatch truth's sensed acceleration by its definition: the nominal's samples,
    linear between them, times the thrust scale of the phase of ``t_phase``."""
    a = np.column_stack([np.interp(t, nom.t_s, nom.a_pi_m_s2[:, i]) for i in range(3)])
    return a * mm.thrust_scale(np.atleast_1d(t), disp, np.atleast_1d(t_phase))[:, None]


def test_the_continuous_truth_agrees_with_an_independent_integrator(nom):
    """RK4 at 0.01 s on the continuously varying acceleration against DOP853 (rtol 1e-13,
    one call per 0.1 s interval, where the acceleration is smooth) with the J2 gravity of
    tests/independent: 0.33 mm and 1.1 um/s apart at the end (measured; the two gravity
    models differ by 2e-9 m/s^2), held to 1 mm and 1e-5 m/s."""
    ct = mm.continuous_truth(nom, np.random.default_rng(3), MismatchConfig(thrust_drift=0.01))
    rot = _pole_frame(ct.pole_li)
    tn = nom.t_s
    y = ct.x_li[0]
    for k in range(tn.size - 1):
        mid = 0.5 * (tn[k] + tn[k + 1])

        def rhs(t, y_):
            return np.r_[y_[3:], rot.T @ iwgs84.gravity_j2_m_s2(rot @ y_[:3]) + _true_accel(nom, ct.disp, t, mid)[0]]
        y = solve_ivp(rhs, (tn[k], tn[k + 1]), y, method="DOP853", rtol=1e-13, atol=1e-10).y[:, -1]
    assert np.linalg.norm(y[:3] - ct.x_li[-1, :3]) < 1e-3
    assert np.linalg.norm(y[3:] - ct.x_li[-1, 3:]) < 1e-5


def test_the_truth_is_not_the_estimators_piecewise_constant_dynamics(nom):
    """The estimator's integration of the (error-free, unquantised) 10 Hz telemetry misses
    the continuous truth by 2.9 cm at most (measured, largest component; docs/guide.md says
    about 3 cm), held to 1..5 cm: an approximation here; on the matched truth it is exact
    (5e-9 m: round-off)."""
    from pfep_graph.physics.dynamics import Telemetry, integrate_telemetry
    zero = {p: 0.0 for p in range(1, 31)}
    for truth, lo, hi in (("matched", -1.0, 1e-6), ("mismatch", 0.01, 0.05)):
        fl = simulate.simulate(seed=2, truth=truth, mismatch=QUIET if truth == "mismatch" else None,
                               quantum_m_s=0.0, errors=zero)
        x = integrate_telemetry(nom.x_li[0], Telemetry(fl.telemetry.t_s, fl.telemetry.dv_pi_m_s), nom.pole_li)
        d = np.abs(x[:, :3] - fl.truth["x_li"][:, :3]).max()
        assert lo < d < hi, (truth, d)


def test_telemetry_is_the_exact_integral_of_the_true_sensed_acceleration(nom):
    """Error-free, unquantised telemetry against Gauss-Legendre quadrature (5 points per
    0.1 s interval) of the true acceleration: the same to 1e-9 m/s per interval."""
    cfg = dataclasses.replace(QUIET, thrust_dispersion=0.005, thrust_drift=0.01)
    fl = simulate.simulate(seed=4, truth="mismatch", mismatch=cfg, quantum_m_s=0.0,
                           errors={p: 0.0 for p in range(1, 31)})
    disp = np.column_stack([fl.truth["thrust_dispersion"], fl.truth["thrust_drift"]])   # the flight's own
    xg, wg = np.polynomial.legendre.leggauss(5)
    t0, t1 = nom.t_s[:-1], nom.t_s[1:]
    mid, half = 0.5 * (t0 + t1), 0.5 * (t1 - t0)
    dv = sum(w * half[:, None] * _true_accel(nom, disp, mid + x * half, mid) for x, w in zip(xg, wg))
    assert np.abs(fl.telemetry.dv_pi_m_s - dv).max() < 1e-9


def test_a_station_clock_shifts_each_range_by_its_rate_times_the_clock(nom):
    """Two flights of one seed, with and without clocks (every draw is the same, so the
    noise cancels): the range difference is rho_dot * dt, rho from pymap3d."""
    cfg = dataclasses.replace(QUIET, clock_sigma_s=1e-3)
    a = simulate.simulate(seed=8, truth="mismatch", mismatch=cfg)
    b = simulate.simulate(seed=8, truth="mismatch", mismatch=QUIET)
    clock = {int(c) // 100: v for c, v in zip(a.truth["tracking_code"], a.truth["tracking_bias"]) if c % 100 == 10}
    assert np.array_equal(a.radar_t_s, b.radar_t_s)
    fr = nom.frame
    tt = b.telemetry.t_s
    r_e, _ = fr.li_to_ecef(tt, b.truth["x_li"][:, :3], b.truth["x_li"][:, 3:])
    checked = 0
    for n in (1, 3, 8):
        sel = np.flatnonzero((a.radar_station == n) & (a.radar_kind == "range"))[10:40]
        lat, lon, h = (np.degrees(a.stations[n][0]), np.degrees(a.stations[n][1]), a.stations[n][2])
        k = np.searchsorted(tt, a.radar_t_s[sel] - 1e-7)
        rho = lambda kk: pymap3d.ecef2aer(*r_e[kk].T, lat, lon, h)[2]          # noqa: E731
        rate = (rho(k + 1) - rho(k - 1)) / (tt[k + 1] - tt[k - 1])
        d = a.radar_value[sel] - b.radar_value[sel]
        np.testing.assert_allclose(d, rate * clock[n], rtol=2e-3, atol=2e-4)
        checked += sel.size
    assert checked > 60


def test_config_file_and_its_errors(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text("[mismatch]\njitter_sigma_s = 2e-4\nleft_out_sources = [7, 8]\nclock_sigma_s = 0\n")
    cfg = mm.read_config(p)
    assert (cfg.jitter_sigma_s, cfg.left_out_sources, cfg.clock_sigma_s) == (2e-4, (7, 8), 0.0)
    assert MismatchConfig.from_json(cfg.to_json()) == cfg
    for text, word in (("[mismatch]\njiter = 1\n", "jiter"), ("[mismatch]\nfine_step_s = 1.0\n", "fine_step_s"),
                       ("[mismatch]\nleft_out_sources = [31]\n", "left_out_sources"),
                       ("[other]\n", "[mismatch]"), ("[mismatch\n", "TOML")):
        p.write_text(text)
        with pytest.raises(InputError, match=word.replace("[", r"\[")):
            mm.read_config(p)


def _cli(*argv):
    return subprocess.run([sys.executable, "-m", "pfep_graph", *argv], capture_output=True, text=True,
                          timeout=600)


def test_cli_simulate_with_a_mismatch_truth(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text("[mismatch]\nthrust_drift = 0.01\n")
    run = _cli("simulate", "--truth", "mismatch", "--truth-config", str(p), "--seed", "3", "--out",
               str(tmp_path / "f.h5"))
    assert run.returncode == 0, run.stderr
    from pfep_graph.data import flight
    fl = flight.read_file(tmp_path / "f.h5")
    assert fl.attrs["truth_model"] == "mismatch"
    # bad settings: exit 2, one line naming the key; nothing written
    p.write_text("[mismatch]\nthrust_drift = 3\n")
    run = _cli("simulate", "--truth", "mismatch", "--truth-config", str(p), "--out", str(tmp_path / "g.h5"))
    assert run.returncode == 2 and "thrust_drift" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "g.h5").exists()
    run = _cli("simulate", "--truth-config", str(p), "--out", str(tmp_path / "g.h5"))
    assert run.returncode == 2 and "--truth mismatch" in run.stderr


def test_few_mismatch_flights_default_model_consistent_pruned_model_flagged():
    """Acceptance (a) and (b) in small (6 flights; the 200-flight study is
    scripts/validate_mismatch.py): the default model (every bias, location and clock of
    every station) has its mean NEES of the final state and over the trajectory inside the
    95 % band of 6 flights; the report's pruned model is flagged by the model-adequacy tests
    in every flight, a flag naming a station whose biases it leaves out."""
    from scipy import stats

    from pfep_graph.analysis.montecarlo import _adequacy_record
    from pfep_graph.analysis.reconstruction_outputs import truth_comparison
    from pfep_graph.estimation import reconstruct
    n = 6
    lo, hi = stats.chi2.ppf(0.025, 6 * n) / n, stats.chi2.ppf(0.975, 6 * n) / n
    fin, traj, named = [], [], []
    for seed in range(n):
        fl = simulate.simulate(seed=seed, truth="mismatch")
        tr = truth_comparison(reconstruct.reconstruct(fl, "reconstruction"))
        fin.append(tr["nees_state_end"])
        traj.append(tr["nees_trajectory_mean"])
        a = _adequacy_record(reconstruct.reconstruct(fl, "reconstruction_report"), fl)
        named.append(bool(set(a["adequacy_flag_stations"]) & set(a["left_out_stations"])))
    assert lo <= np.mean(fin) <= hi and lo <= np.mean(traj) <= hi, (fin, traj, lo, hi)
    assert all(named), named
