"""pfep-graph on flights it did not simulate (issue 10, item 4; items 3 and 5).

The flights come from ``tests/independent`` (imports nothing from pfep-graph;
see ``independent/flightgen.py`` for what it models and where each formula
comes from). Checks, in order:

1. the generator's own physics against analytic cases and hand constructions;
2. a clean flight (no error, no noise, no quantisation) reconstructed to a few
   centimetres, and why it is not better (the piecewise-constant telemetry);
3. flights with every error class: the model with every bias of every station
   is consistent; today's pruned default is not, and the data show it;
4. early-flight NEES and the piecewise-constant floor that makes it meaningful.

Tests that today's package fails, and must pass once issue 10 is done, are
``xfail(strict=True)`` with the measured numbers. ``PFEP_INDEP_FLIGHTS`` sets
the number of error flights (default 20; scripts/validate_independent.py runs
longer studies and prints the statistics).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pymap3d
import pytest
from scipy import integrate, stats

import independent_checks as ic
from independent import ascent, flightgen, platform_errors, radar, wgs84

N_FLIGHTS = int(os.environ.get("PFEP_INDEP_FLIGHTS", "20"))
SEED0 = 100
EARLY_T_S = (1.0, 5.0, 10.0, 30.0)
NEES_EPOCH_LIMIT = stats.chi2.ppf(0.999, 6)      # 22.46: one epoch's NEES, 0.1 % false alarm
CM = 0.01
EPOCH0_UTC = "2026-03-01T14:00:00Z"     # any date: the generator's physics does not depend on it


# --------------------------------------------------------------------------- 1. the generator


def test_gravity_at_equator_and_pole_against_closed_forms():
    # closed forms of the J2 field, evaluated by hand (30-digit decimal arithmetic):
    # equator r = a: g = GM/a^2 (1 + 3/2 J2); pole r = b: g = GM/b^2 (1 - 3 J2 a^2/b^2)
    g_eq = wgs84.gravity_j2_m_s2(np.array([wgs84.A_M, 0.0, 0.0]))
    g_pole = wgs84.gravity_j2_m_s2(np.array([0.0, 0.0, wgs84.B_M]))
    np.testing.assert_allclose(g_eq, [-9.81419735327356, 0.0, 0.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(g_pole, [0.0, 0.0, -9.83206684652676], rtol=0, atol=1e-12)
    # WGS-84 normal gravity (TR8350.2 Table 3.4: 9.7803253359 at the equator, 9.8321849378 at the
    # pole) includes the level ellipsoid's higher zonals (J4 ~ -2.4e-6, worth ~1e-4 m/s^2): 2e-4
    omega2_a = wgs84.OMEGA_RAD_S**2 * wgs84.A_M          # centrifugal at the equator
    assert abs(-g_eq[0] - omega2_a - 9.7803253359) < 2e-4
    assert abs(-g_pole[2] - 9.8321849378) < 2e-4


def test_gravity_is_the_gradient_of_the_j2_potential():
    def potential(r):
        rn = np.linalg.norm(r)
        s = r[2] / rn
        return -wgs84.GM_M3_S2 / rn * (1.0 - wgs84.J2 * (wgs84.A_M / rn) ** 2 * (3 * s * s - 1) / 2)

    rng = np.random.default_rng(1)
    for _ in range(5):
        u = rng.normal(size=3)
        r = u / np.linalg.norm(u) * rng.uniform(6.36e6, 6.6e6)
        h = 1.0                                               # 1 m central differences
        grad = np.array([(potential(r + h * e) - potential(r - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(wgs84.gravity_j2_m_s2(r), -grad, rtol=0, atol=1e-8)


def test_launch_frame_against_a_direct_construction():
    fr = wgs84.LaunchFrame(28.6082, -80.6041, 60.0, 98.0)
    lat, lon, az = np.radians([28.6082, -80.6041, 98.0])
    n_rad = wgs84.A_M / np.sqrt(1 - wgs84.E2 * np.sin(lat) ** 2)      # prime-vertical radius
    r_pad = np.array([(n_rad + 60.0) * np.cos(lat) * np.cos(lon), (n_rad + 60.0) * np.cos(lat) * np.sin(lon),
                      (n_rad * (1 - wgs84.E2) + 60.0) * np.sin(lat)])
    east = np.array([-np.sin(lon), np.cos(lon), 0.0])
    north = np.array([-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)])
    up = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    x = np.sin(az) * east + np.cos(az) * north
    np.testing.assert_allclose(fr.r_pad_ecef_m, r_pad, rtol=0, atol=1e-6)
    np.testing.assert_allclose(fr.eci_R_li, np.column_stack([x, up, np.cross(x, up)]), rtol=0, atol=1e-14)
    # the pad moves east with the Earth at omega (N + h) cos(lat); X horizontal, Y up there
    v = fr.x0_eci[3:]
    np.testing.assert_allclose(v, wgs84.OMEGA_RAD_S * (n_rad + 60.0) * np.cos(lat) * east, atol=1e-9)
    # in li the pad lies along Y up to the geodetic-geocentric angle (0.18 deg at 28.6 N)
    r_li = fr.to_li(fr.x0_eci)[0, :3]
    off_y = np.hypot(r_li[0], r_li[2]) / np.linalg.norm(r_li)
    geoc = np.arctan((1 - wgs84.E2) * np.tan(lat))          # geocentric latitude of the ellipsoid point
    assert abs(off_y - (lat - geoc)) < 2e-5                  # 60 m of height shifts it by ~2e-6


def test_ecef_rotates_eastward_at_the_wgs84_rate():
    r_ecef = np.array([wgs84.A_M, 0.0, 0.0])
    t = 100.0
    r_eci = wgs84.ecef_R_eci(t).T @ r_ecef              # a fixed ground point, seen inertially
    assert np.isclose(np.arctan2(r_eci[1], r_eci[0]), wgs84.OMEGA_RAD_S * t, rtol=0, atol=1e-15)
    np.testing.assert_allclose(wgs84.eci_to_ecef_m(np.array([t]), r_eci[None])[0], r_ecef, atol=1e-8)


def test_energy_change_equals_work_of_thrust_and_drag():
    # E = v^2/2 + U(r) of the J2 field (static in the inertial frame: the field is axisymmetric);
    # dE/dt = v . a_ng. Quadrature of the work on each smooth segment (Simpson, 0.01 s).
    b = flightgen.basis(ascent.AscentConfig())
    tr = b.traj

    def energy(y):
        r = y[:, :3]
        rn = np.linalg.norm(r, axis=1)
        s = r[:, 2] / rn
        u = -wgs84.GM_M3_S2 / rn * (1 - wgs84.J2 * (wgs84.A_M / rn) ** 2 * (3 * s * s - 1) / 2)
        return 0.5 * np.sum(y[:, 3:6] ** 2, axis=1) + u

    work = 0.0
    for t0, t1 in zip(tr.breaks_s[:-1], tr.breaks_s[1:]):
        t = np.linspace(t0, t1, 2 * int(np.ceil((t1 - t0) / 0.02)) + 1)
        seg = tr.segment_of(np.array([0.5 * (t0 + t1)]))[0]
        y = tr.segments[seg](t).T
        a_li = tr.a_li_m_s2(np.clip(t, t0 + 1e-12, t1 - 1e-12), y)
        power = np.sum(y[:, 3:6] * (a_li @ tr.cfg.frame.li_R_eci), axis=1)
        work += integrate.simpson(power, x=t)
    y_ends = tr.state(np.array([0.0, tr.breaks_s[-1]]))
    de = energy(y_ends)[1] - energy(y_ends)[0]
    assert abs(de - work) < 1e-7 * abs(work)                 # ~3e7 J/kg: integrator and quadrature error


def test_telemetry_is_the_exact_integral_of_the_continuous_sensed_acceleration():
    # every source at 1000 x its sigma, thresholds off (the gate is not smooth): the closed-form
    # increments against Gauss-Legendre quadrature of eq. (2-5) evaluated directly
    cfg = ascent.AscentConfig()
    b = flightgen.basis(cfg)
    progs = [p for p in platform_errors.PROGRAMS if p not in (13, 14, 15)]
    err = platform_errors.draw(np.random.default_rng(4), 1000.0, programs=progs, k2_sigma_s2_m=1e-5)
    dv = platform_errors.increments_m_s(err, b.d_acc, np.zeros((b.t_s.size - 1, 3)))
    x, w = np.polynomial.legendre.leggauss(12)
    k_bo = int(b.traj.tl.burnout_s[0] * 10)
    for k in (0, 5, 700, k_bo - 1, k_bo + 20, 3000, 5659):
        t0, t1 = b.t_s[k], b.t_s[k + 1]
        t = 0.5 * (t1 - t0) * x + 0.5 * (t0 + t1)
        y = b.traj.state(t)
        a = b.traj.a_li_m_s2(t, y)
        a_s = platform_errors.sensed_acceleration_m_s2(err, t, a, y[:, 6:9], y[:, 12:15])
        np.testing.assert_allclose(dv[k], 0.5 * (t1 - t0) * (w @ a_s), rtol=0, atol=2e-10)
    # and the error-free increments integrate the true acceleration: their sum is S1
    dv0 = platform_errors.increments_m_s(platform_errors.PlatformErrors.zero(), b.d_acc, np.zeros_like(dv))
    s1_end = b.traj.state(np.array([cfg.t_end_s]))[0, 6:9]
    np.testing.assert_allclose(dv0.sum(axis=0), s1_end, rtol=1e-12)


def test_threshold_acts_only_while_the_acceleration_is_below_it():
    # a Z threshold of 0.028 m/s^2 (far above the report's 2e-5, so that the small yaw-steered
    # cross-range acceleration crosses it): the gate times against a 1 ms midpoint brute force
    cfg = ascent.AscentConfig()
    b = flightgen.basis(cfg)
    thr = np.array([0.0, 0.0, 0.028])
    gate = platform_errors.gate_times_s(b.t_fine_s, b.a_fine_li, b.interval_of_fine, b.t_s.size - 1, thr)
    n = b.t_s.size - 1
    t_mid = (np.arange(n * 100) + 0.5) * 1e-3
    inside = np.abs(b.traj.a_li_m_s2(t_mid)[:, 2]) < thr[2]
    ref = inside.reshape(n, 100).sum(axis=1) * 1e-3
    np.testing.assert_allclose(gate[:, 2], ref, rtol=0, atol=2e-3)    # 2 crossings x 1 ms
    assert gate[:, :2].sum() == 0.0
    assert 1.0 < gate[:, 2].sum() < cfg.t_end_s - 1.0                 # it does switch


def test_radar_az_el_range_against_an_explicit_enu_rotation():
    st = radar.STATIONS[5]                                    # Bermuda
    e = radar.StationErrors(location_neu_m=np.array([300.0, -200.0, 40.0]))
    site = radar.true_site(st, e)
    lat, lon = np.radians(site[:2])
    fr = wgs84.LaunchFrame(*site[:3], 0.0)
    r_site = fr.r_pad_ecef_m
    rng = np.random.default_rng(2)
    pts = r_site + rng.normal(size=(20, 3)) * 4e5 + 2e5 * np.array([np.cos(lat) * np.cos(lon),
                                                                    np.cos(lat) * np.sin(lon), np.sin(lat)])
    d = pts - r_site
    east = d @ [-np.sin(lon), np.cos(lon), 0.0]
    north = d @ [-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)]
    up = d @ [np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)]
    got = radar.aer(pts, site)
    np.testing.assert_allclose(got[:, 2], np.linalg.norm(d, axis=1), rtol=1e-12)
    np.testing.assert_allclose(got[:, 0], np.mod(np.arctan2(east, north), 2 * np.pi), atol=1e-12)
    np.testing.assert_allclose(got[:, 1], np.arcsin(up / np.linalg.norm(d, axis=1)), atol=1e-12)
    # the displaced site: catalogue + (north, east, up) along the catalogue ENU axes (to ~1 cm)
    n0 = pymap3d.geodetic2enu(*site, st.lat_deg, st.lon_deg, st.h_m, ell=wgs84.WGS84)
    np.testing.assert_allclose([n0[1], n0[0], n0[2]], e.location_neu_m, atol=1e-2)


def test_measurement_model_bias_and_clock():
    clean = flightgen.generate(7, errors=flightgen.ErrorConfig.clean())
    biased = flightgen.generate(7, errors=flightgen.ErrorConfig.clean(bias_scale=1.0, clock_sigma_s=1e-3))
    brk = flightgen.basis(clean.cfg).traj.breaks_s
    for n, e in biased.station_errors.items():
        for j, kind in enumerate(radar.KINDS):
            sc = (clean.radar_station == n) & (clean.radar_kind == kind)
            sb = (biased.radar_station == n) & (biased.radar_kind == kind)
            t = np.intersect1d(clean.radar_t_s[sc], biased.radar_t_s[sb])
            yc = clean.radar_value[sc][np.isin(clean.radar_t_s[sc], t)]
            yb = biased.radar_value[sb][np.isin(biased.radar_t_s[sb], t)]
            if kind == "azimuth":
                yc = np.unwrap(yc)
            rate = np.gradient(yc, t)                          # 1 s central differences
            diff = yb - yc
            if kind == "azimuth":
                diff = np.angle(np.exp(1j * diff))
            # away from the ends and the staging breaks, where the rate has a kink
            far = (np.min(np.abs(t[:, None] - brk[None, :]), axis=1) > 2.5) & (t > t[1]) & (t < t[-2])
            tol = 2e-3 if kind == "range" else 2e-8           # 1/2 y'' dt^2 and the rate's error
            np.testing.assert_allclose(diff[far], (e.bias[j] + rate * e.clock_s)[far], rtol=0, atol=tol)


def test_flight_file_follows_the_schema_and_reads_back(workdir):
    from pfep_graph.data import flight as flight_mod
    fl = flightgen.generate(3, errors=flightgen.ErrorConfig(quantum_m_s=0.05))
    path = flightgen.write(fl, workdir / "schema.h5")
    back = flight_mod.read_file(path)
    np.testing.assert_array_equal(back.telemetry.t_s, fl.t_s)
    np.testing.assert_array_equal(back.truth["x_li"], fl.x_li)
    assert back.n_obs == fl.radar_t_s.size
    assert back.quantum_m_s == 0.05
    assert sorted(back.stations) == list(range(1, 10))
    codes, vals = fl.tracking_truth()
    np.testing.assert_array_equal(back.truth["tracking_code"], codes)
    assert "sigma convention 'tabulated'" in back.attrs["description"]
    assert np.all(np.abs(np.round(fl.dv_pi_m_s / 0.05) * 0.05 - fl.dv_pi_m_s) < 1e-9)


def test_deterministic_and_independent_streams():
    a = flightgen.generate(5)
    b = flightgen.generate(5)
    np.testing.assert_array_equal(a.radar_value, b.radar_value)
    np.testing.assert_array_equal(a.dv_pi_m_s, b.dv_pi_m_s)
    no_noise = flightgen.generate(5, errors=flightgen.ErrorConfig(noise_scale=0.0))
    assert np.array_equal(no_noise.dv_pi_m_s, a.dv_pi_m_s)            # same platform draw
    assert all(np.array_equal(no_noise.station_errors[n].bias, a.station_errors[n].bias) for n in range(1, 10))
    phys = flightgen.generate(5, errors=flightgen.ErrorConfig(sigma_convention="physical"))
    np.testing.assert_allclose(phys.platform.e_si, a.platform.e_si / 3.0, rtol=1e-15)
    np.testing.assert_allclose(np.unique(phys.radar_sigma), np.unique(a.radar_sigma) / 3.0, rtol=1e-15)


def test_options_thrust_dispersion_and_10_hz_radar():
    base = flightgen.generate(6, errors=flightgen.ErrorConfig.clean())
    disp = flightgen.generate(6, errors=flightgen.ErrorConfig.clean(thrust_sigma=0.02))
    assert disp.cfg.thrust_scale != base.cfg.thrust_scale
    assert np.linalg.norm(disp.x_li[-1, :3] - base.x_li[-1, :3]) > 1e3       # another trajectory
    np.testing.assert_allclose(disp.x_li[0], base.x_li[0], atol=1e-9)         # same pad
    assert np.abs(disp.dv_pi_m_s / 0.1).max() < 5 * wgs84.G0_M_S2
    fast = flightgen.generate(6, errors=flightgen.ErrorConfig.clean(radar_rate_hz=10.0))
    assert 9.5 * base.radar_t_s.size < fast.radar_t_s.size < 10.5 * base.radar_t_s.size
    both = np.isin(fast.radar_t_s, base.radar_t_s)
    np.testing.assert_array_equal(np.sort(fast.radar_value[both]), np.sort(base.radar_value))


def test_trajectory_is_a_plausible_ascent_seen_by_all_nine_radars():
    s = flightgen.summary()
    assert s["azimuth_deg"] != 91.503
    assert s["peak_g"] < 5.0
    assert 150e3 < s["altitude_end_m"] < 200e3
    assert 6500.0 < s["speed_inertial_end_m_s"] < 7800.0
    assert all(v > 30 for v in s["visible_s"].values()), s["visible_s"]


# --------------------------------------------------------------------------- 2. a clean flight


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("indep")


@pytest.fixture(scope="module")
def case_file(workdir):
    return ic.write_case_file(workdir / "cases.toml")


@pytest.fixture(scope="module")
def clean_flight(workdir):
    fl = flightgen.generate(0, errors=flightgen.ErrorConfig.clean())
    return fl, flightgen.write(fl, workdir / "clean.h5")


def _max_errors(fit):
    return (float(np.linalg.norm(fit.err[:, :3], axis=1).max()), float(np.linalg.norm(fit.err[:, 3:], axis=1).max()))


@pytest.mark.parametrize("case, limit_m", [("reconstruction", 10 * CM), (ic.ONE_BIAS, 5 * CM)])
def test_clean_flight_reconstructed_within_centimetres(clean_flight, case_file, case, limit_m):
    # measured: the default case (every bias, location and clock of the nine stations, 79
    # parameters) 8.05 cm at the end of the flight, 0.2 % of its 52 m sigma there (the pruned
    # 34-bias model: 2.2 cm at 138 s; 8.07 cm without the clocks: not the clocks); state + one
    # bias 3.3 cm / 0.014 mm/s. The model error is the piecewise-constant treatment of the
    # telemetry (next tests): 3.4 cm at first-stage burnout, h^2/12 times the change of
    # acceleration since liftoff, which the 60 tracking parameters partly absorb on noise-free data.
    fit = ic.reconstruct_file(clean_flight[1], case, case_file)
    pos, vel = _max_errors(fit)
    assert pos < limit_m, f"largest position error {pos:.4f} m"
    assert vel < 1e-3, f"largest velocity error {vel:.2e} m/s"
    assert fit.chi2 / fit.dof < 1e-5      # radar models agree: residuals ~1e-3 sigma or less


def test_clean_flight_state_only_case(clean_flight, case_file):
    # was a ValueError ('zero-size array to reduction operation maximum') at the step size of a
    # case with no parameters; fixed with the estimation model from the data (issue 10 item 1)
    fit = ic.reconstruct_file(clean_flight[1], ic.STATE_ONLY, case_file)
    assert _max_errors(fit)[0] < 5 * CM


def test_clean_telemetry_integration_differs_only_by_the_piecewise_constant_treatment(clean_flight):
    # pfep-graph's telemetry-only integration against the generator's own piecewise-constant
    # integration of the same increments: gravity, frames and Earth rotation agree to 0.33 mm
    # (measured), while both miss the continuous truth by up to 3.4 cm.
    from pfep_graph.data import flight as flight_mod
    from pfep_graph.physics.dynamics import integrate_telemetry
    fl, path = clean_flight
    f = flight_mod.read_file(path)
    fr = f.frame
    x0 = np.hstack([fr.r_pad_li_m, np.cross(fr.omega_li_rad_s, fr.r_pad_li_m)])
    x_pfep = integrate_telemetry(x0, f.telemetry, fr.pole_li)
    x_own = ic.own_piecewise_constant_li(fl)
    assert np.linalg.norm(x_pfep[:, :3] - x_own[:, :3], axis=1).max() < 1e-3          # 1 mm
    assert np.linalg.norm(x_pfep[:, 3:] - x_own[:, 3:], axis=1).max() < 1e-5          # 10 um/s
    off = x_own[:, :3] - fl.x_li[:, :3]
    assert 2 * CM < np.linalg.norm(off, axis=1).max() < 5 * CM
    # the offset is predicted by the telemetry alone until the first staging (a jump inside
    # an interval adds its own term): within 1 % of the largest offset
    k_bo = int(flightgen.basis(fl.cfg).traj.tl.burnout_s[0] * 10)
    pred = ic.pc_offset_m(fl.t_s, fl.dv_pi_m_s)
    assert np.abs(off[:k_bo] - pred[:k_bo]).max() < 0.01 * np.abs(off[:k_bo]).max()


# --------------------------------------------------------------------------- 3. flights with errors


@pytest.fixture(scope="module")
def error_fits(workdir, case_file):
    cases = (ic.pruned_case_name(), ic.ALL_BIASES)
    fits = {c: [] for c in cases}
    for s in range(SEED0, SEED0 + N_FLIGHTS):
        for c, fit in ic.fly_and_fit(s, cases, workdir, case_file).items():
            fits[c].append(fit)
    return {c: ic.aggregate(v) | {"fits": v} for c, v in fits.items()}


def test_every_bias_model_is_consistent(error_fits):
    # measured (20 flights, seeds 100-119): mean NEES 5.97 in [4.58, 7.61]; RMS final position
    # error 53.7 m against RMS sqrt(trace P) 52.4 m; chi2/dof 1.0033, smallest p-value 0.005
    a = error_fits[ic.ALL_BIASES]
    lo, hi = a["nees_band_95"]
    assert lo <= a["nees_end_mean"] <= hi, a["nees_end_mean"]
    assert 0.7 < a["rms_pos_err_end_m"] / a["rms_sqrt_trace_p_end_m"] < 1.4
    assert sum(f.p_value < 1e-3 for f in a["fits"]) <= max(1, N_FLIGHTS // 10)


def test_default_case_is_consistent(error_fits, workdir, case_file):
    # before issue 10 item 1 the default was the report's pruned 34-bias model: mean final NEES
    # 181.5 over 20 flights (band 4.58..7.61), RMS final position error 214 m against a stated
    # 32.6 m. The default now estimates every bias, location and clock of every station.
    a = error_fits.get("reconstruction") or ic.aggregate(
        [ic.reconstruct_file(workdir / f"indep_{s}.h5", "reconstruction", case_file, s)
         for s in range(SEED0, SEED0 + N_FLIGHTS)])
    lo, hi = a["nees_band_95"]
    assert lo <= a["nees_end_mean"] <= hi, a["nees_end_mean"]


def test_pruned_model_misfit_is_visible_in_the_data(error_fits):
    # what issue 10 item 2's tests must be able to see: in every flight either the global
    # chi-square (p < 1e-3) or a station/observable whose mean normalised residual is beyond
    # 4 / sqrt(n) (two-sided 6e-5 per channel; ~27 channels: 2e-3 per flight by chance)
    fits = error_fits[ic.pruned_case_name()]["fits"]
    seen = [f.p_value < 1e-3 or bool(f.flagged_channels(4.0)) for f in fits]
    assert np.mean(seen) >= 0.95, [(f.seed, f.p_value, f.flagged_channels(4.0)) for f in fits]
    # the full model leaves no such signature
    full = error_fits[ic.ALL_BIASES]["fits"]
    assert sum(bool(f.flagged_channels(4.0)) for f in full) <= max(1, N_FLIGHTS // 10)


@pytest.mark.xfail(strict=True, reason="the global chi-square alone does not flag every flight of the "
                   "pruned model: p < 1e-3 in 18 of 20 flights (largest p 0.038, seed 100: chi2/dof 1.026 on "
                   "9 330 dof); a channel mean beyond 4/sqrt(n) flags all 20: issue 10 item 2's per-channel "
                   "tests are needed")
def test_pruned_model_flagged_by_the_global_chi_square(error_fits):
    fits = error_fits[ic.pruned_case_name()]["fits"]
    assert all(f.p_value < 1e-3 for f in fits), [(f.seed, f.p_value) for f in fits]


def test_pruned_model_flagged_by_the_package_tests_in_every_flight(error_fits):
    # the package's own model-adequacy tests (1 % family-wise false-alarm rate): every flight of
    # the pruned model is flagged, and each flag names a station and the parameter to add; the
    # every-bias model is flagged at about the stated rate
    pruned = error_fits[ic.pruned_case_name()]["fits"]
    assert all(f.flags for f in pruned), [(f.seed, f.p_value) for f in pruned if not f.flags]
    assert all(any(g["station"] is not None and g["suggest_code"] for g in f.flags) for f in pruned)
    full = error_fits[ic.ALL_BIASES]["fits"]
    assert sum(bool(f.flags) for f in full) <= max(1, N_FLIGHTS // 10), [f.flags for f in full if f.flags]


def _cli_reconstruct(flight_path, out, *extra):
    cmd = [sys.executable, "-m", "pfep_graph.cli", "reconstruct", str(flight_path), "--out", str(out), *extra]
    return subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=900)


def test_pruned_model_flagged_by_the_package(workdir):
    # reconstruction.json gained 'model_adequacy' (issue 10 item 2); the pruned model is flagged
    s = SEED0
    path = flightgen.write(flightgen.generate(s), workdir / f"indep_cli_{s}.h5", epoch0_utc=EPOCH0_UTC)
    run = _cli_reconstruct(path, workdir / f"rec_{s}", "--case", ic.pruned_case_name())
    assert run.returncode == 0, run.stderr
    ma = json.loads((workdir / f"rec_{s}" / "reconstruction.json").read_text())["model_adequacy"]
    assert ma["p_value"] < 1e-3 or ma["flags"]
    assert any(f["station"] in range(1, 10) for f in ma["flags"])
    assert run.returncode == 0 and "model adequacy" in run.stderr        # warnings, exit 0 without --strict


def test_cli_reconstructs_a_flight_without_epoch0(clean_flight, workdir):
    # issue 10 item 6: no epoch0_utc, so no OEM, and a warning that says how to get it
    run = _cli_reconstruct(clean_flight[1], workdir / "rec_clean")
    assert run.returncode == 0, run.stderr
    assert (workdir / "rec_clean" / "reconstruction.json").exists()
    assert not (workdir / "rec_clean" / "trajectory.oem").exists()
    assert "--epoch0" in run.stderr


# --------------------------------------------------------------------------- 4. early flight


@pytest.fixture(scope="module")
def early_fits(workdir, case_file):
    out = []
    for s in (900,):
        fl = flightgen.generate(s, errors=flightgen.ErrorConfig.clean(noise_scale=1.0))
        out.append(ic.reconstruct_file(flightgen.write(fl, workdir / f"early_{s}.h5"), "reconstruction",
                                       case_file, s))
    return out


def test_early_flight_nees_is_meaningful(early_fits):
    # before the piecewise-constant floor (issue 10 item 5), on clean-but-noisy flights: NEES
    # 2.1e5 at 1 s, 342 at 5 s, 24 at 10 s, 2.2 at 30 s
    for fit in early_fits:
        for t in EARLY_T_S:
            assert fit.nees_at(t) < NEES_EPOCH_LIMIT, (fit.seed, t, fit.nees_at(t))


def test_the_package_covariance_holds_the_derived_piecewise_constant_floor(early_fits):
    # the floor diag(((h^2/12)(a(t) - a(0)))^2) on the position, derived here from the telemetry
    # as written (independent_checks.pc_offset_m): the package's position variance holds it at
    # every early epoch (without it the NEES was 2.1e5 at 1 s: the smoothed covariance of the
    # first second is ~1e-10 m^2, the telemetry error ~1e-5 m)
    for fit in early_fits:
        for t in EARLY_T_S:
            k = int(np.argmin(np.abs(fit.t_s - t)))
            floor = fit.pc_offset_m[k] ** 2
            assert np.all(np.diag(fit.p_x[k])[:3] >= 0.98 * floor), (t, np.diag(fit.p_x[k])[:3], floor)
            assert fit.nees_floor_at(t) < NEES_EPOCH_LIMIT, (fit.seed, t, fit.nees_floor_at(t))


def test_early_nees_of_the_every_bias_model_inside_the_band(error_fits):
    # before the floor (issue 10 item 5), mean over 20 flights: 2.0e5 at 1 s, 333 at 5 s, 27.8 at
    # 10 s, 7.09 at 30 s (band 4.58..7.61)
    a = error_fits[ic.ALL_BIASES]
    lo, hi = a["nees_band_95"]
    for t, v in a["early_nees"].items():
        assert lo <= v["nees_mean"] <= hi, (t, v["nees_mean"])


def test_floor_makes_the_every_bias_model_consistent_from_the_first_second(error_fits):
    # measured: mean NEES with the floor 6.66, 6.71, 6.71, 6.78 at 1, 5, 10, 30 s (band 4.58..7.61)
    a = error_fits[ic.ALL_BIASES]
    lo, hi = a["nees_band_95"]
    for t, v in a["early_nees"].items():
        assert lo <= v["nees_floor_mean"] <= hi, (t, v["nees_floor_mean"])



def test_quantised_flight_early_nees_is_meaningful(workdir, case_file):
    # quantised telemetry (0.05 m/s pulses): the integrated velocity error is q (frac(W0/q) -
    # frac(W(t)/q)), a constant per-flight offset (the sub-pulse phase at liftoff, sigma
    # q/sqrt(12)) plus white rounding. With the white part only in the covariance: every-bias
    # model, 6 flights, mean NEES 9.2, 59, 59, 15 at 1, 5, 10, 30 s. reconstruct now estimates the
    # liftoff phase as an initial-velocity error (reconstruct.liftoff_covariance): measured
    # 2.25, 5.14, 3.59, 4.87 (seed 303) and 0.41, 7.70, 6.36, 6.26 (seed 305)
    for s in (303, 305):
        fl = flightgen.generate(s, errors=flightgen.ErrorConfig(quantum_m_s=0.05))
        fit = ic.reconstruct_file(flightgen.write(fl, workdir / f"quant_{s}.h5"), ic.ALL_BIASES, case_file, s)
        for t in EARLY_T_S:
            assert fit.nees_at(t) < NEES_EPOCH_LIMIT, (s, t, fit.nees_at(t))


def test_quantised_telemetry_velocity_error_has_the_liftoff_phase_offset():
    q = 0.05
    clean = flightgen.generate(300, errors=flightgen.ErrorConfig.clean())
    quant = flightgen.generate(300, errors=flightgen.ErrorConfig.clean(quantum_m_s=q))
    ev = np.cumsum(quant.dv_pi_m_s - clean.dv_pi_m_s, axis=0)        # velocity error at the samples
    assert np.all(np.abs(ev) <= q)                                   # difference of two roundings
    np.testing.assert_allclose(ev.std(axis=0), q / np.sqrt(12), rtol=0.05)   # the white part
    u = np.random.default_rng(300).spawn(flightgen.N_STREAMS)[5].uniform(0, 1, 3)  # the quantiser's phase
    np.testing.assert_allclose(ev.mean(axis=0), q * (u - 0.5), atol=1.5e-3)     # measured 5e-4: the white part averages over 5660 samples

def test_validation_script_smoke(tmp_path, monkeypatch):
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location(
        "validate_independent", Path(__file__).resolve().parents[1] / "scripts" / "validate_independent.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "v.json"
    mod.main(["--flights", "1", "--early-seeds", "0", "--skip-clean", "--out", str(out)])
    res = json.loads(out.read_text())
    assert res["trajectory"]["peak_g"] < 5.0
    assert res["errors"][ic.ALL_BIASES]["flights"] == 1
    assert res["errors"][ic.pruned_case_name()]["nees_end_mean"] > 0
