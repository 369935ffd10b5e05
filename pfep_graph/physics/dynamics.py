"""Vehicle dynamics driven by platform telemetry, and its exact linearisation.

Equation of motion in the launch-inertial frame (report 2-7)::

    r'' = G(r) + a_s(t) - delta_a(e, t)

``a_s`` is the telemetered sensed acceleration on the platform axes, held
constant over each telemetry interval at ``dv_k / h_k`` (the platform sends
velocity increments), and ``delta_a = S(t) e`` the platform error (2-8).

One RK4 step per telemetry interval (0.1 s) propagates the state. The same
step applied to the variational equations (2-13), (2-14)::

    Psi'   = A(t) Psi,               A = [[0, I], [F(r), 0]]
    Theta' = A(t) Theta + [0; -S(t)]

with F evaluated at the RK4 stage points gives the transition Phi and the
sensitivity Phi_u that are the *exact* derivatives of the discrete step (an
explicit Runge-Kutta map differentiated stage by stage is the same scheme
applied to the variational system). The factor graph's Jacobians and the
sequential filter's Phi_e (2-24) are these matrices: one physics, two
estimators.

Telemetry noise (optional, zero by default as in the report): a white
acceleration error of power spectral density ``psd`` (m^2/s^3) per axis, a
velocity random walk, adds per interval Q = psd [[h^3/3, h^2/2], [h^2/2, h]]
(x) I3 (the gravity gradient's effect inside one interval, of relative size
|F| h^2 ~ 1e-8, is neglected).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gravity import gravity, gravity_gradient
from .platform import ALL_PROGRAMS, THRESHOLD_MAGNITUDE_M_S2, sensitivity, spin_axis_accel_sq


@dataclass(frozen=True)
class Telemetry:
    """Platform telemetry on a time grid (the flight's own or the nominal).

    Attributes
    ----------
    t_s : ndarray, shape (N+1,)
        Grid times (s from liftoff), strictly increasing.
    dv_pi_m_s : ndarray, shape (N, 3)
        Sensed velocity increment over each interval, ideal platform axes.
    """

    t_s: np.ndarray
    dv_pi_m_s: np.ndarray

    @property
    def h_s(self) -> np.ndarray:
        return np.diff(self.t_s)

    @property
    def a_pi_m_s2(self) -> np.ndarray:
        """Mean sensed acceleration of each interval, (N, 3)."""
        return self.dv_pi_m_s / self.h_s[:, None]

    @property
    def int_a_m_s(self) -> np.ndarray:
        """Integral of a_pi from liftoff to each grid time, (N+1, 3)."""
        return np.vstack([np.zeros(3), np.cumsum(self.dv_pi_m_s, axis=0)])

    @property
    def int_s2_m2_s3(self) -> np.ndarray:
        """Integral of the squared spin-axis accelerations, (N+1, 3)."""
        inc = spin_axis_accel_sq(self.a_pi_m_s2) * self.h_s[:, None]
        return np.vstack([np.zeros(3), np.cumsum(inc, axis=0)])

    def interval_inputs(self, idx=None) -> "IntervalInputs":
        """Per-interval inputs for :func:`rk4_step` (all or selected intervals)."""
        sl = slice(None) if idx is None else idx
        return IntervalInputs(t0_s=self.t_s[:-1][sl], h_s=self.h_s[sl],
                              a_pi_m_s2=self.a_pi_m_s2[sl], int_a0_m_s=self.int_a_m_s[:-1][sl],
                              int_s2_0=self.int_s2_m2_s3[:-1][sl])


@dataclass(frozen=True)
class IntervalInputs:
    """Inputs of a batch of M telemetry intervals (arrays with leading M)."""

    t0_s: np.ndarray
    h_s: np.ndarray
    a_pi_m_s2: np.ndarray
    int_a0_m_s: np.ndarray
    int_s2_0: np.ndarray

    def stage_sensitivity(self, frac, programs, threshold_m_s2):
        """S at t0 + frac*h for every interval, shape (M, 3, d)."""
        dt = frac * self.h_s
        t = self.t0_s + dt
        ia = self.int_a0_m_s + self.a_pi_m_s2 * dt[:, None]
        is2 = self.int_s2_0 + spin_axis_accel_sq(self.a_pi_m_s2) * dt[:, None]
        return sensitivity(t, self.a_pi_m_s2, ia, is2, programs, threshold_m_s2)


_RK4_STAGES = (0.0, 0.5, 0.5, 1.0)       # stage times as fractions of the interval
_RK4_COEF = (0.0, 0.5, 0.5, 1.0)         # stage increments (classical RK4)


def _stage_sensitivities(inp: IntervalInputs, programs, threshold_m_s2, coef_scale, m: int, d: int):
    """S at the stage points {0, 0.5, 1} of every interval, (M, 3, d) each,
    times the coefficient scale."""
    s_cache = {}
    for frac in (0.0, 0.5, 1.0):
        s_cache[frac] = (inp.stage_sensitivity(frac, programs, threshold_m_s2)
                         if d else np.zeros((m, 3, 0)))
        if coef_scale is not None and d:
            s_cache[frac] = s_cache[frac] * np.asarray(coef_scale, dtype=float)
    return s_cache


def _rk4_states(x0, h, pole, accel):
    """The four stage states (M, 6) and the state x1 at the end of the step;
    ``accel(frac)`` is the corrected sensed acceleration at stage time frac."""
    ks = []
    xs = []
    xi = x0
    for n, frac in enumerate(_RK4_STAGES):
        if n > 0:
            xi = x0 + _RK4_COEF[n] * h * ks[-1]
        xs.append(xi)
        k = np.empty_like(x0)
        k[:, :3] = xi[:, 3:]
        k[:, 3:] = gravity(xi[:, :3], pole) + accel(frac)
        ks.append(k)
    x1 = x0 + h / 6.0 * (ks[0] + 2.0 * ks[1] + 2.0 * ks[2] + ks[3])
    return x1, xs


def _rk4_variational(xs, h, pole, s_cache, y0, d: int):
    """The same RK4 step on the variational equations (2-13, 2-14) for
    Y = [Psi | Theta], F at the stage states, from ``y0`` (M, 6, 6 + d): Y1.

    Worked on the position rows (whose derivative is the velocity rows) and
    the velocity rows (F times the position rows, minus S) separately."""
    hh = h[:, :, None]
    top0, bot0 = y0[:, :3, :], y0[:, 3:, :]
    d_top, d_bot = [], []
    yt, yb = top0, bot0
    for n, frac in enumerate(_RK4_STAGES):
        if n > 0:
            ch = _RK4_COEF[n] * hh
            yt = top0 + ch * d_top[-1]
            yb = bot0 + ch * d_bot[-1]
        db = gravity_gradient(xs[n][:, :3], pole) @ yt
        if d:
            db[:, :, 6:] -= s_cache[frac]
        d_top.append(yb)
        d_bot.append(db)
    w = hh / 6.0
    y1 = np.empty_like(y0)
    y1[:, :3, :] = top0 + w * (d_top[0] + 2.0 * d_top[1] + 2.0 * d_top[2] + d_top[3])
    y1[:, 3:, :] = bot0 + w * (d_bot[0] + 2.0 * d_bot[1] + 2.0 * d_bot[2] + d_bot[3])
    return y1


def rk4_step(x0, inp: IntervalInputs, pole, programs=ALL_PROGRAMS, e=None,
             jacobians=True, threshold_m_s2=THRESHOLD_MAGNITUDE_M_S2, coef_scale=None):
    """One RK4 step over each of M telemetry intervals, with its Jacobians.

    Parameters
    ----------
    x0 : ndarray, shape (M, 6)
        State (r_li_m, v_li_m_s) at the start of each interval.
    inp : IntervalInputs
        Telemetry of the M intervals.
    pole : array_like, shape (3,)
        Earth's rotation axis in li (gravity).
    programs : sequence of int
        Guidance error sources (program numbers) whose sensitivity is formed.
    e : ndarray, shape (d,) or (M, d), optional
        Values of those sources (SI); zero when omitted.
    jacobians : bool
        Also return Phi (M, 6, 6) and Phi_u (M, 6, d).
    coef_scale : array_like, shape (d,), optional
        Effective multiplier of each source's sensitivity (the reproduction
        configuration's inferred g-sensitive scale; 1 = the literal model).

    Returns
    -------
    x1 : ndarray, shape (M, 6)
    phi : ndarray, shape (M, 6, 6)      (only with ``jacobians``)
    phi_u : ndarray, shape (M, 6, d)    (only with ``jacobians``)
    """
    x0 = np.asarray(x0, dtype=float)
    m = x0.shape[0]
    d = len(programs)
    s_cache = _stage_sensitivities(inp, programs, threshold_m_s2, coef_scale, m, d)
    if not jacobians:
        return _step(x0, inp, pole, d, e, s_cache, None)
    y0 = np.zeros((m, 6, 6 + d))
    y0[:, :, :6] = np.eye(6)
    x1, y1 = _step(x0, inp, pole, d, e, s_cache, y0)
    return x1, y1[:, :, :6], y1[:, :, 6:]


def _step(x0, inp: IntervalInputs, pole, d: int, e, s_cache, y0):
    """x1 of one RK4 step (M intervals), and with ``y0`` (M, 6, 6 + d) the
    variational Y1 from it: (x1, y1)."""
    m = x0.shape[0]
    h = inp.h_s[:, None]
    ee = None
    if e is not None and d:
        ee = np.broadcast_to(np.asarray(e, dtype=float), (m, d))

    def accel(frac):
        a = inp.a_pi_m_s2
        if ee is not None:
            a = a - np.einsum("mij,mj->mi", s_cache[frac], ee)
        return a

    x1, xs = _rk4_states(x0, h, pole, accel)
    if y0 is None:
        return x1
    return x1, _rk4_variational(xs, h, pole, s_cache, y0, d)


def process_noise(h_s, psd_m2_s3: float):
    """Telemetry-noise covariance of one interval, shape (M, 6, 6).

    White acceleration noise of spectral density ``psd`` per axis (velocity
    random walk): Q = psd [[h^3/3, h^2/2], [h^2/2, h]] (x) I3.
    """
    h = np.atleast_1d(np.asarray(h_s, dtype=float))
    q = np.zeros((h.size, 6, 6))
    i3 = np.eye(3)
    q[:, :3, :3] = (h**3 / 3.0)[:, None, None] * i3
    q[:, :3, 3:] = (h**2 / 2.0)[:, None, None] * i3
    q[:, 3:, :3] = q[:, :3, 3:]
    q[:, 3:, 3:] = h[:, None, None] * i3
    return psd_m2_s3 * q


def propagate_spans(x0, telemetry: Telemetry, start, stop, pole, programs=ALL_PROGRAMS,
                    e=None, psd_m2_s3: float = 0.0, jacobians=True,
                    threshold_m_s2=THRESHOLD_MAGNITUDE_M_S2, coef_scale=None, stage_cache=None):
    """Propagate M states over spans of telemetry intervals, with Jacobians.

    This is the dynamics of both estimators: the factor graph's platform
    dynamics factor between epochs k and k+1 has residual
    ``x_{k+1} - f(x_k, u)`` with ``f`` = the returned ``x1`` and Jacobians
    ``-Phi, I, -Phi_u``; the sequential filter's expanded transition (2-24)
    is built from the same ``Phi`` and ``Phi_u``.

    Parameters
    ----------
    x0 : ndarray, shape (M, 6)
        States at the start samples.
    telemetry : Telemetry
        Grid and sensed velocity increments.
    start, stop : array_like of int, shape (M,)
        Sample indices of each span (stop > start).
    pole : array_like, shape (3,)
        Earth's rotation axis in li.
    programs : sequence of int
        Guidance error sources of ``e`` and of the columns of ``Phi_u``.
    e : ndarray, shape (d,) or (M, d), optional
        Error-source values (SI); zero when omitted.
    psd_m2_s3 : float
        Telemetry-noise spectral density; returns its covariance Q.
    coef_scale : array_like, shape (d,), optional
        Effective multiplier of each source's sensitivity (see rk4_step).
    stage_cache : dict, optional
        Kept by the caller between calls on the same telemetry and spans (the
        Gauss-Newton iterations of a reconstruction): the platform sensitivities
        at the RK4 stage points, which do not depend on the states, are formed
        once (checked against the inputs).

    Returns
    -------
    x1 : (M, 6); and with ``jacobians``: phi (M, 6, 6), phi_u (M, 6, d), q (M, 6, 6).
    """
    start = np.atleast_1d(np.asarray(start, dtype=int))
    stop = np.atleast_1d(np.asarray(stop, dtype=int))
    x = np.array(x0, dtype=float, copy=True)
    m = x.shape[0]
    if start.shape != (m,) or stop.shape != (m,) or np.any(stop <= start):
        raise ValueError("start and stop must be (M,) sample indices with stop > start")
    d = len(programs)
    n_sub = stop - start
    inp_all = telemetry.interval_inputs()
    stages = _stage_cache(stage_cache, telemetry, start, stop, programs, threshold_m_s2, coef_scale)
    y = None
    if jacobians:                 # [Phi | Phi_u] of each span so far
        y = np.zeros((m, 6, 6 + d))
        y[:, :, :6] = np.eye(6)
        q = np.zeros((m, 6, 6))
    ee = None if e is None else np.broadcast_to(np.asarray(e, dtype=float), (m, d))
    for j in range(int(n_sub.max())):
        act = np.nonzero(n_sub > j)[0]
        idx = start[act] + j
        inp = IntervalInputs(inp_all.t0_s[idx], inp_all.h_s[idx], inp_all.a_pi_m_s2[idx],
                             inp_all.int_a0_m_s[idx], inp_all.int_s2_0[idx])
        if j not in stages:
            stages[j] = _stage_sensitivities(inp, programs, threshold_m_s2, coef_scale, act.size, d)
        sel = slice(None) if act.size == m else act      # every span active: no gathers
        e_act = None if ee is None else ee[sel]
        if not jacobians:
            x[sel] = _step(x[sel], inp, pole, d, e_act, stages[j], None)
            continue
        x[sel], y[sel], q[sel] = _span_step(x[sel], inp, pole, d, e_act, stages[j], y[sel], q[sel],
                                            psd_m2_s3)
    if not jacobians:
        return x
    return x, np.ascontiguousarray(y[:, :, :6]), np.ascontiguousarray(y[:, :, 6:]), q


def _span_step(x, inp: IntervalInputs, pole, d: int, e, s_cache, y, q, psd_m2_s3: float):
    """One sub-step of a batch of spans: the step's own [Phi | Phi_u] (from the
    identity) times the span's so far, plus its Phi_u; the noise Q carried the
    same way. Returns (x, y, q)."""
    y_id = np.zeros((x.shape[0], 6, 6 + d))
    y_id[:, :, :6] = np.eye(6)
    x1, y1 = _step(x, inp, pole, d, e, s_cache, y_id)
    p1 = y1[:, :, :6]
    y_new = p1 @ y
    y_new[:, :, 6:] += y1[:, :, 6:]
    if psd_m2_s3:
        q = p1 @ q @ np.swapaxes(p1, -1, -2) + process_noise(inp.h_s, psd_m2_s3)
    return x1, y_new, q


def _stage_cache(cache, telemetry: Telemetry, start, stop, programs, threshold_m_s2, coef_scale):
    """The per-sub-step stage sensitivities of :func:`propagate_spans` (they depend on
    the telemetry and the spans, not on the states): ``cache`` (a dict the caller
    keeps between calls, e.g. across Gauss-Newton iterations) when it holds them for
    these inputs, else emptied and keyed for them; a fresh dict when None."""
    if cache is None:
        return {}
    key = (telemetry.t_s.tobytes(), telemetry.dv_pi_m_s.tobytes(), start.tobytes(), stop.tobytes(),
           tuple(int(p) for p in programs), np.asarray(threshold_m_s2, dtype=float).tobytes(),
           None if coef_scale is None else np.asarray(coef_scale, dtype=float).tobytes())
    if cache.get("key") != key:
        cache.clear()
        cache["key"] = key
    return cache


def stage_corrections(telemetry: Telemetry, programs, e, coef_scale=None,
                      threshold_m_s2=THRESHOLD_MAGNITUDE_M_S2):
    """delta_a(e) at the RK4 stage points of every interval: {0, 0.5, 1} -> (N, 3)."""
    if e is None or not len(programs):
        return None
    inp = telemetry.interval_inputs()
    ee = np.asarray(e, dtype=float)
    out = {}
    for frac in (0.0, 0.5, 1.0):
        s = inp.stage_sensitivity(frac, tuple(programs), threshold_m_s2)
        if coef_scale is not None:
            s = s * np.asarray(coef_scale, dtype=float)
        out[frac] = s @ ee
    return out


def _rk4_pass(x0, h_all, a0, a5, a1, mark, pole) -> dict:
    """The RK4 steps of :func:`integrate_telemetry` in plain floats, one variable per
    component (the arithmetic of :func:`rk4_step`'s stages, in the same order):
    sample -> state at the ``mark``ed samples."""
    import math

    from .constants import EARTH_J2, WGS84_A_M, WGS84_GM_M3_S2
    px, py, pz = (float(v) for v in pole)
    kq = 1.5 * EARTH_J2 * WGS84_A_M * WGS84_A_M
    gm = WGS84_GM_M3_S2
    sqrt = math.sqrt

    def grav(rx, ry, rz):
        rn2 = rx * rx + ry * ry + rz * rz
        z = rx * px + ry * py + rz * pz
        q = kq / rn2
        c1 = 1.0 + q * (1.0 - 5.0 * z * z / rn2)
        mu3 = -(gm / (rn2 * sqrt(rn2)))
        c2 = 2.0 * q * z
        return mu3 * (c1 * rx + c2 * px), mu3 * (c1 * ry + c2 * py), mu3 * (c1 * rz + c2 * pz)

    out = {}
    rx, ry, rz, vx, vy, vz = (float(v) for v in x0)
    if mark[0]:
        out[0] = [rx, ry, rz, vx, vy, vz]
    for k, h in enumerate(h_all):
        b0x, b0y, b0z = a0[k]
        b5x, b5y, b5z = a5[k]
        b1x, b1y, b1z = a1[k]
        hh = 0.5 * h
        g1x, g1y, g1z = grav(rx, ry, rz)
        k1x, k1y, k1z = g1x + b0x, g1y + b0y, g1z + b0z
        v2x, v2y, v2z = vx + hh * k1x, vy + hh * k1y, vz + hh * k1z
        g2x, g2y, g2z = grav(rx + hh * vx, ry + hh * vy, rz + hh * vz)
        k2x, k2y, k2z = g2x + b5x, g2y + b5y, g2z + b5z
        v3x, v3y, v3z = vx + hh * k2x, vy + hh * k2y, vz + hh * k2z
        g3x, g3y, g3z = grav(rx + hh * v2x, ry + hh * v2y, rz + hh * v2z)
        k3x, k3y, k3z = g3x + b5x, g3y + b5y, g3z + b5z
        v4x, v4y, v4z = vx + h * k3x, vy + h * k3y, vz + h * k3z
        g4x, g4y, g4z = grav(rx + h * v3x, ry + h * v3y, rz + h * v3z)
        h6 = h / 6.0
        rx += h6 * (vx + 2.0 * v2x + 2.0 * v3x + v4x)
        ry += h6 * (vy + 2.0 * v2y + 2.0 * v3y + v4y)
        rz += h6 * (vz + 2.0 * v2z + 2.0 * v3z + v4z)
        vx += h6 * (k1x + 2.0 * k2x + 2.0 * k3x + (g4x + b1x))
        vy += h6 * (k1y + 2.0 * k2y + 2.0 * k3y + (g4y + b1y))
        vz += h6 * (k1z + 2.0 * k2z + 2.0 * k3z + (g4z + b1z))
        if mark[k + 1]:
            out[k + 1] = [rx, ry, rz, vx, vy, vz]
    return out


def integrate_telemetry(x0, telemetry: Telemetry, pole, programs=(), e=None, coef_scale=None,
                        samples=None, accel_stages=None):
    """Integrate the telemetry from ``x0`` (the same RK4 step as
    :func:`rk4_step`, in plain floats for a fast sequential pass).

    With ``e`` the sensed acceleration is corrected by -delta_a(e). Returns
    the states at ``samples`` (default every sample), shape (len, 6).
    ``accel_stages`` (optional): the sensed acceleration at the start, the
    middle and the end of every interval, three arrays (N, 3) in m/s^2, used
    instead of the piecewise-constant ``dv / h`` (a continuously varying
    acceleration, as the mismatch truth of ``analysis/mismatch.py`` has).
    """
    a = telemetry.a_pi_m_s2
    corr = stage_corrections(telemetry, programs, e, coef_scale)
    if accel_stages is not None:
        if corr is not None:
            raise ValueError("integrate_telemetry: give accel_stages or platform errors e, not both")
        a0, a5, a1 = (np.asarray(s_, dtype=float).tolist() for s_ in accel_stages)
    elif corr is not None:
        a0 = (a - corr[0.0]).tolist()
        a5 = (a - corr[0.5]).tolist()
        a1 = (a - corr[1.0]).tolist()
    else:
        a0 = a5 = a1 = a.tolist()
    h_all = telemetry.h_s.tolist()
    n = len(h_all)
    want = np.arange(n + 1) if samples is None else np.asarray(samples, dtype=int)
    mark = np.zeros(n + 1, dtype=bool)
    mark[want] = True
    out = _rk4_pass(x0, h_all, a0, a5, a1, mark.tolist(), pole)
    return np.array([out[int(i)] for i in want])
