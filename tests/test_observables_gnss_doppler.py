"""Range rate (two-way Doppler) and GNSS position / velocity fixes: values against
independent references (pymap3d and the independent WGS-84 frame of tests/independent,
analytic cases) and analytic partials against central differences with physical steps
(1 m, 1 mm/s) at seeded points of the nominal ascent.
"""
from __future__ import annotations

import numpy as np
import pymap3d
import pytest

from independent import wgs84 as iw
from pfep_graph.data import nominal
from pfep_graph.data.report_tables import load_stations
from pfep_graph.physics.constants import DEG_RAD
from pfep_graph.physics.observables import (
    FIX_KINDS,
    OBSERVABLES,
    Site,
    observe,
    observe_fix,
    whitening,
)

STEPS = np.array([1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3])     # 1 m, 1 mm/s


@pytest.fixture(scope="module")
def nom():
    return nominal.load()


def _indep_frame(frame):
    return iw.LaunchFrame(frame.lat_rad / DEG_RAD, frame.lon_rad / DEG_RAD, frame.h_m,
                          frame.azimuth_rad / DEG_RAD)


def _indep_ecef(frame, t_s, x_li):
    """ECEF position and Earth-relative velocity of li states, by the independent frame."""
    f = _indep_frame(frame)
    r_eci = x_li[:, :3] @ f.eci_R_li.T
    v_eci = x_li[:, 3:] @ f.eci_R_li.T
    rot = iw.ecef_R_eci(t_s)                                   # (N, 3, 3)
    r_e = np.einsum("nij,nj->ni", rot, r_eci)
    v_e = np.einsum("nij,nj->ni", rot, v_eci - np.cross(f.omega_eci_rad_s, r_eci))
    return r_e, v_e


def test_observable_names():
    assert OBSERVABLES == ("range", "azimuth", "elevation", "range_rate", "gnss_position",
                           "gnss_velocity")


def test_gnss_fix_values_against_independent_frame(nom):
    """gnss_position / gnss_velocity equal the ECEF position and Earth-relative velocity
    computed by the independent frame (pymap3d axes, its own Earth rotation): 1e-6 m,
    1e-9 m/s."""
    k = np.arange(100, nom.t_s.size, 700)
    t, x = nom.t_s[k], nom.x_li[k]
    r_e, v_e = _indep_ecef(nom.frame, t, x)
    pos = observe_fix("gnss_position", t, x, nom.frame, jacobians=False).y
    vel = observe_fix("gnss_velocity", t, x, nom.frame, jacobians=False).y
    np.testing.assert_allclose(pos, r_e, rtol=0, atol=1e-6)
    np.testing.assert_allclose(vel, v_e, rtol=0, atol=1e-9)


def test_vehicle_at_rest_on_the_pad_analytic():
    """A vehicle standing on the pad (turning with the Earth): the position fix is the
    pad's ECEF position (pymap3d), the velocity fix is zero and the range rate from any
    station is zero at every time -- the station's inertial velocity is in the model (a
    range rate that ignored it would read up to omega * baseline ~ 10 m/s here)."""
    from pfep_graph.physics.frames import LaunchFrame

    fr = LaunchFrame(28.5 * DEG_RAD, -80.6 * DEG_RAD, 20.0, 72.0 * DEG_RAD)
    t = np.array([0.0, 100.0, 400.0, 1000.0])
    # on the pad: inertial state rotates with the Earth about the pole
    r_pad_ecef = np.array(pymap3d.geodetic2ecef(28.5, -80.6, 20.0))
    x = np.zeros((t.size, 6))
    for i, ti in enumerate(t):
        li_R_ecef = fr.li_R_ecef(ti)
        x[i, :3] = li_R_ecef @ r_pad_ecef
        x[i, 3:] = np.cross(fr.omega_li_rad_s, x[i, :3])
    pos = observe_fix("gnss_position", t, x, fr, jacobians=False).y
    vel = observe_fix("gnss_velocity", t, x, fr, jacobians=False).y
    np.testing.assert_allclose(pos, np.broadcast_to(r_pad_ecef, pos.shape), atol=1e-6)
    np.testing.assert_allclose(vel, 0.0, atol=1e-9)
    for st in load_stations():
        rr = observe("range_rate", t, x, Site(st.lat_rad, st.lon_rad, st.h_m), fr,
                     jacobians=False).y
        np.testing.assert_allclose(rr, 0.0, atol=1e-9)
        # an inertial-only range rate (station frozen in inertial space) is far from 0
        d = x[:, :3] - fr.li_R_ecef(0.0) @ np.array(pymap3d.geodetic2ecef(
            st.lat_rad, st.lon_rad, st.h_m, deg=False))
        naive = np.sum(d * x[:, 3:], axis=1) / np.linalg.norm(d, axis=1)
        assert np.abs(naive[1:]).max() > 1.0


def test_range_rate_against_pymap3d_range(nom):
    """Range rate equals the time derivative of pymap3d's slant range (ecef2aer on the
    independent frame's ECEF track), central difference over +-0.1 s (curvature term
    rho''' h^2 / 6 < 2e-3 m/s)."""
    k = np.arange(1001, 5600, 450)
    for st in load_stations()[::3]:
        site = Site(st.lat_rad, st.lon_rad, st.h_m)

        def rng(kk):
            r_e, _ = _indep_ecef(nom.frame, nom.t_s[kk], nom.x_li[kk])
            return pymap3d.ecef2aer(r_e[:, 0], r_e[:, 1], r_e[:, 2], st.lat_rad, st.lon_rad,
                                    st.h_m, deg=False)[2]

        num = (rng(k + 1) - rng(k - 1)) / (nom.t_s[k + 1] - nom.t_s[k - 1])
        rr = observe("range_rate", nom.t_s[k], nom.x_li[k], site, nom.frame, jacobians=False).y
        np.testing.assert_allclose(rr, num, rtol=0, atol=2e-3)


@pytest.mark.parametrize("kind", FIX_KINDS)
def test_fix_partials_against_central_differences(nom, kind):
    """H of a fix (with a receiver bias applied) equals central differences with 1 m /
    1 mm/s steps at seeded points; the bias partial is the identity (1 m / 1 mm/s steps).
    Linear in r, v for a given t: tolerance 1e-9 of the row norm."""
    rng = np.random.default_rng(5)
    k = np.sort(rng.choice(np.arange(10, nom.t_s.size - 10), 6, replace=False))
    t = nom.t_s[k]
    x = nom.x_li[k] + rng.normal(0, [300, 300, 300, 3, 3, 3], (k.size, 6))
    b = rng.normal(0, 5.0, 3)
    ob = observe_fix(kind, t, x, nom.frame, bias=b)
    f = lambda xx, bb: observe_fix(kind, t, xx, nom.frame, bias=bb, jacobians=False).y
    for j in range(6):
        xp, xm = x.copy(), x.copy()
        xp[:, j] += STEPS[j]
        xm[:, j] -= STEPS[j]
        col = (f(xp, b) - f(xm, b)) / (2 * STEPS[j])
        np.testing.assert_allclose(ob.h[:, :, j], col, rtol=0, atol=1e-9 * max(1.0, np.abs(col).max()))
    for j in range(3):
        step = 1.0 if kind == "gnss_position" else 1e-3
        bp, bm = b.copy(), b.copy()
        bp[j] += step
        bm[j] -= step
        col = (f(x, bp) - f(x, bm)) / (2 * step)
        np.testing.assert_allclose(ob.g_bias[:, :, j], col, atol=1e-6)


def test_fix_clock_partial_is_time_derivative(nom):
    """A receiver time-tag error dt: the position fix's clock partial equals the central
    difference of the fix over the nominal's +-0.1 s samples (1e-3 relative, the
    curvature term), and the velocity fix's (given the acceleration) too."""
    k = np.arange(1001, 5600, 500)
    t = nom.t_s[k]
    pos = observe_fix("gnss_position", t, nom.x_li[k], nom.frame)
    f = lambda kind, kk: observe_fix(kind, nom.t_s[kk], nom.x_li[kk], nom.frame, jacobians=False).y
    dt = (nom.t_s[k + 1] - nom.t_s[k - 1])[:, None]
    num = (f("gnss_position", k + 1) - f("gnss_position", k - 1)) / dt
    np.testing.assert_allclose(pos.g_clock, num, rtol=0, atol=1e-3 * np.abs(num).max())
    # the nominal's inertial acceleration from its own velocity samples (central difference)
    acc = (nom.x_li[k + 1, 3:] - nom.x_li[k - 1, 3:]) / dt
    vel = observe_fix("gnss_velocity", t, nom.x_li[k], nom.frame, accel_li_m_s2=acc)
    num_v = (f("gnss_velocity", k + 1) - f("gnss_velocity", k - 1)) / dt
    np.testing.assert_allclose(vel.g_clock, num_v, rtol=0, atol=2e-3 * np.abs(num_v).max())
    with pytest.raises(ValueError, match="needs accel_li_m_s2"):
        observe_fix("gnss_velocity", t, nom.x_li[k], nom.frame, clock_s=1e-3)


def test_fix_with_clock_error_partials(nom):
    """With a nonzero clock error the position fix's H (y + v_e dt) still matches central
    differences (1 m / 1 m/s: the fix is linear in the state at a given time, and a 1 mm/s
    step would move y by 5e-5 m, near the round-off of a 6e6 m coordinate)."""
    k = np.array([2000, 4000])
    t, x = nom.t_s[k], nom.x_li[k].copy()
    ob = observe_fix("gnss_position", t, x, nom.frame, clock_s=0.05)
    for j in range(6):
        xp, xm = x.copy(), x.copy()
        xp[:, j] += 1.0
        xm[:, j] -= 1.0
        col = (observe_fix("gnss_position", t, xp, nom.frame, clock_s=0.05, jacobians=False).y
               - observe_fix("gnss_position", t, xm, nom.frame, clock_s=0.05, jacobians=False).y) \
            / 2.0
        np.testing.assert_allclose(ob.h[:, :, j], col, atol=1e-8)


def test_observe_forwards_fix_kinds(nom):
    k = np.array([3000])
    a = observe("gnss_velocity", nom.t_s[k], nom.x_li[k], None, nom.frame)
    b = observe_fix("gnss_velocity", nom.t_s[k], nom.x_li[k], nom.frame)
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.h, b.h)


def test_whitening_against_dense_inverse():
    """W C W^T = I, and W^T W = C^-1 (dense inverse), for random SPD covariances; a
    non-positive-definite or asymmetric one is refused naming the fix."""
    rng = np.random.default_rng(2)
    a = rng.normal(size=(5, 3, 3))
    c = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(3)
    w = whitening(c)
    np.testing.assert_allclose(w @ c @ np.swapaxes(w, 1, 2), np.broadcast_to(np.eye(3), c.shape),
                               atol=1e-10)
    np.testing.assert_allclose(np.swapaxes(w, 1, 2) @ w, np.linalg.inv(c), rtol=1e-9, atol=1e-9)
    bad = c.copy()
    bad[3] = -np.eye(3)
    with pytest.raises(ValueError, match="fix covariance 3 is not positive definite"):
        whitening(bad)
    bad = c.copy()
    bad[1, 0, 1] += 1.0
    with pytest.raises(ValueError, match="fix covariance 1 is not symmetric"):
        whitening(bad)


def test_range_rate_clock_partial_is_time_derivative(nom):
    """With the vehicle's acceleration given, the clock partial of range rate equals the
    central difference of range rate over the nominal's +-0.1 s samples (2e-3 relative: the
    curvature term and the acceleration's own central difference)."""
    st = load_stations()[3]
    site = Site(st.lat_rad, st.lon_rad, st.h_m)
    k = np.arange(1501, 5000, 400)
    dt = (nom.t_s[k + 1] - nom.t_s[k - 1])
    acc = (nom.x_li[k + 1, 3:] - nom.x_li[k - 1, 3:]) / dt[:, None]
    ob = observe("range_rate", nom.t_s[k], nom.x_li[k], site, nom.frame, accel_li_m_s2=acc)
    f = lambda kk: observe("range_rate", nom.t_s[kk], nom.x_li[kk], site, nom.frame, jacobians=False).y
    num = (f(k + 1) - f(k - 1)) / dt
    np.testing.assert_allclose(ob.g_clock, num, rtol=0, atol=2e-3 * np.abs(num).max())
