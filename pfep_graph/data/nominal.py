"""The nominal ascent: built from the generator, stored in ``datasets/``.

The platform sends velocity increments; the nominal trajectory is defined
as the one the telemetry implies under the project's dynamics
(:mod:`pfep_graph.physics.dynamics`), so that the factor graph's residuals vanish exactly on
the nominal and both estimators linearise at the same states. The
continuous generator's own trajectory differs from it by the
piecewise-constant-acceleration discretisation only (a few cm; stored as
``discretisation_error_m``).

File ``datasets/nominal_ascent.h5`` (schema ``nominal``, version 1):

=====================  ==========  ==========================================
dataset                units       content
=====================  ==========  ==========================================
t_s                    s           (N+1,) grid, 0.1 s, last point 565.985 s
r_li_m, v_li_m_s       m, m/s      (N+1, 3) state in launch-inertial
dv_pi_m_s              m/s         (N, 3) sensed velocity increments (platform)
a_pi_m_s2              m/s^2       (N+1, 3) instantaneous non-grav. accel.
mass_kg                kg          (N+1,)
r_ecef_m, v_ecef_m_s   m, m/s      (N+1, 3) Earth-fixed (v relative to Earth)
lat_deg, lon_deg       deg         (N+1,) geodetic
alt_m                  m           (N+1,) geodetic height
event_t_s              s           (E,) event times; names in ``event_name``
=====================  ==========  ==========================================

Attributes hold the whole :class:`ascent.AscentConfig` (pad, azimuth,
guidance constants) and provenance.
"""
from __future__ import annotations

import json
from dataclasses import MISSING, asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from ..physics.ascent import AscentConfig, default_phases, integrate
from ..physics.constants import DEG_RAD
from ..physics.dynamics import Telemetry, integrate_telemetry
from ..physics.frames import LaunchFrame, ecef_to_geodetic
from .h5io import atomic_h5, check_time, open_h5, put, put_strings, read, read_strings
from .report_tables import dataset_path

NOMINAL_FILE = "nominal_ascent.h5"
SCHEMA = "nominal"
SCHEMA_VERSION = 1
# The chosen launch azimuth: 91.503 deg, the flight azimuth of Apollo 17
# (AS-512, Boeing D5-15560-12), the one Saturn V flight azimuth inside the
# 90-100 deg band (docs/design.md, "Launch azimuth"). With a 3 deg
# elevation mask all nine radars of Table 5-2 track the vehicle for at least
# 30 s (Antigua and Grand Turk included; at Apollo 11's 72 deg Antigua never
# rises).
LAUNCH_AZIMUTH_DEG = 91.503


@dataclass(frozen=True)
class Nominal:
    """The nominal ascent on its telemetry grid (see module docstring)."""

    frame: LaunchFrame
    telemetry: Telemetry
    x_li: np.ndarray          # (N+1, 6)
    a_pi_m_s2: np.ndarray     # (N+1, 3) instantaneous, for figures
    mass_kg: np.ndarray
    r_ecef_m: np.ndarray
    v_ecef_m_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    events: tuple             # ((name, t_s), ...)
    attrs: dict

    @property
    def t_s(self) -> np.ndarray:
        return self.telemetry.t_s

    @property
    def r_li_m(self) -> np.ndarray:
        return self.x_li[:, :3]

    @property
    def v_li_m_s(self) -> np.ndarray:
        return self.x_li[:, 3:]

    @property
    def pole_li(self) -> np.ndarray:
        return self.frame.pole_li

    def index_of(self, t_s: float, tol: float = 1e-6) -> int:
        """Grid index of time ``t_s`` (must be a grid point)."""
        k = int(np.searchsorted(self.t_s, t_s - tol))
        if k >= self.t_s.size or abs(self.t_s[k] - t_s) > tol:
            raise ValueError(f"t = {t_s} s is not a point of the nominal grid "
                             f"({self.t_s[0]}..{self.t_s[-1]} s, step 0.1 s)")
        return k


def build(cfg: AscentConfig) -> Nominal:
    """Integrate the generator and derive the telemetry-consistent nominal."""
    raw = integrate(cfg)
    fr = cfg.frame
    tel = Telemetry(raw.t_s, np.diff(raw.vs_li_m_s, axis=0))
    x0 = np.hstack([raw.r_li_m[0], raw.v_li_m_s[0]])
    x = integrate_telemetry(x0, tel, fr.pole_li)
    disc_m = float(np.max(np.linalg.norm(x[:, :3] - raw.r_li_m, axis=1)))
    disc_v = float(np.max(np.linalg.norm(x[:, 3:] - raw.v_li_m_s, axis=1)))
    r_ecef, v_ecef = fr.li_to_ecef(raw.t_s, x[:, :3], x[:, 3:])
    lat, lon, h = ecef_to_geodetic(r_ecef)
    events = [(ph.name + " start", ph.t_start_s) for ph in cfg.phases]
    events += [(name, t) for t, _, name in cfg.drops]
    events = tuple(sorted(((n, t) for n, t in events if t <= raw.t_s[-1]), key=lambda e: e[1]))
    attrs = _config_attrs(cfg)
    attrs["discretisation_error_m"] = disc_m
    attrs["discretisation_error_m_s"] = disc_v
    return Nominal(frame=fr, telemetry=tel, x_li=x, a_pi_m_s2=raw.a_pi_m_s2, mass_kg=raw.mass_kg,
                   r_ecef_m=r_ecef, v_ecef_m_s=v_ecef, lat_deg=lat / DEG_RAD, lon_deg=lon / DEG_RAD,
                   alt_m=h, events=events, attrs=attrs)


def _config_attrs(cfg: AscentConfig) -> dict:
    d = asdict(cfg)
    phases = d.pop("phases")
    drops = d.pop("drops")
    out = {k: v for k, v in d.items()}
    out["phases_json"] = json.dumps(phases)
    out["drops_json"] = json.dumps(drops)
    out["provenance"] = ("pfep-graph scripts/generate_nominal.py: 3-DOF Saturn V-class ascent "
                         "(docs/references.md, Saturn V stage model and steering); the report's "
                         "trajectory tape is lost")
    return out


def config_from_attrs(attrs) -> AscentConfig:
    """Rebuild the :class:`AscentConfig` stored in a nominal file."""
    from ..physics.ascent import Phase
    fields = AscentConfig.__dataclass_fields__
    kw = {}
    for k in fields:
        if k in ("phases", "drops"):
            continue
        if k not in attrs and fields[k].default is not MISSING:
            v = fields[k].default        # a file written before the field existed
        else:
            v = attrs[k]
        kw[k] = float(v)
    phases = tuple(Phase(**p) for p in json.loads(attrs["phases_json"]))
    drops = tuple(tuple(d) for d in json.loads(attrs["drops_json"]))
    return AscentConfig(**kw, phases=phases, drops=drops)


def write(nom: Nominal, path) -> None:
    """Write a nominal ascent file atomically (schema ``nominal`` v1)."""
    with atomic_h5(path, SCHEMA, SCHEMA_VERSION) as f:
        for k, v in nom.attrs.items():
            f.attrs[k] = v
        put(f, "t_s", nom.t_s, "s", "grid times from liftoff")
        put(f, "r_li_m", nom.r_li_m, "m", "position, launch-inertial")
        put(f, "v_li_m_s", nom.v_li_m_s, "m/s", "inertial velocity, launch-inertial")
        put(f, "dv_pi_m_s", nom.telemetry.dv_pi_m_s, "m/s",
            "sensed velocity increment per interval on the ideal platform axes")
        put(f, "a_pi_m_s2", nom.a_pi_m_s2, "m/s^2",
            "instantaneous non-gravitational acceleration, platform axes (figures)")
        put(f, "mass_kg", nom.mass_kg, "kg", "vehicle mass")
        put(f, "r_ecef_m", nom.r_ecef_m, "m", "position, ECEF")
        put(f, "v_ecef_m_s", nom.v_ecef_m_s, "m/s", "velocity relative to the Earth, ECEF")
        put(f, "lat_deg", nom.lat_deg, "deg", "geodetic latitude")
        put(f, "lon_deg", nom.lon_deg, "deg", "longitude (east positive)")
        put(f, "alt_m", nom.alt_m, "m", "geodetic height")
        put(f, "event_t_s", np.array([t for _, t in nom.events]), "s", "event times")
        put_strings(f, "event_name", [n for n, _ in nom.events], "event names, in the order of event_t_s")


def read_file(path) -> Nominal:
    """Read and validate a nominal ascent file."""
    path = Path(path)
    with open_h5(path, SCHEMA, 1, SCHEMA_VERSION) as f:
        t = read(f, "t_s", "s", shape=(None,), path=path)
        check_time(t, f"{path}:/t_s")
        n = t.size
        r = read(f, "r_li_m", "m", shape=(n, 3), path=path)
        v = read(f, "v_li_m_s", "m/s", shape=(n, 3), path=path)
        dv = read(f, "dv_pi_m_s", "m/s", shape=(n - 1, 3), path=path)
        a = read(f, "a_pi_m_s2", "m/s^2", shape=(n, 3), path=path)
        mass = read(f, "mass_kg", "kg", shape=(n,), path=path)
        re = read(f, "r_ecef_m", "m", shape=(n, 3), path=path)
        ve = read(f, "v_ecef_m_s", "m/s", shape=(n, 3), path=path)
        lat = read(f, "lat_deg", "deg", shape=(n,), path=path)
        lon = read(f, "lon_deg", "deg", shape=(n,), path=path)
        alt = read(f, "alt_m", "m", shape=(n,), path=path)
        et = read(f, "event_t_s", "s", shape=(None,), path=path)
        en = read_strings(f, "event_name", shape=(et.size,), path=path) if "event_name" in f else []
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
    try:
        cfg = config_from_attrs(attrs)
    except (KeyError, TypeError, ValueError) as exc:
        raise DataFileError(f"{path}: generator configuration attributes are incomplete ({exc})") from None
    return Nominal(frame=cfg.frame, telemetry=Telemetry(t, dv), x_li=np.hstack([r, v]),
                   a_pi_m_s2=a, mass_kg=mass, r_ecef_m=re, v_ecef_m_s=ve, lat_deg=lat,
                   lon_deg=lon, alt_m=alt, events=tuple(zip(en, et.tolist())), attrs=attrs)


def from_telemetry(frame: LaunchFrame, telemetry: Telemetry, source: str = "") -> Nominal:
    """A reference trajectory built from a flight's telemetry: the state the telemetry implies
    (the project's dynamics, :func:`integrate_telemetry`) from the pad at rest on the rotating
    Earth at liftoff, as the bundled nominal is defined. No mass or events (unknown from
    telemetry: ``mass_kg`` is NaN); ``a_pi_m_s2`` is each interval's mean sensed acceleration."""
    r0 = frame.r_pad_li_m
    x0 = np.hstack([r0, np.cross(frame.omega_li_rad_s, r0)])
    t = telemetry.t_s
    x = integrate_telemetry(x0, telemetry, frame.pole_li)
    r_ecef, v_ecef = frame.li_to_ecef(t, x[:, :3], x[:, 3:])
    lat, lon, h = ecef_to_geodetic(r_ecef)
    a = telemetry.dv_pi_m_s / np.diff(t)[:, None]
    attrs = {"pad_lat_deg": frame.lat_rad / DEG_RAD, "pad_lon_deg": frame.lon_rad / DEG_RAD,
             "pad_h_m": frame.h_m, "azimuth_deg": frame.azimuth_rad / DEG_RAD,
             "provenance": f"built from the telemetry of {source or 'a flight'}"}
    return Nominal(frame=frame, telemetry=telemetry, x_li=x, a_pi_m_s2=np.vstack([a, a[-1:]]),
                   mass_kg=np.full(t.size, np.nan), r_ecef_m=r_ecef, v_ecef_m_s=v_ecef,
                   lat_deg=lat / DEG_RAD, lon_deg=lon / DEG_RAD, alt_m=h, events=(), attrs=attrs)


@lru_cache(maxsize=4)
def from_flight(path: str) -> Nominal:
    """:func:`from_telemetry` of a flight file's telemetry and launch frame."""
    from . import flight
    fl = flight.read_file(path)
    return from_telemetry(fl.frame, fl.telemetry, str(path))


@lru_cache(maxsize=4)
def load(path: str | None = None) -> Nominal:
    """The bundled nominal ascent (or a given file)."""
    return read_file(path if path else dataset_path(NOMINAL_FILE))


def default_config() -> AscentConfig:
    """Generator configuration of the bundled nominal (guidance still to solve)."""
    return AscentConfig(azimuth_deg=LAUNCH_AZIMUTH_DEG, phases=default_phases())
