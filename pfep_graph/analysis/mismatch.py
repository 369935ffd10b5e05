"""A truth model richer than any estimation case (the *mismatch* truth of ``simulate``).

The matched truth of :mod:`.simulate` draws exactly what a case estimates and flies
the estimator's own discrete dynamics, so a Monte Carlo on it tests the estimator's
statistics only. The mismatch truth adds what real flights have and no estimation case
models in full (docs/guide.md, "A truth richer than the estimator"):

* a **bias on every channel** (range, azimuth, elevation) of every station of the case,
  drawn from the Table 5-2 bias sigmas, whatever the case's tracking list holds;
* **station location errors** (north, east, up) of every station, Table 5-2 sigmas;
* a **clock (time-tag) error** per station (the observation tagged t is taken at
  t + dt, the sign of ``physics.observables.observe``), and white **time-tag jitter**
  per measurement, both applied exactly: the true state and the Earth's rotation at
  the true time;
* the sensed acceleration **varying continuously** (linear between the nominal's
  instantaneous samples, times the thrust dispersion) and integrated by RK4 at a
  finer step than the telemetry (``fine_step_s``, 0.01 s by default); the telemetry
  is the exact integral of that acceleration (plus the platform errors), so the
  estimator's constant-acceleration-per-interval model is an approximation here;
* **thrust dispersions**: a constant relative error per propulsion phase and a linear
  drift within each phase;
* **parameters the estimation case leaves out**: guidance error sources drawn at their
  prior sigma (``left_out_sources``, by default the ten of the 30 the report's nominal
  model prunes).

Every setting is in :class:`MismatchConfig`; a TOML file (``[mismatch]`` table, the
same keys) sets them from the command line (docs/schemas.md, "Mismatch truth file").
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from ..data.report_tables import DEFAULT_CLOCK_SIGMA_S, load_error_sources
from ..errors import InputError
from ..physics.dynamics import Telemetry, integrate_telemetry, stage_corrections
from ..physics.gravity import gravity

PHASE_BREAKS_S = (0.0, 161.6, 548.2, 1e9)   # S-IC, S-II, S-IVB (as simulate.py)
PRUNED_SOURCES = (7, 8, 9, 13, 14, 24, 25, 26, 28, 29)   # the 30 minus the nominal model's 20


@dataclass(frozen=True)
class MismatchConfig:
    """Settings of the mismatch truth (SI; sigmas are 1-sigma of the draws).

    Bias and location sigmas are the Table 5-2 values under the truth case's sigma
    convention and tracking sigma factor, times the factors below.
    """

    channel_biases: bool = True          # a bias on range, azimuth and elevation of every station
    bias_sigma_factor: float = 1.0
    station_locations: bool = True       # north, east, up errors of every station
    location_sigma_factor: float = 1.0
    clock_sigma_s: float = DEFAULT_CLOCK_SIGMA_S   # per-station time-tag bias
    jitter_sigma_s: float = 1.0e-4       # white time-tag error per measurement
    fine_step_s: float = 0.01            # RK4 step of the continuous truth (<= the 0.1 s grid)
    thrust_dispersion: float = 0.005     # relative thrust error per propulsion phase
    thrust_drift: float = 0.002          # relative thrust change over each phase (linear)
    left_out_sources: tuple = PRUNED_SOURCES
    left_out_sigma_factor: float = 1.0

    def to_json(self) -> str:
        d = asdict(self)
        d["left_out_sources"] = list(self.left_out_sources)
        return json.dumps(d, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "MismatchConfig":
        d = json.loads(text)
        d["left_out_sources"] = tuple(d.get("left_out_sources", PRUNED_SOURCES))
        return cls(**d)


_LIMITS = {   # key -> (low, high) inclusive
    "bias_sigma_factor": (0.0, 100.0), "location_sigma_factor": (0.0, 100.0),
    "clock_sigma_s": (0.0, 0.1), "jitter_sigma_s": (0.0, 0.01), "fine_step_s": (1e-3, 0.1),
    "thrust_dispersion": (0.0, 0.2), "thrust_drift": (0.0, 0.2), "left_out_sigma_factor": (0.0, 100.0),
}


def check_config(cfg: MismatchConfig, where: str = "mismatch") -> MismatchConfig:
    """Validate every setting; InputError naming the key, the rule and the fix."""
    for k, (lo, hi) in _LIMITS.items():
        v = getattr(cfg, k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise InputError(f"{where}: {k} = {v!r}: give a number in [{lo:g}, {hi:g}]")
    for k in ("channel_biases", "station_locations"):
        if not isinstance(getattr(cfg, k), bool):
            raise InputError(f"{where}: {k} = {getattr(cfg, k)!r}: give true or false")
    progs = {s.program for s in load_error_sources()}
    src = cfg.left_out_sources
    if not isinstance(src, (tuple, list)) or any(isinstance(p, bool) or not isinstance(p, int)
                                                 or p not in progs for p in src):
        raise InputError(f"{where}: left_out_sources = {list(src) if isinstance(src, (tuple, list)) else src!r}: "
                         "give a list of guidance program numbers 1..30")
    return cfg


def read_config(path) -> MismatchConfig:
    """A :class:`MismatchConfig` from a TOML file with a ``[mismatch]`` table
    (keys as the dataclass fields; missing keys keep their defaults)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: mismatch truth file not found (or not a file); give a TOML file with a "
                         "[mismatch] table (docs/schemas.md, 'Mismatch truth file')")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    if set(doc) != {"mismatch"} or not isinstance(doc["mismatch"], dict):
        raise InputError(f"{path}: expected one [mismatch] table, found {sorted(doc) or 'nothing'}")
    tab = doc["mismatch"]
    names = {f.name for f in fields(MismatchConfig)}
    unknown = set(tab) - names
    if unknown:
        raise InputError(f"{path}: [mismatch] unknown key(s) {', '.join(sorted(unknown))}; allowed: "
                         f"{', '.join(sorted(names))}")
    kw = dict(tab)
    if "left_out_sources" in kw and isinstance(kw["left_out_sources"], list):
        kw["left_out_sources"] = tuple(kw["left_out_sources"])
    for k in _LIMITS:
        if isinstance(kw.get(k), int) and not isinstance(kw.get(k), bool):
            kw[k] = float(kw[k])
    return check_config(MismatchConfig(**kw), f"{path}: [mismatch]")


@dataclass(frozen=True)
class ContinuousTruth:
    """The true flight on the fine grid.

    Attributes
    ----------
    t_s : ndarray, shape (F+1,)
        Fine grid (s), ``n_sub`` steps per interval of the nominal's 0.1 s grid.
    x_li : ndarray, shape (F+1, 6)
        True state (m, m/s), launch-inertial.
    a_pi_m_s2 : ndarray, shape (F+1, 3)
        True sensed acceleration at the fine points (m/s^2).
    dv_pi_m_s : ndarray, shape (F, 3)
        Exact integral of the true sensed acceleration over each fine step (m/s).
    n_sub : int
        Fine steps per nominal interval.
    disp : ndarray, shape (phases, 2)
        Relative thrust dispersion and drift of each propulsion phase.
    """

    t_s: np.ndarray
    x_li: np.ndarray
    a_pi_m_s2: np.ndarray
    dv_pi_m_s: np.ndarray
    n_sub: int
    disp: np.ndarray
    pole_li: np.ndarray

    def state_at(self, t_s) -> np.ndarray:
        """True state at any times inside the flight, (M, 6): a second-order
        expansion from the nearest fine point (error ~ jerk dt^3 / 6, below 1e-8 m
        for dt <= fine_step / 2 plus a few ms)."""
        t = np.asarray(t_s, dtype=float)
        k = np.clip(np.rint(np.interp(t, self.t_s, np.arange(self.t_s.size))).astype(int), 0, self.t_s.size - 1)
        dt = (t - self.t_s[k])[:, None]
        x = self.x_li[k]
        acc = gravity(x[:, :3], self.pole_li) + self.a_pi_m_s2[k]
        return np.hstack([x[:, :3] + x[:, 3:] * dt + 0.5 * acc * dt**2, x[:, 3:] + acc * dt])


def thrust_scale(t_s, disp, t_phase_s=None) -> np.ndarray:
    """1 + dispersion + drift * (fraction of the phase elapsed) at times t, (M,);
    the phase is that of ``t_phase_s`` (default t: an interval's end takes its
    own interval's phase, so the scale is continuous inside every interval)."""
    br = np.asarray(PHASE_BREAKS_S)
    t_ph = t_s if t_phase_s is None else t_phase_s
    ph = np.clip(np.searchsorted(br, t_ph, side="right") - 1, 0, len(br) - 2)
    end = np.minimum(br[ph + 1], 566.0)
    frac = np.clip((t_s - br[ph]) / (end - br[ph]), 0.0, 1.0)
    return 1.0 + disp[ph, 0] + disp[ph, 1] * frac


def continuous_truth(nom, rng, cfg: MismatchConfig) -> ContinuousTruth:
    """The true trajectory: the nominal's instantaneous sensed acceleration,
    linear between its 0.1 s samples, times the thrust dispersion of the phase,
    integrated from the pad by RK4 at ``cfg.fine_step_s``."""
    t_nom = nom.telemetry.t_s
    n_sub = max(1, int(round(0.1 / cfg.fine_step_s)))
    frac = np.arange(n_sub) / n_sub
    t_f = np.append((t_nom[:-1, None] + np.diff(t_nom)[:, None] * frac).ravel(), t_nom[-1])
    n_ph = len(PHASE_BREAKS_S) - 1
    # every draw is made whatever the settings, so that two configurations of one seed share
    # their random streams (a setting's effect is then its own, not a reshuffle)
    disp = rng.standard_normal((n_ph, 2)) * np.array([cfg.thrust_dispersion, cfg.thrust_drift])

    def accel(t, t_phase=None):
        a = np.column_stack([np.interp(t, t_nom, nom.a_pi_m_s2[:, i]) for i in range(3)])
        return a * thrust_scale(t, disp, t_phase)[:, None]

    mid = 0.5 * (t_f[:-1] + t_f[1:])
    a0, a5, a1 = accel(t_f[:-1], mid), accel(mid), accel(t_f[1:], mid)
    h = np.diff(t_f)[:, None]
    dv = h * (a0 + 4.0 * a5 + a1) / 6.0          # exact for the quadratic a(t) of a phase
    tel_f = Telemetry(t_f, dv)
    x = integrate_telemetry(nom.x_li[0], tel_f, nom.pole_li, accel_stages=(a0, a5, a1))
    return ContinuousTruth(t_s=t_f, x_li=x, a_pi_m_s2=accel(t_f), dv_pi_m_s=dv, n_sub=n_sub, disp=disp,
                           pole_li=np.asarray(nom.pole_li, dtype=float))


def sensed_increments(truth: ContinuousTruth, programs, e) -> np.ndarray:
    """What the platform senses over each interval of the nominal grid, (N, 3):
    the true increments plus the platform errors' effect, both integrated on the
    fine grid (the error by Simpson over each fine step), summed per interval."""
    tel_f = Telemetry(truth.t_s, truth.dv_pi_m_s)
    corr = stage_corrections(tel_f, programs, e)
    dv = truth.dv_pi_m_s.copy()
    if corr is not None:
        dv += np.diff(truth.t_s)[:, None] * (corr[0.0] + 4.0 * corr[0.5] + corr[1.0]) / 6.0
    return dv.reshape(-1, truth.n_sub, 3).sum(axis=1)


def left_out_draw(case, cfg: MismatchConfig, rng) -> tuple[tuple, np.ndarray]:
    """The left-out guidance sources (those of ``cfg.left_out_sources`` the case
    does not hold) and their true values, drawn at their prior sigma under the
    case's sigma convention and guidance sigma factor times ``left_out_sigma_factor``."""
    from ..model.parameters import SIGMA_CONVENTION_FACTOR
    srcs = {s.program: s for s in load_error_sources()}
    conv = SIGMA_CONVENTION_FACTOR[case.sigma_convention]
    progs = tuple(p for p in cfg.left_out_sources if p not in case.guidance)
    sig = np.array([srcs[p].sigma * conv * case.guidance_sigma_factor * cfg.left_out_sigma_factor
                    for p in progs])
    return progs, rng.normal(0.0, 1.0, len(progs)) * sig


def station_truth(case, stations: dict, cfg: MismatchConfig, rng, kinds: dict | None = None):
    """True location errors (station -> north, east, up, m), channel biases
    ((station, error type) -> SI), clocks (station -> s) and the truth record
    (codes, values) of every station of the case. ``kinds``: station -> the
    observables it reports (default range, azimuth, elevation): one bias each."""
    from ..physics.observables import KINDS
    from ..model.parameters import SIGMA_CONVENTION_FACTOR
    conv = SIGMA_CONVENTION_FACTOR[case.sigma_convention] * case.tracking_sigma_factor
    loc, bias, clock, codes, vals = {}, {}, {}, [], []
    f_loc = conv * cfg.location_sigma_factor if cfg.station_locations else 0.0
    f_bias = conv * cfg.bias_sigma_factor if cfg.channel_biases else 0.0
    for num, st in stations.items():
        types = [KINDS[k][0] for k in (kinds or {}).get(num, ("range", "azimuth", "elevation"))]
        z = rng.standard_normal(4 + len(types))   # drawn whatever the settings (streams stay aligned)
        loc[num] = np.array([z[i] * st.bias_sigma(et) * f_loc for i, et in enumerate((7, 8, 9))])
        for i, et in enumerate((7, 8, 9)):
            if st.bias_sigma(et) * f_loc > 0:
                codes.append(100 * num + et)
                vals.append(loc[num][i])
        for i, et in enumerate(types):
            bias[(num, et)] = z[4 + i] * st.bias_sigma(et) * f_bias
            if st.bias_sigma(et) * f_bias > 0:
                codes.append(100 * num + et)
                vals.append(bias[(num, et)])
        clock[num] = z[3] * cfg.clock_sigma_s
        if cfg.clock_sigma_s > 0:
            codes.append(100 * num + 10)
            vals.append(clock[num])
    return loc, bias, clock, np.array(codes, dtype=int), np.array(vals, dtype=float)
