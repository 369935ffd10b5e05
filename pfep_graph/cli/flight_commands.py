"""Flights: ``simulate``, ``reconstruct``, ``montecarlo``."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.parameters import sigma_tag
from .common import (
    EXIT_ESTIMATION,
    EXIT_OK,
    add_case_options,
    add_dashboard,
    add_mission,
    check_malfunction_source,
    check_workers,
    epoch0_arg,
    liftoff_utc,
    malfunction,
    out_file,
    out_folder,
    rate,
    seed_arg,
    sub,
)


# --- simulate ----------------------------------------------------------------------------
def add_simulate(subs):
    sm = sub(subs, "simulate", "simulate a flight (telemetry and radar data with known truth)",
             "pfep-graph simulate --seed 7 --out flight.h5 --malfunction 1:10")
    sm.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sm.add_argument("--out", type=Path, required=True, help="flight file to write (HDF5; required)")
    sm.add_argument("--case", default="reconstruction",
                    help="error model of the truth (named case; default 'reconstruction', for another "
                         "mission than tr-da1569 its own case)")
    add_mission(sm)
    sm.add_argument("--rate", type=float, default=1.0, help="radar observations per second (default 1)")
    sm.add_argument("--telemetry-rate", type=float, default=10.0,
                    help="telemetry samples per second (divides 10; default 10)")
    sm.add_argument("--malfunction", default=None, metavar="SOURCE:FACTOR",
                    help="one guidance source at FACTOR times its sigma, e.g. 1:10")
    sm.add_argument("--outliers", type=float, default=0.0, help="fraction of gross radar outliers (e.g. 0.01)")
    sm.add_argument("--dropouts", type=float, default=0.02, help="fraction of 10 s blocks lost per radar")
    sm.add_argument("--quantum", type=float, default=None,
                    help="telemetry pulse weight, m/s (0: none; default: the mission's, 0.05 for "
                         "tr-da1569)")
    sm.add_argument("--thrust-dispersion", type=float, default=0.005,
                    help="1-sigma relative thrust error per stage of the matched truth (default 0.005; "
                         "a mismatch truth takes its own from --truth-config)")
    _add_truth_options(sm)


def _add_truth_options(p):
    p.add_argument("--truth", choices=("matched", "mismatch"), default="matched",
                   help="truth model: 'matched' draws exactly what the truth case models (default); "
                        "'mismatch' a richer truth: a bias on every channel of every station, station "
                        "locations and clocks, time-tag jitter, continuously varying acceleration, thrust "
                        "drift and guidance sources the case leaves out (docs/guide.md)")
    p.add_argument("--truth-config", type=Path, default=None, metavar="FILE.toml",
                   help="settings of the mismatch truth, a [mismatch] table (docs/schemas.md; "
                        "default: the documented defaults); needs --truth mismatch")


def _mismatch_config(args):
    """The MismatchConfig of --truth / --truth-config (None for a matched truth)."""
    from ..analysis.mismatch import MismatchConfig, read_config
    if args.truth_config is not None and args.truth != "mismatch":
        raise InputError(f"--truth-config {args.truth_config}: settings of a mismatch truth; add "
                         "--truth mismatch")
    if args.truth != "mismatch":
        return None
    return read_config(args.truth_config) if args.truth_config is not None else MismatchConfig()


def _check_simulate_options(args):
    from ..data.flight import MAX_QUANTUM_M_S

    for name, v, lo, hi in (("--outliers", args.outliers, 0, 0.5), ("--dropouts", args.dropouts, 0, 0.9),
                            ("--quantum", 0.0 if args.quantum is None else args.quantum, 0, MAX_QUANTUM_M_S),
                            ("--thrust-dispersion", args.thrust_dispersion, 0, 0.2)):
        if not lo <= v <= hi:
            raise InputError(f"{name} {v}: must lie in [{lo}, {hi}]")
    rate(args.rate, "--rate", "the radar rate")
    rate(args.telemetry_rate, "--telemetry-rate", "the telemetry rate")
    if args.rate > args.telemetry_rate or abs(args.telemetry_rate / args.rate
                                              - round(args.telemetry_rate / args.rate)) > 1e-9:
        raise InputError(f"--rate {args.rate:g}: radar times lie on telemetry samples, so the radar rate "
                         f"must divide --telemetry-rate {args.telemetry_rate:g}")


def cmd_simulate(args, progress):
    from ..analysis import simulate
    from ..data import flight

    seed_arg(args.seed, "--seed")
    mal = malfunction(args.malfunction)
    check_malfunction_source(args.malfunction, mal, args.case)
    _check_simulate_options(args)
    mis = _mismatch_config(args)
    out_file(args.out)
    try:
        fl = simulate.simulate(seed=args.seed, case=args.case, rate_hz=args.rate, malfunction=mal,
                               outlier_fraction=args.outliers, dropout_fraction=args.dropouts,
                               quantum_m_s=args.quantum, thrust_dispersion=args.thrust_dispersion,
                               telemetry_rate_hz=args.telemetry_rate, mission=args.mission, truth=args.truth,
                               mismatch=mis)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    flight.write(fl, args.out)
    print(f"wrote {args.out}: {fl.telemetry.t_s.size - 1} telemetry intervals, {fl.n_obs} radar "
          f"measurements from {len(set(fl.radar_station.tolist()))} stations (seed {args.seed})")
    return EXIT_OK


# --- reconstruct -------------------------------------------------------------------------
def add_reconstruct(subs):
    rc = sub(subs, "reconstruct", "reconstruct a flight: trajectory, error sources and tracking biases",
             "pfep-graph reconstruct flight.h5 --out rec/ --robust huber")
    rc.add_argument("flight", type=Path, help="flight file (HDF5, see the flight schema)")
    rc.add_argument("--out", type=Path, required=True, help="output folder (required)")
    add_case_options(rc, case_help="estimation model (named case; default 'reconstruction', for "
                     "another mission than tr-da1569 its own case)", default="reconstruction")
    rc.add_argument("--robust", choices=("huber",), default=None, help="Huber re-weighting of radar residuals")
    rc.add_argument("--edit-sigma", type=float, default=5.0,
                    help="edit (and report) residuals beyond this many sigmas (default 5; 0 = no editing)")
    rc.add_argument("--epoch0", default=None,
                    help="UTC of liftoff for the OEM (default: the flight's epoch0_utc; without either "
                         "the OEM is skipped, with a warning)")
    rc.add_argument("--object-name", default=None,
                    help="OBJECT_NAME of the OEM (default: the flight's object_name attribute, else UNKNOWN)")
    rc.add_argument("--object-id", default=None,
                    help="OBJECT_ID of the OEM, e.g. the international designator (default: the flight's "
                         "object_id attribute, else UNKNOWN)")
    rc.add_argument("--false-alarm-rate", type=float, default=0.01, metavar="ALPHA",
                    help="family-wise false-alarm rate of the model-adequacy tests (default 0.01)")
    rc.add_argument("--strict", action="store_true",
                    help="exit 1 when a model-adequacy test fails (default: a warning)")


def cmd_reconstruct(args, progress):
    from ..analysis.reconstruction_outputs import model_listing, reconstruction_outputs
    from ..data import flight
    from ..estimation import adequacy, reconstruct
    from ..model.cases import get_case

    if not (np.isfinite(args.edit_sigma) and args.edit_sigma >= 0):
        raise InputError(f"--edit-sigma {args.edit_sigma:g}: give a number of sigmas >= 0 (0: no editing)")
    if not (np.isfinite(args.false_alarm_rate) and 0 < args.false_alarm_rate < 1):
        raise InputError(f"--false-alarm-rate {args.false_alarm_rate:g}: give a probability in (0, 1), "
                         "e.g. 0.01")
    epoch0_arg(args.epoch0)
    out_folder(args.out)
    for opt, v in (("--object-name", args.object_name), ("--object-id", args.object_id)):
        if v is not None and not (v.strip() and v.isprintable() and v.isascii()):
            raise InputError(f"{opt} {v!r}: give printable ASCII text (it becomes a line of the OEM)")
    fl = flight.read_file(args.flight)
    epoch0 = liftoff_utc(args.epoch0, fl, args.flight)
    from ..model.cases import receivers_for
    from ..model.mission import DEFAULT_MISSION, flight_for_mission, get_mission
    mission = get_mission(args.mission)
    own = mission.name != DEFAULT_MISSION
    case = get_case(None if own and args.case == "reconstruction" else args.case, args.case_file,
                    mission)
    fl = flight_for_mission(fl, mission)
    rec = reconstruct.reconstruct(fl, case, robust=args.robust,
                                  edit_sigma=args.edit_sigma if args.edit_sigma > 0 else None,
                                  progress=progress, false_alarm_rate=args.false_alarm_rate,
                                  receivers=receivers_for(case))
    s = reconstruction_outputs(rec, args.out, epoch0, object_name=args.object_name,
                               object_id=args.object_id)
    msg = (f"converged in {s['iterations']} iterations; chi2/dof {s['chi2_per_dof']:.3f}; "
           f"RMSP {s['rmsp_end_m']:.1f} m at the end ({sigma_tag(s['sigma_convention'])}); {s['edited']} "
           "residuals edited; flagged: "
           f"{s['flagged_sources'] or 'none'}")
    if "position_error_end_m" in s:
        msg += (f"; against the truth: position {s['position_error_end_m']:.1f} m, velocity "
                f"{s['velocity_error_end_m_s']:.3f} m/s, NEES of the final state {s['nees_state_end']:.2f} (6 dof)")
    print(msg + f"; results in {args.out}")
    if not args.quiet:
        for line in model_listing(rec):
            print(f"  {line}")
    ma = s["model_adequacy"]
    print(f"{s['model']}; model adequacy: p = {ma['p_value']:.3g} (chi2 {ma['chi2']:.1f} on {ma['dof']} dof), "
          f"{len(ma['flags'])} of {ma['tests']} tests failed at a family-wise false-alarm rate of "
          f"{ma['false_alarm_rate']:g}")
    for w in s["warnings"]:
        print(f"pfep-graph reconstruct: warning: {w}", file=sys.stderr)
    for f in rec.adequacy["flags"]:
        print(f"pfep-graph reconstruct: warning: {adequacy.describe(f)}", file=sys.stderr)
    if args.strict and ma["flags"]:
        print(f"pfep-graph reconstruct: {len(ma['flags'])} model-adequacy test(s) failed (--strict): the "
              f"model does not fit the data; see {args.out}/report.html", file=sys.stderr)
        return EXIT_ESTIMATION
    return EXIT_OK


# --- montecarlo --------------------------------------------------------------------------
def add_montecarlo(subs):
    mc = sub(subs, "montecarlo", "Monte Carlo validation: seeded flights simulated and reconstructed on Dask",
             "pfep-graph montecarlo --runs 200 --out mc.h5\n  pfep-graph montecarlo --runs 50 --out "
             "malfunction.h5 --truth-case reconstruction_calibrated --case malfunction_search "
             "--malfunction 1:10")
    mc.add_argument("--runs", type=int, required=True, help="number of flights")
    mc.add_argument("--out", type=Path, default=Path("pfep-graph-montecarlo.h5"),
                    help="results file (HDF5, a group per run; rerunning resumes it; "
                         "default: ./pfep-graph-montecarlo.h5)")
    mc.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="an existing Dask scheduler (default: a local cluster)")
    mc.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    add_dashboard(mc)
    mc.add_argument("--case", default="reconstruction",
                    help="estimation model (named case; default 'reconstruction', for another mission "
                         "than tr-da1569 its own case)")
    add_mission(mc)
    mc.add_argument("--truth-case", default=None, help="error model of the simulated truth (default: --case)")
    _add_truth_options(mc)
    mc.add_argument("--malfunction", default=None, metavar="SOURCE:FACTOR",
                    help="inject one source at FACTOR times its sigma in every flight")
    mc.add_argument("--outliers", type=float, default=0.0, help="fraction of gross radar outliers")
    mc.add_argument("--robust", choices=("huber",), default=None,
                    help="Huber re-weighting of the radar residuals in every reconstruction (k = 1.5: "
                         "residuals beyond 1.5 sigma count linearly), as reconstruct --robust; default: "
                         "plain least squares")
    mc.add_argument("--rate", type=float, default=1.0, help="radar observations per second")
    mc.add_argument("--seed0", type=int, default=1000, help="seed of the first flight")
    mc.add_argument("--figures", type=Path, default=None,
                    help="folder for histograms and plots (default: none drawn)")


def _montecarlo_line(st, mal, stats_path) -> str:
    line = (f"{st['converged']}/{st['runs']} converged; NEES state {st.get('nees_state_mean', float('nan')):.2f} "
            f"in {st.get('nees_state_interval')}: {st.get('nees_state_inside')}; NEES guidance "
            f"{st.get('nees_guidance_mean', float('nan')):.2f} in {st.get('nees_guidance_interval')}: "
            f"{st.get('nees_guidance_inside')}")
    if "nees_trajectory_mean" in st:
        line += (f"; NEES over the trajectory (mean over epochs) {st['nees_trajectory_mean']:.2f}: "
                 f"{st['nees_trajectory_inside']}")
    ex = st.get("excluded", {})
    if ex.get("count"):
        line += (f"; {ex['count']} run(s) left out of the statistics (estimation failed: "
                 + ", ".join(f"{k} x {v}" for k, v in sorted(ex["reasons"].items())) + ")")
    if mal and "malfunction_detection_rate" in st:
        line += (f"; malfunction {mal[0]} flagged in {100 * st['malfunction_detection_rate']:.0f} % of flights, "
                 f"{st['other_flags_per_flight']:.2f} other flags per flight")
    return line + f"; statistics in {stats_path}"


def cmd_montecarlo(args, progress):
    from ..analysis import montecarlo
    from ..data.json_writer import write_json

    if args.runs < 1:
        raise InputError(f"--runs {args.runs}: give at least one flight")
    check_workers(args)
    seed_arg(args.seed0, "--seed0", args.runs)
    if not 0 <= args.outliers <= 0.5:
        raise InputError(f"--outliers {args.outliers}: must lie in [0, 0.5]")
    rate(args.rate, "--rate", "the radar rate")
    out_file(args.out)
    out_folder(args.figures, "--figures")
    mal = malfunction(args.malfunction)
    from ..model.cases import get_case
    from ..model.mission import DEFAULT_MISSION, get_mission
    mission = get_mission(args.mission)
    if mission.name == DEFAULT_MISSION:
        get_case(args.case)                          # both names checked before any worker starts
        check_malfunction_source(args.malfunction, mal, args.truth_case or args.case)
    else:
        get_case(None if args.case == "reconstruction" else args.case, mission=mission)
    mis = _mismatch_config(args)
    cfg = montecarlo.MonteCarloConfig(truth_case=args.truth_case or args.case, case=args.case,
                                      rate_hz=args.rate, malfunction=mal, outlier_fraction=args.outliers,
                                      robust=args.robust, seed0=args.seed0,
                                      mission=None if args.mission is None else str(
                                          mission.path if mission.name not in ("tr-da1569", "gnss-ascent")
                                          else mission.name),
                                      truth_model=args.truth, mismatch_json=mis.to_json() if mis is not None else "")
    runs = montecarlo.run(args.runs, args.out, cfg, scheduler=args.scheduler, n_workers=args.workers,
                          progress=progress, dashboard=args.dashboard)
    st = montecarlo.statistics(runs, malfunction_source=mal[0] if mal else None)
    stats_path = args.out.with_suffix(".json")
    write_json(stats_path, st)
    if args.figures:
        args.figures.mkdir(parents=True, exist_ok=True)
        montecarlo.figures(runs, args.figures)
    print(_montecarlo_line(st, mal, stats_path))
    failed = [r for r in runs.values() if not r["converged"]]
    if failed:
        print(f"pfep-graph montecarlo: {len(failed)} run(s) failed; the first (seed {failed[0]['seed']}): "
              f"{failed[0].get('error', 'did not converge')}", file=sys.stderr)
    return EXIT_OK if st["converged"] == st["runs"] else EXIT_ESTIMATION
