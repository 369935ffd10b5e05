"""The filtered history's Potter pass on the active blocks of z
(pfep_graph/estimation/graph/filtered_potter.py): the blocks it finds, and
its covariances when blocks are parked and activated again, against the
sequential filter at every epoch."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components

from pfep_graph.data import nominal
from pfep_graph.estimation import graph, linearize, sequential
from pfep_graph.estimation.graph import filtered_potter
from pfep_graph.model.cases import Case, get_case


@pytest.fixture(scope="module")
def nom():
    return nominal.load()


def _reference_blocks(cs, ob: int):
    """Connected components of the bias columns outside x_0 and guidance
    that share a row, from the dense nonzero pattern (scipy's graph
    components on the co-occurrence matrix: another algorithm)."""
    nz = ob + cs.n_b
    loc = np.setdiff1d(np.arange(ob, nz), ob + cs.g_cols)
    pat = (cs.obs_g[:, loc - ob] != 0).astype(float)
    n, lab = connected_components(pat.T @ pat > 0, directed=False)
    return sorted(tuple(loc[lab == i]) for i in range(n))


@pytest.mark.parametrize("name", ["nominal", "reconstruction"])
def test_local_blocks_are_the_connected_bias_columns(nom, name):
    """The blocks found from the rows' bias slots (and, without slots, from
    the nonzero pattern) are the connected components of the bias columns
    that share an observation row, and every row's nonzero bias columns lie
    in its block: on the nominal case, one block per station's tracking
    biases."""
    ls = linearize.build(get_case(name), nom)
    cs = graph.build_linear_graph(ls, graph.KeyLayout(ls, per_station=False)).system
    ref = _reference_blocks(cs, 0)
    for system in (cs, replace(cs, obs_slots=None, cache={})):
        blocks, row_block = filtered_potter.local_blocks(system, 0)
        assert sorted(tuple(b) for b in blocks) == ref
        rows = np.nonzero(cs.obs_g)
        member = np.zeros((len(blocks) + 1, cs.n_b), dtype=bool)
        for i, b in enumerate(blocks):
            member[i, b] = True
        on_g = np.isin(rows[1], cs.g_cols)
        assert np.all(member[row_block[rows[0][~on_g]], rows[1][~on_g]])
    if name == "nominal":
        labels = [[cs.labels[j] for j in b] for b in ref]
        assert all(len({lab[0] for lab in b}) == 1 for b in labels)      # one station each


def _without_rows(ls, keep):
    """The linear system with only the observation rows ``keep`` (bool, (M,))."""
    fields = {f: getattr(ls, f)[keep] for f in ("obs_t", "obs_epoch", "obs_station", "obs_code",
                                                 "obs_h", "obs_g_idx", "obs_g_val", "obs_r")}
    fields["obs_kind"] = tuple(k for k, y in zip(ls.obs_kind, keep) if y)
    if ls.obs_w is not None:
        fields["obs_w"] = ls.obs_w[keep]
    return replace(ls, **fields)


@pytest.mark.parametrize("x0_free", [False, True])
def test_parked_blocks_equal_filter_every_epoch(nom, monkeypatch, x0_free):
    """With blocks parked after 2 epochs without their rows (instead of
    64), and one station's rows taken out of the middle of its pass (so
    that its block is parked and activated again), the filtered history
    from the linear system equals the sequential filter's joint covariance
    of the state and every parameter at every epoch, 1e-9; with the
    liftoff state known and uncertain (x_0 then part of z_G)."""
    monkeypatch.setattr(filtered_potter, "_GAP", 2)
    monkeypatch.setattr(filtered_potter, "_MERGE", 1)
    case = Case("small_blocks", guidance=(1, 2, 4, 10, 17, 18, 21, 27),
                tracking=(101, 104, 201, 203, 204, 401, 407, 408, 601, 607, 608, 609),
                stations=(1, 2, 4, 6))
    if x0_free:
        case = replace(case, initial_position_sigma_m=30.0, initial_velocity_sigma_m_s=0.3)
    ls = linearize.build(case, nom, epochs=list(range(0, 5660, 50)) + [5660])
    stn = np.bincount(ls.obs_station).argmax()
    ep = ls.obs_epoch[ls.obs_station == stn]
    lo, hi = np.percentile(ep, [35, 65])
    ls = _without_rows(ls, ~((ls.obs_station == stn) & (ls.obs_epoch > lo) & (ls.obs_epoch < hi)))
    cs = graph.build_linear_graph(ls, graph.KeyLayout(ls, per_station=False)).system
    assert cs.noise_free and cs.x0_free == x0_free
    blocks, row_block = filtered_potter.local_blocks(cs, 6 if x0_free else 0)
    events = filtered_potter._events(cs, row_block, len(blocks))
    assert sum(len(leave) for leave, _ in events.values()) >= 4      # parked ...
    assert sum(len(enter) for _, enter in events.values()) > len(blocks)  # ... and back
    res = sequential.run(ls, store_all=True, update="scalar")
    filt = graph.filtered_covariance(ls, output_epochs=range(ls.n_epochs))
    for k in range(1, ls.n_epochs):
        p, q = filt.p_full[k], res.p_epochs[k]
        s, t = np.sqrt(np.diag(p)), np.sqrt(np.diag(q))
        assert np.max(np.abs(s - t) / t) < 1e-9
        assert np.max(np.abs(p / np.outer(s, s) - q / np.outer(t, t))) < 1e-9
    assert np.max(np.abs(filt.sigma[1:] - res.sigma[1:]) / res.sigma[1:]) < 1e-9


def _long_double_history(cs):
    """Sigmas of x_k (K+1, 6) and of z (K+1, n_z) at every epoch by the plain
    covariance form P <- P - P J^T (J P J^T + I)^-1 J P in numpy's long
    double (80-bit on x86-64; 64-bit mantissa), the 16 x 16 inverse by
    Gauss-Jordan with partial pivoting: another algorithm in another
    precision on the same condensed rows."""
    from pfep_graph.estimation.graph import chain
    dt = np.longdouble
    m, stack = chain._condensed(cs)
    ob = 6 if cs.x0_free else 0
    nz, ng = ob + cs.n_b, cs.g_cols.size
    rows = stack[nz:, :nz].astype(dt)
    bounds = cs.epoch_bounds()
    lk = m[:, :, (0 if cs.x0_free else 6):6 + ng].astype(dt)
    sub = np.concatenate([np.arange(ob), ob + cs.g_cols])
    p = np.zeros((nz, nz), dtype=dt)
    if cs.x0_free:
        w0inv = np.linalg.inv(cs.w0)
        p[:6, :6] = w0inv @ w0inv.T
    p[np.arange(ob, nz), np.arange(ob, nz)] = cs.prior_sigma.astype(dt) ** 2
    sx, sz = np.empty((cs.n_epochs, 6)), np.empty((cs.n_epochs, nz))
    for k in range(cs.n_epochs):
        j = rows[bounds[k]:bounds[k + 1]]
        if j.shape[0]:
            pjt = p @ j.T
            n = j.shape[0]
            a = np.concatenate([j @ pjt + np.eye(n, dtype=dt), np.eye(n, dtype=dt)], axis=1)
            for i in range(n):
                piv = i + int(np.argmax(np.abs(a[i:, i])))
                a[[i, piv]] = a[[piv, i]]
                a[i] /= a[i, i]
                f = a[:, i].copy()
                f[i] = 0
                a -= np.outer(f, a[i])
            p = p - pjt @ a[:, n:] @ pjt.T
            p = (p + p.T) / 2
        sx[k] = np.sqrt(np.maximum(np.diag(lk[k] @ p[np.ix_(sub, sub)] @ lk[k].T), 0)).astype(float)
        sz[k] = np.sqrt(np.diag(p)).astype(float)
    return sx, sz


@pytest.mark.skipif(np.finfo(np.longdouble).eps > 1e-18,
                    reason="numpy's long double is no wider than double on this platform")
@pytest.mark.parametrize("name", ["random_only", "tracking_1000x_better"])
def test_filtered_history_equals_long_double_reference(nom, name):
    """On the two named cases where the graph's filtered history and the
    sequential filter differ most (1.5e-10 and 1.3e-10), the filtered
    history equals a long-double covariance-form reference at every epoch
    to 1e-11 relative on every sigma (measured 8e-13 and 2.6e-13): the
    difference to the filter is the filter's rounding (measured 1.5e-10 and
    1.3e-10 from the same reference; a float64 covariance form 1.5e-9 and
    2.6e-10, its Joseph form 3.4e-8 and 5.0e-9)."""
    ls = linearize.build(get_case(name), nom)
    lg = graph.build_linear_graph(ls, graph.KeyLayout(ls, per_station=False))
    cs = lg.system
    assert cs.noise_free and cs.n_b == cs.n_be
    sx, sz = _long_double_history(cs)
    filt = graph.filtered_covariance(ls)
    ob = 6 if cs.x0_free else 0
    perm = np.array([lg.layout.b_index[i] for i in range(len(ls.params))])
    sb = sz[:, ob:][:, perm] * ls.prior_sigma                  # ls order, SI
    ok = sx > 0
    assert np.array_equal(filt.sigma[:, :6] > 0, ok)
    assert np.max(np.abs(filt.sigma[:, :6][ok] - sx[ok]) / sx[ok]) < 1e-11
    assert np.max(np.abs(filt.sigma[:, 6:] - sb) / sb) < 1e-11
