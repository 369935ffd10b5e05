"""Covariance analysis of the named cases: ``budget``, ``filter``, ``cases``, ``marginals``,
``compare``, ``linearize``."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.parameters import sigma_tag
from .common import EXIT_OK, add_case_options, add_mission, case_system, out_file, out_folder, sub


# --- budget ------------------------------------------------------------------------------
def add_budget(subs):
    b = sub(subs, "budget", "the no-tracking error budget (Table 5-1, Figs 5-1..5-8)",
            "pfep-graph budget --out budget/")
    b.add_argument("--out", type=Path, default=Path("pfep-graph-budget"),
                   help="output folder (default: ./pfep-graph-budget)")


def cmd_budget(args, progress):
    from ..analysis.main_job import budget_section
    from ..data import nominal
    from ..data.json_writer import write_json

    out_folder(args.out)
    nom = nominal.load()
    args.out.mkdir(parents=True, exist_ok=True)
    sec = budget_section(nom, args.out, progress)
    write_json(args.out / "budget.json", sec)
    print(f"RMSP {sec['rmsp_end_m']:.1f} m, RMSV {sec['rmsv_end_m_s']:.3f} m/s at the end "
          f"({sigma_tag('report')}); "
          f"largest sources {sec['rank'][:5]}; table in {args.out / 'table_5_1_budget.md'}")
    return EXIT_OK


# --- filter ------------------------------------------------------------------------------
def add_filter(subs):
    f = sub(subs, "filter", "run the sequential PFEP covariance analysis on a case",
            "pfep-graph filter --case nominal --print")
    add_case_options(f)
    f.add_argument("--print", dest="print_", action="store_true",
                   help="print the Appendix A style printout to stdout")
    f.add_argument("--units", choices=("report", "si"), default="report",
                   help="units of the printout (report: km, km/s, rad; si: m, m/s, rad)")
    f.add_argument("--out", type=Path, default=None,
                   help="folder for the results file and printout (default: none written)")
    f.add_argument("--estimator", choices=("sequential", "graph"), default="sequential",
                   help="sequential PFEP filter (default) or the full-flight factor graph's filtered "
                        "marginals: the same numbers")
    f.add_argument("--update", choices=("vector", "scalar"), default="vector",
                   help="sequential filter: each epoch's observations in one Joseph update (vector, "
                        "default) or the report's one-at-a-time scalar sequence (scalar, what "
                        "'reproduce' uses); the same covariances to 1e-10 or better")


def cmd_filter(args, progress):
    from ..analysis.studies import run_case
    from ..data import results_file
    from ..estimation import sequential
    from ..output import printout

    out_folder(args.out)
    case, ls = case_system(args, progress)
    outs = [ls.epoch_index(t) for t in case.output_times_s]
    if args.estimator == "sequential":
        res = sequential.run(ls, output_epochs=outs, progress=progress, update=args.update)
    else:
        progress.info(f"solving the factor graph of case {case.name!r}")
        res = run_case(ls, "graph", outs)
    text = printout.render(res, units=args.units)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        results_file.write(res, args.out / f"{case.name}_filter_results.h5")
        from ..data.h5io import atomic_write_text
        atomic_write_text(args.out / f"{case.name}_printout.txt", text)
        progress.info(f"wrote {args.out / (case.name + '_filter_results.h5')} and the printout")
    if args.print_:
        sys.stdout.write(text)
    else:
        print(f"case {case.name} ({args.estimator}): RMSP {res.rmsp_m()[-1]:.2f} m, RMSV {res.rmsv_m_s()[-1]:.4f} m/s at "
              f"{ls.t_epoch[-1]:.3f} s ({sigma_tag(case.sigma_convention)}; {ls.obs_t.size} observations); "
              "--print for the printout")
    return EXIT_OK


# --- cases -------------------------------------------------------------------------------
def add_cases(subs):
    cs = sub(subs, "cases", "list the named cases of a mission (and those of a TOML case file)",
             "pfep-graph cases --case-file my_cases.toml")
    add_mission(cs)
    cs.add_argument("--case-file", type=Path, default=None, help="TOML file defining more cases")


def cmd_cases(args, progress):
    from ..model.cases import cases_of, load_case_file
    from ..model.mission import get_mission

    mission = get_mission(args.mission)
    cases = cases_of(mission)
    extra = load_case_file(args.case_file, mission) if args.case_file else {}
    cases.update(extra)
    w = max(len(n) for n in cases)
    for name, c in cases.items():
        tag = " (file)" if name in extra else ""
        refs = f" [{', '.join(c.report_refs)}]" if c.report_refs else ""
        print(f"{name:<{w}}  {len(c.guidance):2d} guidance, {len(c.tracking):2d} tracking, "
              f"{c.rate_hz:g} Hz  {c.description}{refs}{tag}")
    return EXIT_OK


# --- marginals ---------------------------------------------------------------------------
def add_marginals(subs):
    mg = sub(subs, "marginals", "marginal covariances from the full-flight factor graph",
             "pfep-graph marginals --case nominal --source 17 --source 18 --epoch end")
    add_case_options(mg)
    mg.add_argument("--source", action="append", default=None, metavar="ID",
                    help="error source (program number or name), tracking code (e.g. 308), or a state "
                         "component (x, y, z, vx, vy, vz); repeat for a joint marginal")
    mg.add_argument("--epoch", default="end",
                    help="'end', 'mid', 'start' or a time in s from liftoff (default: end)")
    mg.add_argument("--budget", action="store_true",
                    help="also print every source's share of the position and velocity uncertainty "
                         "at the epoch (smoothed)")
    mg.add_argument("--history", action="store_true",
                    help="also write the smoothed and filtered history (CSV and figures) to --out")
    mg.add_argument("--out", type=Path, default=Path("pfep-graph-marginals"),
                    help="folder for --history outputs (default: ./pfep-graph-marginals)")


def _epoch_index(ls, spec: str) -> int:
    if spec == "end":
        return ls.n_epochs - 1
    if spec == "start":
        return 0
    if spec == "mid":
        return ls.n_epochs // 2
    try:
        t = float(spec)
    except ValueError:
        raise InputError(f"--epoch {spec!r}: use end, mid, start or a time in s") from None
    if not ls.t_epoch[0] <= t <= ls.t_epoch[-1]:
        raise InputError(f"--epoch {t}: outside the flight ({ls.t_epoch[0]}..{ls.t_epoch[-1]:.3f} s)")
    return int(np.argmin(np.abs(ls.t_epoch - t)))


def _marginal_keys(ls, sources, comp):
    """The --source values as state components, program numbers, codes or names."""
    keys = sources or [p.label for p in ls.params if p.kind == "guidance"]
    for k in keys:
        if k not in comp:
            try:
                ls.param_index(int(k) if k.isdigit() else k)
            except KeyError as exc:
                raise InputError(f"--source {k}: " + str(exc).strip('"')) from None
    return [k if k in comp else (int(k) if k.isdigit() else k) for k in keys]


def _print_marginals(case, ls, j, keys, joint, jf, comp):
    print(f"case {case.name}, epoch {j} (t = {ls.t_epoch[j]:.3f} s), factor graph marginals")
    print(f"{'source':>8s} {'name':34s} {'smoothed sigma':>16s} {'filtered sigma':>16s} {'prior sigma':>14s}  unit")
    for n, k in enumerate(keys):
        if k in comp:
            name, unit, prior = f"state {k}", ("m" if len(k) == 1 else "m/s"), float("nan")
        else:
            par = ls.params[ls.param_index(k)]
            name, unit, prior = par.name, par.unit, par.sigma
        sf = np.sqrt(jf[n, n])
        print(f"{str(k):>8s} {name[:34]:34s} {np.sqrt(joint[n, n]):16.6e} {sf:16.6e} {prior:14.4e}  {unit}")
    if len(keys) > 1:
        s_ = np.sqrt(np.diag(joint))
        c = joint / np.outer(s_, s_)
        print("correlations (smoothed):")
        print("        " + "".join(f"{str(k):>9s}" for k in keys))
        for n, k in enumerate(keys):
            print(f"{str(k):>8s}" + "".join(f"{c[n, m]:9.4f}" for m in range(n + 1)))


def _print_budget(sol, ls, j):
    bud = sol.error_budget(j)
    rank = sorted(bud, key=lambda k: -bud[k]["rmspp_m"])
    print(f"uncertainty budget at t = {ls.t_epoch[j]:.3f} s (smoothed; |Cov(x, b)| / sigma_b)")
    print(f"{'source':>8s} {'name':34s} {'position m':>12s} {'velocity m/s':>13s}")
    for k in rank:
        par = ls.params[ls.param_index(k)]
        print(f"{str(k):>8s} {par.name[:34]:34s} {bud[k]['rmspp_m']:12.3f} {bud[k]['rmsvp_m_s']:13.5f}")


def _write_history(sol, filt, case, ls, out: Path):
    from ..data.h5io import atomic_write_text
    from ..output import figures
    out.mkdir(parents=True, exist_ok=True)
    hist = sol.history()
    filt_all = filt
    udc_s, udc_f = hist.sigma_udc(), filt_all.sigma_udc()
    rmsp_s, rmsp_f = hist.rmsp_m(), filt_all.rmsp_m()
    cols = ["t_s", "rmsp_smoothed_m", "rmsp_filtered_m"] + \
        [f"{a}_{w}" for w in ("smoothed", "filtered") for a in ("up_m", "dr_m", "cr_m", "upd_m_s", "drd_m_s", "crd_m_s")] + \
        [f"{p.label}_{w}" for p in ls.params for w in ("smoothed", "filtered")]
    lines = [",".join(cols)]
    for e in range(ls.n_epochs):
        row = [ls.t_epoch[e], rmsp_s[e], rmsp_f[e], *udc_s[e], *udc_f[e]]
        for i in range(len(ls.params)):
            row += [hist.sigma[e, 6 + i], filt_all.sigma[e, 6 + i]]
        lines.append(",".join(f"{v:.9g}" for v in row))
    atomic_write_text(out / f"{case.name}_history.csv", "\n".join(lines) + "\n")
    figures.fig_smoothed_filtered(hist, filt_all, out, case.name)
    print(f"history (smoothed and filtered, every epoch) in {out}")


def cmd_marginals(args, progress):
    from ..estimation import graph

    if args.history:
        out_folder(args.out)
    case, ls = case_system(args, progress)
    j = _epoch_index(ls, args.epoch)
    comp = graph.STATE_COMPONENTS
    keys = _marginal_keys(ls, args.source, comp)
    progress.info(f"solving the factor graph of case {case.name!r}")
    sol = graph.solve_covariance(ls)
    filt = sol.filtered_history(output_epochs=[j])     # one forward pass, also for --history
    joint = sol.joint(keys, j)
    idx = sol.indices(keys)
    jf = filt.p_full[j][np.ix_(idx, idx)]
    _print_marginals(case, ls, j, keys, joint, jf, comp)
    if args.budget:
        _print_budget(sol, ls, j)
    if args.history:
        _write_history(sol, filt, case, ls, args.out)
    return EXIT_OK


# --- compare -----------------------------------------------------------------------------
def add_compare(subs):
    cp = sub(subs, "compare", "both estimators side by side: agreement and time each took",
             "pfep-graph compare --case nominal  (or --case all)")
    add_case_options(cp, case_help="named case, or 'all' (default: the mission's own, 'nominal' for "
                     "tr-da1569)")


def cmd_compare(args, progress):
    from ..analysis.main_job import compare_estimators
    from ..estimation import linearize
    from ..model.cases import cases_of, get_case
    from ..model.mission import get_mission

    mission = get_mission(args.mission)
    nom = mission.nominal()
    names = sorted(cases_of(mission)) if args.case == "all" else [args.case or mission.case]
    print(f"{'case':30s} {'epochs':>6s} {'obs':>6s} {'filter s':>9s} {'graph s':>8s} "
          f"{'max rel sigma':>14s} {'(where)':>8s} {'max abs corr':>13s}")
    worst = 0.0
    for name in names:
        ls = linearize.build(get_case(name, args.case_file, mission), nom)
        r = compare_estimators(ls, progress)
        worst = max(worst, r["max_rel_sigma_diff"], r["max_abs_corr_diff"])
        print(f"{name:30s} {r['epochs']:6d} {r['observations']:6d} {r['filter_s']:9.3f} {r['graph_s']:8.3f} "
              f"{r['max_rel_sigma_diff']:14.2e} {r['worst_sigma']:>8s} {r['max_abs_corr_diff']:13.2e}")
    print(f"largest deviation over {len(names)} case(s): {worst:.2e}")
    return EXIT_OK


# --- linearize ---------------------------------------------------------------------------
def add_linearize(subs):
    li = sub(subs, "linearize", "export a case's linear system (Phi, Phi_u, H, G, R, P0) to HDF5",
             "pfep-graph linearize --case nominal --out nominal_linear.h5")
    add_case_options(li)
    li.add_argument("--out", type=Path, required=True, help="HDF5 file to write (required)")


def cmd_linearize(args, progress):
    from ..estimation import linearize

    out_file(args.out)
    case, ls = case_system(args, progress)
    linearize.write(ls, args.out)
    print(f"wrote {args.out}: {ls.n_epochs} epochs, {ls.obs_t.size} observations, "
          f"state of {ls.n_state}")
    return EXIT_OK


# --- missions ----------------------------------------------------------------------------
def add_missions(subs):
    ms = sub(subs, "missions", "list the bundled missions (trajectory, platform, tracking network)",
             "pfep-graph missions  (or: pfep-graph missions --mission my_mission.toml)")
    add_mission(ms)


def cmd_missions(args, progress):
    from ..model.mission import BUNDLED, get_mission

    names = [args.mission] if args.mission else list(BUNDLED)
    for spec in names:
        m = get_mission(spec)
        trackers = [s.id for s in m.stations] + [g.ident for g in m.gnss]
        print(f"{m.name}: {m.description}")
        print(f"  launch {m.launch_lat_deg:.4f} N {m.launch_lon_deg:.4f} E, azimuth "
              f"{m.azimuth_deg:g} deg; reference {m.nominal_path.name}; case {m.case!r}; "
              f"{len(m.sources)} platform sources ({m.sigma_convention} sigmas)")
        print(f"  trackers {', '.join(trackers)}; observables {', '.join(m.observables)}")
    return EXIT_OK


# --- sweep -------------------------------------------------------------------------------
def add_sweep(subs):
    sw = sub(subs, "sweep", "final uncertainty against one source's prior sigma (equivalent "
             "observations, both estimators)",
             "pfep-graph sweep --source 17 --k 0.1,1,10 --out sweep/")
    add_case_options(sw)
    sw.add_argument("--source", required=True, metavar="ID",
                    help="error source (program number or name) or tracking code (required)")
    sw.add_argument("--k", default="0.01,0.1,1,10,100", metavar="K1,K2,...",
                    help="factors on the prior variance (default 0.01,0.1,1,10,100)")
    sw.add_argument("--out", type=Path, default=Path("pfep-graph-sweep"),
                    help="folder for the CSV and the figure (default: ./pfep-graph-sweep)")


def _ks(text: str) -> list:
    try:
        ks = [float(x) for x in text.split(",")]
    except ValueError:
        raise InputError(f"--k {text!r}: give positive numbers separated by commas, e.g. "
                         "0.1,1,10") from None
    if not ks or not all(np.isfinite(k) and k > 0 for k in ks):
        raise InputError(f"--k {text!r}: every factor must be a positive finite number, e.g. "
                         "0.1,1,10")
    if len(set(ks)) != len(ks):
        raise InputError(f"--k {text!r}: a factor is given twice; give each once")
    return ks


def cmd_sweep(args, progress):
    from ..analysis import sweep
    from ..model.mission import get_mission

    ks = _ks(args.k)
    out_folder(args.out)
    case, ls = case_system(args, progress)
    key = int(args.source) if args.source.isdigit() else args.source
    try:
        ls.param_index(key)
    except KeyError as exc:
        raise InputError(f"--source {args.source}: " + str(exc).strip('"')) from None
    rows = sweep.sweep(ls, key, ks, get_mission(args.mission).nominal(), progress)
    files = sweep.write(rows, ls, args.out)
    print(f"{'k':>8s} {'RMSP filter m':>14s} {'RMSP graph m':>13s} {'RMSP re-run m':>14s} "
          f"{'max rel diff vs re-run':>23s}")
    for r in rows:
        print(f"{r['k']:8g} {r['rmsp_filter_m']:14.4f} {r['rmsp_graph_m']:13.4f} "
              f"{r['rmsp_rerun_m']:14.4f} {r['max_rel_sigma_diff_vs_rerun']:23.2e}")
    print(f"wrote {files[0]} and {files[1]}")
    return EXIT_OK
