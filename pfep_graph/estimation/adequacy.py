"""Model-adequacy tests of a reconstruction (issue 10 item 2; docs/design.md, "Model adequacy").

Residuals are whitened by the random-error sigma of each measurement (``radar/sigma`` of the
flight file): z_i = (model_i - measured_i) / sigma_i, angles wrapped to (-pi, pi]; only the
measurements the fit used (not edited out) enter. Under a model that fits, each z_i is a
standard normal variable up to the fit's own projection: the fitted parameters take out a few
degrees of freedom (one per estimated unknown carrying no prior; the priors add as many
pseudo-observations as they constrain), which the whole-fit test counts in its degrees of
freedom and the per-channel tests in their null moments.

Tests, each with a p-value:

* **chi_square** (the whole fit): the cost at the solution, J = sum z_i^2 + sum (b_j /
  sigma_j)^2 over the estimated parameters' prior pseudo-observations, against chi-square with
  the fit's degrees of freedom (upper tail);
* per station and observable with at least ``MIN_CHANNEL`` measurements:
  **mean**: the sum of z over its standard deviation under the model (two-sided): a missing
  bias, location or clock error shows as a mean; **serial_correlation**: the lag-1 sum of the
  de-meaned z in time order, centred on its expectation under the model and over sqrt(n - 1)
  (upper tail: an unmodelled systematic error makes neighbouring residuals alike). Both use the
  fit's exact null moments (:func:`fitted_moments`, :func:`channel_statistics`): a fitted
  residual is not white (a channel's own estimated bias takes up its mean).

The family-wise false-alarm rate ``alpha`` (default 1 %) is the probability that any test of
one reconstruction fails when the model fits: each of the N tests runs at the Sidak level
1 - (1 - alpha)^(1/N). A failed test is a flag; :func:`suggest` names the parameter most likely
missing from the candidates' computed chi-square reductions.
"""
from __future__ import annotations

import numpy as np
from scipy import stats

FALSE_ALARM_RATE = 0.01
MIN_CHANNEL = 10
TESTS = ("chi_square", "mean", "serial_correlation")


def sidak_level(alpha: float, n_tests: int) -> float:
    """Per-test level for a family-wise false-alarm rate ``alpha`` over ``n_tests``."""
    return float(-np.expm1(np.log1p(-alpha) / max(n_tests, 1)))


def fitted_moments(q_rows: np.ndarray) -> tuple:
    """Null moments of one channel's fitted residuals from its rows of
    Q = J R^-1 (time order, (n, n_z); J the whitened Jacobian of the
    measurements on the unknowns, R the square-root information of the fit,
    so that the residuals' covariance is I - Q Q^T): (variance of their sum,
    n - |Q^T 1|^2; expected lag-1 sum, -sum_i Q_i . Q_i+1)."""
    s = q_rows.sum(axis=0)
    n = q_rows.shape[0]
    return float(n - s @ s), float(-np.sum(q_rows[:-1] * q_rows[1:]))


def fitted_moments_from_rows(j_rows: np.ndarray, r: np.ndarray, p: np.ndarray | None = None) -> tuple:
    """:func:`fitted_moments` from the channel's rows of J (time order, (n, n_z))
    and R (n_z, n_z, upper triangular) without forming Q = J R^-1 (a triangular
    solve with every row of the flight): Q^T 1 = R^-T (J^T 1), and
    sum_i Q_i . Q_i+1 = sum(P * (J[:-1]^T J[1:])) with P = R^-1 R^-T (``p``, if
    already formed, for several channels of one fit)."""
    from scipy.linalg import solve_triangular
    n = j_rows.shape[0]
    s = solve_triangular(r, j_rows.sum(axis=0), trans="T", check_finite=False)
    if p is None:
        rinv = solve_triangular(r, np.eye(r.shape[0]), check_finite=False)
        p = rinv @ rinv.T
    return float(n - s @ s), float(-np.sum(p * (j_rows[:-1].T @ j_rows[1:])))


def channel_statistics(z_sorted: np.ndarray, moments: tuple | None = None) -> dict:
    """Mean and serial-correlation statistics of one channel's whitened
    residuals in time order, (n,): ``{"n", "mean", "mean_stat", "mean_p",
    "lag1", "lag1_stat", "lag1_p"}``.

    With ``moments`` (:func:`fitted_moments`) the statistics are exact in
    their first two moments for fitted residuals: the sum over the standard
    deviation the fit leaves it, n - |Q^T 1|^2 (a channel whose own bias is
    estimated keeps little: the test then weighs the bias the fit took up
    against its prior), and the de-meaned lag-1 sum centred on its
    expectation (the fit makes neighbouring residuals alike or opposite:
    -sum Q_i.Q_i+1 - var(sum) / n) over sqrt(n - 1). Without, white
    residuals are assumed: sqrt(n) mean and sqrt(n) r_1."""
    z = np.asarray(z_sorted, dtype=float)
    n = z.size
    m = float(z.mean())
    d = z - m
    ss = float(d @ d)
    lag = float(d[:-1] @ d[1:]) if n > 1 else 0.0
    r1 = lag / ss if ss > 0 else 0.0
    if moments is None:
        t_mean, t_r1 = m * np.sqrt(n), r1 * np.sqrt(n)
    else:
        var_sum, lag_sum = moments
        t_mean = float(z.sum() / np.sqrt(var_sum)) if var_sum > 1e-9 * n else 0.0
        t_r1 = (lag - (lag_sum - max(var_sum, 0.0) / n)) / np.sqrt(max(n - 1, 1))
    return {"n": int(n), "mean": m, "mean_stat": float(t_mean),
            "mean_p": float(2.0 * stats.norm.sf(abs(t_mean))), "lag1": r1, "lag1_stat": float(t_r1),
            "lag1_p": float(stats.norm.sf(t_r1))}


def channels(t_s, station, kind, normalized, used) -> list:
    """((station, observable), time-ordered whitened residuals, their
    measurement indices) of every channel with at least ``MIN_CHANNEL`` used
    measurements, in station and observable order."""
    out = []
    station = np.asarray(station)
    kind = np.asarray(kind)
    for s in sorted(set(station.tolist())):
        for k in sorted(set(kind[station == s].tolist())):
            sel = np.nonzero((station == s) & (kind == k) & used)[0]
            if sel.size < MIN_CHANNEL:
                continue
            order = sel[np.argsort(np.asarray(t_s)[sel], kind="stable")]
            out.append(((s, str(k)), np.asarray(normalized)[order], order))
    return out


def run_tests(chi2: float, dof: int, chans: list, alpha: float = FALSE_ALARM_RATE,
              moments: dict | None = None) -> dict:
    """Every test of one reconstruction and the flags (failed tests).

    Parameters
    ----------
    chi2, dof : float, int
        The fit's cost at the solution and its degrees of freedom.
    chans : list
        ``((station, observable), z, ...)`` from :func:`channels`.
    alpha : float
        Family-wise false-alarm rate.
    moments : dict, optional
        (station, observable) -> :func:`fitted_moments` of the channel.
    """
    n_tests = 1 + 2 * len(chans)
    level = sidak_level(alpha, n_tests)
    p_fit = float(stats.chi2.sf(chi2, dof)) if dof > 0 else float("nan")
    flags = []
    if dof > 0 and p_fit < level:
        flags.append({"station": None, "observable": None, "test": "chi_square",
                      "statistic": float(chi2 / dof), "p_value": p_fit})
    table = []
    for (s, k), z, *_ in chans:
        c = channel_statistics(z, (moments or {}).get((s, k)))
        table.append({"station": s, "observable": k, **c})
        if c["mean_p"] < level:
            flags.append({"station": s, "observable": k, "test": "mean", "statistic": c["mean_stat"],
                          "p_value": c["mean_p"]})
        if c["lag1_p"] < level:
            flags.append({"station": s, "observable": k, "test": "serial_correlation",
                          "statistic": c["lag1_stat"], "p_value": c["lag1_p"]})
    return {"chi2": float(chi2), "dof": int(dof), "p_value": p_fit, "false_alarm_rate": float(alpha),
            "tests": n_tests, "per_test_level": level, "correction": "Sidak", "channels": table,
            "null_moments": "fitted" if moments else "white", "flags": flags}


def suggest(result: dict, reductions: dict, names: dict, station_of: dict, note: str = "") -> None:
    """Fill each flag's ``suggest``: the candidate parameter whose addition
    lowers chi-square most (``reductions``: code -> reduction), among the
    flagged station's candidates (a whole-fit flag: among all).

    ``names``: code -> name; ``station_of``: code -> station. In place."""
    for f in result["flags"]:
        pool = {c: r for c, r in reductions.items()
                if f["station"] is None or station_of[c] == f["station"]}
        if not pool:
            where = "the flight's stations" if f["station"] is None else f"station {f['station']}"
            f["suggest"] = (f"no candidate: every bias, location and clock of {where} with a prior "
                            "sigma is estimated; the misfit is something the model lacks (outliers, "
                            "time-tag jitter, a malfunction)" + (f"; {note}" if note else ""))
            f["suggest_code"] = None
            f["chi2_reduction"] = None
            continue
        best = max(pool, key=pool.get)
        f["suggest"] = f"estimate {best} ({names[best]}): lowers chi-square by {pool[best]:.1f}"
        f["suggest_code"] = int(best)
        f["chi2_reduction"] = float(pool[best])


def describe(flag: dict) -> str:
    """One line for a flag (the console warning)."""
    where = ("the whole fit" if flag["station"] is None
             else f"station {flag['station']} {flag['observable']}")
    what = {"chi_square": f"chi2/dof {flag['statistic']:.4f}",
            "mean": f"mean residual test {flag['statistic']:+.2f} (sqrt(n) mean / sigma)",
            "serial_correlation": f"lag-1 autocorrelation test {flag['statistic']:+.2f} (sqrt(n) r1)"}
    return (f"model adequacy: {where} fails the {flag['test'].replace('_', '-')} test "
            f"({what[flag['test']]}, p = {flag['p_value']:.2g}); {flag.get('suggest', '')}")
