"""The main job (``pfep-graph run``) and its sections.

Each section computes its numbers, writes its figures and tables into the
output folder and returns a JSON-ready dict; ``run`` writes them together
into ``summary.json`` (atomically, at the end).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .._version import __version__
from ..data.h5io import atomic_write_text
from ..data.json_writer import write_json
from ..data.report_tables import load_stations
from ..model.tracking_schedule import ELEVATION_MASK_DEG, visibility_seconds
from ..model.parameters import SIGMA_CONVENTION_NOTE
from ..output.progress import SILENT, Progress
from ..physics.constants import G0_M_S2

DEFAULT_OUT = Path("pfep-graph-output")


def _stage_windows(nom, stations):
    """Boolean masks of the first and second stage's burns: the report's S-IC and S-II for
    the bundled Saturn V-class nominal, else the first two propulsion phases of the
    reference trajectory's events."""
    t = nom.t_s
    if stations is None:
        return t < 161.6, (t > 164.0) & (t < 548.2)
    starts = sorted(tt for name, tt in nom.events if name.endswith(" start"))
    b1 = starts[1] if len(starts) > 1 else t[-1]
    b2 = starts[2] if len(starts) > 2 else t[-1] + 1.0
    return t < b1, (t > b1) & (t < b2)


def trajectory_section(nom, out_dir, progress: Progress = SILENT, stations=None) -> dict:
    """Section ``trajectory``: the nominal ascent and Figs 4-1 to 4-3 (``stations``: a
    mission's trackers; default the nine radars of Table 5-2)."""
    from ..output import figures

    s_ic, s_ii = _stage_windows(nom, stations)
    stations = load_stations() if stations is None else stations
    progress.info(f"trajectory: visibility of the {len(stations)} stations")
    vis = visibility_seconds(nom, stations, ELEVATION_MASK_DEG)
    a = np.linalg.norm(nom.a_pi_m_s2, axis=1)
    ratio = np.abs(nom.a_pi_m_s2[:, 2]) / np.where(a > 0, a, 1.0)
    t = nom.t_s
    progress.info("trajectory: figures 4-1, 4-2, 4-3")
    out = Path(out_dir)
    figs = [figures.fig_4_1_altitude(nom, out), figures.fig_4_2_ground_track(nom, stations, vis, out),
            figures.fig_4_3_acceleration(nom, out)]
    return {
        "t_end_s": float(t[-1]),
        "altitude_end_m": float(nom.alt_m[-1]),
        "speed_inertial_end_m_s": float(np.linalg.norm(nom.v_li_m_s[-1])),
        "max_nongrav_accel_g": float(a.max() / G0_M_S2),
        "max_nongrav_accel_first_stage_g": float(a[s_ic].max() / G0_M_S2),
        "max_nongrav_accel_second_stage_g": float(a[s_ii].max() / G0_M_S2),
        "max_crossrange_accel_ratio": float(ratio.max()),
        "launch_azimuth_deg": float(nom.attrs["azimuth_deg"]),
        "elevation_mask_deg": ELEVATION_MASK_DEG,
        "visible_s": vis,
        "figures": [p.name for p in figs],
    }


def _fmt(x):
    if x == 0:
        return "0"
    return f"{x:.3g}" if abs(x) >= 1e-3 else f"{x:.2e}"


def budget_section(nom, out_dir, progress: Progress = SILENT) -> dict:
    """Section ``budget``: the no-tracking error budget (Table 5-1, Figs 5-1..5-8)."""
    from ..estimation.linearize import build
    from ..model.cases import get_case
    from ..output import figures
    from . import budget as bud

    progress.info("budget: 30 platform error sources propagated without tracking")
    case = get_case("no_tracking")
    b = bud.compute(build(case, nom))
    lit = bud.literal_budget(nom)
    progress.info("budget: experiments on the sources that differ from Table 5-1 by > 3x")
    notes = bud.explanations(nom, b)
    rows = bud.table_5_1(b, lit, notes)
    out = Path(out_dir)
    figs = figures.budget_figures(b, out, case.sigma_convention)
    # the table, as CSV and Markdown
    import csv
    import io
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0].keys()))
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(out / "table_5_1_budget.csv", buf.getvalue())
    end = b.sigma_udc[-1]
    largest = ["UP", "DR", "CR"][int(np.argmax(end[:3]))]
    md = ["# Table 5-1: order of importance of the platform errors (no tracking, t = "
          f"{b.t_s[-1]:.3f} s)", "",
          f"RMSP {b.rmsp_m[-1]:.1f} m (report 500 m), RMSV {b.rmsv_m_s[-1]:.3f} m/s (report 2 m/s). "
          f"Position sigma UP {end[0]:.0f} m, DR {end[1]:.0f} m, CR {end[2]:.0f} m: the largest is "
          f"{largest}. Section 5.1 says UP is the largest; Table 5-1 itself forces at least ~400 m "
          "into cross range (sources 17, 3, 16, 6, 20, 12, 19 act only there), so that statement "
          "cannot hold for the no-tracking case (docs/design.md, \"Section 5.1's largest error\").", "",
          f"g-sensitive sources 22-30: coefficients x {b.g_sensitive_scale:.4f} (**inferred** from "
          "Table 5-1 sources 27 and 30, the project's only calibration; their sigmas stay the "
          "literal values); the literal column uses the report's coefficients as printed.", "",
          "| rank | prog | source | RMSPP (m) | report rank | report (m) | ratio | literal (m) | UP / DR / CR (m) | why |",
          "|---:|---:|---|---:|---:|---:|---:|---:|---|---|"]
    for r in rows:
        md.append(f"| {r['rank']} | {r['program']} | {r['name']} | {_fmt(r['rmspp_m'])} | {r['report_rank']} | "
                  f"{_fmt(r['report_rmspp_m'])} | {_fmt(r['ratio'])} | {_fmt(r['rmspp_literal_m'])} | "
                  f"{_fmt(r['up_m'])} / {_fmt(r['dr_m'])} / {_fmt(r['cr_m'])} | {r['note']} |")
    atomic_write_text(out / "table_5_1_budget.md", "\n".join(md) + "\n")
    return {
        "sigma_convention": SIGMA_CONVENTION_NOTE[case.sigma_convention],
        "rmsp_end_m": float(b.rmsp_m[-1]),
        "rmsv_end_m_s": float(b.rmsv_m_s[-1]),
        "sigma_up_dr_cr_end_m": [float(v) for v in end[:3]],
        "largest_position_direction": largest,
        "rmspp_m": {str(p): float(v) for p, v in zip(b.programs, b.rmspp_m)},
        "rank": b.rank(),
        "g_sensitive_scale_inferred": b.g_sensitive_scale,
        "explanations": {str(k): v for k, v in notes.items()},
        "figures": [p.name for p in figs] + ["table_5_1_budget.md", "table_5_1_budget.csv"],
    }


def _case_system(nom, case_name: str, ls=None):
    """The named case linearised at ``nom`` (or ``ls`` when given: built once
    for several sections)."""
    from ..estimation import linearize
    from ..model.cases import get_case

    if ls is not None and ls.case.name == case_name:
        return ls.case, ls
    case = get_case(case_name)
    return case, (ls if ls is not None and ls.case == case else linearize.build(case, nom))


def filter_section(nom, out_dir, progress: Progress = SILENT, case_name: str = "nominal",
                   ls=None) -> dict:
    """Section ``filter``: the nominal case with the sequential PFEP, its
    Appendix A printout and results file."""
    from ..data import results_file as results
    from ..estimation import sequential
    from ..output import printout

    progress.info(f"filter: sequential covariance analysis, case {case_name!r}")
    case, ls = _case_system(nom, case_name, ls)
    res = sequential.run(ls)
    out = Path(out_dir)
    results.write(res, out / f"{case.name}_filter_results.h5")
    atomic_write_text(out / f"{case.name}_printout.txt", printout.render(res))
    ids = {p.id for p in ls.guidance}
    corr = {f"{a}/{b}": res.correlation(a, b) for a, b in ((2, 18), (4, 18), (3, 17), (6, 16))
            if a in ids and b in ids}
    udc = res.sigma_udc()[-1]
    return {
        "case": case.name,
        "sigma_convention": SIGMA_CONVENTION_NOTE[case.sigma_convention],
        "rmsp_end_m": float(res.rmsp_m()[-1]),
        "rmsv_end_m_s": float(res.rmsv_m_s()[-1]),
        "sigma_end": {p.label: float(res.sigma[-1, 6 + i]) for i, p in enumerate(ls.params)},
        "percent_decrease": {str(k): v for k, v in res.percent_decrease().items()
                             if k in {p.id for p in ls.guidance}},
        "corr": corr,
        "rms_up_dr_cr_end_m": [float(x) for x in udc[:3]],
        "rms_up_dr_cr_end_m_s": [float(x) for x in udc[3:]],
        "n_observations": int(ls.obs_t.size),
        "files": [f"{case.name}_filter_results.h5", f"{case.name}_printout.txt"],
    }


def reproduction_section(nom, out_dir, progress: Progress = SILENT) -> dict:
    """Section ``reproduction``: every published number beside ours."""
    from . import reproduction as reproduce

    rep_dir = Path(out_dir) / "reproduction"
    _, _, summ = reproduce.build(nom, rep_dir, progress)
    return {"report": "reproduction/reproduction.html", "markdown": "reproduction/reproduction.md",
            "tables": summ}


def run_mission(mission, out_dir=None, progress: Progress = SILENT) -> dict:
    """The main job on a mission other than the report's: the sections of the default run
    for that mission (trajectory, budget, filter, graph, reconstruction of a simulated flight of
    the mission) and the section ``mission``; the report's reproduction belongs to
    ``tr-da1569`` only. Returns the summary dict."""
    from ..estimation import linearize
    from ..model.cases import get_case
    from . import mission_report

    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT
    out.mkdir(parents=True, exist_ok=True)
    progress.info(f"loading the reference trajectory of mission {mission.name}")
    nom = mission.nominal()
    case = get_case(None, mission=mission)
    summary = {"pfep_graph_version": __version__}
    summary["trajectory"] = trajectory_section(nom, out, progress, stations=mission.stations)
    summary["budget"] = mission_report.budget_section(mission, case, nom, out, progress)
    ls = linearize.build(case, nom)
    summary["filter"] = filter_section(nom, out, progress, case_name=case.name, ls=ls)
    summary["graph"] = graph_section(nom, out, progress, case_name=case.name, ls=ls)
    summary["reconstruction"] = reconstruction_section(nom, out, progress, mission=mission)
    summary["mission"] = mission_report.mission_section(mission, ls, out, progress)
    write_json(out / "summary.json", summary)
    from ..output.html_report import run_report
    run_report(summary, out)
    progress.info(f"wrote {out / 'summary.json'} and {out / 'report.html'}")
    return summary


def run(out_dir=None, progress: Progress = SILENT, nominal_path=None, mission=None) -> dict:
    """The main job on the bundled defaults (or on ``mission``); returns the summary dict."""
    from ..data import nominal as nominal_mod
    from ..model.mission import DEFAULT_MISSION, get_mission

    if mission is not None and get_mission(mission).name != DEFAULT_MISSION:
        return run_mission(get_mission(mission), out_dir, progress)
    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT
    out.mkdir(parents=True, exist_ok=True)
    progress.info("loading the nominal ascent")
    nom = nominal_mod.load(nominal_path)
    summary = {"pfep_graph_version": __version__}
    summary["trajectory"] = trajectory_section(nom, out, progress)
    summary["budget"] = budget_section(nom, out, progress)
    from ..estimation import linearize
    from ..model.cases import get_case
    ls = linearize.build(get_case("nominal"), nom)        # shared by the filter and graph sections
    summary["filter"] = filter_section(nom, out, progress, ls=ls)
    summary["graph"] = graph_section(nom, out, progress, ls=ls)
    summary["reconstruction"] = reconstruction_section(nom, out, progress)
    summary["reproduction"] = reproduction_section(nom, out, progress)
    from . import mission_report
    summary["mission"] = mission_report.mission_section(get_mission(DEFAULT_MISSION), ls, out,
                                                        progress)
    write_json(out / "summary.json", summary)
    from ..output.html_report import run_report
    run_report(summary, out)
    progress.info(f"wrote {out / 'summary.json'} and {out / 'report.html'}")
    return summary


def compare_estimators(ls, progress: Progress = SILENT) -> dict:
    """Both estimators on one linear system: final-epoch agreement and times."""
    import time

    from ..estimation import graph, sequential

    t0 = time.perf_counter()
    res = sequential.run(ls)
    t1 = time.perf_counter()
    sol = graph.solve_covariance(ls)
    hist = sol.history()                 # every epoch's smoothed marginal: part of the graph's time
    t2 = time.perf_counter()
    pf, pg = res.p_final, sol.full_covariance()
    sf, sg = np.sqrt(np.diag(pf)), np.sqrt(np.diag(pg))
    ok = sf > 0
    cf = pf / np.where(np.outer(sf, sf) > 0, np.outer(sf, sf), 1.0)
    cg = pg / np.where(np.outer(sg, sg) > 0, np.outer(sg, sg), 1.0)
    rel = np.abs(sg[ok] / sf[ok] - 1.0)
    labels = list(graph.STATE_COMPONENTS) + [p.label for p in ls.params]
    worst = int(np.argmax(np.where(ok, np.abs(sg / np.where(ok, sf, 1.0) - 1.0), 0.0)))
    return {"case": ls.case.name, "epochs": int(ls.n_epochs), "observations": int(ls.obs_t.size),
            "filter_s": t1 - t0, "graph_s": t2 - t1,
            "max_rel_sigma_diff": float(rel.max()), "worst_sigma": labels[worst],
            "max_abs_corr_diff": float(np.max(np.abs(cg - cf)[np.ix_(ok, ok)])),
            "rmsp_filter_m": float(res.rmsp_m()[-1]), "rmsp_graph_m": float(hist.rmsp_m()[-1]),
            "_filter": res, "_graph": sol, "_history": hist}


def graph_section(nom, out_dir, progress: Progress = SILENT, case_name: str = "nominal",
                  ls=None) -> dict:
    """Section ``graph``: the nominal case as a full-flight factor graph,
    against the filter, with smoothed and filtered histories and the
    separability groups."""
    from ..data import results_file as results
    from ..estimation import separability
    from ..output import figures

    progress.info(f"graph: full-flight factor graph, case {case_name!r}")
    case, ls = _case_system(nom, case_name, ls)
    cmp_ = compare_estimators(ls, progress)
    sol = cmp_.pop("_graph")
    cmp_.pop("_filter")
    hist = cmp_.pop("_history")
    progress.info("graph: filtered history (the graph cut at every epoch)")
    filt = sol.filtered_history()
    mid = ls.n_epochs // 2
    sep = separability.diagnose_solution(sol)
    out = Path(out_dir)
    results.write(hist, out / f"{case.name}_graph_results.h5")
    figs = figures.fig_smoothed_filtered(hist, filt, out, case.name)
    budget_mid = sol.error_budget(mid)
    return {
        "case": case.name,
        "sigma_convention": SIGMA_CONVENTION_NOTE[case.sigma_convention],
        "rmsp_end_m": float(hist.rmsp_m()[-1]),
        "rmsv_end_m_s": float(hist.rmsv_m_s()[-1]),
        "sigma_end": {p.label: float(hist.sigma[-1, 6 + i]) for i, p in enumerate(ls.params)},
        "max_rel_sigma_diff_vs_filter": cmp_["max_rel_sigma_diff"],
        "max_abs_corr_diff_vs_filter": cmp_["max_abs_corr_diff"],
        "mid_epoch_s": float(ls.t_epoch[mid]),
        "rmsp_mid_smoothed_m": float(hist.rmsp_m()[mid]),
        "rmsp_mid_filtered_m": float(filt.rmsp_m()[mid]),
        "filtered_end_equals_smoothed_end": bool(abs(filt.rmsp_m()[-1] / hist.rmsp_m()[-1] - 1) < 1e-6),
        "groups": [g["sources"] for g in sep["groups"]],
        "separability": sep,
        "error_budget_mid_m": {k: v["rmspp_m"] for k, v in budget_mid.items()},
        "timings_s": {"filter": cmp_["filter_s"], "graph": cmp_["graph_s"]},
        "files": [f"{case.name}_graph_results.h5"] + [p.name for p in figs],
    }


def reconstruction_section(nom, out_dir, progress: Progress = SILENT, seed: int = 1,
                           mission=None) -> dict:
    """Section ``reconstruction``: a seeded demo flight simulated and reconstructed (of
    ``mission``, with its own case and receivers, when given)."""
    from ..data import flight as flight_mod
    from ..estimation import reconstruct
    from ..model.cases import get_case, receivers_for
    from . import simulate
    from .reconstruction_outputs import reconstruction_outputs

    progress.info(f"reconstruction: simulating the demo flight (seed {seed})")
    if mission is not None:
        case = get_case(None, mission=mission)
        fl = simulate.simulate(seed=seed, nom=nom, mission=mission.name)
        out = Path(out_dir) / "reconstruction"
        out.mkdir(parents=True, exist_ok=True)
        flight_mod.write(fl, out / "demo_flight.h5")
        progress.info("reconstruction: Gauss-Newton on the full-flight graph")
        rec = reconstruct.reconstruct(fl, case, receivers=receivers_for(case))
        s = reconstruction_outputs(rec, out)
        s["files"] = ["reconstruction/" + f for f in s["files"]] + ["reconstruction/demo_flight.h5"]
        s["seed"] = seed
        return s
    fl = simulate.simulate(seed=seed, nom=nom)
    out = Path(out_dir) / "reconstruction"
    out.mkdir(parents=True, exist_ok=True)
    flight_mod.write(fl, out / "demo_flight.h5")
    progress.info("reconstruction: Gauss-Newton on the full-flight graph")
    rec = reconstruct.reconstruct(fl, "reconstruction")
    s = reconstruction_outputs(rec, out)
    s["files"] = ["reconstruction/" + f for f in s["files"]] + ["reconstruction/demo_flight.h5"]
    s["seed"] = seed
    return s
