"""What a reconstruction leaves behind: HDF5, tables, figures, the CCSDS OEM, the HTML page.

:func:`reconstruction_outputs` writes them (``pfep-graph reconstruct`` and the main job's
reconstruction section); :func:`truth_comparison` measures a reconstruction of a simulated
flight against its truth (also for the Monte Carlo runs).
"""
from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ..data import ccsds
from ..data.h5io import atomic_h5, atomic_write_text, put, put_strings
from ..data.json_writer import write_json
from ..estimation.reconstruct import residual_statistics
from ..model.parameters import SIGMA_CONVENTION_NOTE
from ..output.html_report import reconstruction_report
from ..physics.constants import AS512_LIFTOFF_UTC
from ..physics.frames import OMEGA_EI_RAD_S


def _ecef_state_and_cov(rec):
    """Best estimate and covariance in ECEF (v relative to the Earth)."""
    fr = rec.flight.frame
    r_e, v_e = fr.li_to_ecef(rec.t_s, rec.x_li[:, :3], rec.x_li[:, 3:])
    rot = np.swapaxes(fr.li_R_ecef(rec.t_s), -1, -2)               # ecef_R_li
    w = np.array([[0.0, -OMEGA_EI_RAD_S[2], 0.0], [OMEGA_EI_RAD_S[2], 0.0, 0.0], [0.0, 0.0, 0.0]])
    j = np.zeros((rec.t_s.size, 6, 6))
    j[:, :3, :3] = rot
    j[:, 3:, 3:] = rot
    j[:, 3:, :3] = -w @ rot
    cov = j @ rec.p_x @ np.swapaxes(j, -1, -2)
    return r_e, v_e, cov


def truth_comparison(rec) -> dict | None:
    """Errors against the truth of a simulated flight."""
    tr = rec.flight.truth
    if tr is None:
        return None
    xt = tr["x_li"][rec.ls.epoch_sample]
    err = rec.x_li - xt
    p_end = rec.p_x[-1]
    nees = float(err[-1] @ np.linalg.solve(p_end, err[-1]))
    # every epoch's NEES but liftoff's (the state at liftoff is known: P = 0)
    nees_k = np.einsum("ki,ki->k", err[1:], np.linalg.solve(rec.p_x[1:], err[1:, :, None])[..., 0])
    true_par = {int(p): v for p, v in zip(tr["guidance_program"], tr["guidance_error"])}
    true_par.update({int(c): v for c, v in zip(tr["tracking_code"], tr["tracking_bias"])})
    t_vec = np.array([true_par.get(p.id, 0.0) for p in rec.params])
    e_par = rec.estimate - t_vec
    gi = [i for i, p in enumerate(rec.params) if p.kind == "guidance"]
    pg = rec.p_params[np.ix_(gi, gi)]
    nees_g = float(e_par[gi] @ np.linalg.solve(pg, e_par[gi]))
    return {"position_error_end_m": float(np.linalg.norm(err[-1, :3])),
            "velocity_error_end_m_s": float(np.linalg.norm(err[-1, 3:])),
            "nees_state_end": nees, "nees_guidance": nees_g, "nees_state": nees_k,
            "nees_trajectory_mean": float(nees_k.mean()),
            "state_error": err, "param_error": e_par, "param_truth": t_vec}


def _write_reconstruction_h5(rec, path, r_e, v_e) -> None:
    """The reconstruction file (schema ``reconstruction`` v1, docs/schemas.md)."""
    with atomic_h5(path, "reconstruction", 1) as f:
        f.attrs["case"] = rec.case.name
        f.attrs["sigma_convention"] = SIGMA_CONVENTION_NOTE[rec.case.sigma_convention]
        f.attrs["iterations"] = rec.iterations
        f.attrs["converged"] = rec.converged
        f.attrs["chi2"] = rec.chi2
        f.attrs["dof"] = rec.dof
        put(f, "t_s", rec.t_s, "s")
        put(f, "x_li", rec.x_li, "m, m/s", "best-estimate state, launch-inertial")
        put(f, "p_x", rec.p_x, "m^2, m^2/s, m^2/s^2", "smoothed covariance, launch-inertial")
        put(f, "r_ecef_m", r_e, "m")
        put(f, "v_ecef_m_s", v_e, "m/s")
        put(f, "param_id", np.array([p.id for p in rec.params]), "-")
        put_strings(f, "param_name", [p.name for p in rec.params])
        put_strings(f, "param_unit", [p.unit for p in rec.params])
        put(f, "estimate", rec.estimate, "SI (per parameter)")
        put(f, "sigma", rec.sigma, "SI (per parameter)")
        put(f, "p_params", rec.p_params, "SI")
        g = f.create_group("residuals")
        put(g, "t_s", rec.residuals["t_s"], "s")
        put(g, "station", rec.residuals["station"], "-")
        put_strings(g, "kind", rec.residuals["kind"])
        put(g, "residual", rec.residuals["residual"], "SI (m for range, rad for angles)")
        put(g, "normalized", rec.residuals["normalized"], "-")
        put(g, "used", rec.residuals["used"], "-")
        put(g, "weight", rec.residuals["weight"], "-")
        h = f.create_group("convergence")
        put(h, "cost", np.array([x["cost"] for x in rec.history]), "-")
        put(h, "max_step", np.array([x["max_step"] for x in rec.history]), "m, mm/s, prior sigma")


def _write_residual_statistics(stats, path) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(stats[0].keys()) if stats else ["station"])
    w.writeheader()
    w.writerows(stats)
    atomic_write_text(path, buf.getvalue())


def _estimates_markdown(rec, screen, truth) -> str:
    """estimates.md: every source's and bias's estimate, sigma and screen (and truth)."""
    lines = ["| source | name | estimate | sigma | prior sigma | z (vs spec) | flagged |" +
             (" truth | error / sigma |" if truth else ""),
             "|---:|---|---:|---:|---:|---:|---|" + ("---:|---:|" if truth else "")]
    for i, (row, p) in enumerate(zip(screen, [p for p in rec.params if p.kind == "guidance"])):
        j = rec.params.index(p)
        extra = (f" {truth['param_truth'][j]:.4e} | {truth['param_error'][j] / rec.sigma[j]:+.2f} |"
                 if truth else "")
        lines.append(f"| {row['source']} | {row['name']} | {row['estimate']:.4e} | {row['sigma']:.4e} | "
                     f"{p.sigma:.4e} | {row['z']:.2f} | {'**yes**' if row['flagged'] else ''} |" + extra)
    for j, p in enumerate(rec.params):
        if p.kind == "tracking":
            extra = (f" {truth['param_truth'][j]:.4e} | {truth['param_error'][j] / rec.sigma[j]:+.2f} |"
                     if truth else "")
            lines.append(f"| {p.id} | {p.name} | {rec.estimate[j]:.4e} | {rec.sigma[j]:.4e} | {p.sigma:.4e} "
                         f"| | |" + extra)
    return "\n".join(lines) + "\n"


def model_adequacy(rec) -> dict:
    """The ``model_adequacy`` entry of reconstruction.json (docs/schemas.md)."""
    a = rec.adequacy
    keep = ("station", "observable", "test", "statistic", "p_value", "suggest", "suggest_code",
            "chi2_reduction")
    return {"p_value": a["p_value"], "false_alarm_rate": a["false_alarm_rate"], "tests": a["tests"],
            "per_test_level": a["per_test_level"], "correction": a["correction"], "chi2": a["chi2"],
            "dof": a["dof"], "whitening": ("residual / sigma of each used radar measurement; each GNSS fix's 3 "
                         "residuals multiplied by L^-1 of its covariance L L^T"),
            "flags": [{k: f.get(k) for k in keep} for f in a["flags"]]}


def estimated_parameters(rec) -> list:
    """Every parameter of the model with why it is there (reconstruction.json ``parameters``)."""
    out = []
    for i, p in enumerate(rec.params):
        out.append({"id": int(p.id), "kind": p.kind, "name": p.name, "unit": p.unit,
                    "estimated": not p.neglected, "reason": rec.reasons[i] if rec.reasons else "",
                    "estimate": float(rec.estimate[i]), "sigma": float(rec.sigma[i]),
                    "prior_sigma": float(p.sigma)})
    return out


def model_line(rec) -> str:
    """One sentence: what the model estimates (the console and the report)."""
    est = [p for p in rec.params if not p.neglected]
    ng = sum(1 for p in est if p.kind == "guidance")
    st = sorted({p.station for p in est if p.kind == "tracking"})
    src = ("from the flight's data" if rec.case.tracking_model == "data"
           else f"from case {rec.case.name!r}'s list")
    return (f"estimated {len(est)} parameters: {ng} platform error sources and {len(est) - ng} tracking "
            f"parameters of {len(st)} stations ({src}); {len(rec.left_out)} held at zero "
            f"(no prior sigma); {len(rec.separability.get('groups', []))} inseparable group(s)")


def model_listing(rec) -> list:
    """Every estimated parameter, grouped, with why (console lines): the
    platform sources, then one line per station."""
    est = [(p, rec.reasons[i] if rec.reasons else "") for i, p in enumerate(rec.params) if not p.neglected]
    g = [p.id for p, _ in est if p.kind == "guidance"]
    lines = []
    if g:
        lines.append(f"platform error sources {', '.join(map(str, g))}: the platform model of case "
                     f"{rec.case.name!r}")
    by_station: dict = {}
    for p, why in est:
        if p.kind == "tracking":
            by_station.setdefault(p.station, []).append((p, why))
    for st, items in sorted(by_station.items()):
        label = items[0][0].name.rsplit(" ", 1)[0]
        what = ", ".join(p.name.rsplit(" ", 1)[1] for p, _ in items)
        why = ("from its data: a bias of each observable it reports, its location, its clock"
               if rec.case.tracking_model == "data" else f"in the tracking list of case {rec.case.name!r}")
        lines.append(f"station {st} {label}: {what} ({why})")
    for x in rec.left_out:
        lines.append(f"held at zero: {x['code']} ({x['reason']})")
    for grp in rec.separability.get("groups", []):
        lines.append(f"inseparable: {', '.join(grp['sources'])} (the data cannot tell them apart; "
                     f"calibrate one of {', '.join(grp['calibrate_one_of']) or 'them'})")
    return lines


def _summary(rec, truth, figs) -> dict:
    summary = {"case": rec.case.name, "sigma_convention": rec.case.sigma_convention,
               "sigma_convention_note": SIGMA_CONVENTION_NOTE[rec.case.sigma_convention]
               + "; the radar sigmas are the flight file's",
               "iterations": rec.iterations, "converged": rec.converged,
               "chi2": rec.chi2, "dof": rec.dof, "chi2_per_dof": rec.chi2 / max(rec.dof, 1),
               "chi2_measurements": rec.chi2_measurements, "chi2_prior": rec.chi2_prior,
               "model": model_line(rec), "tracking_model": rec.case.tracking_model,
               "parameters": estimated_parameters(rec), "held_at_zero": list(rec.left_out),
               "separability": {k: rec.separability.get(k, []) for k in
                                ("unobservable", "groups", "weakly_separable", "strong_correlations")},
               "model_adequacy": model_adequacy(rec),
               "edited": len(rec.edited), "flagged_sources": rec.flagged_sources(),
               "warnings": list(rec.warnings),
               "rmsp_end_m": float(np.sqrt(np.trace(rec.p_x[-1][:3, :3]))),
               "rmsv_end_m_s": float(np.sqrt(np.trace(rec.p_x[-1][3:, 3:]))),
               "seconds": rec.timings.get("total_s"),
               "files": ["reconstruction.h5", "residual_statistics.csv", "estimates.md"]
               + [p.name for p in figs]}
    if truth:
        for k in ("position_error_end_m", "velocity_error_end_m_s", "nees_state_end", "nees_guidance"):
            summary[k] = truth[k]
    return summary


def _write_oem(rec, path, epoch0, r_e, v_e, cov_e, object_name, object_id) -> list:
    """trajectory.oem, naming the object from the options or the flight file
    (never invented: UNKNOWN, with a warning, when neither gives it); the warnings."""
    warn = []
    name = object_name or rec.flight.attrs.get("object_name")
    oid = object_id or rec.flight.attrs.get("object_id")
    if not (name and oid):
        warn.append("trajectory.oem names the object UNKNOWN (OBJECT_NAME and/or OBJECT_ID): give "
                    "--object-name / --object-id, or the flight file attributes object_name / object_id")
    ccsds.write_oem(path, rec.t_s, r_e, v_e, cov_e, epoch0_utc=epoch0,
                    object_name=name or "UNKNOWN", object_id=oid or "UNKNOWN", ref_frame="ITRF",
                    comments=["pfep-graph best-estimate trajectory with smoothed covariance",
                              f"case {rec.case.name}; ECEF (WGS-84) labelled ITRF",
                              "covariance: " + SIGMA_CONVENTION_NOTE[rec.case.sigma_convention]])
    return warn


def reconstruction_outputs(rec, out_dir, epoch0_utc: str | None = None, object_name: str | None = None,
                           object_id: str | None = None) -> dict:
    """Write a reconstruction's results: HDF5, tables, figures, OEM; return
    the summary numbers. Without a UTC of liftoff (``epoch0_utc`` or the flight's
    attribute) the OEM is skipped and the summary's warnings say how to get it."""
    from ..output import figures  # matplotlib, only where figures are drawn

    epoch0 = epoch0_utc or rec.flight.attrs.get("epoch0_utc")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    truth = truth_comparison(rec)
    screen = rec.malfunction_screen()
    stats = residual_statistics(rec)
    r_e, v_e, cov_e = _ecef_state_and_cov(rec)
    _write_reconstruction_h5(rec, out / "reconstruction.h5", r_e, v_e)
    _write_residual_statistics(stats, out / "residual_statistics.csv")
    atomic_write_text(out / "estimates.md", _estimates_markdown(rec, screen, truth))
    figs = figures.reconstruction_figures(rec, truth, out)
    summary = _summary(rec, truth, figs)
    if epoch0:
        summary["warnings"] += _write_oem(rec, out / "trajectory.oem", epoch0, r_e, v_e, cov_e,
                                          object_name, object_id)
        summary["files"].append("trajectory.oem")
    else:
        summary["warnings"].append("no trajectory.oem: the flight file has no epoch0_utc (UTC of liftoff) "
                                   f"and no --epoch0 was given; rerun with e.g. --epoch0 {AS512_LIFTOFF_UTC} "
                                   "or set the flight attribute epoch0_utc (docs/schemas.md, 'flight')")
    reconstruction_report(rec, summary, stats, screen, out)
    summary["files"].append("report.html")
    write_json(out / "reconstruction.json", summary)
    return summary
