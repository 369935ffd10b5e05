"""Post-flight reconstruction from data (issue 6), on seeded simulated flights.

Small versions of the acceptance studies; the full ones (200 and 50
flights) are `pfep-graph montecarlo` runs recorded in BENCHMARKS.md.
"""
from __future__ import annotations

import numpy as np
import pytest

from pfep_graph import cli
from pfep_graph.analysis import simulate
from pfep_graph.estimation import reconstruct
from pfep_graph.data import flight, nominal
from pfep_graph.physics.dynamics import integrate_telemetry
from pfep_graph.analysis.reconstruction_outputs import truth_comparison


@pytest.fixture(scope="module")
def nom():
    return nominal.load()


@pytest.fixture(scope="module")
def clean(nom):
    fl = simulate.simulate(seed=11, nom=nom)
    return fl, reconstruct.reconstruct(fl, "reconstruction")


def test_simulation_is_seeded(nom):
    """The same seed gives the same flight; another seed another one."""
    a = simulate.simulate(seed=4, nom=nom)
    b = simulate.simulate(seed=4, nom=nom)
    c = simulate.simulate(seed=5, nom=nom)
    np.testing.assert_array_equal(a.radar_value, b.radar_value)
    np.testing.assert_array_equal(a.telemetry.dv_pi_m_s, b.telemetry.dv_pi_m_s)
    assert not np.array_equal(a.truth["guidance_error"], c.truth["guidance_error"])


def test_telemetry_encodes_the_true_errors(nom):
    """Unquantised telemetry corrected by the true platform errors
    re-integrates to the true trajectory. The simulator evaluates delta_a on
    the true acceleration, the estimator on the sensed one; they differ to
    second order (coefficients ~1e-4 times delta_a ~2e-3 m/s^2, and the
    drift terms' integrals of delta_a): ~0.1 m over the flight, hence 0.5 m,
    while the uncorrected telemetry drifts by tens of metres or more."""
    fl = simulate.simulate(seed=8, nom=nom, quantum_m_s=0.0)
    x0 = fl.truth["x_li"][0]
    progs = tuple(int(p) for p in fl.truth["guidance_program"])
    x = integrate_telemetry(x0, fl.telemetry, nom.pole_li, progs, fl.truth["guidance_error"], samples=[5660])
    assert np.linalg.norm(x[0, :3] - fl.truth["x_li"][-1, :3]) < 0.5
    x_raw = integrate_telemetry(x0, fl.telemetry, nom.pole_li, samples=[5660])
    assert np.linalg.norm(x_raw[0, :3] - fl.truth["x_li"][-1, :3]) > 20.0


def test_quantisation_is_bounded(nom):
    """Pulse counting: the quantised accumulated velocity never differs from
    the unquantised by more than half a pulse on any axis."""
    a = simulate.simulate(seed=9, nom=nom, quantum_m_s=0.0)
    b = simulate.simulate(seed=9, nom=nom, quantum_m_s=0.05)
    d = np.cumsum(b.telemetry.dv_pi_m_s - a.telemetry.dv_pi_m_s, axis=0)
    assert np.abs(d).max() <= 0.025 + 1e-12


def test_reconstruction_converges_and_fits(clean):
    """Gauss-Newton converges in a few iterations; the fit's chi-square per
    degree of freedom is near 1 (9 000 residuals: 1 +- 0.05)."""
    fl, rec = clean
    assert rec.converged and rec.iterations <= 6
    assert 0.95 < rec.chi2 / rec.dof < 1.05
    assert len(rec.edited) == 0
    assert rec.history[-1]["max_step"] < 1e-3


def test_reconstruction_is_statistically_consistent(clean):
    """Against the truth: final-state NEES below the 99.9 % point of
    chi-square(6) (22.5) and every error within 4.5 posterior sigmas."""
    fl, rec = clean
    tr = truth_comparison(rec)
    assert tr["nees_state_end"] < 22.5
    assert np.all(np.abs(tr["param_error"] / rec.sigma) < 4.5)
    # the estimate beats the telemetry-only trajectory by far
    x_tel = integrate_telemetry(rec.x_li[0], fl.telemetry, fl.frame.pole_li, samples=[5660])
    assert tr["position_error_end_m"] < 0.2 * np.linalg.norm(x_tel[0, :3] - fl.truth["x_li"][-1, :3])


def test_outliers_are_edited_and_reported(nom, clean):
    """1 % gross radar outliers (30 sigma): the edited residuals are
    reported, and with the robust option the final position error stays
    within 1.5 x that of the clean run on the same seed."""
    fl_o = simulate.simulate(seed=11, nom=nom, outlier_fraction=0.01)
    rec_o = reconstruct.reconstruct(fl_o, "reconstruction", robust="huber")
    n_out = int(round(0.01 * fl_o.n_obs))
    assert n_out * 0.9 <= len(rec_o.edited) <= n_out * 1.1 + 3
    assert all(abs(e["residual_sigma"]) > 5 for e in rec_o.edited)
    clean_err = truth_comparison(clean[1])["position_error_end_m"]
    assert truth_comparison(rec_o)["position_error_end_m"] <= 1.5 * clean_err + 1.0


def test_malfunction_is_flagged(nom):
    """Section 6.5: with large initial guidance uncertainties a component at
    10 x its sigma is flagged and named, and no other is (on this seed; the
    false-flag rate of a healthy source at z > 3 is 0.27 %, about 4 % a
    flight over 16 sources: the Monte Carlo in BENCHMARKS.md measures it)."""
    fl = simulate.simulate(seed=21, nom=nom, case="reconstruction_calibrated", malfunction=(1, 10.0))
    rec = reconstruct.reconstruct(fl, "malfunction_search")
    assert rec.flagged_sources() == [1]


def test_flight_file_round_trip(tmp_path, nom):
    """A flight file written and read back gives the same data."""
    fl = simulate.simulate(seed=2, nom=nom)
    p = tmp_path / "f.h5"
    flight.write(fl, p)
    back = flight.read_file(p)
    np.testing.assert_array_equal(back.telemetry.dv_pi_m_s, fl.telemetry.dv_pi_m_s)
    np.testing.assert_array_equal(back.radar_value, fl.radar_value)
    assert list(back.radar_kind) == list(fl.radar_kind)
    np.testing.assert_array_equal(back.truth["x_li"], fl.truth["x_li"])
    assert back.frame == fl.frame


def test_cli_simulate_and_reconstruct(tmp_path):
    """`simulate` then `reconstruct` write the flight, the results, the
    tables, the figures and an OEM with covariance."""
    f = tmp_path / "flight.h5"
    assert cli.main(["simulate", "--seed", "3", "--out", str(f), "--quiet"]) == 0
    out = tmp_path / "rec"
    assert cli.main(["reconstruct", str(f), "--out", str(out), "--quiet"]) == 0
    for name in ("reconstruction.h5", "residual_statistics.csv", "estimates.md", "trajectory.oem",
                 "residuals.png", "state_uncertainty.png", "reconstruction.json"):
        assert (out / name).stat().st_size > 0
    from pfep_graph.data import ccsds
    oem = ccsds.read_oem(out / "trajectory.oem")
    assert oem.r_m.shape[1] == 3 and len(oem.cov) == oem.r_m.shape[0]


def test_montecarlo_on_dask_is_resumable(tmp_path):
    """Three flights on a local Dask cluster; rerunning with four keeps the
    first three (same recorded times) and adds one."""
    from pfep_graph.analysis import montecarlo
    out = tmp_path / "mc.h5"
    cfg = montecarlo.MonteCarloConfig(seed0=50)
    a = montecarlo.run(3, out, cfg, n_workers=1)
    assert sorted(a) == [50, 51, 52] and all(r["converged"] for r in a.values())
    b = montecarlo.run(4, out, cfg, n_workers=1)
    assert sorted(b) == [50, 51, 52, 53]
    for s in (50, 51, 52):
        assert b[s]["seconds"] == pytest.approx(a[s]["seconds"])
    st = montecarlo.statistics(b)
    assert st["converged"] == 4 and "nees_state_mean" in st


def test_reconstruction_with_neglected_biases_is_a_consider_fit(nom, clean):
    """Station locations neglected (consider parameters): the fit holds them
    at zero, their sigma stays the prior, and the final covariance of the
    estimated parameters equals the sequential filter's neglect option run on
    the reconstruction's own linear system (an independent estimator); the
    guidance sigmas grow against the fit that estimates the locations."""
    from dataclasses import replace

    from pfep_graph.estimation import sequential
    from pfep_graph.model.cases import get_case

    fl, full = clean
    base = get_case("reconstruction_report")
    loc = tuple(c for c in base.tracking if c % 100 in (7, 8, 9))
    case = replace(base, name="reconstruction_loc_neglected", tracking_neglected=loc)
    rec = reconstruct.reconstruct(fl, case, edit_sigma=None)    # the neglected errors stay in the data
    assert rec.converged
    neg = np.array([p.neglected for p in rec.params])
    assert neg.sum() == len([c for c in loc if c // 100 in fl.stations])
    np.testing.assert_array_equal(rec.estimate[neg], 0.0)
    np.testing.assert_allclose(rec.sigma[neg], [p.sigma for p in np.array(rec.params)[neg]], rtol=1e-9)
    seq = sequential.run(rec.ls)
    p_f = seq.p_final[6:, 6:]
    np.testing.assert_allclose(np.sqrt(np.diag(p_f)), rec.sigma, rtol=1e-6)
    g = [i for i, p in enumerate(rec.params) if p.kind == "guidance"]
    assert np.all(rec.sigma[g] >= full.sigma[g] * (1 - 1e-6))
    assert np.any(rec.sigma[g] > 1.05 * full.sigma[g])


def test_reconstruction_uses_the_case_model(nom, clean):
    """Case fields the reconstruction must honour: clock biases are estimated
    (data shrink their prior sigma), a non-zero initial-state sigma enters as
    the prior of the first state (its smoothed sigma lies between 0 and the
    prior), and a tracking-only case is refused with a message."""
    from dataclasses import replace

    from pfep_graph.model.cases import get_case
    from pfep_graph.errors import InputError

    fl, _ = clean
    base = get_case("reconstruction_report")
    clocks = tuple(100 * s + 10 for s in (1, 2, 3))
    case = replace(base, name="with_clocks_and_p0", tracking=base.tracking + clocks,
                   initial_position_sigma_m=5.0, initial_velocity_sigma_m_s=0.05)
    rec = reconstruct.reconstruct(fl, case)
    idx = [next(i for i, p in enumerate(rec.params) if p.id == c) for c in clocks]
    prior = np.array([rec.params[i].sigma for i in idx])
    assert np.all(rec.sigma[idx] < 0.9 * prior)
    # the clock's G column is its partial: the range rate of the station-to-vehicle line
    s0 = np.sqrt(np.diag(rec.p_x[0]))
    assert np.all(s0[:3] > 0.1) and np.all(s0[:3] < 5.0 + 1e-9)
    assert np.all(s0[3:] > 1e-4) and np.all(s0[3:] < 0.05 + 1e-12)
    with pytest.raises(InputError, match="tracking-only"):
        reconstruct.reconstruct(fl, "tracking_only")


def test_editing_stops_with_a_warning_not_a_false_divergence(clean):
    """Neglected station locations leave systematic residuals: editing at 5
    sigma keeps finding a few more after each refit. After EDIT_ROUNDS
    refits the fit is kept (it converged) and the user is told, rather than
    being told Gauss-Newton diverged."""
    from dataclasses import replace

    from pfep_graph.model.cases import get_case

    fl, _ = clean
    base = get_case("reconstruction_report")
    loc = tuple(c for c in base.tracking if c % 100 in (7, 8, 9))
    rec = reconstruct.reconstruct(fl, replace(base, name="loc_neglected", tracking_neglected=loc))
    assert rec.converged and rec.edited
    assert len(rec.warnings) == 1 and "editing stopped" in rec.warnings[0]
    assert rec.chi2 / rec.dof > 1.1          # the misfit the neglected errors leave
