"""Post-flight reconstruction: Gauss-Newton over the full-flight factor graph.

From a flight file (telemetry and radar data) and a case (which error
sources and tracking biases to estimate, with their priors):

1. the initial trajectory integrates the telemetry alone from the pad;
2. each Gauss-Newton iteration linearises every factor at the current
   estimate with the vectorised path (``physics.dynamics.propagate_spans`` and
   ``physics.observables.observe``, the physics of the public factors and of the filter),
   builds the linear graph with the real residuals, eliminates it (states
   exactly, :func:`graph.eliminate`), back-substitutes the step and updates
   states and biases;
3. with ``robust="huber"`` the first fit re-weights the radar rows every
   iteration (Huber, k = 1.5: residuals beyond 1.5 sigma count linearly), so
   gross outliers cannot drag it; after convergence, residuals beyond
   ``edit_sigma`` are edited out and *reported*, and the fit is repeated as
   plain least squares on the edited data (weights 1, so good data keep
   their full weight) until no new edit;
4. the smoothed covariance of every epoch and the joint covariance of all
   biases come from the final elimination; the state covariance then adds
   the telemetry quantisation (:func:`quantisation_covariance`): the
   velocity of an epoch carries that sample's rounding error of the
   accumulated count, independent of everything the estimator sees; and
   the piecewise-constant telemetry floor (:mod:`.discretisation`), the
   position error of integrating each interval with its mean acceleration;
5. the model-adequacy tests (:mod:`.adequacy`): whole-fit chi-square,
   per station and observable mean and serial correlation, each failed test
   with the candidate parameter whose addition lowers chi-square most.

The estimation model comes from the case; a ``tracking_model = "data"`` case
(the default ``reconstruction``) takes its tracking parameters from the
flight's data (:mod:`pfep_graph.model.data_model`).

GNSS fixes enter as three whitened scalar rows each (:func:`.data.flight.with_fix_rows`:
value (W y)_c, sigma 1, model W (f(x) + b)); their residuals are whitened too. A
receiver's position / velocity biases are estimated when ``receivers`` give their prior
sigmas (:class:`pfep_graph.model.gnss.GnssReceiver`, matched to the flight's receivers by
identifier).

Outputs (:class:`Reconstruction`): best-estimate trajectory with its
covariance, each source's and bias's estimate and sigma, normalised
residuals per station and observable, the chi-square of the fit,
convergence details, and the malfunction screen of Section 6.5.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..data.flight import ON_GRID_TOLERANCE_S, Flight, with_fix_rows
from ..errors import ConvergenceError, InputError
from ..model.cases import Case, get_case
from ..model.data_model import estimation_model, observed_channels, tracking_from_data
from ..model.parameters import (
    coefficient_scale,
    initial_state_covariance,
    process_noise_psd,
    tracking_params,
)
from ..physics.dynamics import integrate_telemetry, propagate_spans
from ..physics.observables import FIX_KINDS
from . import adequacy, graph
from .data_checks import check_edited_fraction, check_no_duplicates
from .discretisation import piecewise_constant_floor
from .g_sensitive_scale import resolve_g_scale
from .linear_system import LinearSystem
from .threads import small_matrix
from .observation_rows import (  # noqa: F401  (velocity_quantisation: part of this module's API)
    RadarGroups,
    channel_kinds,
    own_codes,
    radar_model,
    station_label,
    velocity_quantisation,
)

HUBER_K = 1.5
EDIT_SIGMA = 5.0
EDIT_ROUNDS = 3            # editing refits after the first fit; then residuals are reported, not edited
FLAG_SIGMA = 3.0


@dataclass
class Reconstruction:
    """Result of :func:`reconstruct` (SI, launch-inertial)."""

    flight: Flight
    case: Case
    ls: LinearSystem
    t_s: np.ndarray                # (K+1,) epochs
    x_li: np.ndarray               # (K+1, 6) best estimate
    p_x: np.ndarray                # (K+1, 6, 6) smoothed covariance
    params: tuple
    estimate: np.ndarray           # (n_params,) SI
    sigma: np.ndarray              # (n_params,) posterior sigma, SI
    p_params: np.ndarray           # (n_params, n_params) SI
    residuals: dict
    chi2: float                    # cost at the solution: radar residuals + prior pseudo-observations
    dof: int                       # measurements used + prior pseudo-observations - estimated parameters
    iterations: int
    converged: bool
    history: list = field(default_factory=list)
    edited: list = field(default_factory=list)
    warnings: list = field(default_factory=list)   # sentences for the user (e.g. editing stopped)
    timings: dict = field(default_factory=dict)
    reasons: tuple = ()            # why each parameter is in the model, aligned with params
    left_out: list = field(default_factory=list)   # parameters the data call for, held at zero
    chi2_measurements: float = 0.0
    chi2_prior: float = 0.0
    separability: dict = field(default_factory=dict)
    adequacy: dict = field(default_factory=dict)   # model-adequacy tests (estimation/adequacy.py)
    p_x_added: np.ndarray | None = None            # (K+1, 6, 6) quantisation + piecewise-constant floor in p_x

    @property
    def guidance(self):
        return [(i, p) for i, p in enumerate(self.params) if p.kind == "guidance"]

    def malfunction_screen(self, spec_sigma: dict | None = None, threshold: float = FLAG_SIGMA):
        """Section 6.5: which guidance components performed outside their
        specification. z = |estimate| / sqrt(sigma_spec^2 + sigma_post^2) is
        the estimate in units of the spread a healthy component would show
        (its specification sigma and the estimation error combined); flagged
        when z > ``threshold``. Also |estimate| / sigma_post."""
        out = []
        for i, p in self.guidance:
            spec = (spec_sigma or {}).get(p.id, p.sigma / self.case.guidance_sigma_factor)
            z = abs(self.estimate[i]) / np.hypot(spec, self.sigma[i])
            out.append({"source": p.id, "name": p.name, "estimate": float(self.estimate[i]),
                        "sigma": float(self.sigma[i]), "spec_sigma": float(spec),
                        "z": float(z), "estimate_over_sigma": float(abs(self.estimate[i]) / self.sigma[i]),
                        "flagged": bool(z > threshold)})
        return out

    def flagged_sources(self, threshold: float = FLAG_SIGMA):
        return [r["source"] for r in self.malfunction_screen(threshold=threshold) if r["flagged"]]


def _epochs(flight: Flight, grid_s: float = 1.0):
    """Telemetry sample indices of the epochs: every radar time, a regular
    grid and the ends. Radar times must lie on telemetry samples."""
    t = flight.telemetry.t_s
    k = np.searchsorted(t, flight.radar_t_s - 1e-7)
    k = np.clip(k, 0, t.size - 1)
    off = np.abs(t[k] - flight.radar_t_s)
    if np.any(off > ON_GRID_TOLERANCE_S):
        i = int(np.argmax(off))
        raise InputError(f"radar measurement at t = {flight.radar_t_s[i]} s is not at a telemetry sample "
                         f"(nearest {t[k[i]]} s); resample the radar times onto the telemetry grid")
    h0 = float(t[1] - t[0])
    step = max(1, int(round(grid_s / h0)))
    ep = np.union1d(np.union1d(k, np.arange(0, t.size, step)), [0, t.size - 1])
    return ep, k


@dataclass(frozen=True)
class _Fit:
    """What stays fixed while Gauss-Newton iterates on one flight."""

    flight: Flight
    case: Case
    params: tuple
    ng: int                  # the guidance parameters come first in params
    programs: tuple
    sig: np.ndarray          # prior sigma of every parameter (SI)
    coef: np.ndarray         # coefficient scale of the guidance sources
    p0_x: np.ndarray
    psd: float
    ep: np.ndarray           # telemetry sample index of every epoch
    obs_epoch: np.ndarray    # epoch of every radar measurement
    own_code: np.ndarray     # measurement-bias code of every radar measurement
    trk_index: dict          # tracking code -> index among the tracking parameters
    x0: np.ndarray           # the state at liftoff (known)
    groups: object = None    # RadarGroups: measurements per (station, observable), rotations
    reasons: tuple = ()      # why each parameter is in the model
    left_out: tuple = ()     # parameters the data call for, held at zero (no prior sigma)
    stages: dict = field(default_factory=dict, compare=False)   # propagate_spans' stage_cache
    memo: dict = field(default_factory=dict, compare=False)     # the used rows' kinds (a tuple)


@dataclass
class _FitState:
    """What Gauss-Newton updates: the estimate, the weights and edits, the record."""

    x: np.ndarray            # (K+1, 6) states
    b: np.ndarray            # biases in prior-sigma units
    used: np.ndarray         # radar measurements not edited out
    weight: np.ndarray       # robust weights of the radar measurements
    ls: LinearSystem | None = None
    layout: object = None
    bn: object = None
    iters: int = 0
    converged: bool = False
    history: list = field(default_factory=list)
    edited: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    resid: np.ndarray | None = None   # radar residuals at (x, b), once computed there


def _residuals(fit: _Fit, st: _FitState) -> np.ndarray:
    """Model minus measured of every radar row at the current (x, b), computed once
    per point (the edit test and the result read the same)."""
    if st.resid is None:
        st.resid = radar_model(fit.flight, st.x, st.b, fit.ng, fit.sig, fit.trk_index, fit.obs_epoch,
                               fit.flight.frame, jacobians=False, groups=fit.groups)
    return st.resid


def _setup(flight: Flight, case: Case, grid_s: float, extra=(), receivers=()) -> _Fit:
    """Parameters, priors, epochs and per-measurement bookkeeping of a
    reconstruction (``extra``: tracking parameters appended to the model, for
    the adequacy tests' candidates; ``receivers``: GNSS receiver bias priors)."""
    params, reasons, left_out = estimation_model(case, flight, receivers)
    params = params + tuple(extra)
    ng = sum(1 for p in params if p.kind == "guidance")
    programs = tuple(p.id for p in params[:ng])
    sig = np.array([p.sigma for p in params])
    if case.g_sensitive_scale == "inferred":      # inferred on the bundled nominal, as linearize does
        from ..data import nominal as nominal_mod
        g_scale = resolve_g_scale(case, nominal_mod.load())
    else:
        g_scale = float(case.g_sensitive_scale)
    coef = coefficient_scale(case, g_scale)
    ep, obs_sample = _epochs(flight, grid_s)
    obs_epoch = np.searchsorted(ep, obs_sample)          # every radar sample is an epoch
    # the state at liftoff is known: the pad, turning with the Earth
    r0 = flight.frame.r_pad_li_m
    x0 = np.hstack([r0, np.cross(flight.frame.omega_li_rad_s, r0)])
    own_code = own_codes(flight)
    trk_index = {p.id: i - ng for i, p in enumerate(params) if p.kind == "tracking"}
    return _Fit(flight=flight, case=case, params=params, ng=ng, programs=programs, sig=sig, coef=coef,
                p0_x=liftoff_covariance(case, flight.quantum_m_s), psd=process_noise_psd(case), ep=ep,
                obs_epoch=obs_epoch, own_code=own_code, trk_index=trk_index, x0=x0,
                groups=RadarGroups(flight, flight.frame), reasons=reasons, left_out=tuple(left_out))


def _linearise(fit: _Fit, x, b):
    """Every factor's residual and Jacobian at (x, b) by the vectorised path:
    (dyn_res, phi, phi_u, q, radar residuals, h rows, g_idx, g_val)."""
    flight = fit.flight
    e_si = b[:fit.ng] * fit.sig[:fit.ng]
    f_x, phi, phi_u, q = propagate_spans(x[:-1], flight.telemetry, fit.ep[:-1], fit.ep[1:],
                                         flight.frame.pole_li, programs=fit.programs, e=e_si,
                                         psd_m2_s3=fit.psd, coef_scale=fit.coef, stage_cache=fit.stages)
    dyn_res = x[1:] - f_x
    resid, h_rows, g_idx, g_val = radar_model(flight, x, b, fit.ng, fit.sig, fit.trk_index, fit.obs_epoch,
                                               flight.frame, jacobians=True, groups=fit.groups)
    return dyn_res, phi, phi_u, q, resid, h_rows, g_idx, g_val


def _solve_step(fit: _Fit, x, b, lin, used, weight):
    """The Gauss-Newton step from (x, b): the linear graph with the real
    residuals, eliminated (states exactly) and back-substituted with the
    neglected (consider) parameters held at zero. Returns (dx, db, ls, layout, bn)."""
    flight = fit.flight
    tel = flight.telemetry
    dyn_res, phi, phi_u, q, resid, h_rows, g_idx, g_val = lin
    sel = slice(None) if used.all() else np.nonzero(used)[0]      # every row used: no copies
    key = used.tobytes()
    if fit.memo.get("obs_kind", (None,))[0] != key:                 # the kinds' tuple, once per edit
        fit.memo["obs_kind"] = (key, tuple(flight.radar_kind[sel]))
    ls = LinearSystem(
        case=fit.case, t_epoch=tel.t_s[fit.ep], epoch_sample=fit.ep, x_nom=x, params=fit.params, phi=phi,
        phi_u=phi_u, q=q, p0_x=fit.p0_x, obs_t=flight.radar_t_s[sel],
        obs_epoch=fit.obs_epoch[sel], obs_station=flight.radar_station[sel],
        obs_kind=fit.memo["obs_kind"][1], obs_code=fit.own_code[sel], obs_h=h_rows[sel],
        obs_g_idx=g_idx[sel], obs_g_val=g_val[sel],
        obs_r=(flight.radar_sigma[sel] ** 2) / weight[sel], coef_scale=fit.coef)
    layout = graph.KeyLayout(ls, per_station=False)
    lg = graph.build_linear_graph(ls, layout, dyn_residual=dyn_res, obs_residual=resid[sel],
                                  prior_residual=b, x0_residual=x[0] - fit.x0)
    bn = graph.eliminate(lg, ls)
    dx, db = graph.solve_step(bn, ls, layout)      # consider parameters held at 0
    return dx, db, ls, layout, bn


def _iterate(fit: _Fit, st: _FitState, robust, round_: int, max_iter: int, tol: float, progress) -> None:
    """The Gauss-Newton iterations of one round (Huber weights in the first
    round when robust) until the step falls below ``tol``."""
    flight = fit.flight
    m_all = flight.n_obs
    for it in range(max_iter):
        st.iters += 1
        lin = _linearise(fit, st.x, st.b)
        prior_cost = float(np.sum(st.b ** 2))
        norm = lin[4] / flight.radar_sigma
        if robust == "huber" and round_ == 0:
            a = np.abs(norm)
            st.weight = np.where(a <= HUBER_K, 1.0, HUBER_K / np.maximum(a, 1e-300))
        else:
            st.weight = np.ones(m_all)
        dx, db, st.ls, st.layout, st.bn = _solve_step(fit, st.x, st.b, lin, st.used, st.weight)
        st.x = st.x + dx
        st.b = st.b + db
        st.resid = None
        # the cost at the point the residuals were evaluated (before this step)
        sel = np.nonzero(st.used)[0]
        cost = float(np.sum((norm[sel] ** 2) * st.weight[sel]) + prior_cost)
        step = max(np.abs(dx[:, :3]).max(), 1e3 * np.abs(dx[:, 3:]).max(), np.abs(db).max(initial=0.0))
        st.history.append({"iteration": st.iters, "cost": cost, "max_step": float(step),
                           "max_step_position_m": float(np.abs(dx[:, :3]).max()),
                           "max_step_velocity_m_s": float(np.abs(dx[:, 3:]).max()),
                           "max_step_bias_sigma": float(np.abs(db).max(initial=0.0))})
        if progress is not None:
            progress.info(f"reconstruct: iteration {st.iters}, cost {cost:.6g}, largest step {step:.3g}")
        if step < tol or (it > 0 and step < 1e-3 and abs(st.history[-2]["cost"] - cost) < 1e-10 * cost):
            st.converged = True
            break


def _edit(fit: _Fit, st: _FitState, robust, round_: int, edit_sigma) -> bool:
    """Edit the residuals beyond ``edit_sigma`` at the converged point; True
    when the fit is to be repeated, False when it is final."""
    flight = fit.flight
    r_now = _residuals(fit, st)
    z = np.abs(r_now / flight.radar_sigma)
    new = (np.nonzero(st.used & (z > edit_sigma))[0] if edit_sigma is not None
           else np.zeros(0, dtype=int))
    if new.size == 0 and not (robust == "huber" and round_ == 0):
        return False
    if new.size and round_ == EDIT_ROUNDS:
        st.warnings.append(f"editing stopped after {EDIT_ROUNDS} refits with {new.size} residuals still "
                           f"beyond {edit_sigma:g} sigma (kept in the fit): the model may miss a "
                           "systematic error (a neglected bias, a malfunction); see the residual "
                           "statistics")
        return False
    for i in new:
        st.edited.append({"t_s": float(flight.radar_t_s[i]), "station": int(flight.radar_station[i]),
                          "kind": str(flight.radar_kind[i]), "residual_sigma": float(r_now[i] / flight.radar_sigma[i])})
    st.used[new] = False
    st.converged = False
    return True


def degrees_of_freedom(fit: _Fit, n_used: int) -> int:
    """Degrees of freedom of the fit's chi-square (docs/schemas.md, "reconstruction"):
    measurements used + prior pseudo-observations - estimated unknowns.

    Each estimated parameter has a prior (one pseudo-observation and one
    unknown); the state at liftoff is an unknown with six pseudo-observations
    when its prior is not zero (known: neither); noisy dynamics add six
    pseudo-observations and six unknowns per interval (exact dynamics:
    neither). Neglected parameters are held at zero: no unknown and no
    pseudo-observation. So the count is the number of radar measurements
    used, written out so that a model with unknowns without priors would
    subtract them."""
    n_est = sum(1 for p in fit.params if not p.neglected)
    pseudo, unknowns = n_est, n_est
    if np.any(np.diag(fit.p0_x) > 0):
        pseudo, unknowns = pseudo + 6, unknowns + 6
    if fit.psd > 0:
        n_int = int(fit.ep.size - 1)
        pseudo, unknowns = pseudo + 6 * n_int, unknowns + 6 * n_int
    return int(n_used + pseudo - unknowns)


def _result(fit: _Fit, st: _FitState, t_start: float) -> Reconstruction:
    """Covariances from the final elimination, residuals, chi-square,
    separability of the estimated parameters."""
    from .separability import diagnose_solution

    flight = fit.flight
    tel = flight.telemetry
    sm = graph.recover_covariances(st.bn, st.ls, st.layout)
    sol = graph.GraphSolution(st.ls, st.layout, sm)
    p_par = sol.joint_bias_covariance()
    t_ep = tel.t_s[fit.ep]
    added = (quantisation_covariance(t_ep, float(np.median(tel.h_s)), flight.quantum_m_s)
             + piecewise_constant_floor(tel.t_s, tel.dv_pi_m_s, fit.ep))
    p_x = sm.p_x + added
    r_fin = _residuals(fit, st)
    norm = r_fin / flight.radar_sigma
    res = {"t_s": flight.radar_t_s, "station": flight.radar_station, "kind": flight.radar_kind,
           "residual": r_fin, "normalized": norm, "used": st.used, "weight": st.weight}
    chi2_meas = float(np.sum(norm[st.used] ** 2))
    chi2_prior = float(np.sum(st.b ** 2))          # neglected parameters stay at 0
    sep = diagnose_solution(sol, "all") if any(not p.neglected for p in fit.params) else {}
    return Reconstruction(flight=flight, case=fit.case, ls=st.ls, t_s=t_ep, x_li=st.x, p_x=p_x,
                          params=fit.params, estimate=st.b * fit.sig, sigma=np.sqrt(np.diag(p_par)),
                          p_params=p_par, residuals=res, chi2=chi2_meas + chi2_prior,
                          dof=degrees_of_freedom(fit, int(st.used.sum())), iterations=st.iters,
                          converged=st.converged, history=st.history, edited=st.edited,
                          warnings=st.warnings, timings={"total_s": time.perf_counter() - t_start},
                          reasons=fit.reasons, left_out=list(fit.left_out), chi2_measurements=chi2_meas,
                          chi2_prior=chi2_prior, separability=sep, p_x_added=added)


def candidate_reductions(fit: _Fit, st: _FitState, stations) -> tuple:
    """Chi-square reduction of adding each candidate parameter alone (score
    test at the solution): the tracking parameters of ``stations`` that the
    data call for (a bias per observable, location, clock, with a prior
    sigma) and the model lacks.

    One Gauss-Newton step of the model with every candidate appended, from
    the solution with the candidates at zero, gives the information Lambda
    over z = (x_0 if free, estimated biases) and the gradient g = Lambda dz.
    With theta the model's own unknowns, candidate c alone lowers chi-square
    by (g_c - L_ct L_tt^-1 g_t)^2 / (L_cc - L_ct L_tt^-1 L_tc) (prior
    sigma units: L_cc includes its prior). Returns (reductions: code ->
    reduction, the candidates' Params)."""
    from scipy.linalg import solve_triangular

    have = {p.id for p in fit.params if p.kind == "tracking"}
    codes, _, _ = tracking_from_data(fit.case, observed_channels(fit.flight))
    codes = tuple(c for c in codes if c not in have and c // 100 in set(stations))
    if not codes:
        return {}, ()
    cands = tuple(tracking_params(replace(fit.case, tracking=codes, tracking_neglected=(),
                                          tracking_model="case")))
    params = fit.params + cands
    aug = replace(fit, params=params, sig=np.array([p.sigma for p in params]),
                  trk_index={p.id: i - fit.ng for i, p in enumerate(params) if p.kind == "tracking"})
    b = np.concatenate([st.b, np.zeros(len(cands))])
    lin = _linearise(aug, st.x, b)
    _, _, _, layout, bn = _solve_step(aug, st.x, b, lin, st.used, np.ones(fit.flight.n_obs))
    if not isinstance(bn, graph.ChainElimination):
        return {}, cands
    r = bn.r_zz
    off = r.shape[0] - bn.cs.n_be
    lam = r.T @ r
    g = lam @ solve_triangular(r, bn.d_z)
    ci = np.array([off + layout.b_index[len(fit.params) + j] for j in range(len(cands))])
    ti = np.setdiff1d(np.arange(r.shape[0]), ci)
    a = np.linalg.solve(lam[np.ix_(ti, ti)], lam[np.ix_(ti, ci)])           # (n_t, n_c)
    info = np.diag(lam[np.ix_(ci, ci)]) - np.sum(lam[np.ix_(ci, ti)] * a.T, axis=1)
    u = g[ci] - a.T @ g[ti]
    return {p.id: float(u[j] ** 2 / info[j]) for j, p in enumerate(cands)}, cands


def _channel_moments(st: _FitState, chans) -> dict | None:
    """Null moments of each channel's fitted residuals (adequacy.fitted_moments_from_rows)
    from the final elimination: Q = J R^-1 with J the condensed, whitened rows
    of the used measurements on z = (x_0 if free, estimated biases). None for
    noisy dynamics (the states are not functions of z)."""
    from scipy.linalg import solve_triangular

    bn = st.bn
    if not isinstance(bn, graph.ChainElimination) or bn.m is None:
        return None
    cs = bn.cs
    stack = cs.cache.get("condensed", (None, None))[1]
    if stack is None:
        return None
    n_obs = cs.obs_epoch.size
    n_z = bn.r_zz.shape[0]
    jac = stack[stack.shape[0] - n_obs:, :n_z]                 # [x_0 | B estimated first]
    used = np.nonzero(st.used)[0]
    row_of = np.empty(st.used.size, dtype=int)                  # flight index -> condensed row
    row_of[used[np.argsort(st.ls.obs_epoch, kind="stable")]] = np.arange(n_obs)
    rinv = solve_triangular(bn.r_zz, np.eye(n_z), check_finite=False)
    p = rinv @ rinv.T
    return {key: adequacy.fitted_moments_from_rows(jac[row_of[idx]], bn.r_zz, p) for key, _, idx in chans}


def _assess(fit: _Fit, st: _FitState, rec: Reconstruction, alpha: float) -> dict:
    """The model-adequacy tests of a reconstruction, each flag with its suggestion."""
    r = rec.residuals
    chans = adequacy.channels(r["t_s"], r["station"], channel_kinds(fit.flight), r["normalized"],
                              r["used"])
    res = adequacy.run_tests(rec.chi2, rec.dof, chans, alpha, _channel_moments(st, chans))
    if res["flags"]:
        flagged = {f["station"] for f in res["flags"]}
        stations = set(fit.flight.stations) if None in flagged else flagged
        red, cands = candidate_reductions(fit, st, sorted(stations))
        adequacy.suggest(res, red, {p.id: p.name for p in cands}, {p.id: p.station for p in cands})
    return res


@small_matrix
def reconstruct(flight: Flight, case: str | Case = "reconstruction", robust: str | None = None,
                edit_sigma: float | None = EDIT_SIGMA, max_iter: int = 12, tol: float = 1e-3,
                grid_s: float = 1.0, progress=None,
                false_alarm_rate: float = adequacy.FALSE_ALARM_RATE, receivers=()) -> Reconstruction:
    """Reconstruct a flight: best-estimate trajectory, error sources and
    tracking biases with their covariances (see the module docstring). All of
    it (linearisation, elimination, separability and adequacy diagnostics:
    matrices of 80 x 80 and smaller) runs in one BLAS thread
    (:mod:`pfep_graph.estimation.threads`).

    Parameters
    ----------
    flight : Flight
        From :func:`pfep_graph.data.flight.read_file` or :func:`pfep_graph.analysis.simulate.simulate`.
    case : str or Case
        The estimation model (sources, tracking biases, priors).
    robust : None or "huber"
        Huber re-weighting of the radar residuals.
    edit_sigma : float or None
        Edit (and report) residuals beyond this many sigmas after convergence.
    tol : float
        Convergence: largest step below tol in mm-scaled units (1e-3: 1 mm,
        1 um/s, 1e-3 prior sigma), negligible against the posterior sigmas.
    false_alarm_rate : float
        Family-wise false-alarm rate of the model-adequacy tests
        (:mod:`.adequacy`); the result's ``adequacy`` holds them.
    receivers : sequence of GnssReceiver
        Prior sigmas of the flight's GNSS receivers' biases (matched by identifier).
    """
    t_start = time.perf_counter()
    case = get_case(case) if isinstance(case, str) else case
    if robust not in (None, "huber"):
        raise InputError(f"robust = {robust!r}: use None or 'huber'")
    if not case.telemetry:
        raise InputError(f"case {case.name!r} is tracking-only (telemetry = false); a reconstruction "
                         "integrates the flight's telemetry: choose a case with telemetry")
    check_no_duplicates(flight)
    flight = with_fix_rows(velocity_quantisation(flight))
    fit = _setup(flight, case, grid_s, receivers=receivers)
    # initial: the telemetry alone, from the pad (the state at liftoff is known)
    x = integrate_telemetry(fit.x0, flight.telemetry, flight.frame.pole_li, samples=fit.ep)
    st = _FitState(x=x, b=np.zeros(len(fit.params)), used=np.ones(flight.n_obs, dtype=bool),
                   weight=np.ones(flight.n_obs))
    for round_ in range(EDIT_ROUNDS + 1):
        _iterate(fit, st, robust, round_, max_iter, tol, progress)
        if not st.converged or (edit_sigma is None and not (robust == "huber" and round_ == 0)):
            break
        if not _edit(fit, st, robust, round_, edit_sigma):
            break
    if not st.converged:
        raise ConvergenceError(f"Gauss-Newton did not converge in {st.iters} iterations (last step "
                               f"{st.history[-1]['max_step']:.3g}); check the data (outliers: --robust)")
    check_edited_fraction(flight, st.used, edit_sigma)
    rec = _result(fit, st, t_start)
    rec.adequacy = _assess(fit, st, rec, false_alarm_rate)
    rec.timings["total_s"] = time.perf_counter() - t_start
    return rec


PAD_POSITION_SIGMA_M = 1e-3      # the surveyed pad: known far better than any radar sees


def liftoff_covariance(case: Case, quantum_m_s: float) -> np.ndarray:
    """The prior of the state at liftoff, (6, 6): the case's; for a case
    with a known state and quantised telemetry, the pulse phase at liftoff.

    A pulse-integrating accelerometer telemeters the accumulated count, so
    the velocity integrated from the increments is off by the rounding of
    the count at each sample minus that at liftoff: q (frac(W0/q) -
    frac(W(t)/q)). The liftoff term is one constant per flight and axis,
    uniform over a pulse (sigma q / sqrt(12)): an initial-velocity error the
    fit estimates (the white part is :func:`quantisation_covariance`). The
    position keeps a 1 mm sigma (the exact elimination frees x_0 as a whole)."""
    p0 = initial_state_covariance(case)
    if quantum_m_s > 0 and not np.any(np.diag(p0) > 0):
        p0 = np.diag([PAD_POSITION_SIGMA_M**2] * 3 + [quantum_m_s**2 / 12.0] * 3)
    return p0


def quantisation_covariance(t_s, h_s: float, quantum_m_s: float) -> np.ndarray:
    """State covariance of the telemetry quantisation at times t, (K, 6, 6).

    A pulse-integrating accelerometer telemeters the accumulated count, so
    the velocity integrated from the increments is off by that sample's
    rounding error, uniform over one pulse (variance q^2 / 12 per axis) and
    independent from sample to sample while the vehicle accelerates; the
    position integrates those errors over each interval h: variance
    t h q^2 / 12, covariance with the velocity h q^2 / 12.
    """
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    out = np.zeros((t.size, 6, 6))
    if quantum_m_s <= 0:
        return out
    v = quantum_m_s**2 / 12.0
    i3 = np.eye(3)
    out[:, :3, :3] = (t * h_s * v)[:, None, None] * i3
    out[:, :3, 3:] = h_s * v * i3
    out[:, 3:, :3] = h_s * v * i3
    out[:, 3:, 3:] = v * i3
    out[0] = 0.0   # the state at liftoff is known
    return out


def residual_statistics(rec: Reconstruction) -> list:
    """Normalised residuals per station and observable: count, mean, RMS, max."""
    r = rec.residuals
    out = []
    kinds = [k for k in ("range", "azimuth", "elevation", "range_rate") + FIX_KINDS
             if np.any(r["kind"] == k)]
    for num in np.unique(r["station"]):
        for kind in kinds:
            sel = (r["station"] == num) & (r["kind"] == kind) & r["used"]
            if not sel.any():
                continue
            z = r["normalized"][sel]
            out.append({"station": int(num), "label": station_label(rec.flight, int(num)), "kind": kind,
                        "n": int(sel.sum()), "mean": float(z.mean()), "rms": float(np.sqrt(np.mean(z**2))),
                        "max_abs": float(np.abs(z).max()),
                        "edited": int(((r["station"] == num) & (r["kind"] == kind) & ~r["used"]).sum())})
    return out
