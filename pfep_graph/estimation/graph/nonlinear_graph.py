"""The case's graph from the public (nonlinear) ``factors``, for checks and for GTSAM users."""
from __future__ import annotations

import gtsam
import numpy as np

import factors
from factors.noise import noise_free_model

from ...data.report_tables import station_by_number
from ...model.tracking_schedule import station_site
from ...physics.observables import FIX_BIAS_TYPES, FIX_KINDS, KINDS, observe, observe_fix
from ..linear_system import LinearSystem
from .keys import KeyLayout, X


def build_nonlinear_graph(ls: LinearSystem, nom, layout: KeyLayout | None = None, measured=None,
                          states=None):
    """The case's graph from the public ``factors`` (CustomFactors calling
    the same physics), with Values at the nominal (or ``states``).

    ``measured`` (M,) are the observations (default: the nominal model
    values, i.e. covariance mode). Returns (graph, values). Its
    linearisation equals :func:`build_linear_graph` (a test proves it);
    the solvers use the vectorised path because every CustomFactor call
    runs Python (about 1.5 ms for a 1 s dynamics span).
    """
    layout = layout or KeyLayout(ls)
    sig = ls.prior_sigma
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    xs = ls.x_nom if states is None else states
    for k in range(ls.n_epochs):
        values.insert(X(k), np.asarray(xs[k], dtype=float))
    for blk in layout.blocks:
        values.insert(blk.key, np.zeros(len(blk.params)))
    graph.add(factors.state_prior(X(0), ls.p0_x, mean=ls.x_nom[0]))
    for blk in layout.estimated:
        graph.add(factors.bias_prior(blk.key, len(blk.params)))
    g_blocks = [b for b in layout.blocks if ls.params[b.params[0]].kind == "guidance"]
    progs = [tuple(ls.params[i].id for i in b.params) for b in g_blocks]
    sigs = [sig[b.params] for b in g_blocks]
    coef = None if ls.coef_scale is None else [ls.coef_scale[b.params] for b in g_blocks]
    noise_free = not np.any(ls.q)
    for k in range(ls.n_epochs - 1):
        if noise_free:
            model = noise_free_model(6)
        else:
            model = gtsam.noiseModel.Gaussian.Covariance(ls.q[k])
        graph.add(factors.platform_dynamics_factor(
            X(k), X(k + 1), [b.key for b in g_blocks], nom.telemetry, int(ls.epoch_sample[k]),
            int(ls.epoch_sample[k + 1]), nom.pole_li, progs, sigs, model, coef))
    # radar: slot of each tracking parameter in its block
    slot = {}
    for i, p in enumerate(ls.params):
        if p.kind == "tracking":
            blk, j = layout.slot[i]
            slot[p.id] = (blk.key, j, sig[i])
    for m in range(ls.obs_t.size):
        kind = ls.obs_kind[m]
        if kind in FIX_KINDS:
            if _first_fix_row(ls, m):
                graph.add(_fix_factor(ls, nom, m, slot, measured))
            continue
        stn = int(ls.obs_station[m])
        et = KINDS[kind][0]
        own = 100 * stn + et
        bias = slot.get(own)
        # north, east, up: each in its own block (estimated l<s> or neglected m<s>)
        loc_specs = tuple(slot.get(100 * stn + t) for t in (7, 8, 9))
        location = loc_specs if any(s is not None for s in loc_specs) else None
        clock = slot.get(100 * stn + 10)
        site = (ls.sites or {}).get(stn) or station_site(station_by_number(stn))
        e = int(ls.obs_epoch[m])
        if measured is None:
            y = observe(kind, ls.obs_t[m:m + 1], ls.x_nom[e:e + 1], site, nom.frame,
                        jacobians=False).y[0]
        else:
            y = float(measured[m])
        graph.add(factors.radar_factor(kind, X(e), float(ls.obs_t[m]), y, float(np.sqrt(ls.obs_r[m])),
                                       site, nom.frame, bias=bias, location=location, clock=clock))
    return graph, values


def _first_fix_row(ls: LinearSystem, m: int) -> bool:
    """Row m starts a GNSS fix: its whitening row is row 0 of W = L^-1 (lower triangular
    with a positive diagonal, so row c has its last nonzero entry in column c); the fix's
    three rows are consecutive."""
    return int(np.max(np.nonzero(ls.obs_w[m])[0])) == 0


def _fix_factor(ls: LinearSystem, nom, m: int, slot: dict, measured):
    """The public GNSS factor of the fix whose whitened rows are m, m+1, m+2."""
    kind = ls.obs_kind[m]
    rcv = int(ls.obs_station[m])
    w = ls.obs_w[m:m + 3]
    cov = np.linalg.inv(w.T @ w)
    e = int(ls.obs_epoch[m])
    if measured is None:
        y = observe_fix(kind, ls.obs_t[m:m + 1], ls.x_nom[e:e + 1], nom.frame, jacobians=False).y[0]
    else:
        y = np.linalg.solve(w, np.asarray(measured[m:m + 3], dtype=float))
    specs = [slot.get(100 * rcv + et) for et in FIX_BIAS_TYPES[kind]]
    bias = None
    if any(s is not None for s in specs):
        keys = {s[0] for s in specs if s is not None}
        if len(keys) != 1:
            raise ValueError(f"receiver {rcv}: its {kind} biases sit in more than one block")
        bias = (keys.pop(), tuple(None if s is None else s[1] for s in specs),
                tuple(1.0 if s is None else s[2] for s in specs))
    return factors.gnss_factor(kind, X(e), float(ls.obs_t[m]), y, cov, nom.frame, bias=bias,
                               clock=slot.get(100 * rcv + 10))
