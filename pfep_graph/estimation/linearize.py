"""The linear system of a case, built and exported.

:func:`build` linearises a case at the nominal ascent (:mod:`.linear_system`) with the
g-sensitive coefficient scale the case asks for (:mod:`.g_sensitive_scale`). The state order
of every matrix (docs/design.md, "Identifiers"): position (3, li), velocity (3, li),
guidance error sources by program number, tracking biases by Appendix A code.

Exported as HDF5 (schema ``linear_system``, version 1) so that external tools
can check the estimators: see :func:`write` for the layout.
"""
from __future__ import annotations

import numpy as np

from ..data.h5io import atomic_h5, open_h5, put, put_strings, read, read_bool, read_strings
from ..model.cases import Case
from .g_sensitive_scale import resolve_g_scale
from .linear_system import LinearSystem, assemble

SCHEMA = "linear_system"
SCHEMA_VERSION = 1


def build(case: Case, nom, epochs=None, stations=None, receivers=None) -> LinearSystem:
    """Linearise a case at the nominal ascent (``stations``, ``receivers``: see
    :func:`.linear_system.assemble`; by default the receivers of the case's mission whose
    fixes the case asks for, :func:`pfep_graph.model.cases.receivers_for`)."""
    from ..model.cases import receivers_for
    receivers = receivers_for(case) if receivers is None else receivers
    return assemble(case, nom, resolve_g_scale(case, nom), epochs, stations=stations,
                    receivers=receivers)


def write(ls: LinearSystem, path) -> None:
    """Export the linear system (schema ``linear_system`` v1).

    Datasets: ``t_epoch_s`` (K+1,); ``phi`` (K, 6, 6) and ``phi_u`` (K, 6, d)
    with ``x_{j+1} = phi_j x_j + phi_u_j u``; ``q`` (K, 6, 6); ``p0`` (n, n)
    the initial covariance over the whole state; ``param_id`` and
    ``param_kind``, ``param_neglected``; observations ``obs_t_s``,
    ``obs_epoch``, ``obs_station``, ``obs_kind``, ``obs_h`` (M, 6),
    ``obs_g`` (M, n_tracking) dense, ``obs_r`` (M,) variances. State order:
    position, velocity (li), guidance by program number, tracking by code.
    """
    n = ls.n_state
    p0 = np.zeros((n, n))
    p0[:6, :6] = ls.p0_x
    p0[6:, 6:] = np.diag(ls.prior_sigma**2)
    with atomic_h5(path, SCHEMA, SCHEMA_VERSION) as f:
        f.attrs["case"] = ls.case.name
        f.attrs["state_order"] = ("x y z (m, li), vx vy vz (m/s, li), guidance by program "
                                  "number, tracking biases by Appendix A code")
        put(f, "t_epoch_s", ls.t_epoch, "s")
        put(f, "x_nominal", ls.x_nom, "m, m/s")
        put(f, "phi", ls.phi, "mixed (state units)")
        put(f, "phi_u", ls.phi_u, "mixed (state units per source unit)")
        put(f, "q", ls.q, "m^2, m^2/s, m^2/s^2")
        put(f, "p0", p0, "state units squared")
        put(f, "param_id", np.array([p.id for p in ls.params]), "-")
        put_strings(f, "param_kind", [p.kind for p in ls.params])
        put(f, "param_neglected", np.array([p.neglected for p in ls.params]), "-")
        put(f, "param_sigma", ls.prior_sigma, "SI unit of each parameter")
        put(f, "coef_scale", ls.coef_scale if ls.coef_scale is not None else np.ones(ls.n_guidance),
            "-", "effective sensitivity multiplier of each guidance source (already in phi_u)")
        put(f, "obs_t_s", ls.obs_t, "s")
        put(f, "obs_epoch", ls.obs_epoch, "-")
        put(f, "obs_station", ls.obs_station, "-")
        put_strings(f, "obs_kind", ls.obs_kind)
        put(f, "obs_h", ls.obs_h, "observable unit per state unit")
        put(f, "obs_g", ls.obs_g_dense, "observable unit per parameter unit")
        put(f, "obs_r", ls.obs_r, "observable unit squared")


def read_export(path) -> dict:
    """Read an exported linear system into plain arrays (for external checks)."""
    with open_h5(path, SCHEMA, 1, SCHEMA_VERSION) as f:
        out = {k: read(f, k, None, path=path, finite=True, dtype=float if k not in (
            "param_id", "obs_epoch", "obs_station") else int)
               for k in ("t_epoch_s", "phi", "phi_u", "q", "p0", "param_id", "param_sigma",
                         "obs_t_s", "obs_epoch", "obs_station", "obs_h", "obs_g", "obs_r")}
        n_par, n_obs = out["param_id"].size, out["obs_t_s"].size
        out["param_kind"] = read_strings(f, "param_kind", shape=(n_par,), path=path)
        out["param_neglected"] = read_bool(f, "param_neglected", shape=(n_par,), path=path)
        out["obs_kind"] = read_strings(f, "obs_kind", shape=(n_obs,), path=path)
    return out
