"""A flight's full graph from the public factors, solved by GTSAM's own optimiser.

    python scripts/native_gtsam.py --rate 1            # simulate seed 1 at 1 Hz, LM, compare
    python scripts/native_gtsam.py --rate 10 --max-iterations 3
    python scripts/native_gtsam.py --flight FILE.h5 --json out.json
    python scripts/native_gtsam.py --scaling           # where an LM iteration's time goes

What it does: builds a ``gtsam.NonlinearFactorGraph`` of one flight from
:mod:`factors` only (one platform dynamics factor per epoch interval with
the telemetry-noise Gaussian, one radar factor per measurement, the bias
priors and the liftoff-state prior; telemetry noise and an uncertain
liftoff state, so no constrained row), starts from the telemetry-integrated
trajectory and runs ``gtsam.LevenbergMarquardtOptimizer`` to convergence,
iteration by iteration (timed). Then GTSAM's sequential QR of the graph
linearised at the solution gives the sigmas (:func:`marginals`),
and the same flight and case go through ``pfep_graph.reconstruct`` for the
comparison: trajectory, bias estimates and sigmas.

Keys: ``x<k>`` the 6-D states, ``u0`` the guidance sources, ``s<n>`` all
tracking biases of station n (measurement biases, location, clock), every
bias in units of its prior sigma (as in pfep-graph's own graph).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import gtsam
import numpy as np

import factors
from pfep_graph.analysis import simulate
from pfep_graph.estimation import reconstruct
from pfep_graph.model.cases import get_case
from pfep_graph.model.parameters import (coefficient_scale, guidance_prior_sigmas,
                                         initial_state_covariance, process_noise_psd, tracking_params)
from pfep_graph.physics.dynamics import Telemetry, integrate_telemetry, propagate_spans
from pfep_graph.physics.observables import KINDS, Site

X = lambda k: gtsam.symbol("x", int(k))  # noqa: E731
U = gtsam.symbol("u", 0)
S = lambda n: gtsam.symbol("s", int(n))  # noqa: E731

TELEMETRY_PSD_M2_S3 = 1e-6     # telemetry noise on: no constraint rows
P0_SIGMAS = (1.0, 1e-3)        # liftoff position (m) and velocity (m/s) sigmas


def native_case(name: str = "reconstruction"):
    """The case with telemetry noise and an uncertain liftoff state."""
    return replace(get_case(name), name=f"{name}_native", telemetry_psd_m2_s3=TELEMETRY_PSD_M2_S3,
                   initial_position_sigma_m=P0_SIGMAS[0], initial_velocity_sigma_m_s=P0_SIGMAS[1],
                   g_sensitive_scale=1.0)


def truncate(flight, t_end_s: float):
    """The flight up to t_end (a short flight for tests)."""
    tel = flight.telemetry
    n = int(np.searchsorted(tel.t_s, t_end_s, side="right"))
    keep = flight.radar_t_s <= tel.t_s[n - 1]
    return replace(flight, telemetry=Telemetry(tel.t_s[:n], tel.dv_pi_m_s[:n - 1]),
                   radar_t_s=flight.radar_t_s[keep], radar_station=flight.radar_station[keep],
                   radar_kind=flight.radar_kind[keep], radar_value=flight.radar_value[keep],
                   radar_sigma=flight.radar_sigma[keep], truth=None)


class NativeGraph:
    """The graph, initial values and bookkeeping of one flight."""

    def __init__(self, flight, case, grid_s: float = 1.0, q_states=None):
        self.flight, self.case = flight, case
        tel, frame = flight.telemetry, flight.frame
        self.guid = list(guidance_prior_sigmas(case))
        self.trk = [p for p in tracking_params(case) if p.station in flight.stations]
        progs = tuple(p.id for p in self.guid)
        sig_g = np.array([p.sigma for p in self.guid])
        coef = coefficient_scale(case, 1.0)
        ep, obs_sample = reconstruct._epochs(flight, grid_s)
        self.ep = ep
        index = {int(k): j for j, k in enumerate(ep)}
        obs_epoch = np.array([index[int(k)] for k in obs_sample])
        r0 = frame.r_pad_li_m
        self.x_pad = np.hstack([r0, np.cross(frame.omega_li_rad_s, r0)])
        x_init = integrate_telemetry(self.x_pad, tel, frame.pole_li, samples=ep)
        psd = process_noise_psd(case)
        # the telemetry-noise covariance of each interval, at the initial trajectory
        # (a noise model is fixed; reconstruct re-evaluates it at every iterate)
        xq = x_init if q_states is None else np.asarray(q_states)
        _, _, _, q = propagate_spans(xq[:-1], tel, ep[:-1], ep[1:], frame.pole_li,
                                     programs=progs, psd_m2_s3=psd, coef_scale=coef)
        g = gtsam.NonlinearFactorGraph()
        v = gtsam.Values()
        for k in range(ep.size):
            v.insert(X(k), x_init[k])
        g.add(factors.state_prior(X(0), initial_state_covariance(case), mean=self.x_pad))
        gkeys = []
        if self.guid:
            v.insert(U, np.zeros(len(self.guid)))
            g.add(factors.bias_prior(U, len(self.guid)))
            gkeys = [U]
        for k in range(ep.size - 1):
            g.add(factors.platform_dynamics_factor(
                X(k), X(k + 1), gkeys, tel, int(ep[k]), int(ep[k + 1]), frame.pole_li,
                [progs] if gkeys else [], [sig_g] if gkeys else [],
                gtsam.noiseModel.Gaussian.Covariance(q[k]), [coef] if gkeys else None))
        # station blocks: slot of each tracking parameter
        self.blocks = {}
        for p in self.trk:
            self.blocks.setdefault(p.station, []).append(p)
        slot = {}
        for st, ps in self.blocks.items():
            v.insert(S(st), np.zeros(len(ps)))
            g.add(factors.bias_prior(S(st), len(ps)))
            for j, p in enumerate(ps):
                slot[p.id] = (S(st), j, p.sigma)
        for m in range(flight.n_obs):
            st = int(flight.radar_station[m])
            kind = str(flight.radar_kind[m])
            loc = [slot.get(100 * st + t) for t in (7, 8, 9)]
            location = None
            if any(s is not None for s in loc):
                location = (S(st), tuple(None if s is None else s[1] for s in loc),
                            tuple(1.0 if s is None else s[2] for s in loc))
            g.add(factors.radar_factor(kind, X(obs_epoch[m]), float(flight.radar_t_s[m]),
                                       float(flight.radar_value[m]), float(flight.radar_sigma[m]),
                                       Site(*flight.stations[st]), frame,
                                       bias=slot.get(100 * st + KINDS[kind][0]), location=location,
                                       clock=slot.get(100 * st + 10)))
        self.graph, self.values = g, v

    def states(self, values) -> np.ndarray:
        return np.array([values.atVector(X(k)) for k in range(self.ep.size)])

    def biases_si(self, values) -> dict:
        out = {}
        if self.guid:
            u = values.atVector(U)
            out.update({p.id: float(u[i] * p.sigma) for i, p in enumerate(self.guid)})
        for st, ps in self.blocks.items():
            b = values.atVector(S(st))
            out.update({p.id: float(b[j] * p.sigma) for j, p in enumerate(ps)})
        return out

    def sigmas(self, bayes_net, epochs) -> tuple:
        """(state sigmas at ``epochs`` (n, 6), bias sigmas SI by id) from the
        Bayes net of :func:`marginals` (states in time order, then the bias
        blocks): the covariances recovered backward from its conditionals,
        x_f = R^-1 (d - S x_p) + R^-1 w with w ~ N(0, I), so that
        P_ff = R^-1 R^-T + T P_pp T^T and P_fp = T P_pp with T = -R^-1 S, every
        state's joint with all bias blocks carried to the state before it (a
        sum of positive terms: no cancellation)."""
        bkeys = ([U] if self.guid else []) + [S(st) for st in self.blocks]
        dims = {k: self.values.atVector(k).size for k in bkeys}
        off, pos = 6, {}
        for k in bkeys:
            pos[k] = np.arange(off, off + dims[k])
            off += dims[k]
        n = off                                        # [x_k | all bias blocks]
        joint = np.zeros((n, n))
        sx = np.zeros((self.ep.size, 6))
        for i in range(bayes_net.size() - 1, -1, -1):
            c = bayes_net.at(i)
            keys = list(c.keys())
            f = keys[0]
            if any(p not in pos and p != X(gtsam.Symbol(f).index() + 1) for p in keys[1:]):
                raise RuntimeError("the Bayes net is not a chain in time order")
            idx = [np.arange(6) if p not in pos else pos[p] for p in keys[1:]]
            idx = np.concatenate(idx) if idx else np.zeros(0, dtype=int)
            rinv = np.linalg.solve(c.R(), np.eye(c.R().shape[0]))
            t = -rinv @ c.S()
            if f in pos:                               # a bias block given later bias blocks
                fi = pos[f]
                joint[np.ix_(fi, fi)] = rinv @ rinv.T + t @ joint[np.ix_(idx, idx)] @ t.T
                cross = t @ joint[idx, :]                  # blocks not yet recovered: set later
                rest = np.setdiff1d(np.arange(6, n), fi)
                joint[np.ix_(fi, rest)] = cross[:, rest]
                joint[np.ix_(rest, fi)] = cross[:, rest].T
                continue
            # a state x_k given x_k+1 (in the slot [:6] of the joint) and bias blocks
            new = joint.copy()
            p_pp = joint[np.ix_(idx, idx)]
            new[:6, :6] = rinv @ rinv.T + t @ p_pp @ t.T
            cross = t @ joint[idx, 6:]
            new[:6, 6:] = cross
            new[6:, :6] = cross.T
            joint = new
            k = gtsam.Symbol(f).index()
            sx[k] = np.sqrt(np.diag(joint[:6, :6]))
        by_key = {k: np.sqrt(np.diag(joint[np.ix_(pos[k], pos[k])])) for k in bkeys}
        sb = {}
        if self.guid:
            sb.update({p.id: float(by_key[U][i] * p.sigma) for i, p in enumerate(self.guid)})
        for st, ps in self.blocks.items():
            sb.update({p.id: float(by_key[S(st)][j] * p.sigma) for j, p in enumerate(ps)})
        return sx[np.asarray(epochs, dtype=int)], sb


def solve_lm(ng: NativeGraph, max_iterations: int = 50, rel_tol: float = 1e-10,
             ordering: str = "COLAMD", verbose: bool = False) -> dict:
    """GTSAM's Levenberg-Marquardt to convergence, one timed iteration at a time."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(rel_tol)
    params.setAbsoluteErrorTol(0.0)
    params.setOrderingType(ordering)
    # QR, not the default Cholesky: with telemetry noise of ~1 mm against radar sigmas of
    # metres the information matrix is too ill-conditioned for Cholesky; LM catches the
    # "Indeterminant linear system" of every trial step at small lambda and raises lambda,
    # and converges like steepest descent (measured: 10 iterations and still 1.4 % above
    # the minimum on a 120 s flight, against 2 iterations with QR)
    params.setLinearSolverType("MULTIFRONTAL_QR")
    t0 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(ng.graph, ng.values, params)
    t_setup = time.perf_counter() - t0
    errors = [ng.graph.error(ng.values)]
    iters = []
    converged = False
    for _ in range(max_iterations):
        t = time.perf_counter()
        opt.iterate()
        iters.append(time.perf_counter() - t)
        errors.append(opt.error())
        if verbose:
            print(f"  LM iteration {len(iters)}: {iters[-1]:.2f} s, error {errors[-1]:.10g}", flush=True)
        if abs(errors[-2] - errors[-1]) <= rel_tol * errors[-1]:
            converged = True
            break
    return {"values": opt.values(), "iteration_s": iters, "errors": errors, "setup_s": t_setup,
            "converged": converged, "total_s": time.perf_counter() - t0}


def marginals(ng: NativeGraph, values):
    """The Bayes net of the graph linearised at ``values``, eliminated by
    GTSAM's sequential QR in time order (x_0, x_1, ..., then the bias
    blocks): the conditionals :meth:`NativeGraph.sigmas` recovers every
    covariance from. Not ``gtsam.Marginals`` (Cholesky of the information
    matrix, which raises "Indeterminant linear system" on this graph:
    telemetry noise of ~1 mm against radar sigmas of metres) nor the Bayes
    tree's ``marginalCovariance`` of a multifrontal QR (it assembles a
    clique's joint through Cholesky: state sigmas off by up to 1.6e-5 on the
    full flight, measured)."""
    gfg = ng.graph.linearize(values)
    order = gtsam.Ordering()
    for k in range(ng.ep.size):
        order.push_back(X(k))
    for k in ([U] if ng.guid else []) + [S(st) for st in ng.blocks]:
        order.push_back(k)
    return gfg.eliminateSequential(order, gtsam.EliminateQR)


def dense_sigmas(ng: NativeGraph, values, epochs) -> tuple:
    """The independent reference for :meth:`NativeGraph.sigmas`: the dense
    whitened Jacobian of the graph linearised at ``values`` (numpy's QR,
    sigmas as the row norms of R^-1); (state sigmas at ``epochs``, bias
    sigmas by key). Dense: for flights up to the 1 Hz full flight (a
    12 000 x 3 500 matrix)."""
    gfg = ng.graph.linearize(values)
    order = gtsam.Ordering()
    keys = [X(k) for k in range(ng.ep.size)] + ([U] if ng.guid else []) + [S(st) for st in ng.blocks]
    for k in keys:
        order.push_back(k)
    a, _ = gfg.jacobian(order)
    r = np.linalg.qr(a, mode="r")
    rinv = np.linalg.solve(r, np.eye(r.shape[0]))
    sig = np.sqrt(np.einsum("ij,ij->i", rinv, rinv))
    nx = 6 * ng.ep.size
    sx = sig[:nx].reshape(-1, 6)[np.asarray(epochs, dtype=int)]
    by_key, off = {}, nx
    for k in keys[ng.ep.size:]:
        d = values.atVector(k).size
        by_key[k] = sig[off:off + d]
        off += d
    return sx, by_key


def compare(ng: NativeGraph, lm: dict, rec, epochs, dense: bool = False) -> dict:
    """Native result against pfep-graph's reconstruction: relative
    differences (and, with ``dense``, the native sigmas against
    :func:`dense_sigmas`)."""
    vals = lm["values"]
    x_n = ng.states(vals)
    t = time.perf_counter()
    marg = marginals(ng, vals)
    sx_n, sb_n = ng.sigmas(marg, epochs)
    t_marg = time.perf_counter() - t
    p_rec = rec.p_x - rec.p_x_added      # the smoothed covariance (without quantisation and floor)
    sx_r = np.sqrt(np.maximum(np.einsum("kii->ki", p_rec[epochs]), 0.0))
    ids = [p.id for p in rec.params]
    sb_r = dict(zip(ids, rec.sigma))
    eb_r = dict(zip(ids, rec.estimate))
    eb_n = ng.biases_si(vals)
    ok = sx_r > 0
    d_sig_x = float(np.max(np.abs(sx_n[ok] - sx_r[ok]) / sx_r[ok]))
    d_sig_b = float(max(abs(sb_n[i] - sb_r[i]) / sb_r[i] for i in ids))
    dx = x_n - rec.x_li
    corr = np.max(np.abs(rec.x_li - ng.states(ng.values)), axis=0)     # size of the correction
    d_x = float(np.max(np.abs(dx) / corr))
    d_x_sigma = float(np.max(np.abs(dx[epochs][ok.all(axis=1)]) / sx_r[ok.all(axis=1)]))
    d_b = float(max(abs(eb_n[i] - eb_r[i]) / sb_r[i] for i in ids))
    return {"state_sigma_rel": d_sig_x, "bias_sigma_rel": d_sig_b,
            "trajectory_rel_to_correction": d_x, "trajectory_over_sigma": d_x_sigma,
            "bias_estimate_over_sigma": d_b, "marginals_s": t_marg,
            **(_dense_check(ng, vals, epochs, sx_n, sb_n) if dense else {})}


def _dense_check(ng: NativeGraph, values, epochs, sx_n, sb_n) -> dict:
    """Largest relative difference of the native sigmas from the dense reference."""
    sx_d, by_key = dense_sigmas(ng, values, epochs)
    sb_d = {}
    if ng.guid:
        sb_d.update({p.id: by_key[U][i] * p.sigma for i, p in enumerate(ng.guid)})
    for st, ps in ng.blocks.items():
        sb_d.update({p.id: by_key[S(st)][j] * p.sigma for j, p in enumerate(ps)})
    ok = sx_d > 0
    return {"state_sigma_rel_dense": float(np.max(np.abs(sx_n[ok] - sx_d[ok]) / sx_d[ok])),
            "bias_sigma_rel_dense": float(max(abs(sb_n[i] - sb_d[i]) / sb_d[i] for i in sb_d))}


def scaling(rate_hz: float, fractions=(0.25, 0.5, 1.0), seed: int = 1) -> list:
    """Per-iteration cost of LM against the graph size, and its parts:
    ``graph.linearize(values)`` and ``graph.error(values)`` from Python, the
    factors' Python callbacks (counted and timed by wrapping one factor),
    and one LM iteration."""
    fl = simulate.simulate(seed=seed, rate_hz=rate_hz)
    out = []
    for f in fractions:
        t_end = fl.telemetry.t_s[-1] * f
        ng = NativeGraph(truncate(fl, t_end) if f < 1.0 else fl, native_case())
        n_fac = ng.graph.size()
        t = time.perf_counter()
        ng.graph.linearize(ng.values)
        t_lin = time.perf_counter() - t
        t = time.perf_counter()
        ng.graph.error(ng.values)
        t_err = time.perf_counter() - t
        lm = solve_lm(ng, max_iterations=1)
        out.append({"fraction": f, "epochs": int(ng.ep.size), "factors": n_fac,
                    "keys": int(ng.values.size()), "linearize_s": t_lin, "error_s": t_err,
                    "lm_iteration_s": lm["iteration_s"][0], "lm_setup_s": lm["setup_s"]})
        r = out[-1]
        print(f"  {r['epochs']:5d} epochs {r['factors']:6d} factors: linearize {t_lin:.3f} s, error "
              f"{t_err:.3f} s, one LM iteration {r['lm_iteration_s']:.3f} s", flush=True)
    return out


def solve_python_lm(ng: NativeGraph, max_iterations: int = 50, rel_tol: float = 1e-9,
                    lam0: float = 1e-5) -> dict:
    """Levenberg-Marquardt driven from Python over the same graph: GTSAM
    linearises (``graph.linearize`` on a Values this process owns), damps
    (a prior sqrt(lambda) I on every key, as GTSAM's LM does), eliminates
    (multifrontal QR) and retracts; lambda x10 on a rejected step, /10 on
    an accepted one. The same iterations as the optimizer, but each
    factor's callback gets the Values it was called with, not a copy."""
    values = ng.values
    err = ng.graph.error(values)
    errors, iters = [err], []
    lam = lam0
    keys = [values.keys()[i] for i in range(values.size())]
    dims = {k: values.atVector(k).size for k in keys}
    ordering = None
    t0 = time.perf_counter()
    converged = False
    for _ in range(max_iterations):
        t = time.perf_counter()
        gfg = ng.graph.linearize(values)
        if ordering is None:
            ordering = gtsam.Ordering.ColamdGaussianFactorGraph(gfg)
        while True:
            damped = gtsam.GaussianFactorGraph()
            damped.push_back(gfg)
            for k in keys:
                d = dims[k]
                damped.push_back(gtsam.JacobianFactor(k, np.sqrt(lam) * np.eye(d), np.zeros(d),
                                                      gtsam.noiseModel.Unit.Create(d)))
            delta = damped.eliminateMultifrontal(ordering, gtsam.EliminateQR).optimize()
            trial = values.retract(delta)
            e_new = ng.graph.error(trial)
            if e_new <= err or lam > 1e10:
                break
            lam *= 10.0
        iters.append(time.perf_counter() - t)
        values, done = trial, abs(err - e_new) <= rel_tol * e_new
        err = e_new
        errors.append(err)
        lam = max(lam / 10.0, 1e-12)
        if done:
            converged = True
            break
    return {"values": values, "iteration_s": iters, "errors": errors, "setup_s": 0.0,
            "converged": converged, "total_s": time.perf_counter() - t0}


def optimizer_overhead(sizes=(250, 500, 1000, 2000)) -> list:
    """Why GTSAM's optimisers scale worse than linearly with CustomFactors:
    a chain of trivial 6-D CustomFactors (a few microseconds of Python
    each), one iteration of GaussNewtonOptimizer and of
    LevenbergMarquardtOptimizer against ``graph.linearize(values)`` called
    from Python, for growing numbers of keys."""
    out = []
    for n in sizes:
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        for k in range(n):
            v.insert(X(k), np.full(6, float(k)))
        g.add(gtsam.PriorFactorVector(X(0), np.zeros(6), gtsam.noiseModel.Unit.Create(6)))

        def make(k):
            def cb(this, values, jac):
                a, b = values.atVector(X(k)), values.atVector(X(k + 1))
                if jac is not None:
                    jac[0] = -np.eye(6)
                    jac[1] = np.eye(6)
                return b - a - 1.0
            return cb
        for k in range(n - 1):
            g.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(6), [X(k), X(k + 1)], make(k)))
        t = time.perf_counter()
        g.linearize(v)
        t_lin = time.perf_counter() - t
        row = {"keys": n, "python_linearize_s": t_lin}
        for name, opt in (("gauss_newton_iteration_s", gtsam.GaussNewtonOptimizer(g, v, gtsam.GaussNewtonParams())),
                          ("lm_iteration_s", gtsam.LevenbergMarquardtOptimizer(g, v, gtsam.LevenbergMarquardtParams()))):
            t = time.perf_counter()
            opt.iterate()
            row[name] = time.perf_counter() - t
        out.append(row)
        print(f"  {n:5d} keys: graph.linearize from Python {t_lin * 1e3:8.1f} ms, one GN iteration "
              f"{row['gauss_newton_iteration_s'] * 1e3:8.1f} ms, one LM iteration "
              f"{row['lm_iteration_s'] * 1e3:8.1f} ms", flush=True)
    return out


def callback_cost(sizes=(500, 2000, 8000), n_custom: int = 200) -> list:
    """The cost of one CustomFactor callback inside GTSAM's optimiser against
    the number of keys in the Values: one GaussNewton iteration of a graph of
    cheap C++ priors on every key, with and without ``n_custom`` one-key
    CustomFactors whose Python body does almost nothing. A per-callback cost
    growing with the keys is a copy of the whole Values per callback."""
    out = []
    for nk in sizes:
        row = {"keys": nk}
        for n_c in (0, n_custom):
            g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
            for k in range(nk):
                v.insert(X(k), np.zeros(6))
                g.add(gtsam.PriorFactorVector(X(k), np.zeros(6), gtsam.noiseModel.Unit.Create(6)))

            def cb(this, values, jac):
                if jac is not None:
                    jac[0] = np.eye(6)
                return values.atVector(X(0)) - 1.0
            for _ in range(n_c):
                g.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(6), [X(0)], cb))
            opt = gtsam.GaussNewtonOptimizer(g, v, gtsam.GaussNewtonParams())
            t = time.perf_counter()
            opt.iterate()
            row[f"iteration_s_{n_c}_custom"] = time.perf_counter() - t
        row["per_callback_s"] = (row[f"iteration_s_{n_custom}_custom"] - row["iteration_s_0_custom"]) / n_custom
        out.append(row)
        print(f"  {nk:5d} keys in the Values: {row['per_callback_s'] * 1e6:7.0f} us per CustomFactor "
              "callback inside GaussNewtonOptimizer", flush=True)
    return out


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--flight", default=None, help="flight file (default: simulate --seed at --rate)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--rate", type=float, default=1.0, help="radar rate of the simulated flight (Hz)")
    p.add_argument("--t-end", type=float, default=None, help="cut the flight at this time (s)")
    p.add_argument("--max-iterations", type=int, default=50)
    p.add_argument("--ordering", default="COLAMD", choices=("COLAMD", "METIS", "NATURAL"),
                   help="LM's ordering (METIS with the QR solver crashed the process: heap "
                        "corruption in the PyPI wheel)")
    p.add_argument("--sigma-every", type=int, default=1, help="state sigmas compared every n epochs")
    p.add_argument("--scaling", action="store_true", help="measure the cost against the graph size")
    p.add_argument("--overhead", action="store_true",
                   help="GTSAM's optimisers against graph.linearize on trivial CustomFactors")
    p.add_argument("--driver", choices=("gtsam", "python"), default="gtsam",
                   help="gtsam: LevenbergMarquardtOptimizer; python: the same LM steps from Python")
    p.add_argument("--dense", action="store_true",
                   help="also check the sigmas against a dense QR of the linearised graph")
    p.add_argument("--json", default=None)
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    if args.overhead:
        res = {"optimizer_overhead": optimizer_overhead(), "callback_cost": callback_cost()}
    elif args.scaling:
        res = {"scaling": scaling(args.rate)}
    else:
        if args.flight:
            from pfep_graph.data import flight as flight_mod
            fl = flight_mod.read_file(args.flight)
        else:
            fl = simulate.simulate(seed=args.seed, rate_hz=args.rate)
        if args.t_end is not None:
            fl = truncate(fl, args.t_end)
        case = native_case()
        t = time.perf_counter()
        ng = NativeGraph(fl, case)
        t_build = time.perf_counter() - t
        print(f"graph: {ng.ep.size} epochs, {ng.graph.size()} factors, {ng.values.size()} keys, "
              f"built in {t_build:.2f} s", flush=True)
        lm = (solve_lm(ng, args.max_iterations, ordering=args.ordering, verbose=True)
              if args.driver == "gtsam"
              else solve_python_lm(ng, args.max_iterations))
        print(f"LM: {len(lm['iteration_s'])} iterations, converged {lm['converged']}, "
              f"{lm['total_s']:.2f} s; per iteration "
              + ", ".join(f"{s:.2f}" for s in lm["iteration_s"]) + " s", flush=True)
        t = time.perf_counter()
        rec = reconstruct.reconstruct(fl, case=case, edit_sigma=None, tol=1e-7, max_iter=30)
        t_rec = time.perf_counter() - t
        print(f"pfep-graph reconstruct: {rec.iterations} iterations, {t_rec:.2f} s", flush=True)
        epochs = np.arange(0, ng.ep.size, args.sigma_every)
        cmp_ = compare(ng, lm, rec, epochs, dense=args.dense)
        print("native - reconstruct: " + ", ".join(f"{k} {v:.2e}" for k, v in cmp_.items()))
        res = {"driver": args.driver, "epochs": int(ng.ep.size), "factors": int(ng.graph.size()),
               "build_s": t_build,
               "lm_total_s": lm["total_s"], "lm_iteration_s": lm["iteration_s"],
               "lm_errors": lm["errors"], "lm_converged": lm["converged"],
               "reconstruct_s": t_rec, "reconstruct_iterations": rec.iterations, "compare": cmp_}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
