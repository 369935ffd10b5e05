"""GNSS receivers on the vehicle: fix schedule, fix covariances and receiver biases.

A :class:`GnssReceiver` reports position and/or velocity fixes (ECEF, the observables
``gnss_position`` / ``gnss_velocity`` of :mod:`pfep_graph.physics.observables`) at a fixed
rate from liftoff. Its sigma model gives each fix's random error as standard deviations along
the local east, north and up axes at the vehicle (GNSS is typically worse vertically), so the
fix covariance in ECEF is full: ``C = ecef_R_enu diag(sigma^2) enu_R_ecef``. A receiver can
carry constant position and velocity biases (ECEF x, y, z), estimated as tracking parameters
with codes ``100 * number + 19..21`` (position) and ``22..24`` (velocity); the receiver number
shares the space of station numbers (docs/design.md, "Identifiers").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data.report_tables import ERROR_TYPE_UNITS_SI, ERROR_TYPES
from ..physics.frames import ecef_to_geodetic, enu_R_ecef
from ..physics.observables import FIX_BIAS_TYPES, FIX_KINDS


@dataclass(frozen=True)
class GnssReceiver:
    """One GNSS receiver on the vehicle (SI; sigmas under the case's sigma convention).

    Parameters
    ----------
    number : int
        Internal number (>= 1, distinct from every station's): tracking codes
        ``100 * number + error type``.
    ident : str
        Identifier, e.g. ``"GNSS-1"`` (flight schema version 2, ``/receivers/id``).
    name : str
        Readable name.
    kinds : tuple of str
        Subset of ``("gnss_position", "gnss_velocity")``.
    rate_hz : float
        Fix rate; fixes at every epoch whose time is a multiple of 1 / rate_hz.
    sigma_position_enu_m, sigma_velocity_enu_m_s : tuple of 3 floats
        Random error of a fix along east, north, up at the vehicle (> 0).
    bias_position_sigma_m, bias_velocity_sigma_m_s : float
        Prior sigma of the constant receiver bias per ECEF axis; 0 = no bias parameter.
    """

    number: int
    ident: str
    name: str = ""
    kinds: tuple = FIX_KINDS
    rate_hz: float = 1.0
    sigma_position_enu_m: tuple = (3.0, 3.0, 6.0)
    sigma_velocity_enu_m_s: tuple = (0.05, 0.05, 0.1)
    bias_position_sigma_m: float = 0.0
    bias_velocity_sigma_m_s: float = 0.0

    def __post_init__(self):
        where = f"GNSS receiver {self.ident!r}"
        if isinstance(self.number, bool) or not isinstance(self.number, (int, np.integer)) \
                or self.number < 1:
            raise ValueError(f"{where}: number = {self.number!r} must be an integer >= 1")
        if not self.kinds or any(k not in FIX_KINDS for k in self.kinds):
            raise ValueError(f"{where}: kinds = {self.kinds!r}; choose from {', '.join(FIX_KINDS)}")
        if not self.rate_hz > 0:
            raise ValueError(f"{where}: rate_hz = {self.rate_hz!r} must be > 0")
        for name in ("sigma_position_enu_m", "sigma_velocity_enu_m_s"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise ValueError(f"{where}: {name} = {getattr(self, name)!r}: give three sigmas "
                                 "> 0 (east, north, up)")
        for name in ("bias_position_sigma_m", "bias_velocity_sigma_m_s"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"{where}: {name} = {v!r} must be >= 0 (0: no bias parameter)")

    def sigma_enu(self, kind: str) -> np.ndarray:
        """Random-error sigmas (east, north, up) of a fix of ``kind``, (3,)."""
        return np.asarray(self.sigma_position_enu_m if kind == "gnss_position"
                          else self.sigma_velocity_enu_m_s, dtype=float)

    def bias_sigma(self, kind: str) -> float:
        """Prior sigma of the receiver bias of ``kind`` per ECEF axis (0: none)."""
        return float(self.bias_position_sigma_m if kind == "gnss_position"
                     else self.bias_velocity_sigma_m_s)

    def bias_codes(self, kind: str) -> tuple:
        """Tracking codes of the bias of ``kind`` (ECEF x, y, z)."""
        return tuple(100 * int(self.number) + et for et in FIX_BIAS_TYPES[kind])


def fix_covariance_ecef(r_ecef_m, sigma_enu) -> np.ndarray:
    """ECEF covariances (M, 3, 3) of fixes with independent errors ``sigma_enu`` (3,)
    along the local east, north, up axes at the vehicle positions ``r_ecef_m`` (M, 3)."""
    r = np.atleast_2d(np.asarray(r_ecef_m, dtype=float))
    lat, lon, _ = ecef_to_geodetic(r)
    rot = enu_R_ecef(lat, lon)                                  # (M, 3, 3)
    d = np.diag(np.asarray(sigma_enu, dtype=float) ** 2)
    c = np.einsum("mji,jk,mkl->mil", rot, d, rot)
    return 0.5 * (c + np.swapaxes(c, 1, 2))          # exactly symmetric (a file keeps one triangle)


def receiver_params(receivers, sigma_factor: float):
    """Tracking parameters (:class:`.parameters.Param`) of the receivers' biases, in
    receiver then code order; ``sigma_factor`` is the case's convention x tracking factor."""
    from .param import Param

    out = []
    for rc in receivers:
        for kind in rc.kinds:
            sig = rc.bias_sigma(kind) * sigma_factor
            if sig <= 0:
                continue
            for code in rc.bias_codes(kind):
                et = code % 100
                out.append(Param(code, "tracking", f"{rc.ident} {ERROR_TYPES[et]} bias", sig,
                                 ERROR_TYPE_UNITS_SI[et], False, int(rc.number), et))
    return out


@dataclass(frozen=True)
class FixSchedule:
    """GNSS fixes in time order: ``t_s`` (F,), ``epoch`` (F,) into the epoch grid,
    ``sample`` (F,) into the nominal grid, ``receiver`` (F,) numbers, ``kind`` (F,) and
    ``cov`` (F, 3, 3) ECEF covariances (before the case's sigma factors)."""

    t_s: np.ndarray
    epoch: np.ndarray
    sample: np.ndarray
    receiver: np.ndarray
    kind: tuple
    cov: np.ndarray

    def __len__(self):
        return self.t_s.size


def fix_schedule(nom, receivers, epochs) -> FixSchedule:
    """Every epoch (after liftoff) on a receiver's cadence gives one fix of each of its
    kinds; covariances from the sigma model at the nominal's position."""
    ep = np.asarray(epochs)
    rows = []
    for j, k in enumerate(ep):
        t = float(nom.t_s[k])
        if k == 0:
            continue
        for rc in receivers:
            period = 1.0 / rc.rate_hz
            if abs(t / period - round(t / period)) > 1e-6:
                continue
            for kind in rc.kinds:
                rows.append((t, j, int(k), int(rc.number), kind, rc.sigma_enu(kind)))
    if not rows:
        return FixSchedule(np.zeros(0), np.zeros(0, int), np.zeros(0, int), np.zeros(0, int), (),
                           np.zeros((0, 3, 3)))
    t, j, k, n, kind, sig = zip(*rows)
    k = np.array(k)
    cov = np.stack([fix_covariance_ecef(nom.r_ecef_m[kk], s)[0] for kk, s in zip(k, sig)])
    return FixSchedule(np.array(t), np.array(j), k, np.array(n), tuple(kind), cov)
