"""Results of an estimator run: HDF5 file, report units, deterministic errors.

HDF5 schema ``results`` (version 1), written atomically:

=========================  =============  ====================================
dataset                    units          content
=========================  =============  ====================================
t_s                        s              (K+1,) epochs
sigma                      SI per column  (K+1, n) standard deviations, state order
p_xx                       m^2 ...        (K+1, 6, 6) position/velocity block, li
sigma_udc                  m, m/s         (K+1, 6) UP, DR, CR position then velocity
rmsp_m, rmsv_m_s           m, m/s         (K+1,)
p_final                    SI             (n, n) total covariance at the end
deterministic_errors       SI per row     (n, n_params) P_ij / sigma_j at the end
param_id, param_kind,      -              parameter identity (program number or code)
param_name, param_unit,
param_neglected,
prior_sigma                SI             prior standard deviations
outputs/t_<time>/p         SI             full covariance at extra output times
=========================  =============  ====================================

Attributes: ``case`` (name), ``estimator`` ("sequential" or "graph"),
``case_json`` (the full case), ``state_order``.
"""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..physics.constants import REPORT_UNIT_TO_SI
from .h5io import atomic_h5, open_h5, put, put_strings, read, read_strings
from .report_tables import load_error_sources

SCHEMA = "results"
SCHEMA_VERSION = 1
STATE_LABELS_UDC = ("UP", "DR", "CR", "UPD", "DRD", "CRD")
# report units of the tracking error types (the printed magnitudes of Appendix A)
TRACKING_REPORT_UNIT = {1: "km", 2: "km/s", 3: "rad", 4: "rad", 5: "rad/s", 6: "rad/s",
                        7: "km", 8: "km", 9: "km", 10: "s", 19: "km", 20: "km", 21: "km",
                        22: "km/s", 23: "km/s", 24: "km/s"}


def report_unit(param) -> str:
    """The report's unit of a parameter (Appendix A printout)."""
    if param.kind == "guidance":
        return {s.program: s.unit_report for s in load_error_sources()}[param.id]
    return TRACKING_REPORT_UNIT[param.error_type]


def to_report(value, param):
    """SI value of a parameter to the report's unit."""
    return value / REPORT_UNIT_TO_SI[report_unit(param)]


def deterministic_errors(p, n_params):
    """P_ij / sigma_j for the parameter columns: the deviation of each state
    element's estimation error caused by error source j at its standard
    deviation (our reading of Appendix A's DETERMINISTIC ERRORS: the printed
    columns start with the source's own sigma, P_jj / sigma_j)."""
    n = p.shape[0]
    cols = np.arange(n - n_params, n)
    sig = np.sqrt(np.maximum(np.diag(p)[cols], 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(sig > 0, p[:, cols] / sig, 0.0)
    return d


def udc_transform(ls, epoch=-1):
    """(n, n) transform putting position and velocity into UP, DR, CR."""
    from ..physics.frames import udc_R_li
    rot = udc_R_li(ls.x_nom[epoch, :3])
    t = np.eye(ls.n_state)
    t[:3, :3] = rot
    t[3:6, 3:6] = rot
    return t


def estimator_name(res) -> str:
    """Which estimator made a result: "sequential", "graph (filtered)" or
    "graph (smoothed)" (the filter's results carry no label)."""
    return res.info.get("estimator", "sequential")


def write(res, path) -> None:
    """Write a :class:`sequential.FilterResult` (or a graph result with the
    same attributes) as a results file; attribute ``estimator`` says which
    estimator made it (:func:`estimator_name`)."""
    ls = res.ls
    with atomic_h5(path, SCHEMA, SCHEMA_VERSION) as f:
        f.attrs["case"] = ls.case.name
        f.attrs["estimator"] = estimator_name(res)
        f.attrs["case_json"] = json.dumps(asdict(ls.case), default=str)
        f.attrs["state_order"] = ("position x y z (li, m), velocity (li, m/s), guidance by "
                                  "program number, tracking by Appendix A code")
        put(f, "t_s", ls.t_epoch, "s")
        put(f, "sigma", res.sigma, "SI (per column)")
        put(f, "p_xx", res.p_xx, "m^2, m^2/s, m^2/s^2")
        put(f, "sigma_udc", res.sigma_udc(), "m, m/s")
        put(f, "rmsp_m", res.rmsp_m(), "m")
        put(f, "rmsv_m_s", res.rmsv_m_s(), "m/s")
        put(f, "p_final", res.p_final, "SI")
        put(f, "deterministic_errors", deterministic_errors(res.p_final, len(ls.params)), "SI (per row)")
        put(f, "param_id", np.array([p.id for p in ls.params], dtype=int), "-")
        put_strings(f, "param_kind", [p.kind for p in ls.params])
        put_strings(f, "param_name", [p.name for p in ls.params])
        put_strings(f, "param_unit", [p.unit for p in ls.params])
        put(f, "param_neglected", np.array([p.neglected for p in ls.params]), "-")
        put(f, "prior_sigma", ls.prior_sigma, "SI (per parameter)")
        g = f.create_group("outputs")
        for j, p in sorted(res.p_full.items()):
            sub = g.create_group(f"t_{ls.t_epoch[j]:.3f}")
            sub.attrs["epoch"] = int(j)
            put(sub, "p", p, "SI")


def read_file(path) -> dict:
    """Read a results file into a dict of arrays (validated)."""
    path = Path(path)
    with open_h5(path, SCHEMA, 1, SCHEMA_VERSION) as f:
        out = {"case": f.attrs["case"], "estimator": f.attrs["estimator"]}
        t = read(f, "t_s", "s", shape=(None,), path=path)
        n = int(f["prior_sigma"].shape[0]) + 6
        out["t_s"] = t
        out["sigma"] = read(f, "sigma", "SI (per column)", shape=(t.size, n), path=path)
        out["p_xx"] = read(f, "p_xx", "m^2, m^2/s, m^2/s^2", shape=(t.size, 6, 6), path=path)
        out["p_final"] = read(f, "p_final", "SI", shape=(n, n), path=path)
        out["rmsp_m"] = read(f, "rmsp_m", "m", shape=(t.size,), path=path)
        out["param_id"] = read(f, "param_id", "-", shape=(n - 6,), path=path, dtype=int)
        out["prior_sigma"] = read(f, "prior_sigma", "SI (per parameter)", shape=(n - 6,), path=path)
        out["param_kind"] = read_strings(f, "param_kind", shape=(n - 6,), path=path)
    return out
