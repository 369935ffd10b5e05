"""pfep-graph evaluated on independently generated flights (shared by
tests/test_independent_flights.py and scripts/validate_independent.py).

This is the consumer side: it uses pfep-graph's public API (flight reading,
``reconstruct``, case files) on files written by ``independent.flightgen``,
which itself imports nothing from pfep-graph.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

from independent import flightgen, radar

# Case names: issue 10 renames today's pruned default ("reconstruction") to
# "reconstruction_report"; use that name once it exists.
STATE_ONLY = "indep_state_only"
ONE_BIAS = "indep_one_bias"
ALL_BIASES = "indep_all_biases"


def all_bias_codes() -> list:
    """Every Appendix A code with a nonzero Table 5-2 sigma (R, A, E, La,
    Lo, Al) plus every station clock (x10): 51 + 9 = 60 codes."""
    codes = []
    for st in radar.STATIONS:
        sig = list(st.bias_sigma_si()) + list(st.location_sigma_m())
        codes += [100 * st.number + t for t, s in zip((1, 3, 4, 7, 8, 9), sig) if s > 0]
        codes.append(100 * st.number + 10)
    return sorted(codes)


def write_case_file(path: Path) -> Path:
    """TOML cases (docs/schemas.md): state only, state + one bias, and every
    bias of every station, each on top of the named reconstruction case."""
    path = Path(path)
    path.write_text(
        f'[case.{STATE_ONLY}]\nbase = "reconstruction"\ndescription = "the state only"\n'
        'guidance = []\ntracking = []\n\n'
        f'[case.{ONE_BIAS}]\nbase = "reconstruction"\ndescription = "the state and the Cape range '
        'bias"\nguidance = []\ntracking = [101]\n\n'
        f'[case.{ALL_BIASES}]\nbase = "reconstruction"\ndescription = "every bias, location and clock '
        f'of every station"\ntracking = {all_bias_codes()}\n')
    return path


def pruned_case_name() -> str:
    from pfep_graph.model.cases import named_cases
    return "reconstruction_report" if "reconstruction_report" in named_cases() else "reconstruction"


@dataclass
class Fit:
    """One reconstruction compared with the truth."""

    seed: int
    case: str
    t_s: np.ndarray
    err: np.ndarray             # (K+1, 6) estimate - truth at the epochs
    p_x: np.ndarray             # (K+1, 6, 6)
    chi2: float
    dof: int
    iterations: int
    channels: dict = field(default_factory=dict)   # (station, kind) -> (n, mean normalised residual)
    pc_offset_m: np.ndarray | None = None          # (K+1, 3) pc_offset_m at the epochs
    flags: list = field(default_factory=list)      # the package's model-adequacy flags

    def nees_floor_at(self, t_s: float) -> float:
        """NEES with the piecewise-constant floor diag(pc_offset^2) added to
        the position block of P (see pc_offset_m)."""
        k = int(np.argmin(np.abs(self.t_s - t_s)))
        p = self.p_x[k].copy()
        p[:3, :3] += np.diag(self.pc_offset_m[k] ** 2)
        return nees(self.err[k], p)

    def flagged_channels(self, z: float = 4.0) -> list:
        """Channels whose mean normalised residual is beyond z / sqrt(n)."""
        return [key for key, (n, m) in self.channels.items() if abs(m) * np.sqrt(n) > z]

    @property
    def nees_end(self) -> float:
        return nees(self.err[-1], self.p_x[-1])

    def nees_at(self, t_s: float) -> float:
        k = int(np.argmin(np.abs(self.t_s - t_s)))
        return nees(self.err[k], self.p_x[k])

    @property
    def p_value(self) -> float:
        return float(stats.chi2.sf(self.chi2, self.dof))

    @property
    def pos_err_end_m(self) -> float:
        return float(np.linalg.norm(self.err[-1, :3]))

    @property
    def sqrt_trace_p_end_m(self) -> float:
        return float(np.sqrt(np.trace(self.p_x[-1, :3, :3])))


def nees(e: np.ndarray, p: np.ndarray) -> float:
    return float(e @ np.linalg.solve(p, e))


def reconstruct_file(path: Path, case: str, case_file: Path, seed: int = -1) -> Fit:
    """Read a flight file with pfep-graph and reconstruct it with ``case``."""
    import h5py

    from pfep_graph.data import flight as flight_mod
    from pfep_graph.model.cases import get_case
    from pfep_graph.estimation.reconstruct import reconstruct
    fl = flight_mod.read_file(path)
    rec = reconstruct(fl, get_case(case, case_file))
    k = np.searchsorted(fl.telemetry.t_s, rec.t_s - 1e-9)
    err = rec.x_li - fl.truth["x_li"][k]
    r = rec.residuals
    ch = {}
    for st in np.unique(r["station"]):
        for kind in ("range", "azimuth", "elevation"):
            sel = (r["station"] == st) & (r["kind"] == kind) & r["used"]
            if sel.any():
                ch[(int(st), kind)] = (int(sel.sum()), float(np.mean(r["normalized"][sel])))
    with h5py.File(path, "r") as f:                  # the telemetry as written, for the floor
        d = pc_offset_m(f["telemetry/t_s"][()], f["telemetry/dv_pi_m_s"][()])
    return Fit(seed, case, rec.t_s, err, rec.p_x, float(rec.chi2), int(rec.dof), int(rec.iterations), ch,
               d[k], list(rec.adequacy.get("flags", [])))


def fly_and_fit(seed: int, cases, workdir: Path, case_file: Path,
                errors: flightgen.ErrorConfig = flightgen.ErrorConfig()) -> dict:
    """Generate flight ``seed``, write it, reconstruct it with each case."""
    fl = flightgen.generate(seed, errors=errors)
    path = flightgen.write(fl, Path(workdir) / f"indep_{seed}.h5")
    return {c: reconstruct_file(path, c, case_file, seed) for c in cases}


def nees_band(n_flights: int, dim: int = 6, level: float = 0.95):
    """Two-sided interval of the mean of n chi-square(dim) NEES values."""
    a = (1 - level) / 2
    return (stats.chi2.ppf(a, n_flights * dim) / n_flights, stats.chi2.ppf(1 - a, n_flights * dim) / n_flights)


def aggregate(fits: list, early_t_s=(1.0, 5.0, 10.0, 30.0)) -> dict:
    """Statistics of one case over flights (the numbers the report quotes)."""
    ne = np.array([f.nees_end for f in fits])
    pe = np.array([f.pos_err_end_m for f in fits])
    sp = np.array([f.sqrt_trace_p_end_m for f in fits])
    chi = np.array([f.chi2 / f.dof for f in fits])
    pv = np.array([f.p_value for f in fits])
    chans = {}
    for f in fits:
        for key, (n, m) in f.channels.items():
            chans.setdefault(key, []).append((n, m))
    per_channel = {f"{s}:{k}": {"n_mean": float(np.mean([n for n, _ in v])),
                                "mean_normalised_residual": float(np.mean([m for _, m in v])),
                                "rms_flight_mean": float(np.sqrt(np.mean([m * m for _, m in v]))),
                                "max_abs_flight_mean": float(np.max(np.abs([m for _, m in v])))}
                   for (s, k), v in sorted(chans.items())}
    early = {str(t): {"nees_mean": float(np.mean([f.nees_at(t) for f in fits])),
                      "nees_floor_mean": float(np.mean([f.nees_floor_at(t) for f in fits]))} for t in early_t_s}
    lo, hi = nees_band(len(fits))
    return {"flights": len(fits), "nees_end_mean": float(ne.mean()), "nees_band_95": [lo, hi],
            "nees_inside": bool(lo <= ne.mean() <= hi), "rms_pos_err_end_m": float(np.sqrt(np.mean(pe**2))),
            "rms_sqrt_trace_p_end_m": float(np.sqrt(np.mean(sp**2))), "chi2_per_dof_mean": float(chi.mean()),
            "p_value_max": float(pv.max()), "p_value_min": float(pv.min()),
            "fraction_p_below_1e-3": float(np.mean(pv < 1e-3)),
            "fraction_channel_flagged_4sigma": float(np.mean([bool(f.flagged_channels()) for f in fits])),
            "fraction_flagged_by_the_package": float(np.mean([bool(f.flags) for f in fits])),
            "early_nees": early,
            "dof_mean": float(np.mean([f.dof for f in fits])), "per_channel": per_channel}


def pc_offset_m(t_s: np.ndarray, dv_m_s: np.ndarray) -> np.ndarray:
    """Position offset (N+1, 3) that integrating each telemetry interval as
    its mean acceleration adds to the continuous integral, predicted from the
    telemetry alone: (h^2 / 12) (a(t) - a(0)).

    Over one interval with jerk j, int (h - tau) a dtau differs from the
    mean's h^2 abar / 2 by -j h^3 / 12 while the velocity increments agree, so
    the offsets add up without growing: sum_k j_k h^3 / 12 = (h^2 / 12)
    (a(t) - a(0)). a at the samples: means of adjacent intervals; a(0) by
    linear extrapolation (uniform h assumed)."""
    h = float(np.median(np.diff(t_s)))
    abar = dv_m_s / np.diff(t_s)[:, None]
    a = np.vstack([1.5 * abar[0] - 0.5 * abar[1], 0.5 * (abar[1:] + abar[:-1]), 1.5 * abar[-1] - 0.5 * abar[-2]])
    return (h * h / 12.0) * (a - a[0])


def pc_floor_span_m2(t_s: np.ndarray, dv_m_s: np.ndarray, t_epoch_s: np.ndarray) -> np.ndarray:
    """A process-noise floor (K, 3) per axis, position variance at the
    epochs: each epoch-to-epoch span adds the square of its own coherent
    offset ((h^2/12) times the change of a over the span), independent from
    span to span (a random walk over spans, no dynamics coupling: it matters
    only in the first seconds)."""
    d = pc_offset_m(t_s, dv_m_s)
    k = np.searchsorted(t_s, t_epoch_s - 1e-9)
    step = np.diff(d[k], axis=0, prepend=d[k][:1])
    return np.cumsum(step**2, axis=0)


def own_piecewise_constant_li(fl) -> np.ndarray:
    """The flight's telemetry integrated as piecewise-constant acceleration
    with the generator's own J2 gravity (DOP853, rtol 1e-12), from the true
    initial state: isolates the piecewise-constant error from any
    difference of gravity or frames. Returns (N+1, 6) li states."""
    from scipy.integrate import solve_ivp

    from independent import wgs84
    rot = fl.cfg.frame.eci_R_li
    abar = fl.dv_pi_m_s / np.diff(fl.t_s)[:, None]
    y = fl.x_li[0].copy()
    out = [y]
    for k in range(abar.shape[0]):
        ak = abar[k]

        def f(t, x, ak=ak):
            return np.hstack([x[3:], rot.T @ wgs84.gravity_j2_m_s2(rot @ x[:3]) + ak])
        y = solve_ivp(f, (fl.t_s[k], fl.t_s[k + 1]), y, method="DOP853", rtol=1e-12, atol=1e-9).y[:, -1]
        out.append(y)
    return np.array(out)
