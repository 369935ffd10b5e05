"""Radar tracking model, report (2-15) to (2-17) and (2-25).

A station at geodetic (lat, lon, h) rotates with the Earth. Its true
location differs from the catalogue by the location errors ``w_loc`` =
(north, east, up) displacements in metres (the report's latitude,
longitude and altitude errors, Table 5-2 in feet); the radar is levelled and
referenced to north at its true location, so a location error moves both the
origin and the axes of its east-north-up frame. A measurement is::

    y(t) = f(x(t + dt_clock), station) + b + q

with b the additive measurement bias of that observable, dt_clock the
station clock (time-tag) error and q white noise.

Observables (``KINDS``): range, range rate, azimuth (from north toward
east), elevation and their rates, in the station's ENU frame; topocentric
right ascension and declination and their rates in the inertial equatorial
frame ``ei`` (right ascension counted from the Greenwich meridian at
liftoff plus ``gmst0_rad``); direction cosines l = e / range, m = n / range
and their rates.

All partials are analytic: H = df/dx (1 x 6, launch-inertial state), G on
the station location (1 x 3), the clock (1) and the bias (1). Rates follow
from the gradient and Hessian of the position-type observable:
f_dot = grad f . p_dot and d f_dot / dp = Hess f p_dot.

``range_rate`` is the instantaneous two-way Doppler observable: the time
derivative of the range with the station fixed on the rotating Earth, so the
station's inertial velocity omega x r_s is in it (the line-of-sight rate is
the vehicle's Earth-relative velocity projected on the line of sight); its
partials have position and velocity columns.

GNSS fixes (``FIX_KINDS``, :func:`observe_fix`) are 3-vectors from a
receiver on the vehicle: ``gnss_position`` the ECEF position (m),
``gnss_velocity`` the ECEF (Earth-relative) velocity (m/s), each with an
optional receiver bias (ECEF, added) and time-tag error. A fix with its 3 x 3
covariance C enters the estimators as three whitened scalar rows
(:func:`whitening`: W C W^T = I), so the sequential filter and the factor
graph process it through the same scalar-observation machinery.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frames import (
    OMEGA_EI_RAD_S,
    LaunchFrame,
    ei_R_ecef,
    enu_R_ecef,
    geodetic_to_ecef,
    meridian_radius_m,
    prime_vertical_radius_m,
)

# kind -> (tracking error-type code, base observable, is_rate)
KINDS = {
    "range": (1, "range", False),
    "range_rate": (2, "range", True),
    "azimuth": (3, "azimuth", False),
    "elevation": (4, "elevation", False),
    "azimuth_rate": (5, "azimuth", True),
    "elevation_rate": (6, "elevation", True),
    # extensions beyond the Appendix A code list (codes 11-18)
    "right_ascension": (11, "ra", False),
    "declination": (12, "dec", False),
    "right_ascension_rate": (13, "ra", True),
    "declination_rate": (14, "dec", True),
    "dircos_l": (15, "l", False),
    "dircos_m": (16, "m", False),
    "dircos_l_rate": (17, "l", True),
    "dircos_m_rate": (18, "m", True),
}
KIND_OF_TYPE = {v[0]: k for k, v in KINDS.items()}
# GNSS fixes (3-vectors, ECEF) and the error types of their receiver biases (x, y, z)
FIX_KINDS = ("gnss_position", "gnss_velocity")
FIX_BIAS_TYPES = {"gnss_position": (19, 20, 21), "gnss_velocity": (22, 23, 24)}
FIX_UNITS = {"gnss_position": "m", "gnss_velocity": "m/s"}
# the observables a station or receiver can report (docs/schemas.md, flight v2)
OBSERVABLES = ("range", "azimuth", "elevation", "range_rate") + FIX_KINDS
# error type of the measurement bias of each scalar observable (Appendix A codes)
BIAS_TYPE = {k: v[0] for k, v in KINDS.items()}
ANGLE_KINDS = ("azimuth", "right_ascension")   # residuals wrapped to (-pi, pi]
KIND_UNITS = {"range": "m", "range_rate": "m/s", "azimuth": "rad", "elevation": "rad",
              "azimuth_rate": "rad/s", "elevation_rate": "rad/s", "right_ascension": "rad",
              "declination": "rad", "right_ascension_rate": "rad/s", "declination_rate": "rad/s",
              "dircos_l": "-", "dircos_m": "-", "dircos_l_rate": "1/s", "dircos_m_rate": "1/s"}


def wrap_angle(x):
    """Wrap angles (rad) into (-pi, pi]."""
    return -np.mod(-np.asarray(x) + np.pi, 2.0 * np.pi) + np.pi


@dataclass(frozen=True)
class Site:
    """Catalogue position of a radar (geodetic, WGS-84)."""

    lat_rad: float
    lon_rad: float
    h_m: float


# ---------------------------------------------------------------------------
# value, gradient and Hessian of the position-type observables of p (M, 3)
# ---------------------------------------------------------------------------
def _ggh_range(p):
    rho = np.linalg.norm(p, axis=-1)
    u = p / rho[:, None]
    hess = (np.eye(3)[None] - u[:, :, None] * u[:, None, :]) / rho[:, None, None]
    return rho, u, hess


def _ggh_atan2(p, ia, ib):
    """atan2(p[ia], p[ib]) (azimuth: a = east, b = north; RA: a = y, b = x)."""
    a, b = p[:, ia], p[:, ib]
    s2 = a * a + b * b
    val = np.arctan2(a, b)
    g = np.zeros_like(p)
    g[:, ia] = b / s2
    g[:, ib] = -a / s2
    h = np.zeros(p.shape + (3,))
    s4 = s2 * s2
    h[:, ia, ia] = -2.0 * a * b / s4
    h[:, ib, ib] = 2.0 * a * b / s4
    h[:, ia, ib] = h[:, ib, ia] = (a * a - b * b) / s4
    return val, g, h


def _ggh_elev(p, iv):
    """atan2(p[iv], horizontal norm) (elevation: iv = up; declination: iv = z)."""
    w = p[:, iv]
    hvec = p.copy()
    hvec[:, iv] = 0.0
    s = np.linalg.norm(hvec, axis=-1)
    rho2 = np.sum(p * p, axis=-1)
    val = np.arctan2(w, s)
    zhat = np.zeros_like(p)
    zhat[:, iv] = 1.0
    a = -w / (rho2 * s)
    b = s / rho2
    g = a[:, None] * hvec + b[:, None] * zhat
    grad_a = (-zhat / (rho2 * s)[:, None] + (2.0 * w / (rho2 * rho2 * s))[:, None] * p
              + (w / (rho2 * s**3))[:, None] * hvec)
    grad_b = hvec / (s * rho2)[:, None] - (2.0 * s / (rho2 * rho2))[:, None] * p
    ph = np.ones(3)
    ph[iv] = 0.0
    h = (hvec[:, :, None] * grad_a[:, None, :] + a[:, None, None] * np.diag(ph)[None]
         + zhat[:, :, None] * grad_b[:, None, :])
    return val, g, h


def _ggh_dircos(p, i):
    """p[i] / |p| (direction cosine along axis i)."""
    rho2 = np.sum(p * p, axis=-1)
    rho = np.sqrt(rho2)
    val = p[:, i] / rho
    ei = np.zeros(3)
    ei[i] = 1.0
    g = ei[None] / rho[:, None] - p[:, i:i + 1] * p / (rho2 * rho)[:, None]
    r3 = (rho2 * rho)[:, None, None]
    pi = p[:, i][:, None, None]
    h = (-(ei[None, :, None] * p[:, None, :]) - (p[:, :, None] * ei[None, None, :]) - pi * np.eye(3)[None]) / r3 \
        + 3.0 * pi * p[:, :, None] * p[:, None, :] / (r3 * rho2[:, None, None])
    return val, g, h


_BASE = {
    "range": lambda p: _ggh_range(p),
    "azimuth": lambda p: _ggh_atan2(p, 0, 1),
    "elevation": lambda p: _ggh_elev(p, 2),
    "ra": lambda p: _ggh_atan2(p, 1, 0),
    "dec": lambda p: _ggh_elev(p, 2),
    "l": lambda p: _ggh_dircos(p, 0),
    "m": lambda p: _ggh_dircos(p, 1),
}
_INERTIAL_BASES = ("ra", "dec")


@dataclass
class Observation:
    """Values and partials of M scalar observations of one kind.

    ``y`` (M,) model value (bias included); ``h`` (M, 6) d y / d x_li;
    ``g_loc`` (M, 3) d y / d (north, east, up) location errors (m);
    ``g_clock`` (M,) d y / d dt_clock (s); the bias partial is 1.
    """

    y: np.ndarray
    h: np.ndarray
    g_loc: np.ndarray
    g_clock: np.ndarray


def _times_and_states(t_s, x_li):
    """``t_s`` as (M,) and ``x_li`` as (M, 6), checked once at the public entries."""
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    x = np.atleast_2d(np.asarray(x_li, dtype=float))
    if x.shape != (t.size, 6):
        raise ValueError(f"x_li must have shape ({t.size}, 6) to match t_s, got {x.shape}")
    return t, x


def _vehicle_ecef(t, x, frame: LaunchFrame, ecef_R_li=None):
    """``ecef_R_li`` (M, 3, 3), the vehicle's ECEF position and Earth-relative
    velocity (M, 3) from the launch-inertial state x (M, 6) at times t."""
    if ecef_R_li is None:
        ecef_R_li = np.swapaxes(frame.li_R_ecef(t), -1, -2)    # (M,3,3)
    r_e = np.einsum("mij,mj->mi", ecef_R_li, x[:, :3])
    v_e = np.einsum("mij,mj->mi", ecef_R_li, x[:, 3:]) - np.cross(OMEGA_EI_RAD_S, r_e)
    return ecef_R_li, r_e, v_e


def _true_site(site: Site, loc_err_m, m: int):
    """True geodetic latitude, longitude and height (each (M,)) of a station
    whose catalogue position is displaced by ``loc_err_m`` (north, east, up in
    m), and the catalogue radii (M + h) and (N + h) cos(lat) of that conversion."""
    lat, lon, h = site.lat_rad, site.lon_rad, site.h_m
    m_rad = float(meridian_radius_m(lat)) + h
    n_rad = (float(prime_vertical_radius_m(lat)) + h) * np.cos(lat)
    if loc_err_m is not None:
        le = np.broadcast_to(np.asarray(loc_err_m, dtype=float), (m, 3))
        lat_t = lat + le[:, 0] / m_rad
        lon_t = lon + le[:, 1] / n_rad
        h_t = h + le[:, 2]
    else:
        lat_t = np.full(m, lat)
        lon_t = np.full(m, lon)
        h_t = np.full(m, h)
    return lat_t, lon_t, h_t, m_rad, n_rad


def _line_of_sight(base: str, t, gmst0_rad: float, a_enu, d_e, v_e):
    """``obs_R_ecef`` (M, 3, 3) of the observable's frame (the station's ENU, or
    the inertial equatorial frame for RA / dec), and the line of sight p and its
    rate p_dot (M, 3) in it."""
    if base in _INERTIAL_BASES:
        rot = ei_R_ecef(t)
        if gmst0_rad:
            c, s = np.cos(gmst0_rad), np.sin(gmst0_rad)
            rz = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
            rot = rz @ rot
        obs_R_ecef = rot
        p = np.einsum("mij,mj->mi", rot, d_e)
        pd = np.einsum("mij,mj->mi", rot, v_e + np.cross(OMEGA_EI_RAD_S, d_e))
    else:
        obs_R_ecef = a_enu
        p = np.einsum("mij,mj->mi", a_enu, d_e)
        pd = np.einsum("mij,mj->mi", a_enu, v_e)
    return obs_R_ecef, p, pd


def _time_derivative(base: str, is_rate: bool, grad, hess_pd, pd, accel_li_m_s2, ecef_R_li,
                     obs_R_ecef, r_e, v_e, d_e):
    """d y / dt of the observable (for the clock partial); None for a rate
    observable without the vehicle's acceleration."""
    if is_rate:
        if accel_li_m_s2 is None:
            ydot = None
        else:
            a_li = np.atleast_2d(np.asarray(accel_li_m_s2, dtype=float))
            w = OMEGA_EI_RAD_S
            a_e = (np.einsum("mij,mj->mi", ecef_R_li, a_li) - 2.0 * np.cross(w, v_e)
                   - np.cross(w, np.cross(w, r_e)))
            if base in _INERTIAL_BASES:
                pdd = np.einsum("mij,mj->mi", obs_R_ecef,
                                a_e + 2.0 * np.cross(w, v_e) + np.cross(w, np.cross(w, d_e)))
            else:
                pdd = np.einsum("mij,mj->mi", obs_R_ecef, a_e)
            ydot = np.sum(hess_pd * pd, axis=-1) + np.sum(grad * pdd, axis=-1)
    else:
        ydot = np.sum(grad * pd, axis=-1)
    return ydot


def _state_maps(base: str, obs_R_ecef, ecef_R_li):
    """d p / d r, d p_dot / d r, d p_dot / d v (each (M, 3, 3)): the same for every
    observable of one frame (topocentric or inertial) at the same rows."""
    m_p_r = np.einsum("mij,mjk->mik", obs_R_ecef, ecef_R_li)          # dp/dr
    if base in _INERTIAL_BASES:
        m_pd_r = np.zeros_like(m_p_r)                                   # inertial relative velocity
        m_pd_v = m_p_r
    else:
        wx = np.array([[0.0, -OMEGA_EI_RAD_S[2], 0.0], [OMEGA_EI_RAD_S[2], 0.0, 0.0],
                       [0.0, 0.0, 0.0]])
        m_pd_r = -np.einsum("mij,jk,mkl->mil", obs_R_ecef, wx, ecef_R_li, optimize=True)
        m_pd_v = m_p_r
    return m_p_r, m_pd_r, m_pd_v


def _state_partials(maps, dy_dp, dy_dpd):
    """H = d y / d x_li (M, 6) from the partials on p and p_dot (``maps``: :func:`_state_maps`)."""
    m_p_r, m_pd_r, m_pd_v = maps
    h_r = np.einsum("mi,mij->mj", dy_dp, m_p_r) + np.einsum("mi,mij->mj", dy_dpd, m_pd_r)
    h_v = np.einsum("mi,mij->mj", dy_dpd, m_pd_v)
    return np.hstack([h_r, h_v])


def _location_maps(base: str, lat_t, h_t, m_rad, n_rad, a_enu, obs_R_ecef, p, pd):
    """d p / d (north, east, up) and d p_dot / d (north, east, up) (each (M, 3, 3)),
    the same for every observable of one frame at the same rows. The origin moves
    by (n, e, u) and, for topocentric observables, the ENU axes turn with
    latitude and longitude."""
    # d r_s / d(n, e, u), exact at the true location: d r/d lat = (M + h) n,
    # d r/d lon = (N + h) cos(lat) e, d r/d h = u (rows of a_enu are e, n, u)
    f_n = (meridian_radius_m(lat_t) + h_t) / m_rad
    f_e = (prime_vertical_radius_m(lat_t) + h_t) * np.cos(lat_t) / n_rad
    dr_s = np.stack([f_n[:, None] * a_enu[:, 1], f_e[:, None] * a_enu[:, 0], a_enu[:, 2]], axis=1)
    dp_dloc = -np.einsum("mij,mkj->mik", obs_R_ecef, dr_s)                     # (M, 3, 3)
    dpd_dloc = np.zeros_like(dp_dloc)
    if base in _INERTIAL_BASES:
        w = OMEGA_EI_RAD_S
        dpd_dloc = -np.einsum("mij,mkj->mik", obs_R_ecef, np.cross(w, dr_s))
    else:
        sl = np.sin(lat_t)[:, None]
        cl = np.cos(lat_t)[:, None]
        for vec, out in ((p, dp_dloc), (pd, dpd_dloc)):
            e_, n_, u_ = vec[:, 0:1], vec[:, 1:2], vec[:, 2:3]
            d_lat = np.hstack([np.zeros_like(e_), -u_, n_]) / m_rad
            d_lon = np.hstack([sl * n_ - cl * u_, -sl * e_, cl * e_]) / n_rad
            out[:, :, 0] += d_lat
            out[:, :, 1] += d_lon
    return dp_dloc, dpd_dloc


class StationGeometry:
    """The station-vehicle geometry of M rows (one station, its true location, the
    vehicle's states at the rows' times): what every observable of that station at
    those rows shares. Line of sight and partial maps are formed on first use, per
    frame (topocentric or inertial). :func:`observe` takes it (``geometry``) to
    compute several observables of a station without repeating it."""

    def __init__(self, t_s, x_li, site: Site, frame: LaunchFrame, loc_err_m=None, ecef_R_li=None,
                 gmst0_rad: float = 0.0):
        t, x = _times_and_states(t_s, x_li)
        self.t, self.gmst0_rad = t, gmst0_rad
        self.ecef_R_li, self.r_e, self.v_e = _vehicle_ecef(t, x, frame, ecef_R_li)
        self.lat_t, self.lon_t, self.h_t, self.m_rad, self.n_rad = _true_site(site, loc_err_m, t.size)
        r_s = geodetic_to_ecef(self.lat_t, self.lon_t, self.h_t)               # (M,3)
        self.a_enu = enu_R_ecef(self.lat_t, self.lon_t)                        # (M,3,3)
        self.d_e = self.r_e - r_s
        self._memo = {}

    def _get(self, what: str, base: str):
        key = (what, base in _INERTIAL_BASES)
        if key not in self._memo:
            if what == "sight":
                val = _line_of_sight(base, self.t, self.gmst0_rad, self.a_enu, self.d_e, self.v_e)
            elif what == "state":
                val = _state_maps(base, self.sight(base)[0], self.ecef_R_li)
            else:
                obs_R_ecef, p, pd = self.sight(base)
                val = _location_maps(base, self.lat_t, self.h_t, self.m_rad, self.n_rad, self.a_enu,
                                     obs_R_ecef, p, pd)
            self._memo[key] = val
        return self._memo[key]

    def sight(self, base: str):
        """(obs_R_ecef, p, p_dot) of :func:`_line_of_sight` for observables of ``base``."""
        return self._get("sight", base)

    def state_maps(self, base: str):
        return self._get("state", base)

    def location_maps(self, base: str):
        return self._get("location", base)


def _location_partials(maps, dy_dp, dy_dpd):
    """G = d y / d (north, east, up) location errors (M, 3) (``maps``: :func:`_location_maps`)."""
    dp_dloc, dpd_dloc = maps
    return np.einsum("mi,mij->mj", dy_dp, dp_dloc) + np.einsum("mi,mij->mj", dy_dpd, dpd_dloc)


def observe(kind: str, t_s, x_li, site: Site, frame: LaunchFrame, loc_err_m=None,
            bias=None, clock_s=None, accel_li_m_s2=None, gmst0_rad: float = 0.0,
            jacobians: bool = True, ecef_R_li=None, geometry: StationGeometry | None = None
            ) -> Observation:
    """Model value and partials of observations of ``kind`` from one station.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`; a GNSS kind (:data:`FIX_KINDS`) goes to :func:`observe_fix`.
    t_s : array_like, shape (M,)
        Observation times (s from liftoff).
    x_li : array_like, shape (M, 6)
        Vehicle state (position m, inertial velocity m/s) in launch-inertial.
    site : Site
        Catalogue station position.
    frame : LaunchFrame
        Launch-inertial frame definition.
    loc_err_m : array_like, shape (3,) or (M, 3), optional
        True minus catalogue station position as (north, east, up) in m.
    bias : float or array_like (M,), optional
        Additive measurement bias (unit of the observable).
    clock_s : float or array_like (M,), optional
        Station clock error: the observation tagged t is taken at t + dt.
        Applied to first order (f + f_dot dt), as the linearised model does.
    accel_li_m_s2 : array_like, shape (M, 3), optional
        Vehicle acceleration in li; for the clock partial of rate observables.
    gmst0_rad : float
        Right ascension of the Greenwich meridian at liftoff.
    ecef_R_li : array_like, shape (M, 3, 3), optional
        The rotation li -> ECEF at ``t_s``, if known.
    geometry : StationGeometry, optional
        The geometry of these rows (the same ``t_s``, ``x_li``, ``site``,
        ``loc_err_m``, ``ecef_R_li`` and ``gmst0_rad``), shared by several
        observables of the station; given, it replaces those arguments.
    """
    if kind in FIX_KINDS:
        return observe_fix(kind, t_s, x_li, frame, bias, clock_s, accel_li_m_s2, jacobians, ecef_R_li)
    if kind not in KINDS:
        raise ValueError(f"unknown observable {kind!r}; choose one of {', '.join((*KINDS, *FIX_KINDS))}")
    _, base, is_rate = KINDS[kind]
    geo = (geometry if geometry is not None
           else StationGeometry(t_s, x_li, site, frame, loc_err_m, ecef_R_li, gmst0_rad))
    m = geo.t.size
    ecef_R_li, r_e, v_e, d_e = geo.ecef_R_li, geo.r_e, geo.v_e, geo.d_e
    obs_R_ecef, p, pd = geo.sight(base)
    val, grad, hess = _BASE[base](p)
    hess_pd = np.einsum("mij,mj->mi", hess, pd)
    if is_rate:
        y = np.sum(grad * pd, axis=-1)
        dy_dp = hess_pd
        dy_dpd = grad
    else:
        y = val
        dy_dp = grad
        dy_dpd = np.zeros_like(grad)
    ydot = _time_derivative(base, is_rate, grad, hess_pd, pd, accel_li_m_s2, ecef_R_li, obs_R_ecef,
                            r_e, v_e, d_e)
    if clock_s is not None:
        if ydot is None:
            raise ValueError(f"a clock error on {kind} needs accel_li_m_s2")
        dt = np.broadcast_to(np.asarray(clock_s, dtype=float), (m,))
        y = y + ydot * dt
        if jacobians:
            if is_rate:
                raise ValueError(f"partials of {kind} with a nonzero clock error need third "
                                 "derivatives; linearise at zero clock error")
            # d(f_dot dt)/dp = dt Hess f p_dot, d(f_dot dt)/dp_dot = dt grad f
            dy_dp = dy_dp + dt[:, None] * hess_pd
            dy_dpd = dy_dpd + dt[:, None] * grad
    if bias is not None:
        y = y + np.broadcast_to(np.asarray(bias, dtype=float), (m,))
    if kind in ANGLE_KINDS:
        y = np.mod(y, 2.0 * np.pi)
    if not jacobians:
        return Observation(y=y, h=None, g_loc=None, g_clock=ydot)
    hmat = _state_partials(geo.state_maps(base), dy_dp, dy_dpd)
    g_loc = _location_partials(geo.location_maps(base), dy_dp, dy_dpd)
    return Observation(y=y, h=hmat, g_loc=g_loc, g_clock=ydot)


@dataclass
class FixObservation:
    """Values and partials of M GNSS fixes (3-vectors, ECEF).

    ``y`` (M, 3) model value (bias included); ``h`` (M, 3, 6) d y / d x_li;
    ``g_bias`` (M, 3, 3) d y / d receiver bias (the identity); ``g_clock``
    (M, 3) d y / d dt_clock (s), None for a velocity fix without the
    vehicle's acceleration.
    """

    y: np.ndarray
    h: np.ndarray
    g_bias: np.ndarray
    g_clock: np.ndarray


def observe_fix(kind: str, t_s, x_li, frame: LaunchFrame, bias=None, clock_s=None,
                accel_li_m_s2=None, jacobians: bool = True, ecef_R_li=None) -> FixObservation:
    """Model value and partials of GNSS fixes of ``kind`` (a receiver on the vehicle).

    Parameters
    ----------
    kind : str
        ``"gnss_position"`` (ECEF position, m) or ``"gnss_velocity"`` (ECEF
        velocity relative to the rotating Earth, m/s).
    t_s : array_like, shape (M,)
        Fix times (s from liftoff).
    x_li : array_like, shape (M, 6)
        Vehicle state (position m, inertial velocity m/s) in launch-inertial.
    frame : LaunchFrame
        Launch-inertial frame definition.
    bias : array_like, shape (3,) or (M, 3), optional
        Receiver bias in ECEF (m or m/s), added to the fix.
    clock_s : float or array_like (M,), optional
        Receiver time-tag error: the fix tagged t is the state at t + dt, to
        first order (y + y_dot dt).
    accel_li_m_s2 : array_like, shape (M, 3), optional
        Vehicle acceleration (gravity + thrust) in li: the clock partial of a
        velocity fix.
    ecef_R_li : array_like, shape (M, 3, 3), optional
        The rotation li -> ECEF at ``t_s``, if known.

    Returns
    -------
    FixObservation
    """
    if kind not in FIX_KINDS:
        raise ValueError(f"unknown GNSS fix kind {kind!r}; choose one of {', '.join(FIX_KINDS)}")
    t, x = _times_and_states(t_s, x_li)
    m = t.size
    rot, r_e, v_e = _vehicle_ecef(t, x, frame, ecef_R_li)
    w = OMEGA_EI_RAD_S
    wx = np.array([[0.0, -w[2], 0.0], [w[2], 0.0, 0.0], [0.0, 0.0, 0.0]])
    h = np.zeros((m, 3, 6))
    if kind == "gnss_position":
        y = r_e
        ydot = v_e
        h[:, :, :3] = rot
    else:
        y = v_e
        h[:, :, :3] = -np.einsum("ij,mjk->mik", wx, rot)
        h[:, :, 3:] = rot
        ydot = None
        if accel_li_m_s2 is not None:
            a_li = np.atleast_2d(np.asarray(accel_li_m_s2, dtype=float))
            ydot = (np.einsum("mij,mj->mi", rot, a_li) - 2.0 * np.cross(w, v_e)
                    - np.cross(w, np.cross(w, r_e)))
    if clock_s is not None:
        if ydot is None:
            raise ValueError(f"a clock error on {kind} needs accel_li_m_s2")
        dt = np.broadcast_to(np.asarray(clock_s, dtype=float), (m,))
        y = y + ydot * dt[:, None]
        if jacobians:
            if kind == "gnss_velocity":
                raise ValueError("partials of gnss_velocity with a nonzero clock error need the "
                                 "acceleration's partials; linearise at zero clock error")
            # d(v_e dt)/d x = dt (d v_e / d x), the velocity fix's rows
            h[:, :, :3] += dt[:, None, None] * -np.einsum("ij,mjk->mik", wx, rot)
            h[:, :, 3:] += dt[:, None, None] * rot
    if bias is not None:
        y = y + np.broadcast_to(np.asarray(bias, dtype=float), (m, 3))
    if not jacobians:
        return FixObservation(y=y, h=None, g_bias=None, g_clock=ydot)
    return FixObservation(y=y, h=h, g_bias=np.broadcast_to(np.eye(3), (m, 3, 3)).copy(), g_clock=ydot)


def whitening(cov) -> np.ndarray:
    """Whitening matrices W (M, 3, 3) of fix covariances ``cov`` (M, 3, 3):
    W = L^-1 with cov = L L^T (lower Cholesky), so W cov W^T = I.

    Raises ValueError naming the first fix whose covariance is not symmetric
    positive definite.
    """
    c = np.asarray(cov, dtype=float)
    if c.ndim == 2:
        c = c[None]
    if c.shape[1:] != (3, 3):
        raise ValueError(f"fix covariances must have shape (M, 3, 3), got {c.shape}")
    asym = np.abs(c - np.swapaxes(c, 1, 2)).max(axis=(1, 2)) > 1e-9 * np.abs(c).max(axis=(1, 2))
    if np.any(asym):
        raise ValueError(f"fix covariance {int(np.argmax(asym))} is not symmetric")
    try:
        low = np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        ev = np.linalg.eigvalsh(c).min(axis=1)
        raise ValueError(f"fix covariance {int(np.argmax(ev <= 0))} is not positive definite "
                         f"(smallest eigenvalue {ev.min():.3g})") from None
    return np.linalg.inv(low)


def visible(t_s, x_li, site: Site, frame: LaunchFrame, mask_rad: float, max_range_m: float):
    """Boolean (M,): elevation above the mask and range within the limit."""
    el = observe("elevation", t_s, x_li, site, frame, jacobians=False).y
    rng = observe("range", t_s, x_li, site, frame, jacobians=False).y
    return (el > mask_rad) & (rng < max_range_m)
