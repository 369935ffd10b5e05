"""Benchmarks: each job idle and beside a CPU-bound neighbour, with its references.

    python scripts/benchmark.py                 # everything but Monte Carlo (~10 min)
    python scripts/benchmark.py --montecarlo    # also 100 Monte Carlo flights, 2 workers
    python scripts/benchmark.py --groups cov_1hz --repeats 21 --json out.json

Needs the ``bench`` extra (``pip install -e ".[bench]"``: filterpy, the
plain Kalman filter and RTS smoother a user would script instead).

How it measures. Jobs (cov_1hz / cov_10hz: the nominal 20 + 34 case at 1 and 10 Hz):
``linearize`` the case's linear system; ``graph`` the covariance solve
(build, eliminate, every epoch's smoothed marginal, the joint of all
biases); ``bare_qr`` GTSAM's ``eliminateSequential(ordering, EliminateQR)``
on the same GaussianFactorGraph and ordering (the elimination alone, not
exact on the constrained rows); ``graph_filtered`` the filtered history
straight from the linear system, ``graph_filtered_pass`` the same on a
solved graph; ``filter`` the sequential filter (vector updates),
``filter_scalar`` its scalar sequence; ``filterpy_kf`` filterpy's
KalmanFilter with one vector update per epoch on the exported system,
``filterpy_kf_rts`` that plus its rts_smoother. ``reconstruct_1hz`` /
``_10hz``: a simulated flight reconstructed with the default case (the model
from the data: every bias, location and clock of every station), with its
model-adequacy tests; ``reconstruct_report_1hz`` / ``_10hz`` the same flight
with the report's pruned 34-bias model (``reconstruction_report``), whose
adequacy flags add the candidates' score test. ``scaling``: the filtered
history on a solved graph and the covariance solve at 1 and 10 Hz in one
process, round-robin, so that the 10 Hz / 1 Hz ratio is taken within a
round (the cov_1hz and cov_10hz groups run at different times, on a shared
machine under different loads). ``mission_gnss``: ``mission_run`` the whole of
``pfep-graph run --mission gnss-ascent`` in process (its figures, files and the
information form included, into a temporary folder), ``mission_graph`` and
``mission_filter`` the two estimators on that mission's case (as ``graph`` and
``filter`` above). Monte Carlo: ``pfep-graph montecarlo --runs 100``
with 2 workers, idle only: wall clock, the CPU time of the command and every
process it started per flight, and the runs' own mean ``seconds`` in their worker.

Jobs are measured in groups, each group in a fresh worker
process (``--worker``), once on the idle machine and once while a CPU-bound
neighbour process (started and stopped by this script, one busy loop per
``--neighbours``) runs. Within a group the jobs run round-robin after one
warm-up each (A B C, A B C, ...), so that the machine's noise falls on all
of them alike; each ratio (graph / bare elimination, ...) is taken within
one round and its median and range over the rounds are reported. Times are
wall clock (``time.perf_counter``) of the call in process, from the linear
system (the linearisation, shared by every estimator, is timed as its own
job). Peak memory: the resident-set peak of a fresh process that runs one
job once (``--memory``), minus the process's resident set after its imports.
BLAS threads: the library defaults (what a user gets); pfep-graph scopes
its own (pfep_graph.estimation.threads).

Output: a table per condition on stdout and everything as JSON (``--json``).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
import warnings

# ---------------------------------------------------------------------------
# jobs (run inside the worker process)
# ---------------------------------------------------------------------------
GROUPS = {
    "cov_1hz": ("linearize", "graph", "bare_qr", "graph_filtered", "graph_filtered_pass", "filter",
                "filter_scalar", "filterpy_kf", "filterpy_kf_rts"),
    "cov_10hz": ("linearize", "graph", "bare_qr", "graph_filtered", "graph_filtered_pass", "filter",
                 "filterpy_kf", "filterpy_kf_rts"),
    "reconstruct": ("reconstruct_1hz", "reconstruct_10hz", "reconstruct_report_1hz", "reconstruct_report_10hz"),
    "scaling": ("graph_filtered_pass_1hz", "graph_filtered_pass_10hz", "graph_1hz", "graph_10hz"),
    "mission_gnss": ("mission_run", "mission_graph", "mission_filter"),
}
RATIOS = {   # name: (numerator, denominator, acceptance bound or None)
    "graph / bare EliminateQR": ("graph", "bare_qr", 2.0),
    "graph / filterpy KF + RTS": ("graph", "filterpy_kf_rts", 0.8),
    "filter / filterpy KF": ("filter", "filterpy_kf", 1.0),
    "filtered history (from ls) / smoothed solve": ("graph_filtered", "graph", 1.3),
    "filtered history (on the solution) / smoothed solve": ("graph_filtered_pass", "graph", 1.3),
    "filtered history 10 Hz / 1 Hz (10x epochs)": ("graph_filtered_pass_10hz", "graph_filtered_pass_1hz", 11.0),
    "smoothed solve 10 Hz / 1 Hz (10x epochs)": ("graph_10hz", "graph_1hz", None),
    "gnss-ascent graph / filter": ("mission_graph", "mission_filter", None),
}


def _case(rate_hz: float):
    from dataclasses import replace

    from pfep_graph.model.cases import get_case
    case = get_case("nominal")
    return case if rate_hz == 1.0 else replace(case, name=f"nominal_{rate_hz:g}hz", rate_hz=rate_hz)


def kf_inputs(ls):
    """The exported linear system as a plain Kalman filter's per-epoch F, Q,
    H, R (what a user scripts from ``pfep-graph linearize``'s HDF5 file:
    ``linearize.read_export`` gives the same arrays)."""
    import numpy as np
    n, ng, k_ep = ls.n_state, ls.n_guidance, ls.n_epochs
    f = np.zeros((k_ep - 1, n, n))
    f[:] = np.eye(n)
    f[:, :6, :6] = ls.phi
    f[:, :6, 6:6 + ng] = ls.phi_u
    q = np.zeros((k_ep - 1, n, n))
    q[:, :6, :6] = ls.q
    h_all = np.hstack([ls.obs_h, np.zeros((ls.obs_t.size, ng)), ls.obs_g_dense])
    b = np.searchsorted(ls.obs_epoch, np.arange(k_ep + 1))
    hs = [h_all[b[j]:b[j + 1]] for j in range(k_ep)]
    rs = [np.diag(ls.obs_r[b[j]:b[j + 1]]) for j in range(k_ep)]
    zs = [np.zeros((b[j + 1] - b[j], 1)) for j in range(k_ep)]
    p0 = np.zeros((n, n))
    p0[:6, :6] = ls.p0_x
    p0[6:, 6:] = np.diag(ls.prior_sigma ** 2)
    fs = np.concatenate([f, np.eye(n)[None]])
    qs = np.concatenate([q, np.zeros((1, n, n))])
    return f, q, hs, rs, zs, p0, fs, qs


def filterpy_run(ls, inp, smooth: bool):
    """filterpy's KalmanFilter, one vector update per epoch, then (optionally) rts_smoother."""
    import numpy as np
    from filterpy.kalman import KalmanFilter, rts_smoother
    f, q, hs, rs, zs, p0, fs, qs = inp
    n, k_ep = ls.n_state, ls.n_epochs
    kf = KalmanFilter(dim_x=n, dim_z=1)
    kf.x = np.zeros((n, 1))
    kf.P = p0.copy()
    xs = np.zeros((k_ep, n, 1))
    ps = np.zeros((k_ep, n, n))
    for j in range(k_ep):
        if j > 0:
            kf.predict(F=f[j - 1], Q=q[j - 1])
        if hs[j].shape[0]:
            kf.update(zs[j], R=rs[j], H=hs[j])
        xs[j] = kf.x
        ps[j] = kf.P
    if not smooth:
        return ps
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        return rts_smoother(xs, ps, fs, qs)[1]


def _graph_job(graph, ls):
    """The covariance solve: build, eliminate, every epoch's smoothed marginal, the joint of all biases."""
    sol = graph.solve_covariance(ls, keep_graph=False)
    sol.history()
    sol.joint_bias_covariance()


def make_jobs(group: str):
    """{name: callable} of a group, with their shared inputs built once."""
    import gtsam

    from pfep_graph.analysis import simulate
    from pfep_graph.data import nominal
    from pfep_graph.estimation import graph, linearize, reconstruct, sequential
    nom = nominal.load()
    if group in ("cov_1hz", "cov_10hz"):
        case = _case(1.0 if group == "cov_1hz" else 10.0)
        ls = linearize.build(case, nom)
        inp = kf_inputs(ls)
        layout = graph.KeyLayout(ls, per_station=False)
        lg = graph.build_linear_graph(ls, layout)
        gfg, order = lg.gfg, graph.elimination_ordering(ls, layout)
        solved = graph.solve_covariance(ls)

        def bare_qr():
            if layout.neglected:
                gfg.eliminatePartialSequential(order, gtsam.EliminateQR)
            else:
                gfg.eliminateSequential(order, gtsam.EliminateQR)

        jobs = {"linearize": lambda: linearize.build(case, nom),
                "graph": lambda: _graph_job(graph, ls),
                "bare_qr": bare_qr,
                "graph_filtered": lambda: graph.filtered_covariance(ls),
                "graph_filtered_pass": lambda: solved.filtered_history(),
                "filter": lambda: sequential.run(ls),
                "filter_scalar": lambda: sequential.run(ls, update="scalar"),
                "filterpy_kf": lambda: filterpy_run(ls, inp, False),
                "filterpy_kf_rts": lambda: filterpy_run(ls, inp, True)}
        info = {"epochs": int(ls.n_epochs), "observations": int(ls.obs_t.size),
                "state": int(ls.n_state)}
        return {k: jobs[k] for k in GROUPS[group]}, info
    if group == "scaling":        # 1 and 10 Hz side by side: the ratio within a round
        jobs, info = {}, {}
        for r in (1.0, 10.0):
            ls = linearize.build(_case(r), nom)
            solved = graph.solve_covariance(ls)
            jobs[f"graph_filtered_pass_{r:g}hz"] = solved.filtered_history
            jobs[f"graph_{r:g}hz"] = (lambda ls=ls: _graph_job(graph, ls))
            info[f"epochs_{r:g}hz"] = int(ls.n_epochs)
        return {k: jobs[k] for k in GROUPS[group]}, info
    if group == "reconstruct":
        flights = {r: simulate.simulate(seed=1, rate_hz=r) for r in (1.0, 10.0)}
        jobs = {}
        for tag, case in (("", "reconstruction"), ("report_", "reconstruction_report")):
            jobs.update({f"reconstruct_{tag}{r:g}hz": (lambda fl=fl, case=case: reconstruct.reconstruct(fl, case=case))
                         for r, fl in flights.items()})
        rec = reconstruct.reconstruct(flights[1.0], case="reconstruction")
        rep = reconstruct.reconstruct(flights[1.0], case="reconstruction_report")
        info = {"parameters": len(rec.params), "parameters_report": len(rep.params),
                "flags_report_1hz": len(rep.adequacy["flags"]), "iterations_1hz": int(rec.iterations),
                "measurements_1hz": int(flights[1.0].n_obs), "measurements_10hz": int(flights[10.0].n_obs)}
        return jobs, info
    if group == "mission_gnss":
        return _mission_jobs()
    raise SystemExit(f"unknown group {group!r}")


def _mission_ls():
    from pfep_graph.estimation import linearize
    from pfep_graph.model.cases import get_case
    from pfep_graph.model.mission import get_mission
    m = get_mission("gnss-ascent")
    return m, linearize.build(get_case(None, mission=m), m.nominal())


def _mission_run():
    import tempfile

    from pfep_graph.analysis.main_job import run_mission
    with tempfile.TemporaryDirectory() as d:
        run_mission(_mission_ls()[0], d)


def _mission_jobs():
    """The gnss-ascent mission: the whole run, and the two estimators on its case."""
    from pfep_graph.estimation import graph, sequential
    _, ls = _mission_ls()

    def graph_job():
        sol = graph.solve_covariance(ls, keep_graph=False)
        sol.history()
        sol.joint_bias_covariance()

    jobs = {"mission_run": _mission_run, "mission_graph": graph_job,
            "mission_filter": lambda: sequential.run(ls)}
    return jobs, {"epochs": int(ls.n_epochs), "observations": int(ls.obs_t.size),
                  "state": int(ls.n_state)}


def worker(group: str, repeats: int) -> dict:
    """Round-robin timing of a group's jobs in this process."""
    jobs, info = make_jobs(group)
    for fn in jobs.values():          # warm-up
        fn()
    times = {k: [] for k in jobs}
    cpu = {k: [] for k in jobs}
    for _ in range(repeats):
        for k, fn in jobs.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            times[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    return {"times_s": times, "cpu_s": cpu, "info": info}


def memory_worker(group: str, job: str) -> dict:
    """Peak RSS of one run of one job beyond the process holding only its
    input (the linear system): the job's own peak memory."""
    from pfep_graph.data import nominal
    from pfep_graph.estimation import graph, linearize, sequential
    if group == "mission_gnss":
        ls = _mission_ls()[1]
    else:
        ls = linearize.build(_case(1.0 if group == "cov_1hz" else 10.0), nominal.load())
    fn = {"graph": lambda: graph.solve_covariance(ls, keep_graph=False).history(),
          "filter": lambda: sequential.run(ls),
          "graph_filtered": lambda: graph.filtered_covariance(ls),
          "run": _mission_run}[job]
    base = _rss_now_mb()
    peak0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    fn()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"rss_before_mb": base, "peak_before_mb": peak0, "peak_mb": peak,
            "job_peak_increment_mb": peak - base}


def _rss_now_mb() -> float:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return -1.0


# ---------------------------------------------------------------------------
# the driver
# ---------------------------------------------------------------------------
NEIGHBOUR = "while True:\n    pass\n"


class Neighbours:
    """CPU-bound neighbour processes, started and stopped by this script."""

    def __init__(self, n: int):
        self.n = n
        self.procs = []

    def __enter__(self):
        self.procs = [subprocess.Popen([sys.executable, "-c", NEIGHBOUR]) for _ in range(self.n)]
        time.sleep(0.5)
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            p.wait(timeout=10)
        self.procs = []


def _spawn(args: list) -> dict:
    p = subprocess.run([sys.executable, os.path.abspath(__file__), *args], capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"worker {' '.join(args)} failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def _summary(ts):
    return {"median_s": statistics.median(ts), "min_s": min(ts), "max_s": max(ts), "n": len(ts)}


def _ratios(times: dict) -> dict:
    out = {}
    for name, (a, b, bound) in RATIOS.items():
        if a in times and b in times:
            r = [x / y for x, y in zip(times[a], times[b])]
            out[name] = {"median": statistics.median(r), "min": min(r), "max": max(r),
                         "bound": bound, "met": statistics.median(r) <= bound if bound else None}
    return out


def montecarlo_wall(runs: int, workers: int) -> dict:
    """Wall clock of ``pfep-graph montecarlo`` (a fresh process: cluster start, worker
    imports and the results file included) and the CPU time of that process and
    everything it started (scheduler, nannies, workers), per flight; and the mean of the
    runs' own ``seconds`` (simulate, reconstruct, compare, inside a worker)."""
    import tempfile

    import h5py
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "mc")
        c0 = os.times()
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "pfep_graph.cli", "montecarlo", "--runs", str(runs),
                            "--workers", str(workers), "--out", out, "--quiet"],
                           capture_output=True, text=True)
        wall = time.perf_counter() - t0
        c1 = os.times()
        if p.returncode != 0:
            raise RuntimeError(f"montecarlo failed:\n{p.stderr[-3000:]}")
        with h5py.File(out, "r") as f:
            per_run = [float(g.attrs["seconds"]) for g in f.values()]
    cpu = (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system)
    return {"wall_s": wall, "cpu_s": cpu, "cpu_per_flight_s": cpu / runs,
            "run_seconds_mean": statistics.mean(per_run)}


def print_table(cond: str, group: str, res: dict):
    la = res.get("load_average_1min", [float("nan")] * 2)
    print(f"\n[{cond}] {group}  {res['info']}  (1-min load average {la[0]:.2f} before, {la[1]:.2f} after)")
    print(f"  {'job':18s} {'median':>9s} {'min':>9s} {'max':>9s}")
    for k, s in res["summary"].items():
        print(f"  {k:18s} {s['median_s']:9.4f} {s['min_s']:9.4f} {s['max_s']:9.4f}  s (n={s['n']})")
    for k, r in res["ratios"].items():
        ok = "" if r["bound"] is None else (" <= %.2f %s" % (r["bound"], "met" if r["met"] else "NOT met"))
        print(f"  ratio {k:36s} {r['median']:.3f} ({r['min']:.3f} - {r['max']:.3f}){ok}")
    print(f"  CPU time of the process (all its threads; a single-threaded job's CPU time is its "
          "wall time on a free core):")
    for k, c in res.get("cpu_summary", {}).items():
        print(f"  {k:18s} {c['median_s']:9.4f} {c['min_s']:9.4f} {c['max_s']:9.4f}  s CPU")
    for k, r in res.get("cpu_ratios", {}).items():
        print(f"  CPU ratio {k:32s} {r['median']:.3f} ({r['min']:.3f} - {r['max']:.3f})")
    sys.stdout.flush()


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--groups", nargs="*", choices=sorted(GROUPS), default=sorted(GROUPS))
    p.add_argument("--repeats", type=int, default=11, help="rounds per group (1 Hz; 10 Hz and "
                   "reconstruction use a third of them, at least 3)")
    p.add_argument("--neighbours", type=int, default=1, help="CPU-bound neighbour processes when loaded")
    p.add_argument("--conditions", nargs="*", choices=("idle", "loaded"), default=["idle", "loaded"])
    p.add_argument("--montecarlo", action="store_true", help="also 100 flights, 2 workers, idle")
    p.add_argument("--no-memory", dest="memory", action="store_false",
                   help="skip the peak-memory runs")
    p.add_argument("--json", type=str, default="benchmark_results.json", help="JSON output file")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--memory-job", help=argparse.SUPPRESS)
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    if args.worker and args.memory_job:
        print(json.dumps(memory_worker(args.worker, args.memory_job)))
        return
    if args.worker:
        print(json.dumps(worker(args.worker, args.repeats)))
        return
    import numpy
    out = {"machine": {"cores": os.cpu_count(), "python": platform.python_version(),
                       "numpy": numpy.__version__, "platform": platform.platform(),
                       "load_average_start": os.getloadavg()},
           "neighbours": args.neighbours, "results": {}}
    for cond in args.conditions:
        out["results"][cond] = {}
        for group in args.groups:
            reps = args.repeats if group in ("cov_1hz", "scaling") else max(3, args.repeats // 3)
            load0 = os.getloadavg()[0]
            if cond == "loaded":
                with Neighbours(args.neighbours):
                    res = _spawn(["--worker", group, "--repeats", str(reps)])
            else:
                res = _spawn(["--worker", group, "--repeats", str(reps)])
            res["load_average_1min"] = [load0, os.getloadavg()[0]]   # before, after the group
            res["summary"] = {k: _summary(v) for k, v in res["times_s"].items()}
            res["ratios"] = _ratios(res["times_s"])
            res["cpu_summary"] = {k: _summary(v) for k, v in res["cpu_s"].items()}
            res["cpu_ratios"] = _ratios(res["cpu_s"])
            out["results"][cond][group] = res
            print_table(cond, group, res)
    idle = out["results"].get("idle", {})
    if "cov_1hz" in idle and "cov_10hz" in idle:
        e1, e10 = idle["cov_1hz"]["info"]["epochs"], idle["cov_10hz"]["info"]["epochs"]
        out["filtered_scaling"] = {}
        for job in ("graph_filtered", "graph_filtered_pass", "graph"):
            t1 = idle["cov_1hz"]["summary"][job]["median_s"]
            t10 = idle["cov_10hz"]["summary"][job]["median_s"]
            out["filtered_scaling"][job] = {"epochs_ratio": e10 / e1, "time_ratio": t10 / t1, "bound": 11.0}
            print(f"\n{job}: {e10 / e1:.2f}x epochs, {t10 / t1:.2f}x time across the two groups "
                  "(run at different times: see the scaling group for the ratio within a round)")
    if args.memory:
        out["memory"] = {}
        for group, job in (("cov_10hz", "graph"), ("cov_10hz", "graph_filtered"), ("cov_10hz", "filter"),
                           ("cov_1hz", "graph"), ("mission_gnss", "run"), ("mission_gnss", "graph"),
                           ("mission_gnss", "filter")):
            m = _spawn(["--worker", group, "--memory-job", job])
            out["memory"][f"{group}/{job}"] = m
            print(f"peak memory {group}/{job}: process peak {m['peak_mb']:.0f} MB, "
                  f"{m['job_peak_increment_mb']:.0f} MB beyond the set-up")
    if args.montecarlo:
        mcs, loads = [], []
        for _ in range(2):
            loads.append(os.getloadavg()[0])
            mcs.append(montecarlo_wall(100, 2))
        out["montecarlo_100_flights_2_workers_s"] = [m["wall_s"] for m in mcs]
        out["montecarlo_100_flights_2_workers"] = mcs
        out["montecarlo_load_average_1min_before"] = loads
        walls = ", ".join(f"{m['wall_s']:.1f}" for m in mcs)
        cpus = ", ".join(f"{m['cpu_per_flight_s']:.3f}" for m in mcs)
        runs_s = ", ".join(f"{m['run_seconds_mean']:.3f}" for m in mcs)
        print(f"Monte Carlo 100 flights, 2 workers: {walls} s wall; CPU of the command and its "
              f"workers {cpus} s per flight (a run's own seconds in its worker: {runs_s} s mean; "
              f"1-min load average before each: {', '.join(f'{x:.2f}' for x in loads)}; the "
              "workers give about 2)")
    out["machine"]["load_average_end"] = os.getloadavg()
    with open(args.json, "w") as fh:
        json.dump(out, fh, indent=1)
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
