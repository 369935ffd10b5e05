"""Saturn V-class nominal ascent generator (3-DOF point mass, launch-inertial).

The report's trajectory tape is lost (TR-DA1569 Section 4); this module
builds a comparable one from public Saturn V facts
(docs/references.md, "Saturn V stage model" and "Saturn V steering"):

* three stages: S-IC 5 then 4 F-1 engines (sea-level thrust reduced by the
  ambient pressure on the nozzle exit), S-II 5 then 4 J-2, S-IVB one J-2,
  with the mass drops of that stage model and solid ullage motors firing in
  the two staging coasts [A];
* WGS-84 + J2 gravity, a rotating US76 atmosphere with Mach-dependent drag;
* steering in the fixed launch plane: vertical rise to 13 s, the Apollo
  pre-IGM tilt polynomial (NASSP presettings) to tilt arrest at 147 s, hold,
  then a linear-tangent law from 204.1 s whose two constants are solved by
  shooting for the IGM parking-orbit targets (r = R_T, gamma = 0 at V = V_T);
  attitude commands change at no more than 1 deg/s (the LVDC rate limit);
* yaw steering that cancels the aerodynamic force normal to the launch plane,
  so the sensed (non-gravitational) acceleration stays in the platform's
  X-Y plane, as the report's Fig. 4-3 shows (tiny cross-range acceleration).

Everything is in the launch-inertial frame ``li`` (see :mod:`frames`). The
integrator is RK4 on a 0.1 s grid whose points include every event time, so
no step straddles a discontinuity. The inner loop is plain Python floats:
about 0.5 s for a whole ascent.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .atmosphere import us76
from .constants import (
    DEG_RAD,
    EARTH_J2,
    G0_M_S2,
    WGS84_A_M,
    WGS84_E2,
    WGS84_GM_M3_S2,
)
from .frames import LaunchFrame

# --- vehicle (docs/references.md, "Saturn V stage model"; [A] values marked) -
F1_THRUST_VAC_N = 7.811e6          # per engine, vacuum
F1_EXIT_AREA_M2 = 10.435           # nozzle exit area, per engine
DRAG_AREA_M2 = 79.5                # 10.06 m diameter reference area
# Mach -> drag coefficient, generic large launcher [A]
CD_TABLE = ((0.0, 0.30), (0.6, 0.30), (0.8, 0.32), (0.95, 0.42), (1.05, 0.50),
            (1.2, 0.52), (1.5, 0.48), (2.0, 0.40), (3.0, 0.32), (4.0, 0.28),
            (6.0, 0.25))
DRAG_TOP_M = 150e3                 # above this geometric height drag is omitted


@dataclass(frozen=True)
class Phase:
    """A propulsion phase: [t_start, t_end) with thrust and mass flow."""

    name: str
    t_start_s: float
    t_end_s: float
    n_f1: int = 0                  # number of F-1 engines (pressure-dependent thrust)
    thrust_n: float = 0.0          # vacuum thrust of the other engines
    mdot_kg_s: float = 0.0


def default_phases(t_sivb_cutoff_s: float = 1.0e9):
    """The stage model (docs/references.md, "Saturn V stage model") plus ullage motors [A]."""
    return (
        Phase("S-IC 5 x F-1", 0.0, 135.2, n_f1=5, mdot_kg_s=13100.0),
        Phase("S-IC 4 x F-1", 135.2, 161.6, n_f1=4, mdot_kg_s=10480.0),
        # S-II solid ullage motors: 8 x ~101 kN [A]
        Phase("S-II ullage", 161.6, 164.0, thrust_n=8.1e5, mdot_kg_s=350.0),
        Phase("S-II 5 x J-2", 164.0, 460.6, thrust_n=5.085e6, mdot_kg_s=1224.138),
        Phase("S-II 4 x J-2", 460.6, 548.2, thrust_n=3.758e6, mdot_kg_s=890.212),
        # S-IVB solid ullage motors: 2 x 15 kN [A]
        Phase("S-IVB ullage", 548.2, 552.2, thrust_n=3.0e4, mdot_kg_s=11.6),
        Phase("S-IVB 1 x J-2", 552.2, t_sivb_cutoff_s, thrust_n=9.006e5, mdot_kg_s=215.229),
    )


DEFAULT_DROPS = ((162.3, 163000.0, "S-IC separation"),
                 (193.0, 4000.0, "S-II aft interstage jettison"),
                 (198.0, 4000.0, "launch escape tower jettison"),
                 (549.2, 42650.0, "S-II/S-IVB separation"))

# Pre-IGM tilt polynomials (NASSP LVDC presettings, "Apollo 9"); degrees,
# negative toward downrange; segment breaks at 33.6, 68.6, 95.6 s.
TILT_BREAKS_S = (33.6, 68.6, 95.6)
TILT_COEFFS = (
    (3.19840, -0.544236, 0.0351605, -0.00116379, 0.000011386),
    (-10.9607, 0.946620, -0.0294206, 0.000207717, -0.000000439036),
    (78.7826, -2.83749, 0.0289710, -0.000178363, 0.000000463029),
    (69.9191, -2.007490, 0.0105367, -0.0000233163, 0.0000000136702),
)
ATTITUDE_RATE_LIMIT_DEG_S = 1.0


@dataclass(frozen=True)
class AscentConfig:
    """Everything that defines the nominal ascent.

    Angles in degrees at this boundary (they are documented settings).
    ``igm_a`` and ``igm_b_per_s`` are the linear-tangent constants; they are
    solved by :func:`solve_guidance` for the targets below.
    """

    pad_lat_deg: float = 28.6082888        # LC-39A (NASSP presetting)
    pad_lon_deg: float = -80.6041140
    pad_h_m: float = 0.0
    azimuth_deg: float = 95.0
    m0_kg: float = 2.87e6                  # liftoff mass [A]
    dt_s: float = 0.1
    t_end_s: float = 565.985               # report Appendix A end condition
    t_vertical_s: float = 13.0
    t_tilt_arrest_s: float = 147.0
    t_igm_s: float = 204.1
    phi_t_deg: float = 22.0                # linear-tangent reference rotation
    igm_a: float = 1.08144
    igm_b_per_s: float = 2.33064e-3
    target_r_m: float = 6563366.0          # IGM presettings (NASSP)
    target_v_m_s: float = 7793.0429
    target_gamma_deg: float = 0.0
    phases: tuple = field(default_factory=default_phases)
    drops: tuple = DEFAULT_DROPS
    drag_area_m2: float = DRAG_AREA_M2     # drag reference area (another vehicle: its own)

    @property
    def frame(self) -> LaunchFrame:
        return LaunchFrame(self.pad_lat_deg * DEG_RAD, self.pad_lon_deg * DEG_RAD,
                           self.pad_h_m, self.azimuth_deg * DEG_RAD)

    def event_times(self):
        """All times where the model changes (on the integration grid)."""
        ts = {self.t_vertical_s, self.t_tilt_arrest_s, self.t_igm_s, *TILT_BREAKS_S}
        for ph in self.phases:
            ts.add(ph.t_start_s)
        for t, _, _ in self.drops:
            ts.add(t)
        return sorted(t for t in ts if 0.0 < t < 1e8)


# ---------------------------------------------------------------------------
# steering
# ---------------------------------------------------------------------------
def _poly(c, t):
    return c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * c[4])))


def _tilt_raw_deg(t):
    """Pre-IGM tilt (deg from vertical toward downrange) without blending."""
    seg = 0
    for b in TILT_BREAKS_S:
        if t >= b:
            seg += 1
    return max(0.0, -_poly(TILT_COEFFS[seg], t))


def _blend(t, t_break, jump_deg):
    """Rate-limited removal of a command step of ``jump_deg`` at ``t_break``."""
    if jump_deg == 0.0 or t < t_break:
        return 0.0
    tau = abs(jump_deg) / ATTITUDE_RATE_LIMIT_DEG_S
    return jump_deg * max(0.0, 1.0 - (t - t_break) / tau)


class Steering:
    """Commanded thrust angle chi(t) from the launch vertical toward downrange."""

    def __init__(self, cfg: AscentConfig):
        self.cfg = cfg
        self.chi_hold_deg = _tilt_raw_deg(cfg.t_tilt_arrest_s - 1e-9)
        # steps in the command at each break, removed at the rate limit
        self._jumps = []
        for b in TILT_BREAKS_S:
            before = -_poly(TILT_COEFFS[TILT_BREAKS_S.index(b)], b)
            after = -_poly(TILT_COEFFS[TILT_BREAKS_S.index(b) + 1], b)
            self._jumps.append((b, before - after))
        self._jump_vertical = 0.0 - _tilt_raw_deg(cfg.t_vertical_s)
        self._jump_igm = self.chi_hold_deg - self._chi_igm_deg(cfg.t_igm_s)

    def _chi_igm_deg(self, t):
        c = self.cfg
        beta = math.atan(c.igm_a - c.igm_b_per_s * (t - c.t_igm_s)) / DEG_RAD
        return 90.0 + c.phi_t_deg - beta

    def chi_deg(self, t):
        c = self.cfg
        if t < c.t_vertical_s:
            return 0.0
        if t < c.t_tilt_arrest_s:
            chi = _tilt_raw_deg(t) + _blend(t, c.t_vertical_s, self._jump_vertical)
            for b, j in self._jumps:
                chi += _blend(t, b, j)
            return max(0.0, chi)
        if t < c.t_igm_s:
            return self.chi_hold_deg
        return self._chi_igm_deg(t) + _blend(t, c.t_igm_s, self._jump_igm)


# ---------------------------------------------------------------------------
# dynamics (plain floats)
# ---------------------------------------------------------------------------
def _cd(mach):
    tab = CD_TABLE
    if mach <= tab[0][0]:
        return tab[0][1]
    for (m0, c0), (m1, c1) in zip(tab[:-1], tab[1:]):
        if mach <= m1:
            return c0 + (c1 - c0) * (mach - m0) / (m1 - m0)
    return tab[-1][1]


class _Model:
    """Right-hand side of the 3-DOF equations in li, plain floats."""

    def __init__(self, cfg: AscentConfig):
        self.cfg = cfg
        fr = cfg.frame
        self.pole = tuple(fr.pole_li)
        self.omega = tuple(fr.omega_li_rad_s)
        self.steer = Steering(cfg)
        self.phases = cfg.phases

    def phase_at(self, t):
        for ph in self.phases:
            if ph.t_start_s <= t < ph.t_end_s:
                return ph
        return None

    def accel_ng(self, t, r, v, m, ph):
        """Non-gravitational acceleration (m/s^2) in li and mass rate (kg/s)."""
        rx, ry, rz = r
        vx, vy, vz = v
        rn = math.sqrt(rx * rx + ry * ry + rz * rz)
        px, py, pz = self.pole
        sphi = (rx * px + ry * py + rz * pz) / rn
        # geodetic height approximated by the ellipsoid radius at the
        # geocentric latitude (error < 1 m below 150 km): atmosphere only
        r_ell = WGS84_A_M * math.sqrt((1.0 - WGS84_E2) / (1.0 - WGS84_E2 * (1.0 - sphi * sphi)))
        h = rn - r_ell
        dx = dy = dz = 0.0
        p_amb = 0.0
        if h < DRAG_TOP_M:
            _, p_amb, rho, a_snd = us76(h)
            wx, wy, wz = self.omega
            ux = vx - (wy * rz - wz * ry)
            uy = vy - (wz * rx - wx * rz)
            uz = vz - (wx * ry - wy * rx)
            vrel = math.sqrt(ux * ux + uy * uy + uz * uz)
            if vrel > 0.0:
                k = -0.5 * rho * vrel * _cd(vrel / a_snd) * self.cfg.drag_area_m2
                dx, dy, dz = k * ux, k * uy, k * uz
        thrust = 0.0
        mdot = 0.0
        if ph is not None:
            thrust = ph.thrust_n + ph.n_f1 * (F1_THRUST_VAC_N - p_amb * F1_EXIT_AREA_M2)
            mdot = ph.mdot_kg_s
        chi = self.steer.chi_deg(t) * DEG_RAD
        ax = dx
        ay = dy
        az = 0.0
        if thrust > 0.0:
            # yaw steering cancels the drag normal to the launch plane
            s_psi = max(-1.0, min(1.0, -dz / thrust))
            c_psi = math.sqrt(1.0 - s_psi * s_psi)
            ax += thrust * c_psi * math.sin(chi)
            ay += thrust * c_psi * math.cos(chi)
            az = dz + thrust * s_psi
        else:
            az = dz
        return (ax / m, ay / m, az / m), -mdot

    def gravity(self, r):
        rx, ry, rz = r
        px, py, pz = self.pole
        rn2 = rx * rx + ry * ry + rz * rz
        rn = math.sqrt(rn2)
        z = rx * px + ry * py + rz * pz
        q = 1.5 * EARTH_J2 * WGS84_A_M * WGS84_A_M / rn2
        c1 = 1.0 + q * (1.0 - 5.0 * z * z / rn2)
        mu3 = WGS84_GM_M3_S2 / (rn2 * rn)
        c2 = 2.0 * q * z
        return (-mu3 * (c1 * rx + c2 * px), -mu3 * (c1 * ry + c2 * py), -mu3 * (c1 * rz + c2 * pz))

    def deriv(self, t, y, ph):
        r = y[0:3]
        v = y[3:6]
        a, mdot = self.accel_ng(t, r, v, y[6], ph)
        g = self.gravity(r)
        return (v[0], v[1], v[2], g[0] + a[0], g[1] + a[1], g[2] + a[2], mdot,
                a[0], a[1], a[2])


def _rk4(model, t, y, h, ph):
    k1 = model.deriv(t, y, ph)
    y2 = tuple(yi + 0.5 * h * ki for yi, ki in zip(y, k1))
    k2 = model.deriv(t + 0.5 * h, y2, ph)
    y3 = tuple(yi + 0.5 * h * ki for yi, ki in zip(y, k2))
    k3 = model.deriv(t + 0.5 * h, y3, ph)
    y4 = tuple(yi + h * ki for yi, ki in zip(y, k3))
    k4 = model.deriv(t + h, y4, ph)
    return tuple(yi + h / 6.0 * (a + 2.0 * b + 2.0 * c + d)
                 for yi, a, b, c, d in zip(y, k1, k2, k3, k4))


@dataclass
class RawAscent:
    """Output of the continuous-model integration on a time grid.

    ``t_s`` (N+1,), ``r_li_m`` and ``v_li_m_s`` (N+1, 3), ``mass_kg`` (N+1,),
    ``vs_li_m_s`` (N+1, 3) the integrated sensed (non-gravitational) velocity
    on the ideal platform axes, ``a_pi_m_s2`` (N+1, 3) the instantaneous
    non-gravitational acceleration at the grid points (right limits at
    events), and the cutoff time when the integration reached V_T.
    """

    t_s: np.ndarray
    r_li_m: np.ndarray
    v_li_m_s: np.ndarray
    mass_kg: np.ndarray
    vs_li_m_s: np.ndarray
    a_pi_m_s2: np.ndarray
    t_cutoff_s: float | None = None


def time_grid(cfg: AscentConfig, t_end_s: float):
    """Grid 0, dt, 2 dt, ... with ``t_end_s`` as the last point.

    Every event time of the model lies on the grid (they are multiples of
    0.1 s), so no RK4 step straddles a discontinuity.
    """
    n = int(math.floor(t_end_s / cfg.dt_s + 1e-9))
    grid = [round(k * cfg.dt_s, 10) for k in range(n + 1)]
    if t_end_s - grid[-1] > 1e-9:
        grid.append(t_end_s)
    for te in cfg.event_times():
        if te < t_end_s and abs(te / cfg.dt_s - round(te / cfg.dt_s)) > 1e-9:
            raise ValueError(f"event time {te} s is not on the {cfg.dt_s} s grid; "
                             "choose event times that are multiples of dt_s")
    return np.array(grid)


def integrate(cfg: AscentConfig, t_end_s: float | None = None, to_cutoff: bool = False):
    """Integrate the continuous model from liftoff.

    With ``to_cutoff`` the S-IVB burns until the inertial speed reaches
    ``cfg.target_v_m_s`` (last step shortened by a secant search) and the
    result ends at cutoff; otherwise it ends at ``t_end_s`` (default
    ``cfg.t_end_s``).
    """
    model = _Model(cfg)
    fr = cfg.frame
    r0 = fr.r_pad_li_m
    v0 = np.cross(fr.omega_li_rad_s, r0)
    y = (*r0, *v0, cfg.m0_kg, 0.0, 0.0, 0.0)
    t_stop = 2000.0 if to_cutoff else (cfg.t_end_s if t_end_s is None else t_end_s)
    grid = time_grid(cfg, t_stop)
    drops = {round(t, 6): dm for t, dm, _ in cfg.drops}
    ts, ys, acc = [0.0], [y], []
    t_cut = None
    for t0, t1 in zip(grid[:-1], grid[1:]):
        h = t1 - t0
        ph = model.phase_at(t0 + 0.5 * h)
        a_now, _ = model.accel_ng(t0, y[0:3], y[3:6], y[6], model.phase_at(t0))
        acc.append(a_now)
        y_new = _rk4(model, t0, y, h, ph)
        if to_cutoff and ph is not None and ph is cfg.phases[-1]:
            speed = math.sqrt(sum(c * c for c in y_new[3:6]))
            if speed >= cfg.target_v_m_s:
                # secant search for the cutoff inside this step
                lo, hi = 0.0, h
                s_lo = math.sqrt(sum(c * c for c in y[3:6]))
                s_hi = speed
                for _ in range(30):
                    hm = lo + (hi - lo) * (cfg.target_v_m_s - s_lo) / (s_hi - s_lo)
                    ym = _rk4(model, t0, y, hm, ph)
                    sm = math.sqrt(sum(c * c for c in ym[3:6]))
                    if abs(sm - cfg.target_v_m_s) < 1e-9:
                        break
                    if sm < cfg.target_v_m_s:
                        lo, s_lo = hm, sm
                    else:
                        hi, s_hi = hm, sm
                y_new = ym
                t1 = t0 + hm
                t_cut = t1
        dm = drops.get(round(t1, 6))
        if dm:
            y_new = (*y_new[0:6], y_new[6] - dm, *y_new[7:10])
        ts.append(t1)
        ys.append(y_new)
        y = y_new
        if t_cut is not None:
            break
    ph_end = model.phase_at(ts[-1] - 1e-9)
    a_end, _ = model.accel_ng(ts[-1], y[0:3], y[3:6], y[6], ph_end)
    acc.append(a_end)
    arr = np.array(ys)
    return RawAscent(t_s=np.array(ts), r_li_m=arr[:, 0:3], v_li_m_s=arr[:, 3:6],
                     mass_kg=arr[:, 6], vs_li_m_s=arr[:, 7:10],
                     a_pi_m_s2=np.array(acc), t_cutoff_s=t_cut)


def cutoff_residuals(cfg: AscentConfig):
    """Targeting residuals at S-IVB cutoff: (r - R_T) in km, gamma in deg."""
    raw = integrate(cfg, to_cutoff=True)
    if raw.t_cutoff_s is None:
        raise RuntimeError("the S-IVB never reached the target speed")
    r = raw.r_li_m[-1]
    v = raw.v_li_m_s[-1]
    gamma = math.asin(float(r @ v) / (np.linalg.norm(r) * np.linalg.norm(v))) / DEG_RAD
    return np.array([(np.linalg.norm(r) - cfg.target_r_m) / 1000.0,
                     gamma - cfg.target_gamma_deg]), raw


def solve_guidance(cfg: AscentConfig, tol: float = 1e-10, max_iter: int = 25, log=None):
    """Solve the linear-tangent constants (A, B) by Newton shooting.

    Returns a new :class:`AscentConfig`. Residuals are the cutoff radius
    error (km) and flight-path angle (deg); the Jacobian is by forward
    differences (steps 1e-5 in A and 1e-8 /s in B).
    """
    x = np.array([cfg.igm_a, cfg.igm_b_per_s])
    steps = np.array([1e-5, 1e-8])
    for it in range(max_iter):
        c = replace(cfg, igm_a=float(x[0]), igm_b_per_s=float(x[1]))
        res, _ = cutoff_residuals(c)
        if log:
            log(f"  shooting iteration {it}: A={x[0]:.8f} B={x[1]:.10e} "
                f"dr={res[0]:+.3e} km dgamma={res[1]:+.3e} deg")
        if np.all(np.abs(res) < tol):
            return c
        jac = np.zeros((2, 2))
        for j in range(2):
            xp = x.copy()
            xp[j] += steps[j]
            rp, _ = cutoff_residuals(replace(cfg, igm_a=float(xp[0]), igm_b_per_s=float(xp[1])))
            jac[:, j] = (rp - res) / steps[j]
        x = x - np.linalg.solve(jac, res)
    raise RuntimeError(f"guidance shooting did not converge in {max_iter} iterations "
                       f"(residuals {res})")


G0 = G0_M_S2
