"""Monte Carlo validation: seeded flights simulated and reconstructed on Dask.

Each run is an independent job (``dask.distributed``): simulate a flight
with seed s, reconstruct it, compare with the truth. A local cluster is
started by default (one single-threaded worker process per core); pass a
scheduler address to use an existing cluster. Results go to one HDF5 file
(schema ``montecarlo`` v1) with a group per run; the file is rewritten
atomically as runs finish, and a rerun skips the runs already in it
(resumable).

Statistics (:func:`statistics`): NEES of the final 6-D state and of the
guidance-error vector against the two-sided 95 % interval of
chi^2(d N) / N; mean and RMS of error / sigma per source; the malfunction
screen's detection rate and false flags when a malfunction is injected.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
from scipy import stats as sps

from ..data.h5io import atomic_h5, attr_bool, attr_number, open_h5, put, read
from ..errors import EstimationError, InputError
from ..output.progress import SILENT
from .dask_cluster import dask_client

SCHEMA = "montecarlo"
SCHEMA_VERSION = 1
# the twelve most important error sources (Table 5-1 order, nominal model)
TOP12 = (17, 18, 2, 3, 16, 21, 4, 6, 20, 11, 10, 12)


@dataclass(frozen=True)
class MonteCarloConfig:
    truth_case: str = "reconstruction"
    case: str = "reconstruction"
    rate_hz: float = 1.0
    malfunction: tuple | None = None
    outlier_fraction: float = 0.0
    robust: str | None = None
    seed0: int = 1000
    mission: str | None = None          # name or file (default tr-da1569); "reconstruction" means
                                        # the mission's own case for another mission
    truth_model: str = "matched"         # "matched" or "mismatch" (analysis/mismatch.py)
    mismatch_json: str = ""              # MismatchConfig.to_json() of a mismatch truth ("" = defaults)

    def mismatch(self):
        """The :class:`~.mismatch.MismatchConfig` of a mismatch truth, else None."""
        from .mismatch import MismatchConfig
        if self.truth_model != "mismatch":
            return None
        return MismatchConfig.from_json(self.mismatch_json) if self.mismatch_json else MismatchConfig()


def run_one(seed: int, cfg: MonteCarloConfig) -> dict:
    """Simulate and reconstruct one flight; return small arrays (picklable)."""
    from ..estimation import reconstruct
    from . import simulate
    from .reconstruction_outputs import truth_comparison
    t0 = time.perf_counter()
    from ..model.cases import get_case, receivers_for
    from ..model.mission import DEFAULT_MISSION, get_mission
    mission = get_mission(cfg.mission)
    try:
        fl = simulate.simulate(seed=seed, case=cfg.truth_case, rate_hz=cfg.rate_hz,
                               malfunction=cfg.malfunction, outlier_fraction=cfg.outlier_fraction,
                               mission=cfg.mission, truth=cfg.truth_model, mismatch=cfg.mismatch())
    except ValueError as exc:         # a flight simulate refuses (e.g. beyond 20 g): the options are wrong
        raise InputError(f"flight of seed {seed}: {exc}") from None
    own = mission.name != DEFAULT_MISSION
    case = get_case(None if own and cfg.case == "reconstruction" else cfg.case, mission=mission)
    try:
        rec = reconstruct.reconstruct(fl, case, robust=cfg.robust, receivers=receivers_for(case))
    except EstimationError as exc:    # an estimation failure is a result; anything else stops the run
        return {"seed": seed, "converged": False, "error": f"{exc.__class__.__name__}: {exc}",
                "seconds": time.perf_counter() - t0}
    tr = truth_comparison(rec)
    gi = [i for i, p in enumerate(rec.params) if p.kind == "guidance"]
    return {"seed": seed, "converged": bool(rec.converged), "iterations": int(rec.iterations),
            "seconds": time.perf_counter() - t0,
            "state_error_end": tr["state_error"][-1], "p_end": rec.p_x[-1],
            "param_id": np.array([p.id for p in rec.params]), "param_error": tr["param_error"],
            "param_sigma": rec.sigma, "guidance_index": np.array(gi),
            "guidance_cov": rec.p_params[np.ix_(gi, gi)],
            "nees_state": tr["nees_state_end"], "nees_guidance": tr["nees_guidance"],
            "nees_trajectory": tr["nees_trajectory_mean"],
            "flagged": np.array(rec.flagged_sources(), dtype=int), **_adequacy_record(rec, fl),
            "edited": len(rec.edited), "chi2_per_dof": rec.chi2 / max(rec.dof, 1)}


def _adequacy_record(rec, fl) -> dict:
    """The model-adequacy outcome of one run: p-value of the whole fit, the stations its
    flags name, and the stations with true tracking errors the estimation model leaves
    out (so a study can check that a flag names one of them)."""
    a = getattr(rec, "adequacy", None) or {}
    flags = a.get("flags", []) if isinstance(a, dict) else []
    est = {p.id for p in rec.params if not p.neglected}
    codes = [int(c) for c, v in zip(fl.truth["tracking_code"], fl.truth["tracking_bias"]) if v != 0.0]
    return {"adequacy_p_value": float(a.get("p_value", np.nan)) if isinstance(a, dict) else np.nan,
            "adequacy_flag_stations": np.array(sorted({int(f["station"]) for f in flags
                                                       if f.get("station") is not None}), dtype=int),
            "adequacy_flags": len(flags),
            "adequacy_suggest_codes": np.array(sorted({int(f["suggest_code"]) for f in flags
                                                       if f.get("suggest_code") is not None}), dtype=int),
            "left_out_codes": np.array(sorted(c for c in codes if c not in est), dtype=int),
            "left_out_stations": np.array(sorted({c // 100 for c in codes if c not in est}), dtype=int)}


def _write(path, cfg: MonteCarloConfig, runs: dict) -> None:
    with atomic_h5(path, SCHEMA, SCHEMA_VERSION) as f:
        f.attrs["config_json"] = json.dumps(asdict(cfg))
        for seed in sorted(runs):
            r = runs[seed]
            g = f.create_group(f"run_{seed:06d}")
            g.attrs["seed"] = seed
            g.attrs["converged"] = bool(r["converged"])
            g.attrs["seconds"] = float(r["seconds"])
            if not r["converged"]:
                g.attrs["error"] = r.get("error", "not converged")
                continue
            g.attrs["iterations"] = r["iterations"]
            g.attrs["nees_state"] = r["nees_state"]
            g.attrs["nees_guidance"] = r["nees_guidance"]
            g.attrs["nees_trajectory"] = r["nees_trajectory"]
            g.attrs["edited"] = r["edited"]
            g.attrs["chi2_per_dof"] = r["chi2_per_dof"]
            put(g, "state_error_end", r["state_error_end"], "m, m/s")
            put(g, "p_end", r["p_end"], "m^2, m^2/s, m^2/s^2")
            put(g, "param_id", r["param_id"], "-")
            put(g, "param_error", r["param_error"], "SI (per parameter)")
            put(g, "param_sigma", r["param_sigma"], "SI (per parameter)")
            put(g, "guidance_index", r["guidance_index"], "-")
            put(g, "guidance_cov", r["guidance_cov"], "SI")
            put(g, "flagged", r["flagged"], "-")
            if np.isfinite(r["adequacy_p_value"]):
                g.attrs["adequacy_p_value"] = r["adequacy_p_value"]
            g.attrs["adequacy_flags"] = r["adequacy_flags"]
            put(g, "adequacy_flag_stations", r["adequacy_flag_stations"], "-")
            put(g, "left_out_stations", r["left_out_stations"], "-")
            put(g, "adequacy_suggest_codes", r["adequacy_suggest_codes"], "-")
            put(g, "left_out_codes", r["left_out_codes"], "-")


def _read_config(f, path) -> MonteCarloConfig:
    """The configuration a results file was written with (attribute ``config_json``)."""
    if "config_json" not in f.attrs:
        raise InputError(f"{path}: file attribute 'config_json' is missing, so the Monte Carlo "
                         "configuration of these runs is unknown; use another --out (docs/schemas.md, "
                         "'montecarlo')")
    try:
        raw = json.loads(f.attrs["config_json"])
        known = {fl.name for fl in fields(MonteCarloConfig)}
        if not isinstance(raw, dict) or set(raw) - known:
            raise ValueError(f"keys {sorted(set(raw) - known) if isinstance(raw, dict) else raw!r}")
        return MonteCarloConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in raw.items()})
    except (ValueError, TypeError) as exc:
        raise InputError(f"{path}: file attribute 'config_json' is not a Monte Carlo configuration "
                         f"({exc}); use another --out (docs/schemas.md, 'montecarlo')") from None


def read_runs(path) -> tuple[MonteCarloConfig | None, dict]:
    """Runs already in a results file (for resuming and for statistics)."""
    path = Path(path)
    if not path.exists():
        return None, {}
    runs = {}
    with open_h5(path, SCHEMA, 1, SCHEMA_VERSION) as f:
        cfg = _read_config(f, path)
        for name, g in f.items():
            where = f"{path}:/{name}"
            seed = attr_number(g, "seed", where, integer=True)
            r = {"seed": seed, "converged": attr_bool(g, "converged", where),
                 "seconds": attr_number(g, "seconds", where)}
            if r["converged"]:
                for k in ("iterations", "edited"):
                    r[k] = attr_number(g, k, where, integer=True)
                for k in ("nees_state", "nees_guidance", "chi2_per_dof"):
                    r[k] = attr_number(g, k, where)
                r["nees_trajectory"] = (attr_number(g, "nees_trajectory", where)
                                        if "nees_trajectory" in g.attrs else float("nan"))
                if "adequacy_flags" in g.attrs:
                    r["adequacy_p_value"] = (attr_number(g, "adequacy_p_value", where)
                                             if "adequacy_p_value" in g.attrs else float("nan"))
                    r["adequacy_flags"] = attr_number(g, "adequacy_flags", where, integer=True)
                    for k in ("adequacy_flag_stations", "left_out_stations", "adequacy_suggest_codes",
                              "left_out_codes"):
                        r[k] = read(g, k, None, path=str(path), dtype=int)
                for k in ("state_error_end", "p_end", "param_id", "param_error", "param_sigma",
                          "guidance_index", "guidance_cov", "flagged"):
                    r[k] = read(g, k, None, path=str(path), dtype=int if k in (
                        "param_id", "guidance_index", "flagged") else float)
            else:
                r["error"] = g.attrs.get("error", "")
            runs[seed] = r
    return cfg, runs


def run(n_runs: int, out_path, cfg: MonteCarloConfig = MonteCarloConfig(), scheduler: str | None = None,
        n_workers: int = 2, progress=SILENT, save_every_s: float = 5.0,
        dashboard: bool = False) -> dict:
    """Run (or resume) a Monte Carlo of ``n_runs`` flights; returns the runs.
    ``dashboard``: serve the local cluster's Dask dashboard on 127.0.0.1."""
    from dask.distributed import as_completed

    out_path = Path(out_path)
    old_cfg, runs = read_runs(out_path)
    if old_cfg is not None and old_cfg != cfg:
        raise InputError(f"{out_path} holds a Monte Carlo with another configuration ({asdict(old_cfg)}); "
                         "use another --out or the same options")
    seeds = [cfg.seed0 + i for i in range(n_runs)]
    todo = [s for s in seeds if s not in runs]
    if not todo:
        progress.info(f"all {n_runs} runs already in {out_path}")
        return {s: runs[s] for s in seeds}
    progress.info(f"{len(runs)} runs found in {out_path}; {len(todo)} to do")
    with dask_client(scheduler, n_workers, dashboard) as client:
        if dashboard:
            progress.info(f"Dask dashboard: {client.dashboard_link}")
        futures = client.map(run_one, todo, cfg=cfg, pure=False)
        last = time.perf_counter()
        try:
            for fut in progress.bar(as_completed(futures), total=len(futures), label="Monte Carlo"):
                r = fut.result()      # an error that is not an estimation failure stops the run here
                runs[r["seed"]] = r
                if time.perf_counter() - last > save_every_s:
                    _write(out_path, cfg, runs)
                    last = time.perf_counter()
        finally:                      # the finished runs are kept (a rerun resumes)
            client.cancel(futures)
            if runs:
                _write(out_path, cfg, runs)
    return {s: runs[s] for s in seeds}


def statistics(runs: dict, top=TOP12, malfunction_source: int | None = None) -> dict:
    """NEES against chi-square bounds, error / sigma per source, flags."""
    ok = [r for r in runs.values() if r["converged"]]
    n = len(ok)
    out = {"runs": len(runs), "converged": n, "excluded": _excluded(runs)}
    if n == 0:
        return out
    ns = np.array([r["nees_state"] for r in ok])
    ng = np.array([r["nees_guidance"] for r in ok])
    d_g = ok[0]["guidance_index"].size
    out["nees_state_mean"] = float(ns.mean())
    out["nees_state_interval"] = [float(sps.chi2.ppf(0.025, 6 * n) / n), float(sps.chi2.ppf(0.975, 6 * n) / n)]
    out["nees_state_inside"] = bool(out["nees_state_interval"][0] <= ns.mean() <= out["nees_state_interval"][1])
    nt = np.array([r.get("nees_trajectory", np.nan) for r in ok])
    if np.all(np.isfinite(nt)):
        # each flight's NEES averaged over its epochs (liftoff excluded: known state); epochs
        # are correlated, so the variance of that mean is at most one epoch's, and the band
        # of chi^2(6 N) / N is conservative (never narrower than the true one)
        out["nees_trajectory_mean"] = float(nt.mean())
        out["nees_trajectory_interval"] = out["nees_state_interval"]
        out["nees_trajectory_inside"] = bool(out["nees_state_interval"][0] <= nt.mean()
                                             <= out["nees_state_interval"][1])
    out["nees_guidance_mean"] = float(ng.mean())
    out["nees_guidance_dim"] = int(d_g)
    out["nees_guidance_interval"] = [float(sps.chi2.ppf(0.025, d_g * n) / n),
                                     float(sps.chi2.ppf(0.975, d_g * n) / n)]
    out["nees_guidance_inside"] = bool(out["nees_guidance_interval"][0] <= ng.mean() <= out["nees_guidance_interval"][1])
    ids = ok[0]["param_id"]
    z = np.array([r["param_error"] / r["param_sigma"] for r in ok])          # (n, n_params)
    per = {}
    for j, pid in enumerate(ids):
        per[int(pid)] = {"mean": float(z[:, j].mean()), "rms": float(np.sqrt(np.mean(z[:, j] ** 2)))}
    out["error_over_sigma"] = per
    out["top"] = {str(p): per[p] for p in top if p in per}
    out["top_ok"] = bool(all(abs(per[p]["mean"]) < 0.25 and 0.8 <= per[p]["rms"] <= 1.25
                             for p in top if p in per))
    flags = [set(r["flagged"].tolist()) for r in ok]
    out["flags_per_flight_mean"] = float(np.mean([len(f) for f in flags]))
    if malfunction_source is not None:
        det = np.mean([malfunction_source in f for f in flags])
        others = np.mean([len(f - {malfunction_source}) for f in flags])
        out["malfunction_source"] = malfunction_source
        out["malfunction_detection_rate"] = float(det)
        out["other_flags_per_flight"] = float(others)
    if all("adequacy_flags" in r for r in ok):
        flagged = [bool(r["adequacy_flags"]) for r in ok]
        names_left_out = [bool(set(r["adequacy_flag_stations"].tolist()) & set(r["left_out_stations"].tolist()))
                          for r in ok]
        out["adequacy_flagged_fraction"] = float(np.mean(flagged))
        out["adequacy_flag_names_left_out_station_fraction"] = float(np.mean(names_left_out))
        out["adequacy_flags_per_flight_mean"] = float(np.mean([r["adequacy_flags"] for r in ok]))
        out["adequacy_suggests_left_out_code_fraction"] = float(np.mean(
            [bool(set(r["adequacy_suggest_codes"].tolist()) & set(r["left_out_codes"].tolist())) for r in ok]))
    out["seconds_mean"] = float(np.mean([r["seconds"] for r in ok]))
    out["iterations_mean"] = float(np.mean([r["iterations"] for r in ok]))
    return out


def _excluded(runs: dict) -> dict:
    """How many runs the statistics leave out, and why (estimation failures only:
    any other error stops the Monte Carlo)."""
    bad = [r for r in runs.values() if not r["converged"]]
    why = {}
    for r in bad:
        cls = str(r.get("error", "not converged")).split(":", 1)[0]
        why[cls] = why.get(cls, 0) + 1
    return {"count": len(bad), "seeds": sorted(int(r["seed"]) for r in bad), "reasons": why,
            "rule": "runs whose reconstruction failed (an estimation error: no convergence, an "
                    "ill-posed system) are left out of every statistic below"}


def figures(runs: dict, out_dir, top=TOP12):
    """Histograms of NEES and of error / sigma; errors against 3-sigma envelopes."""
    import matplotlib.pyplot as plt

    from ..output import figures as figs
    out = Path(out_dir)
    ok = [r for r in runs.values() if r["converged"]]
    paths = []
    if not ok:
        return paths
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    ns = np.array([r["nees_state"] for r in ok])
    ng = np.array([r["nees_guidance"] for r in ok])
    d_g = ok[0]["guidance_index"].size
    for ax, v, d, lab in ((axes[0], ns, 6, "final state (6-D)"), (axes[1], ng, d_g, f"guidance errors ({d_g}-D)")):
        ax.hist(v, bins=25, density=True, alpha=0.6, label=f"{len(v)} flights")
        xx = np.linspace(0, max(v.max(), sps.chi2.ppf(0.999, d)), 200)
        ax.plot(xx, sps.chi2.pdf(xx, d), "k", label=f"chi-square({d})")
        ax.set_xlabel(f"NEES, {lab}")
        ax.set_ylabel("density (1/NEES)")
        ax.legend(fontsize=7)
    fig.suptitle("Monte Carlo: normalised estimation error squared")
    paths.append(figs.save(fig, out / "mc_nees.png"))
    ids = list(ok[0]["param_id"])
    z = np.array([r["param_error"] / r["param_sigma"] for r in ok])
    fig, axes = plt.subplots(3, 4, figsize=(10, 7), sharex=True)
    for ax, p in zip(axes.ravel(), [p for p in top if p in ids]):
        j = ids.index(p)
        ax.hist(z[:, j], bins=20, range=(-4, 4), density=True, alpha=0.6)
        xx = np.linspace(-4, 4, 200)
        ax.plot(xx, sps.norm.pdf(xx), "k", lw=0.8)
        ax.set_title(f"source {p}", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("error / sigma (-)")
    fig.suptitle("Monte Carlo: estimation error over posterior sigma, twelve most important sources")
    paths.append(figs.save(fig, out / "mc_error_over_sigma.png"))
    fig, ax = figs.new("Monte Carlo: final errors of each parameter against its 3-sigma envelope", figsize=(9, 4))
    for j in range(len(ids)):
        ax.plot(np.full(z.shape[0], j) + np.random.default_rng(0).uniform(-0.25, 0.25, z.shape[0]),
                z[:, j], ".", ms=2, color="tab:blue")
    ax.axhline(3, color="r", lw=0.8)
    ax.axhline(-3, color="r", lw=0.8)
    ax.set_xticks(range(len(ids)))
    ax.set_xticklabels([str(i) for i in ids], rotation=90, fontsize=6)
    ax.set_ylabel("error / sigma (-)")
    ax.set_xlabel("parameter (program number or tracking code)")
    paths.append(figs.save(fig, out / "mc_errors_vs_3sigma.png"))
    return paths
