"""Range rate and GNSS fixes through both estimators: the covariance analysis of a small
case with stations that report range rate and a GNSS receiver (position and velocity fixes
with full ECEF covariances and receiver biases) gives the same final covariance from the
factor graph and the sequential filter (1e-9); the public-factor graph linearises to the
vectorised one; the whitened rows carry the information of the fix covariance (dense
inverse).
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import pytest

from pfep_graph.data import nominal
from pfep_graph.data.report_tables import Station, station_by_number
from pfep_graph.errors import CaseError
from pfep_graph.estimation import graph, linearize, sequential
from pfep_graph.model.cases import Case
from pfep_graph.model.gnss import GnssReceiver, fix_covariance_ecef
from test_graph import _split, assert_cov_equal

RR_SIGMA_M_S = 0.02
RR_BIAS_M_S = 0.01


@dataclass(frozen=True)
class DopplerRadar:
    """A bundled radar that also reports range rate (a mission's station would)."""

    base: Station
    observables: tuple = ("range", "azimuth", "elevation", "range_rate")
    number: int = 0              # 0: the bundled radar's; another: a station of the user's network

    def __post_init__(self):
        if self.number == 0:
            object.__setattr__(self, "number", self.base.number)

    def __getattr__(self, name):
        return getattr(self.base, name)

    def random_sigma(self, kind):
        if kind == "range_rate":
            return RR_SIGMA_M_S
        return {"range": self.base.random_range_m, "azimuth": self.base.random_az_rad,
                "elevation": self.base.random_el_rad}[kind]

    def bias_sigma(self, et):
        return RR_BIAS_M_S if et == 2 else self.base.bias_sigma(et)


@pytest.fixture(scope="module")
def nom():
    return nominal.load()


RECEIVER = GnssReceiver(20, "GNSS-1", "vehicle receiver", rate_hz=0.1,
                        sigma_position_enu_m=(4.0, 3.0, 8.0), sigma_velocity_enu_m_s=(0.05, 0.04, 0.1),
                        bias_position_sigma_m=2.0, bias_velocity_sigma_m_s=0.02)


@pytest.fixture(scope="module")
def small(nom):
    case = Case("small_new_obs", guidance=(1, 2, 4, 10, 17, 18),
                tracking=(101, 102, 107, 108, 201, 203, 204),
                stations=(1, 2), observables=("range", "azimuth", "elevation", "range_rate"))
    # station 12: a radar of the user's network (at station 9's site) reporting range rate only
    stations = (DopplerRadar(station_by_number(1)),
                DopplerRadar(station_by_number(2), ("range", "azimuth", "elevation")),
                DopplerRadar(station_by_number(9), ("range_rate",), number=12))
    ep = list(range(0, 5660, 100)) + [5660]
    return linearize.build(case, nom, epochs=ep, stations=stations, receivers=(RECEIVER,))


def test_small_case_has_the_new_observables(small):
    kinds = set(small.obs_kind)
    assert {"range_rate", "gnss_position", "gnss_velocity"} <= kinds
    # station 12 reports range rate only, the bundled station 2 range, azimuth, elevation
    assert set(k for k, s in zip(small.obs_kind, small.obs_station) if s == 12) == {"range_rate"}
    assert set(k for k, s in zip(small.obs_kind, small.obs_station) if s == 2) == {"range", "azimuth",
                                                                                   "elevation"}
    assert [p.id for p in small.tracking][-6:] == [2019, 2020, 2021, 2022, 2023, 2024]
    # the range-rate rows have velocity columns
    rr = np.array([k == "range_rate" for k in small.obs_kind])
    assert np.abs(small.obs_h[rr, 3:]).max() > 0.1


def test_graph_equals_filter_with_range_rate_and_gnss(small):
    """Final joint covariance (state, platform sources, radar and receiver biases): graph
    and filter agree to 1e-9 (relative sigmas, absolute correlations)."""
    sol = graph.solve_covariance(small, keep_graph=False)
    res = sequential.run(small)
    assert_cov_equal(sol.full_covariance(), res.p_final, rel=1e-9, corr=1e-9)


def test_public_factors_linearise_to_the_vectorised_graph(nom, small):
    """The graph of public factors (radar_factor for range rate, gnss_factor with the 3 x 3
    covariance) has the information matrix of the vectorised graph's whitened rows (1e-9)."""
    lay = graph.KeyLayout(small)
    lg = graph.build_linear_graph(small, lay)
    nlg, vals = graph.build_nonlinear_graph(small, nom, lay)
    o = gtsam.Ordering()
    for k in graph.ordering_keys(small, lay):
        o.push_back(k)
    h1 = _split(lg.gfg)[0].augmentedHessian(o)
    h2 = _split(nlg.linearize(vals))[0].augmentedHessian(o)
    d = np.sqrt(np.maximum(np.diag(h1), 1e-300))
    assert np.max(np.abs(h1 - h2) / np.outer(d, d)) < 1e-9


def test_whitened_rows_carry_the_fix_information(nom, small):
    """For each fix, the sum over its three whitened rows of h^T h equals H^T C^-1 H with
    C from the sigma model and a dense inverse (1e-9 relative)."""
    from pfep_graph.physics.observables import observe_fix

    idx = [m for m in range(small.obs_t.size) if small.obs_kind[m] == "gnss_position"][:9]
    for m0 in idx[::3]:
        rows = small.obs_h[m0:m0 + 3]
        k = int(small.epoch_sample[small.obs_epoch[m0]])
        c = fix_covariance_ecef(nom.r_ecef_m[k], RECEIVER.sigma_position_enu_m)[0]
        h = observe_fix("gnss_position", nom.t_s[k:k + 1], nom.x_li[k:k + 1], nom.frame).h[0]
        ref = h.T @ np.linalg.inv(c) @ h
        np.testing.assert_allclose(rows.T @ rows, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_fix_covariance_is_enu_sigma_model(nom):
    """The ECEF covariance has the ENU sigmas along the local axes (pymap3d's ENU)."""
    import pymap3d

    k = 3000
    c = fix_covariance_ecef(nom.r_ecef_m[k], (4.0, 3.0, 8.0))[0]
    lat, lon, _ = pymap3d.ecef2geodetic(*nom.r_ecef_m[k], deg=False)
    for i, sig in enumerate((4.0, 3.0, 8.0)):
        e = np.zeros(3)
        e[i] = 1.0
        u = np.array(pymap3d.enu2uvw(*e, lat, lon, deg=False))
        assert u @ c @ u == pytest.approx(sig**2, rel=1e-9)


def test_receiver_number_must_not_be_a_station(nom):
    case = Case("clash", guidance=(1,), tracking=(101,), stations=(1,))
    with pytest.raises(CaseError, match=r"number\(s\) \[1\] name both a station and a GNSS receiver"):
        linearize.build(case, nom, epochs=[0, 100, 5660],
                        receivers=(GnssReceiver(1, "GNSS-1"),))


def test_range_rate_needs_a_station_sigma(nom):
    """Table 5-2 has no range-rate sigma: a case asking for range rate from the bundled
    radars is refused naming the case and the observable."""
    case = Case("rr_bundled", guidance=(1,), tracking=(), stations=(1,),
                observables=("range", "range_rate"))
    with pytest.raises(CaseError, match="rr_bundled.*range_rate"):
        linearize.build(case, nom, epochs=list(range(0, 5660, 500)) + [5660])


def test_filtered_history_equals_filter_with_new_observables(small):
    """The graph cut at every epoch (forward GTSAM eliminations) equals the filter's P(t_k)
    at every epoch of the small case with range rate and GNSS fixes (1e-9)."""
    sol = graph.solve_covariance(small)
    res = sequential.run(small, store_all=True)
    filt = sol.filtered_history(output_epochs=range(small.n_epochs))
    for k in range(1, small.n_epochs):
        assert_cov_equal(filt.p_full[k], res.p_epochs[k], rel=1e-9, corr=1e-9)
