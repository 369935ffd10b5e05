"""The factor graph against the sequential filter and independent references
(issue 5, item 4: "the heart of this issue")."""
from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

import factors
from pfep_graph.estimation import graph, linearize, sequential
from pfep_graph.data import nominal
from pfep_graph.model.cases import Case, get_case, named_cases
from pfep_graph.data.report_tables import load_stations
from pfep_graph.errors import IllPosedError
from pfep_graph.physics.observables import Site


@pytest.fixture(scope="module")
def nom():
    return nominal.load()


@pytest.fixture(scope="module")
def small(nom):
    """Reduced case on a 10 s epoch grid (fast enough for dense references)."""
    case = Case("small_graph", guidance=(1, 2, 4, 10, 17, 18, 21, 27),
                tracking=(101, 104, 201, 203, 204, 401, 407, 408, 601, 607, 608, 609),
                stations=(1, 2, 4, 6))
    ep = list(range(0, 5660, 100)) + [5660]
    return linearize.build(case, nom, epochs=ep)


def _sig_corr(p):
    s = np.sqrt(np.maximum(np.diag(p), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(np.outer(s, s) > 0, p / np.outer(s, s), 0.0)
    return s, c


def assert_cov_equal(a, b, rel=1e-6, corr=1e-6):
    """Standard deviations to ``rel`` relative, correlations to ``corr`` absolute."""
    sa, ca = _sig_corr(a)
    sb, cb = _sig_corr(b)
    np.testing.assert_allclose(sa, sb, rtol=rel, atol=1e-300)
    np.testing.assert_allclose(ca, cb, atol=corr)


# ---------------------------------------------------------------------------
# factors: Jacobians against central differences with physical steps
# ---------------------------------------------------------------------------
def _numeric_jacobians(factor, values, steps):
    """Central differences of the unwhitened error per key, steps per key."""
    out = []
    for key, st in zip(factor.keys(), steps):
        v0 = values.atVector(key)
        cols = []
        for j in range(v0.size):
            vp, vm = v0.copy(), v0.copy()
            vp[j] += st[j]
            vm[j] -= st[j]
            values.update(key, vp)
            ep = factor.unwhitenedError(values)
            values.update(key, vm)
            em = factor.unwhitenedError(values)
            values.update(key, v0)
            d = ep - em
            cols.append(d / (2 * st[j]))
        out.append(np.array(cols).T)
    return out


def test_dynamics_factor_jacobians(nom):
    """-Phi, I, -Phi_u of the platform dynamics factor equal central
    differences at seeded random points around the nominal: steps 1 m and
    1 mm/s on the states; 100 prior sigmas on the error sources, since one
    sigma moves a 6.4e6 m state by only ~1e-5 m in 1 s, near its round-off,
    while the factor is affine in u but for gravity's curvature (1e-13 over
    cm). Agreement 1e-6 of each column above a round-off floor."""
    rng = np.random.default_rng(21)
    progs = (1, 2, 10, 17, 21, 27)
    from pfep_graph.data.report_tables import source_by_key
    sig = np.array([source_by_key(p).sigma for p in progs])
    xk, xk1, u = gtsam.symbol("x", 0), gtsam.symbol("x", 1), gtsam.symbol("u", 0)
    for a in rng.integers(0, 5600, 5):
        b = int(a) + 10
        f = factors.platform_dynamics_factor(xk, xk1, [u], nom.telemetry, int(a), b, nom.pole_li,
                                             [progs], [sig], graph.noise_free_model(6))
        vals = gtsam.Values()
        vals.insert(xk, nom.x_li[a] + rng.normal(0, [50, 50, 50, 0.1, 0.1, 0.1]))
        vals.insert(xk1, nom.x_li[b] + rng.normal(0, [50, 50, 50, 0.1, 0.1, 0.1]))
        vals.insert(u, rng.normal(0, 1, len(progs)))
        steps = [[1.0] * 3 + [1e-3] * 3, [1.0] * 3 + [1e-3] * 3, [100.0] * len(progs)]
        num = _numeric_jacobians(f, vals, steps)
        ana = _unwhitened_jacobians(f, vals)
        for jn, ja, st in zip(num, ana, steps):
            for c in range(ja.shape[1]):
                # compare the state changes a step causes, in m and m/s; the
                # difference of two 6.4e6 m positions resolves ~1e-8 m
                dn, da = jn[:, c] * st[c], ja[:, c] * st[c]
                scale = np.linalg.norm(dn)
                assert np.linalg.norm(da[:3] - dn[:3]) <= 1e-6 * scale + 1e-8
                assert np.linalg.norm(da[3:] - dn[3:]) <= 1e-6 * scale + 1e-11


def _unwhitened_jacobians(factor, values):
    """The Jacobians a CustomFactor's error function returns (unwhitened):
    linearise; GTSAM whitens by a diagonal noise model (multiply the rows back
    by its sigmas) and keeps constrained rows as they are."""
    lin = factor.linearize(values)
    a_all = lin.jacobianUnweighted()[0]
    if not lin.isConstrained():
        a_all = a_all * factor.noiseModel().sigmas()[:, None]
    dims = [values.atVector(k).size for k in factor.keys()]
    out = []
    off = 0
    for d in dims:
        out.append(a_all[:, off:off + d])
        off += d
    return out


@pytest.mark.parametrize("split", [False, True])
@pytest.mark.parametrize("kind", ["range", "azimuth", "elevation", "range_rate"])
def test_radar_factor_jacobians(nom, kind, split):
    """H and G of the radar factor (state, measurement bias, station
    location) equal central differences at seeded random points: 1 m,
    1 mm/s, 0.01 prior sigma steps; 1e-6 of each column. ``split``: the
    station's north error in one block, east and up in another (a neglected
    latitude beside an estimated longitude and altitude)."""
    rng = np.random.default_rng(5)
    st = load_stations()[3]
    site = Site(st.lat_rad, st.lon_rad, st.h_m)
    x, b, l = gtsam.symbol("x", 3), gtsam.symbol("b", 4), gtsam.symbol("l", 4)
    m = gtsam.symbol("m", 4)
    for k in rng.integers(1500, 5000, 4):
        if split:
            loc, blocks = ((m, 0, 7.0), (l, 0, 7.0), (l, 1, 3.0)), [(m, 1), (l, 2)]
        else:
            loc, blocks = (l, (0, 1, None), (7.0, 7.0, 1.0)), [(l, 2)]
        f = factors.radar_factor(kind, x, float(nom.t_s[k]), 0.0, 1.0, site, nom.frame,
                                 bias=(b, 0, 10.0), location=loc)
        vals = gtsam.Values()
        vals.insert(x, nom.x_li[k] + rng.normal(0, [30, 30, 30, 0.05, 0.05, 0.05]))
        vals.insert(b, rng.normal(0, 1, 1))
        for key, dim in blocks:
            vals.insert(key, rng.normal(0, 1, dim))
        assert list(f.keys()) == [x, b] + [key for key, _ in blocks]
        num = _numeric_jacobians(f, vals, [[1.0] * 3 + [1e-3] * 3, [0.01]]
                                 + [[0.01] * dim for _, dim in blocks])
        ana = _unwhitened_jacobians(f, vals)
        # floor: round-off of the residual (an angle up to pi: ulp 4.4e-16) over the
        # 0.02 double step of a scaled component, 2.2e-14 (the azimuth barely sees
        # the up error: its column is ~1e-23)
        for jn, ja in zip(num, ana):
            for c in range(ja.shape[1]):
                scale = np.linalg.norm(jn[:, c]) + 1e-300
                assert np.linalg.norm(ja[:, c] - jn[:, c]) <= 1e-6 * scale + 1e-13


def _split(gfg):
    """(regular subgraph, list of constrained factors) of a GaussianFactorGraph."""
    reg = gtsam.GaussianFactorGraph()
    con = []
    for i in range(gfg.size()):
        f = gfg.at(i)
        (con.append(f) if f.isConstrained() else reg.push_back(f))
    return reg, con


def _dense_rows(f, offsets, dims, n):
    """[A | b] of a factor's rows in a global column layout."""
    a, b = f.jacobianUnweighted()
    out = np.zeros((a.shape[0], n + 1))
    c = 0
    for k in f.keys():
        out[:, offsets[k]:offsets[k] + dims[k]] = a[:, c:c + dims[k]]
        c += dims[k]
    out[:, -1] = b
    return out


@pytest.mark.parametrize("neglect", [(), (407,), (408, 607, 104)])
def test_vectorised_linearisation_equals_public_factors(nom, small, neglect):
    """The vectorised linear graph the solvers use equals the linearisation
    of the graph of public CustomFactors at the nominal: the regular factors
    have the same information matrix and vector (normalised entries to
    1e-9), the constrained rows (dynamics, liftoff) are the same rows. Also
    with a station's location errors split between estimated and neglected
    (407 neglected, 408 estimated; 408 neglected beside 407, and 607 beside
    608 and 609), which puts one station's location in two blocks."""
    if neglect:
        small = replace(small, params=tuple(replace(p, neglected=p.id in neglect)
                                            for p in small.params))
    lay = graph.KeyLayout(small)
    lg = graph.build_linear_graph(small, lay)
    nlg, vals = graph.build_nonlinear_graph(small, nom, lay)
    gfg2 = nlg.linearize(vals)
    keys = graph.ordering_keys(small, lay)
    o = gtsam.Ordering()
    for k in keys:
        o.push_back(k)
    reg1, con1 = _split(lg.gfg)
    reg2, con2 = _split(gfg2)
    h1 = reg1.augmentedHessian(o)
    h2 = reg2.augmentedHessian(o)
    d = np.sqrt(np.maximum(np.diag(h1), 1e-300))
    assert np.max(np.abs(h1 - h2) / np.outer(d, d)) < 1e-9
    assert np.max(np.abs(h2[:-1, -1]) / d[:-1]) < 1e-6   # zero residuals at the nominal
    dims = {k: vals.atVector(k).size for k in keys}
    offsets = {}
    n = 0
    for k in keys:
        offsets[k] = n
        n += dims[k]
    assert len(con1) == len(con2) == small.n_epochs      # liftoff prior + dynamics
    by_keys = lambda fs: {tuple(sorted(f.keys())): f for f in fs}  # noqa: E731
    c1, c2 = by_keys(con1), by_keys(con2)
    assert set(c1) == set(c2)
    for kk in c1:
        r1 = _dense_rows(c1[kk], offsets, dims, n)
        r2 = _dense_rows(c2[kk], offsets, dims, n)
        scale = np.abs(r1).max()
        assert np.max(np.abs(r1 - r2)) <= 1e-12 * scale + 1e-6 * np.abs(r1[:, -1]).max()


# ---------------------------------------------------------------------------
# equality with the sequential filter
# ---------------------------------------------------------------------------
# The agreement README ("The two estimators") claims for each named case, sigmas relative and
# correlations absolute. Measured (gtsam 4.3.0, OpenBLAS, chain elimination): at most 1.5e-13 on
# the 14 cases held to 1e-12 (reconstruction_report added by issue 10); 3.7e-13 - 3.2e-12 on the five held to 1e-11; the two cases with data
# 1000 times more precise than the report's lose more to round-off (random_only with random
# errors x 0.1 / 0.01 / 0.001 / 0.0001: 1.7e-13 / 5.8e-12 / 4.6e-10 / 3.4e-8 in correlations):
# tracking_1000x_better 1.3e-10 (sigmas) and 2.8e-10 (correlations), random_only
# 1.5e-10 and 4.6e-10, held to 1e-9.
GRAPH_FILTER_AGREEMENT = 1e-12
GRAPH_FILTER_AGREEMENT_BY_CASE = {"guidance_100x": 1e-11, "measurement_biases_neglected": 1e-11,
                                  "station_locations_neglected": 1e-11, "rate_10hz": 1e-11,
                                  "tracking_100x_better": 1e-11,
                                  "tracking_1000x_better": 1e-9, "random_only": 1e-9}


@pytest.mark.parametrize("name", sorted(named_cases()))
def test_final_marginals_equal_filter(nom, name):
    """For every named case the graph's joint marginal at the final epoch
    equals the sequential filter's final P to the figure the README claims
    for the case (GRAPH_FILTER_AGREEMENT_BY_CASE, else 1e-12), relative on
    every standard deviation, absolute on every correlation."""
    assert set(GRAPH_FILTER_AGREEMENT_BY_CASE) <= set(named_cases())
    tol = GRAPH_FILTER_AGREEMENT_BY_CASE.get(name, GRAPH_FILTER_AGREEMENT)
    ls = linearize.build(get_case(name), nom)
    sol = graph.solve_covariance(ls, keep_graph=False)
    res = sequential.run(ls)
    assert_cov_equal(sol.full_covariance(), res.p_final, rel=tol, corr=tol)


@pytest.mark.parametrize("name", sorted(named_cases()))
def test_filtered_history_equals_filter_every_named_case(nom, name):
    """For every named case the graph's filtered history (the graph cut at
    every epoch, straight from the linear system) equals the sequential
    filter's sigma of every state component and parameter at every epoch,
    and its joint at the final epoch, to 1e-9 (docs/design.md; measured
    7e-15 .. 1.5e-10, the largest on random_only and tracking_1000x_better)."""
    ls = linearize.build(get_case(name), nom)
    res = sequential.run(ls)
    filt = graph.filtered_covariance(ls)
    ok = res.sigma > 0
    assert np.array_equal(filt.sigma > 0, ok)
    assert np.max(np.abs(filt.sigma[ok] - res.sigma[ok]) / res.sigma[ok]) < 1e-9
    assert_cov_equal(filt.p_full[ls.n_epochs - 1], res.p_final, rel=1e-9, corr=1e-9)


def test_uncertain_initial_state_equals_filter(nom):
    """An uncertain state at liftoff (P0 > 0, a whitened prior instead of
    the exact constraint) and a case without guidance sources (the
    nonlinear graph builder must handle no platform keys): the graph's final
    covariance equals the filter's, and the public-factor graph linearises."""
    case = replace(get_case("nominal"), name="p0_uncertain", initial_position_sigma_m=30.0,
                   initial_velocity_sigma_m_s=0.3)
    ls = linearize.build(case, nom)
    assert_cov_equal(graph.solve_covariance(ls, keep_graph=False).full_covariance(),
                     sequential.run(ls).p_final)
    lt = linearize.build(replace(get_case("tracking_only"), rate_hz=0.5), nom)
    g, v = graph.build_nonlinear_graph(lt, nom)
    assert g.linearize(v).size() == g.size()


def test_filtered_history_equals_filter(small):
    """The graph cut at every epoch k (forward pass of GTSAM eliminations)
    equals the filter's P(t_k) at every epoch."""
    sol = graph.solve_covariance(small)
    res = sequential.run(small, store_all=True)
    filt = sol.filtered_history(output_epochs=range(small.n_epochs))
    for k in range(1, small.n_epochs):
        assert_cov_equal(filt.p_full[k], res.p_epochs[k])


def _rts(ex):
    """Independent Rauch-Tung-Striebel smoother on an exported linear system
    (augmented state: x, then the constant parameters; P0 from the export).

    With process noise: the textbook recursion, gains P_k F^T P_pred^-1.
    Without (the report's dynamics and known liftoff state), the smoother
    reduces to the deterministic map x_k = Phi(k, 0) x_0 + Theta_k u of the
    final (all-data) parameter covariance, evaluated forward; evaluating the
    same recursion backward with F^-1 would form the tiny early variances
    (1e-12 m^2) as differences of ~1e3 m^2 terms and lose them to round-off.
    """
    phi, phi_u, q, p0 = ex["phi"], ex["phi_u"], ex["q"], ex["p0"]
    n = p0.shape[0]
    ng = phi_u.shape[2]
    k_ep = ex["t_epoch_s"].size
    h_all, g_all, r_all, ep_all = ex["obs_h"], ex["obs_g"], ex["obs_r"], ex["obs_epoch"]
    nt = g_all.shape[1]
    pf, pp, fs = [], [], []
    p = p0.copy()
    for k in range(k_ep):
        if k > 0:
            f = np.eye(n)
            f[:6, :6] = phi[k - 1]
            f[:6, 6:6 + ng] = phi_u[k - 1]
            fs.append(f)
            p = f @ p @ f.T
            p[:6, :6] += q[k - 1]
            pp.append(p.copy())
        for m in np.nonzero(ep_all == k)[0]:
            row = np.zeros(n)
            row[:6] = h_all[m]
            row[n - nt:] = g_all[m]
            s = row @ p @ row + r_all[m]
            kk = p @ row / s
            p = p - np.outer(kk, row @ p)
            p = 0.5 * (p + p.T)
        pf.append(p.copy())
    ps = [None] * k_ep
    ps[-1] = pf[-1]
    if not np.any(q) and not np.any(p0[:6, :6]):
        # zero process noise, known x_0: map the final parameter covariance forward
        m = np.zeros((n, n))
        m[6:, 6:] = np.eye(n - 6)
        p_par = pf[-1].copy()
        p_par[:6, :] = 0.0
        p_par[:, :6] = 0.0
        for k in range(k_ep):
            if k > 0:
                m = fs[k - 1] @ m
            ps[k] = m @ p_par @ m.T
        return ps
    for k in range(k_ep - 2, -1, -1):
        f = fs[k]
        c = np.linalg.solve(pp[k].T, (pf[k] @ f.T).T).T      # P_k F^T P_pred^-1
        ps[k] = pf[k] + c @ (ps[k + 1] - pp[k]) @ c.T
    return ps


@pytest.mark.parametrize("psd", [0.0, 1e-4])
def test_smoothed_history_equals_rts(nom, small, tmp_path, psd):
    """The smoothed marginal at every epoch equals an independent RTS smoother
    run on the exported linear system, noise-free and with telemetry noise.
    (Tolerance 1e-6: early epochs' state sigmas are ~1e-4 m.)"""
    ls = small if psd == 0.0 else linearize.build(replace(small.case, telemetry_psd_m2_s3=psd), nom,
                                                 epochs=small.epoch_sample)
    path = tmp_path / "lin.h5"
    linearize.write(ls, path)
    ps = _rts(linearize.read_export(path))
    sol = graph.solve_covariance(ls)
    for k in range(1, ls.n_epochs):
        assert_cov_equal(sol.full_covariance(k), ps[k], rel=1e-6, corr=1e-6)


def test_consider_equals_neglect_option(nom, small):
    """Information-form consider analysis (neglected keys eliminated last,
    their block set to the prior) equals the filter's neglect option, with
    neglected guidance errors and tracking biases, including a neglected bias
    sharing a station with estimated ones."""
    neg = {2, 21, 104, 407, 609}
    ls = replace(small, params=tuple(replace(p, neglected=p.id in neg) for p in small.params))
    sol = graph.solve_covariance(ls)
    res = sequential.run(ls)
    assert_cov_equal(sol.full_covariance(), res.p_final)
    for key in neg:
        assert sol.marginal(key) == pytest.approx(ls.params[ls.param_index(key)].sigma, rel=1e-12)


@pytest.mark.parametrize("k", [0.01, 0.1, 0.5, 2.0, 10.0, 100.0])
def test_equivalent_observations_in_information_form(small, k):
    """An equivalent observation with factor k, in information form (k > 1:
    negative information folded into the prior), equals re-solving with
    k P0, to 1e-9 relative; and the sweep answered from one solve by rank-one
    updates of the joint marginal gives the same."""
    base = graph.solve_covariance(small)
    sweep = base.equivalent_sweep([17, 21, 407], [k])
    for key in (17, 21, 407):
        i = small.param_index(key)
        scale = np.ones(len(small.params))
        scale[i] = factors.folded_prior_sigma(k)
        resolved = graph.solve_covariance(small, prior_scale=scale).full_covariance()
        assert_cov_equal(sweep[(key, k)], resolved, rel=1e-9, corr=1e-9)


def test_positive_equivalent_observation_factor(nom, small):
    """For k < 1 the equivalent observation is a proper unary factor of
    variance q = P0 k / (1 - k) (2-35): adding it to the graph equals the
    folded prior."""
    k = 0.25
    lay = graph.KeyLayout(small)
    lg = graph.build_linear_graph(small, lay)
    i = small.param_index(18)
    blk, j = lay.slot[i]
    q_scaled = k / (1.0 - k)
    f = factors.equivalent_observation_factor(blk.key, len(blk.params), j, q_scaled)
    vals = gtsam.Values()
    vals.insert(blk.key, np.zeros(len(blk.params)))
    lg.gfg.push_back(f.linearize(vals))
    bn = graph.eliminate(lg, small)
    sm = graph.recover_covariances(bn, small, lay)
    sol = graph.GraphSolution(small, lay, sm)
    scale = np.ones(len(small.params))
    scale[i] = np.sqrt(k)
    ref = graph.solve_covariance(small, prior_scale=scale)
    assert_cov_equal(sol.full_covariance(), ref.full_covariance(), rel=1e-9, corr=1e-9)
    with pytest.raises(ValueError):
        factors.equivalent_observation_factor(blk.key, len(blk.params), j, -1.0)


def test_perfect_observations_equal_filter(nom, small):
    """Perfect observations of a measurement bias (2-40), a dynamic bias
    (2-41) and of the end-point state (Section 6.4) from the graph equal the
    filter's. Compared on the scale of the covariance before the
    observation: knowing source 17 shrinks the cross-range sigma from ~20 m
    to mm, and the Schur complement magnifies round-off by that ratio."""
    sol = graph.solve_covariance(small)
    p_f = sequential.run(small).p_final
    nom_ls = linearize.build(get_case("perfect_endpoint"), nom)
    cases = [(small, sol, p_f, [607]), (small, sol, p_f, [17]),
             (nom_ls, graph.solve_covariance(nom_ls), sequential.run(nom_ls).p_final,
              ["x", "y", "z", "vx", "vy", "vz"])]
    for small, sol, p_f, keys in cases:
        idx = [("x", "y", "z", "vx", "vy", "vz").index(k) if isinstance(k, str)
               else 6 + small.param_index(k) for k in keys]
        a = sol.perfect(keys)
        b = sequential.perfect_observation(p_f, idx)
        keep = [i for i in range(small.n_state) if i not in idx]
        sc = np.sqrt(np.diag(p_f))[keep]
        diff = (a - b)[np.ix_(keep, keep)] / np.outer(sc, sc)
        assert np.max(np.abs(diff)) < 1e-9
        # and the observation really removed that much
        assert np.trace(a[:3, :3]) <= np.trace(p_f[:3, :3])


def test_ill_posed_is_reported_by_name(small):
    """A bias block with neither a prior nor any observation is reported by
    the names of its sources, not as GTSAM's 'Indeterminant linear system
    near variable <number>'."""
    case = replace(small.case, tracking=small.case.tracking + (908,))
    ls = linearize.build(case, nominal.load(), epochs=small.epoch_sample)
    lay = graph.KeyLayout(ls)
    lg = graph.build_linear_graph(ls, lay)
    gfg = gtsam.GaussianFactorGraph()
    drop = [b.key for b in lay.estimated if any(ls.params[i].id == 908 for i in b.params)][0]
    for i in range(lg.gfg.size()):
        f = lg.gfg.at(i)
        if list(f.keys()) == [drop]:
            continue
        gfg.push_back(f)
    lg.gfg = gfg
    with pytest.raises(IllPosedError) as e:
        graph.eliminate(lg, ls)
    assert "908" in str(e.value) and "near variable" not in str(e.value)
    assert "908" in e.value.names


# ---------------------------------------------------------------------------
# the numpy chain elimination against GTSAM's elimination and dense algebra
# ---------------------------------------------------------------------------
def _gn_residuals(ls, seed):
    """Seeded nonzero residuals of every factor (a Gauss-Newton step's right-hand sides)."""
    rng = np.random.default_rng(seed)
    return dict(dyn_residual=rng.normal(size=(ls.n_epochs - 1, 6)) * np.array([1e-2] * 3 + [1e-4] * 3),
                obs_residual=rng.normal(size=ls.obs_t.size) * np.sqrt(ls.obs_r),
                prior_residual=rng.normal(size=len(ls.params)),
                x0_residual=rng.normal(size=6) * [1.0, 1.0, 1.0, 1e-2, 1e-2, 1e-2])


def _via_gtsam(ls, lay, res):
    """The same graph eliminated by GTSAM with the exact state-elimination
    function (the general path), solution and covariances."""
    lg = graph.build_linear_graph(ls, lay, **res)
    bn = graph.eliminate_gtsam(lg, ls)
    return graph.solve_step(bn, ls, lay), graph.recover_covariances(bn, ls, lay)


@pytest.mark.parametrize("variant", ["noise_free", "noisy_neglected", "p0_free"])
def test_chain_elimination_equals_gtsam_and_dense(nom, small, variant):
    """The numpy chain elimination (:mod:`pfep_graph.estimation.graph.chain`) gives the
    Gauss-Newton step and every epoch's smoothed covariance of GTSAM's
    sequential elimination of the same GaussianFactorGraph (exact state
    elimination function), with nonzero residuals on every factor; where
    no row is a constraint, both equal the dense least-squares solution and
    the inverse of the dense information matrix (1e-9 relative)."""
    case = small.case
    if variant == "noisy_neglected":
        case = replace(case, name="noisy", telemetry_psd_m2_s3=1e-4, initial_position_sigma_m=5.0,
                       initial_velocity_sigma_m_s=0.05, guidance_neglected=(18,),
                       tracking_neglected=(407, 408))
    elif variant == "p0_free":
        case = replace(case, name="p0", initial_position_sigma_m=5.0, initial_velocity_sigma_m_s=0.05)
    ls = linearize.build(case, nom, epochs=small.epoch_sample)
    lay = graph.KeyLayout(ls, per_station=False)
    res = _gn_residuals(ls, 5)
    lg = graph.build_linear_graph(ls, lay, **res)
    bn = graph.eliminate(lg, ls)
    assert not hasattr(bn, "at")                       # the arrays' path, not GTSAM's
    x, db = graph.solve_step(bn, ls, lay)
    sm = graph.recover_covariances(bn, ls, lay)
    (x_g, db_g), sm_g = _via_gtsam(ls, lay, res)
    scale_x = np.abs(x_g).max(axis=0)
    assert np.max(np.abs(x - x_g) / scale_x) < 1e-9
    assert np.max(np.abs(db - db_g)) < 1e-9 * np.abs(db_g).max()
    for k in range(ls.n_epochs):
        s = np.sqrt(np.diag(sm_g.p_x[k]))
        if s.max() == 0.0:
            assert np.abs(sm.p_x[k]).max() == 0.0
            continue
        assert np.max(np.abs(sm.p_x[k] - sm_g.p_x[k]) / np.outer(s, s)) < 1e-9
    sb = np.sqrt(np.diag(sm_g.p_bb))
    assert np.max(np.abs(sm.p_bb - sm_g.p_bb) / np.outer(sb, sb)) < 1e-9
    if variant != "p0_free":
        return
    # no constraint rows (P0 > 0, but noise-free dynamics are constraints):
    # the dense reference eliminates the states through x_k = Phi x_k-1 + ...
    # explicitly, i.e. solves for z = (x_0, biases) from the stacked rows
    cs = lg.system
    m = np.zeros((6, 6 + cs.g_cols.size + 1))
    m[:, :6] = np.eye(6)
    rows, rhs = [], []
    pos = 0
    ob = 6
    nz = ob + cs.n_b
    w0 = cs.w0
    rows.append(np.hstack([w0, np.zeros((6, cs.n_b))]))
    rhs.append(w0 @ cs.b0)
    rows.append(np.hstack([np.zeros((cs.n_b, 6)), np.diag(1.0 / cs.prior_sigma)]))
    rhs.append(cs.prior_rhs / cs.prior_sigma)
    for k in range(ls.n_epochs):
        if k > 0:
            inc = np.zeros_like(m)
            inc[:, 6:-1] = cs.gu[k - 1]
            inc[:, -1] = cs.c[k - 1]
            m = cs.phi[k - 1] @ m + inc
        while pos < cs.obs_epoch.size and cs.obs_epoch[pos] == k:
            h = cs.obs_h[pos]
            row = np.zeros(nz)
            row[:6] = h @ m[:, :6]
            row[ob:] = cs.obs_g[pos]
            row[ob + cs.g_cols] += h @ m[:, 6:-1]
            rows.append(row[None])
            rhs.append([cs.obs_rhs[pos] - h @ m[:, -1]])
            pos += 1
    a = np.vstack(rows)
    b = np.concatenate(rhs)
    z = np.linalg.lstsq(a, b, rcond=None)[0]
    p = np.linalg.inv(a.T @ a)
    sz = np.sqrt(np.diag(p))
    assert np.max(np.abs(bn.solve()[1] - z[6:]) / sz[6:]) < 1e-6
    assert np.max(np.abs(sm.p_bb - p[6:, 6:]) / np.outer(sz[6:], sz[6:])) < 1e-6


def test_inconsistent_constraints_raise(small):
    """Issue 13: constraint rows that the exact state elimination makes
    vanish must agree with the constraint the state is solved from. A
    duplicate of the liftoff constraint with the same value is accepted
    (same covariances); one with another value raises, naming the state."""
    lay = graph.KeyLayout(small)
    base = graph.solve_covariance(small)
    lg = graph.build_linear_graph(small, lay)
    lg.gfg.push_back(gtsam.JacobianFactor(graph.X(0), np.eye(6), np.zeros(6),
                                          graph.noise_free_model(6)))
    bn = graph.eliminate(lg, small)
    sm = graph.recover_covariances(bn, small, lay)
    s = np.sqrt(np.diag(base.smoothed.p_x[-1]))
    assert np.max(np.abs(sm.p_x[-1] - base.smoothed.p_x[-1]) / np.outer(s, s)) < 1e-9
    lg = graph.build_linear_graph(small, lay)
    lg.gfg.push_back(gtsam.JacobianFactor(graph.X(0), np.eye(6), np.array([0.0, 0.0, 1.0, 0, 0, 0]),
                                          graph.noise_free_model(6)))
    with pytest.raises(IllPosedError) as e:
        graph.eliminate(lg, small)
    assert "inconsistent constraints on x0" in str(e.value)


@pytest.mark.parametrize("variant", ["potter", "neglected", "noisy", "noisy_p0_known"])
def test_filtered_covariance_equals_filter_every_epoch(nom, small, variant):
    """The graph's filtered history straight from the linear system (each of
    its three forms: square-root covariance for exact dynamics, square-root
    information with neglected components, the forward square-root
    information filter with noisy dynamics, also from a known liftoff
    state) equals the sequential filter's P at every epoch, 1e-9."""
    case = small.case
    if variant == "neglected":
        case = replace(case, name="neg", guidance_neglected=(18,), tracking_neglected=(407, 408))
    elif variant == "noisy":
        case = replace(case, name="noisy", telemetry_psd_m2_s3=1e-4, initial_position_sigma_m=5.0,
                       initial_velocity_sigma_m_s=0.05, tracking_neglected=(104,))
    elif variant == "noisy_p0_known":
        case = replace(case, name="noisy0", telemetry_psd_m2_s3=1e-4)
    ls = linearize.build(case, nom, epochs=small.epoch_sample)
    res = sequential.run(ls, store_all=True, update="scalar")
    filt = graph.filtered_covariance(ls, output_epochs=range(ls.n_epochs))
    for k in range(1, ls.n_epochs):
        assert_cov_equal(filt.p_full[k], res.p_epochs[k], rel=1e-9, corr=1e-9)
    assert np.max(np.abs(filt.sigma[1:] - res.sigma[1:]) / res.sigma[1:]) < 1e-9
