"""``pfep-graph sweep``: the final uncertainty against one parameter's prior sigma.

Equivalent observations (report 2-33..2-39) on the final covariance of one run of each
estimator: the sequential filter's P_T and the factor graph's joint marginal, k = new prior
variance / old, many k from one run. With neglected parameters in the case the update is the
exact one of :func:`pfep_graph.estimation.sequential.equivalent_observation` (the rank-one
update of P_T alone is off there). Each k is also checked by re-running the filter with the
parameter's prior sigma times sqrt(k) (the per-source prior sigmas of a case,
``guidance_sigma`` / ``tracking_sigma``): the ``rerun`` columns.
"""
from __future__ import annotations

import csv
import io
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..data.h5io import atomic_write_text
from ..estimation import graph, linearize, sequential
from ..output.progress import SILENT, Progress

COLUMNS = ("source", "k", "sigma_factor", "rmsp_filter_m", "rmsp_graph_m", "rmsp_rerun_m",
           "rmsv_filter_m_s", "rmsv_graph_m_s", "rmsv_rerun_m_s", "sigma_filter", "sigma_graph",
           "sigma_rerun", "max_rel_sigma_diff_vs_rerun")


def _with_prior(case, par, factor: float):
    """The case with one parameter's prior sigma times ``factor`` (its tabulated value, before
    the sigma convention and factors, as the case file gives it)."""
    if par.kind == "guidance":
        own = dict(case.guidance_sigma)
        from ..data.report_tables import source_by_key
        base = own.get(par.id, source_by_key(par.id).sigma)
        own[par.id] = base * factor
        return replace(case, guidance_sigma=tuple(sorted(own.items())))
    own = dict(case.tracking_sigma)
    from ..model.mission import get_mission
    from ..data.report_tables import split_code
    st, et = split_code(par.id)
    base = own.get(par.id, get_mission(case.mission).station(st).bias_sigma(et))
    own[par.id] = base * factor
    return replace(case, tracking_sigma=tuple(sorted(own.items())))


def _rms(p):
    return float(np.sqrt(np.trace(p[:3, :3]))), float(np.sqrt(np.trace(p[3:6, 3:6])))


def sweep(ls, source, ks, nom, progress: Progress = SILENT) -> list:
    """Rows of the sweep of parameter ``source`` over ``ks`` (see the module docstring)."""
    i = 6 + ls.param_index(source)
    par = ls.params[i - 6]
    p0 = par.sigma ** 2
    neg = sequential.neglected_indices(ls)
    progress.info(f"sweep: filter and factor graph of case {ls.case.name!r}")
    pf = sequential.run(ls).p_final
    sol = graph.solve_covariance(ls)
    pg_all = sol.equivalent_sweep([par.id], ks)
    rows = []
    for k in ks:
        pk_f = sequential.equivalent_observation(pf, i, p0, float(k), neg)
        pk_g = pg_all[(par.id, float(k))]
        progress.info(f"sweep: k = {k:g}: re-running the filter with prior sigma x {np.sqrt(k):.4g}")
        ls_k = linearize.build(_with_prior(ls.case, par, float(np.sqrt(k))), nom)
        pr = sequential.run(ls_k).p_final
        sf, sr = np.sqrt(np.diag(pk_f)), np.sqrt(np.diag(pr))
        ok = sr > 0
        rows.append({
            "source": par.label, "k": float(k), "sigma_factor": float(np.sqrt(k)),
            "rmsp_filter_m": _rms(pk_f)[0], "rmsp_graph_m": _rms(pk_g)[0], "rmsp_rerun_m": _rms(pr)[0],
            "rmsv_filter_m_s": _rms(pk_f)[1], "rmsv_graph_m_s": _rms(pk_g)[1],
            "rmsv_rerun_m_s": _rms(pr)[1], "sigma_filter": float(sf[i]),
            "sigma_graph": float(np.sqrt(pk_g[i, i])), "sigma_rerun": float(sr[i]),
            "max_rel_sigma_diff_vs_rerun": float(np.max(np.abs(sf[ok] / sr[ok] - 1.0)))})
    return rows


def write(rows, ls, out_dir) -> list:
    """``sweep_<case>_<source>.csv`` and its figure; returns the file paths."""
    from ..output import figures
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"sweep_{ls.case.name}_{rows[0]['source']}"
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in r.items()})
    atomic_write_text(out / f"{stem}.csv", buf.getvalue())
    fig, ax = figures.new(f"Final RMSP against the prior sigma of {rows[0]['source']}, case "
                          f"{ls.case.name} (equivalent observations)")
    x = [r["sigma_factor"] for r in rows]
    ax.loglog(x, [r["rmsp_filter_m"] for r in rows], "k.-", label="sequential filter")
    ax.loglog(x, [r["rmsp_graph_m"] for r in rows], "r+", ms=9, label="factor graph")
    ax.loglog(x, [r["rmsp_rerun_m"] for r in rows], "bo", mfc="none", label="re-run (check)")
    ax.axvline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel("prior standard deviation / case's")
    ax.set_ylabel("final RMSP (m)")
    ax.legend(fontsize=7)
    fig_path = figures.save(fig, out / f"{stem}.png")
    return [out / f"{stem}.csv", fig_path]
