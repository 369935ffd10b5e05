"""The estimation model from the data, model-adequacy tests, degrees of freedom and the
piecewise-constant telemetry floor (issue 10 items 1, 2, 5; issue 13: dof).

References are independent of the code under test: the expected parameter list is read from
the bundled Table 5-2 CSV with the csv module; false-alarm rates from synthetic white
residuals; the chi-square reduction a suggestion predicts against the full nonlinear refit with
that parameter added; the floor against closed-form integration of a known acceleration.
"""
from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pfep_graph import cli
from pfep_graph.analysis import simulate
from pfep_graph.data import nominal
from pfep_graph.errors import CaseError
from pfep_graph.estimation import adequacy, reconstruct
from pfep_graph.estimation.discretisation import piecewise_constant_offset_m
from pfep_graph.model.cases import get_case, load_case_file

STATIONS_CSV = Path(__file__).resolve().parents[1] / "datasets" / "stations.csv"
# Table 5-2 columns of each error type's sigma (clock: 1 ms, docs/design.md "Clock bias")
SIGMA_COLUMN = {1: "bias_range_ft", 3: "bias_az_mrad", 4: "bias_el_mrad", 7: "loc_lat_ft",
                8: "loc_lon_ft", 9: "loc_alt_ft"}
KIND_TYPE = {"range": 1, "azimuth": 3, "elevation": 4}


@pytest.fixture(scope="module")
def nom():
    return nominal.load()


@pytest.fixture(scope="module")
def flight(nom):
    """A flight whose truth has every bias of every station (the default truth)."""
    return simulate.simulate(seed=31, nom=nom)


def _expected_codes(channels: dict) -> set:
    rows = {int(r["station"]): r for r in csv.DictReader(STATIONS_CSV.open())}
    out = set()
    for st, kinds in channels.items():
        for et in sorted({KIND_TYPE[k] for k in kinds} | {7, 8, 9}):
            if float(rows[st][SIGMA_COLUMN[et]]) > 0:
                out.add(100 * st + et)
        out.add(100 * st + 10)
    return out


def test_default_model_is_taken_from_the_data(flight):
    """Drop station 9 entirely and station 3's azimuth: the default case
    estimates, for every station left, a bias of each observable it reports,
    its location and its clock, and nothing for what the data do not hold;
    every parameter says why it is there; zero-sigma ones are reported."""
    keep = (flight.radar_station != 9) & ~((flight.radar_station == 3) & (flight.radar_kind == "azimuth"))
    fl = replace(flight, radar_t_s=flight.radar_t_s[keep], radar_station=flight.radar_station[keep],
                 radar_kind=flight.radar_kind[keep], radar_value=flight.radar_value[keep],
                 radar_sigma=flight.radar_sigma[keep])
    rec = reconstruct.reconstruct(fl, "reconstruction")
    channels = {s: set(fl.radar_kind[fl.radar_station == s]) for s in set(fl.radar_station.tolist())}
    assert channels[3] == {"range", "elevation"} and 9 not in channels
    got = {p.id for p in rec.params if p.kind == "tracking"}
    assert got == _expected_codes(channels)
    assert 303 not in got and not any(c // 100 == 9 for c in got)
    assert {p.id for p in rec.params if p.kind == "guidance"} == set(get_case("reconstruction").guidance)
    assert len(rec.reasons) == len(rec.params) and all(rec.reasons)
    assert "clock" in rec.reasons[[p.id for p in rec.params].index(110)]
    # Table 5-2 altitude sigmas of stations 1-3 are zero: reported, held at zero
    assert sorted(x["code"] for x in rec.left_out) == [109, 209, 309]


def test_report_model_is_a_named_case():
    rep = get_case("reconstruction_report")
    assert len(rep.tracking) == 34 and rep.tracking_model == "case"
    assert rep.guidance == get_case("reconstruction").guidance
    assert rep.g_sensitive_scale == 1.0


def test_case_file_tracking_list_makes_a_list_model(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[case.a]\nbase = "reconstruction"\ntracking = [101]\n\n'
                 '[case.b]\nbase = "reconstruction"\nguidance = []\n\n'
                 '[case.c]\nbase = "nominal"\ntracking_model = "data"\n')
    cases = load_case_file(p)
    assert cases["a"].tracking_model == "case" and cases["a"].tracking == (101,)
    assert cases["b"].tracking_model == "data"
    assert cases["c"].tracking_model == "data"
    p.write_text('[case.d]\nbase = "reconstruction"\ntracking_model = "everything"\n')
    with pytest.raises(CaseError, match="tracking_model"):
        load_case_file(p)


def test_degrees_of_freedom_count_measurements_priors_and_parameters(flight):
    """dof = measurements used + prior pseudo-observations - estimated
    parameters: every estimated parameter has a prior, so dof is the number
    of measurements used; neglected parameters (held at zero) count neither
    way. chi2 is the cost: whitened residuals plus the priors' terms."""
    base = get_case("reconstruction_report")
    loc = tuple(c for c in base.tracking if c % 100 in (7, 8, 9))
    for case in (base, replace(base, name="loc_neglected", tracking_neglected=loc)):
        rec = reconstruct.reconstruct(flight, case, edit_sigma=None)
        used = int(rec.residuals["used"].sum())
        assert rec.dof == used == flight.n_obs
        z = rec.residuals["normalized"][rec.residuals["used"]]
        prior = np.array([p.sigma for p in rec.params])
        est = np.array([not p.neglected for p in rec.params])
        np.testing.assert_allclose(rec.chi2, np.sum(z**2) + np.sum((rec.estimate[est] / prior[est]) ** 2),
                                   rtol=1e-12)


def test_sidak_level_gives_the_family_wise_rate():
    for alpha, n in ((0.01, 55), (0.05, 3), (0.01, 1)):
        lvl = adequacy.sidak_level(alpha, n)
        assert abs(1 - (1 - lvl) ** n - alpha) < 1e-12


def test_channel_statistics_on_constructed_residuals():
    alt = np.tile([1.0, -1.0], 50)
    c = adequacy.channel_statistics(alt)
    assert c["mean"] == 0.0 and abs(c["lag1"] - (-0.99)) < 1e-12        # 99 products of -1 over 100
    c = adequacy.channel_statistics(np.full(400, 0.3) + np.tile([1.0, -1.0], 200))
    assert abs(c["mean_stat"] - 0.3 * 20.0) < 1e-12


def test_fitted_moments_against_sampled_least_squares_residuals():
    """A linear fit with unit priors (x = argmin |J x - y|^2 + |x|^2) on
    smooth columns: the residuals' sum variance and expected lag-1 sum that
    fitted_moments gives from Q = J R^-1 (R from a QR of [J; I]) match 20 000
    sampled fits; the standardised statistics then have unit variance."""
    rng = np.random.default_rng(3)
    n, p = 60, 4
    t = np.linspace(0, 1, n)
    jac = np.column_stack([np.ones(n) * 3, 5 * t, 4 * t**2, np.sin(6 * t)])
    r = np.linalg.qr(np.vstack([jac, np.eye(p)]), mode="r")
    q = jac @ np.linalg.inv(r)
    var_sum, lag_sum = adequacy.fitted_moments(q)
    # the same moments from J and R without forming Q (what reconstruct computes): the
    # algebra of Q^T 1 = R^-T J^T 1 and Q_i . Q_i+1 = J_i P J_i+1^T, P = (R^T R)^-1
    np.testing.assert_allclose(adequacy.fitted_moments_from_rows(jac, r), (var_sum, lag_sum), rtol=1e-12)
    x_true = rng.normal(size=(20000, p))
    y = x_true @ jac.T + rng.normal(size=(20000, n))
    a = np.vstack([jac, np.eye(p)])
    x_hat = np.linalg.lstsq(a, np.hstack([y, np.zeros((20000, p))]).T, rcond=None)[0].T
    e = y - x_hat @ jac.T
    assert abs(np.var(e.sum(axis=1)) / var_sum - 1) < 0.03            # sampling sd ~1 %
    assert abs(np.mean(np.sum(e[:, :-1] * e[:, 1:], axis=1)) - lag_sum) < 0.15   # sd 0.055
    st = np.array([[c["mean_stat"], c["lag1_stat"]] for c in
                   (adequacy.channel_statistics(z, (var_sum, lag_sum)) for z in e[:4000])])
    np.testing.assert_allclose(st.std(axis=0), [1.0, 1.0], atol=0.08)
    assert np.all(np.abs(st.mean(axis=0)) < 0.06)


def test_false_alarm_rate_on_white_residuals():
    """Residual sets of 27 channels of 300 white points with chi-square on the
    right dof: the fraction flagged matches the stated family-wise 1 %
    (1 500 sets: binomial sd 0.26 %)."""
    rng = np.random.default_rng(5)
    n_sets, flagged = 1500, 0
    for _ in range(n_sets):
        chans = [((s, k), rng.normal(size=300)) for s in range(1, 10) for k in ("range", "azimuth", "elevation")]
        chi2 = float(sum(np.sum(z**2) for _, z in chans))
        flagged += bool(adequacy.run_tests(chi2, 27 * 300, chans, 0.01)["flags"])
    assert 0.004 < flagged / n_sets < 0.018


def test_every_bias_model_passes_and_pruned_model_is_flagged(flight):
    ok = reconstruct.reconstruct(flight, "reconstruction")
    assert ok.adequacy["flags"] == [] and ok.adequacy["p_value"] > 1e-3
    bad = reconstruct.reconstruct(flight, "reconstruction_report")
    assert bad.adequacy["flags"]
    assert all(f["suggest_code"] is not None for f in bad.adequacy["flags"])


def test_suggestion_names_the_missing_bias_and_its_chi_square_drop(nom):
    """One large bias (Bermuda FPQ-6 azimuth, 703, 6 prior sigmas) on a
    flight otherwise free of tracking biases, estimated with the report's
    model (which lacks 703): a flag on station 7 azimuth suggests 703, and the
    predicted chi-square reduction matches the full nonlinear refit with 703
    added within 5 %."""
    case = get_case("reconstruction")
    errors = {c: 0.0 for c in case.tracking}
    errors[703] = 6 * 0.3e-3
    fl = simulate.simulate(seed=32, nom=nom, errors=errors)
    rep = get_case("reconstruction_report")
    rec = reconstruct.reconstruct(fl, rep, edit_sigma=None)
    flags = [f for f in rec.adequacy["flags"] if f["station"] == 7 and f["observable"] == "azimuth"]
    assert flags and flags[0]["test"] == "mean" and flags[0]["suggest_code"] == 703
    refit = reconstruct.reconstruct(fl, replace(rep, name="plus_703", tracking=rep.tracking + (703,)),
                                    edit_sigma=None)
    drop = rec.chi2 - refit.chi2
    assert abs(flags[0]["chi2_reduction"] - drop) < 0.05 * drop, (flags[0]["chi2_reduction"], drop)
    # the refit recovers the bias; its channel's mean test now weighs the bias the fit took up
    # against its prior, and a 6-sigma bias is (rightly) still outside what the prior allows
    i = [p.id for p in refit.params].index(703)
    assert abs(refit.estimate[i] - errors[703]) < 3 * refit.sigma[i]
    assert refit.adequacy["p_value"] > 1e-3


def test_cli_reports_model_adequacy_and_strict_exits_1(tmp_path):
    f = tmp_path / "flight.h5"
    assert cli.main(["simulate", "--seed", "33", "--out", str(f), "--quiet"]) == 0
    assert cli.main(["reconstruct", str(f), "--out", str(tmp_path / "ok"), "--strict", "--quiet"]) == 0
    ma = json.loads((tmp_path / "ok" / "reconstruction.json").read_text())["model_adequacy"]
    assert ma["flags"] == [] and ma["false_alarm_rate"] == 0.01 and 0 < ma["p_value"] <= 1
    code = cli.main(["reconstruct", str(f), "--out", str(tmp_path / "bad"), "--case", "reconstruction_report",
                     "--strict", "--quiet"])
    assert code == 1
    out = json.loads((tmp_path / "bad" / "reconstruction.json").read_text())
    assert out["model_adequacy"]["flags"]
    assert {"station", "observable", "test", "statistic", "suggest"} <= set(out["model_adequacy"]["flags"][0])
    assert len(out["parameters"]) == 53 and all(p["reason"] for p in out["parameters"])
    assert "Model adequacy" in (tmp_path / "bad" / "report.html").read_text()


def _integrate_piecewise_constant(t, dv):
    """Position of a point mass driven by each interval's mean acceleration (no gravity)."""
    x, v = np.zeros(3), np.zeros(3)
    out = [x.copy()]
    for k in range(dv.shape[0]):
        h = t[k + 1] - t[k]
        a = dv[k] / h
        x = x + v * h + 0.5 * a * h * h
        v = v + a * h
        out.append(x.copy())
    return np.array(out)


def test_piecewise_constant_offset_against_closed_form_integration():
    """a(t) = a0 + j t + c t^2 integrated exactly: the piecewise-constant
    position minus the exact one is the predicted offset (h^2/12)(a(t) - a(0))
    for a linear a to round-off, and for a curved one to the next order."""
    t = np.arange(0.0, 60.0001, 0.1)
    a0, j = np.array([2.0, 9.0, 0.1]), np.array([0.05, 0.2, -0.01])
    for c in (np.zeros(3), np.array([1e-3, -2e-3, 5e-4])):
        def vel(s):
            return a0 * s + j * s**2 / 2 + c * s**3 / 3

        def pos(s):
            return a0 * s**2 / 2 + j * s**3 / 6 + c * s**4 / 12
        dv = np.array([vel(t[k + 1]) - vel(t[k]) for k in range(t.size - 1)])
        err = _integrate_piecewise_constant(t, dv) - np.array([pos(s) for s in t])
        pred = piecewise_constant_offset_m(t, dv)
        tol = 1e-7 if not c.any() else 2e-3 * np.abs(err).max()     # 1e-7: round-off of 16 km
        np.testing.assert_allclose(pred, err, rtol=0, atol=tol)
