"""Flight simulator: a seeded flight with known truth, in the flight-file format.

1. True error values drawn from the error model of a case (prior sigmas), or
   set by the user; optionally one *malfunction*: a source at 10x (or any
   factor of) its sigma.
2. The true trajectory: the nominal's non-gravitational acceleration with a
   thrust dispersion per propulsion phase (the vehicle does not fly exactly
   the nominal), integrated from the pad.
3. Telemetry as the platform sends it: sensed velocity increments on the
   platform axes at a chosen rate (10 Hz by default; 5, 2 or 1 Hz sum the
   0.1 s increments), the true increments plus the platform errors' effect
   (report 2-8, integrated exactly over each interval), quantised on the
   accumulated count (a pulse-integrating accelerometer: the error of any
   increment is bounded by one pulse and does not accumulate). At a coarser
   rate the estimator's constant-acceleration-per-interval model errs by
   about jerk * h^3 / 12 a step (metres over the flight at 1 Hz).
4. Radar data from the true trajectory: each station at its true location
   (catalogue + location error) with its true biases, white noise of the
   Table 5-2 random sigmas, visibility (mask, range), random dropouts and
   optional gross outliers. A station that reports other observables (a
   mission's, with ``observables`` and ``random_sigma(kind)``) gives those,
   range rate included; the bundled radars give range, azimuth and elevation.
5. GNSS fixes (``receivers``, :class:`pfep_graph.model.gnss.GnssReceiver`): the
   true ECEF position / velocity at every fix time with the receiver's true bias
   and correlated noise drawn from the fix covariance (drawn after everything
   else, so a flight without receivers is the same as before).

The true trajectory is integrated with the same discrete dynamics the
estimator uses (constant sensed acceleration over each 0.1 s interval), so
a Monte Carlo tests the estimator's statistics, not the discretisation
(which stays within 4 cm of the continuous generator, see data/nominal.py).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..data.flight import Flight, GnssFixes, telemetry_beyond_limit
from ..data.report_tables import load_stations, split_code
from ..model.cases import Case, get_case
from ..model.parameters import SIGMA_CONVENTION_FACTOR, guidance_prior_sigmas, tracking_params
from ..model.gnss import fix_covariance_ecef
from ..model.tracking_schedule import DEFAULT_KINDS, epoch_grid, random_sigma
from ..physics.constants import AS512_LIFTOFF_UTC
from ..physics.dynamics import Telemetry, integrate_telemetry, stage_corrections
from ..physics.observables import KINDS, Site, observe, observe_fix
from . import mismatch as mm
from .mismatch import MismatchConfig

PIGA_QUANTUM_M_S = 0.05            # velocity pulse weight [A] (docs/references.md, platform facts)
THRUST_DISPERSION = 0.005          # 1-sigma relative thrust error per propulsion phase [A]
PHASE_BREAKS_S = (0.0, 161.6, 548.2, 1e9)   # S-IC, S-II, S-IVB


@dataclass(frozen=True)
class SimulationOptions:
    """Settings of a simulated flight (see :func:`simulate`)."""

    seed: int = 0
    case: str = "reconstruction"
    rate_hz: float = 1.0
    malfunction: tuple | None = None     # (program, factor of its sigma), sign random
    outlier_fraction: float = 0.0
    outlier_sigma: float = 30.0          # size of a gross outlier in random sigmas
    dropout_fraction: float = 0.02       # fraction of 10 s blocks lost per station
    quantum_m_s: float | None = None     # telemetry pulse weight; None: the mission's (the
                                         # report's PIGA pulse, 0.05 m/s, for tr-da1569)
    thrust_dispersion: float = THRUST_DISPERSION
    elevation_mask_deg: float = 3.0
    telemetry_rate_hz: float = 10.0      # must divide the 10 Hz grid: 10, 5, 2, 1
    mission: str | None = None           # the mission (name or file; default tr-da1569): its
                                         # reference trajectory, stations and receivers
    truth: str = "matched"               # "matched" or "mismatch" (analysis/mismatch.py)
    mismatch: MismatchConfig | None = None   # settings of the mismatch truth (default: MismatchConfig())


def _draw_truth(case: Case, rng, malfunction, stations=None):
    g = guidance_prior_sigmas(case)
    t = tracking_params(case, stations)
    e = np.array([rng.normal(0.0, p.sigma) for p in g])
    if malfunction is not None:
        prog, factor = malfunction
        progs = [p.id for p in g]
        if prog not in progs:
            raise ValueError(f"malfunction source {prog} is not in case {case.name!r} "
                             f"({progs})")
        i = progs.index(prog)
        e[i] = factor * g[i].sigma * (1.0 if rng.random() < 0.5 else -1.0)
    w = np.array([rng.normal(0.0, p.sigma) for p in t])
    return g, e, t, w


def _true_flight(nom, rng, thrust_dispersion: float):
    """The true sensed acceleration (the nominal's with a thrust dispersion per
    propulsion phase) and the true trajectory: (telemetry, x_true (N+1, 6), disp)."""
    tel_nom = nom.telemetry
    ts = tel_nom.t_s
    # true non-gravitational acceleration: thrust dispersion per phase
    phase = np.searchsorted(PHASE_BREAKS_S, ts[:-1], side="right") - 1
    disp = rng.normal(0.0, thrust_dispersion, len(PHASE_BREAKS_S) - 1)
    dv_true = tel_nom.dv_pi_m_s * (1.0 + disp[phase])[:, None]
    tel_true = Telemetry(ts, dv_true)
    x_true = integrate_telemetry(nom.x_li[0], tel_true, nom.pole_li)
    return tel_true, x_true, disp


def _platform_telemetry(nom, tel_true, programs, e, opts: SimulationOptions):
    """The telemetry the platform sends: the true increments plus the platform
    errors' effect, accumulated, sampled at the telemetry rate and quantised:
    (sample indices on the 10 Hz grid, increments (N_tel, 3))."""
    # telemetry: the platform errors' effect integrated exactly over each
    # interval (delta_a is linear in time within an interval: Simpson is exact)
    corr = stage_corrections(tel_true, programs, e)
    h = tel_true.h_s[:, None]
    dv_err = h * (corr[0.0] + 4.0 * corr[0.5] + corr[1.0]) / 6.0 if corr is not None else 0.0
    dv_tel = tel_true.dv_pi_m_s + dv_err
    return _sample_telemetry(nom, dv_tel, opts)


def _sample_telemetry(nom, dv_tel, opts: SimulationOptions):
    """The platform's accumulated sensed velocity (increments ``dv_tel`` on the
    10 Hz grid), sampled at the telemetry rate and quantised: (sample indices on
    the 10 Hz grid, increments (N_tel, 3))."""
    v_acc = np.vstack([np.zeros(3), np.cumsum(dv_tel, axis=0)])
    try:
        tel_idx = epoch_grid(nom, opts.telemetry_rate_hz)      # every 1/rate s, and the end
    except ValueError:
        raise ValueError(f"telemetry rate {opts.telemetry_rate_hz} Hz must divide the 10 Hz grid "
                         "(10, 5, 2, 1, 0.5, ... Hz)") from None
    v_acc = v_acc[tel_idx]
    if opts.quantum_m_s > 0:
        v_acc = np.round(v_acc / opts.quantum_m_s) * opts.quantum_m_s
    return tel_idx, np.diff(v_acc, axis=0)


def _true_tracking_errors(t, w, stations):
    """The true location errors (station -> (3,) north, east, up) and
    measurement biases ((station, error type) -> value) of the tracking truth."""
    loc_true = {st: np.zeros(3) for st in stations}
    bias_true = {}
    for p, val in zip(t, w):
        st, et = split_code(p.id)
        if st not in stations:        # a case's code of a station the network does not have
            continue
        if et in (7, 8, 9):
            loc_true[st][et - 7] = val
        else:
            bias_true[(st, et)] = val
    return loc_true, bias_true


def _radar_rows(nom, case: Case, opts: SimulationOptions, rng, stations, x_true, tel_idx, loc_true,
                bias_true, timing=None):
    """Every station's visible measurements with noise and dropouts: lists of
    per-(station, observable) arrays (t, station, kind, value, sigma).

    ``timing`` (mismatch truth): (state_at, clock by station, jitter sigma): each
    measurement tagged t is taken at t + clock + jitter, from the true state then."""
    ts = nom.telemetry.t_s
    conv = SIGMA_CONVENTION_FACTOR[case.sigma_convention]
    period = 1.0 / opts.rate_hz
    on_tel = np.zeros(ts.size, dtype=bool)
    on_tel[tel_idx] = True
    ratio = ts / period
    k_obs = np.nonzero(on_tel & (np.abs(ratio - np.round(ratio)) < 1e-6))[0]
    k_obs = k_obs[k_obs >= 1]
    rot_obs = np.swapaxes(nom.frame.li_R_ecef(ts[k_obs]), -1, -2)     # li -> ECEF, once
    rows_t, rows_s, rows_k, rows_v, rows_sig = [], [], [], [], []
    mask = np.radians(opts.elevation_mask_deg)
    for num, st in stations.items():
        site = Site(st.lat_rad, st.lon_rad, st.h_m)
        el = observe("elevation", ts[k_obs], x_true[k_obs], site, nom.frame,
                     loc_err_m=loc_true[num], jacobians=False, ecef_R_li=rot_obs).y
        rng_ = observe("range", ts[k_obs], x_true[k_obs], site, nom.frame,
                       loc_err_m=loc_true[num], jacobians=False, ecef_R_li=rot_obs).y
        vis = (el > mask) & (rng_ < st.max_range_m)
        # dropouts: whole 10 s blocks lost
        block = np.floor(ts[k_obs] / 10.0).astype(int)
        lost = {b for b in np.unique(block) if rng.random() < opts.dropout_fraction}
        vis &= ~np.isin(block, list(lost))
        kk = k_obs[vis]
        if kk.size == 0:
            continue
        rot = rot_obs[vis]
        for kind in _station_observables(st):
            et = KINDS[kind][0]
            clock = bias_true.get((num, 10))
            acc = _true_accel(ts, x_true, kk) if KINDS[kind][2] and clock is not None else None
            t_true, x_at, rot_at = ts[kk], x_true[kk], rot
            if timing is not None:          # exact: the true state at the true time
                state_at, clock_m, jitter = timing
                t_true = ts[kk] + clock_m[num] + jitter * rng.standard_normal(kk.size)
                x_at = state_at(t_true)
                rot_at = None
            y = observe(kind, t_true, x_at, site, nom.frame, loc_err_m=loc_true[num],
                        bias=bias_true.get((num, et), 0.0), clock_s=clock, accel_li_m_s2=acc,
                        jacobians=False, ecef_R_li=rot_at).y
            sig = random_sigma(st, kind) * conv * case.tracking_sigma_factor * case.random_sigma_factor
            y = y + rng.normal(0.0, sig, y.size)
            if kind == "azimuth":
                y = np.mod(y, 2.0 * np.pi)
            rows_t.append(ts[kk])
            rows_s.append(np.full(kk.size, num))
            rows_k.append(np.full(kk.size, kind, dtype=object))
            rows_v.append(y)
            rows_sig.append(np.full(kk.size, sig))
    return rows_t, rows_s, rows_k, rows_v, rows_sig


def _true_accel(ts, x_true, kk):
    """The true acceleration (li, (n, 3)) at samples ``kk``: central differences of the true
    velocity (one-sided at the ends); the clock term of a rate observable is first order in
    the clock error, so the O(h^2) difference error is negligible."""
    lo = np.clip(kk - 1, 0, ts.size - 1)
    hi = np.clip(kk + 1, 0, ts.size - 1)
    return (x_true[hi, 3:] - x_true[lo, 3:]) / (ts[hi] - ts[lo])[:, None]


def _station_observables(st) -> tuple:
    """The scalar observables a station reports: its own ``observables`` (a mission's
    station), else range, azimuth and elevation (the bundled radars)."""
    own = getattr(st, "observables", None)
    return DEFAULT_KINDS if own is None else tuple(k for k in own if k in KINDS)


def _gnss_fixes(nom, receivers, rng, x_true, tel_idx, noise_factor: float, bias_factor: float):
    """GNSS fixes of the true trajectory: (GnssFixes or None, truth codes, truth biases).
    Fixes at the telemetry samples on each receiver's cadence (and the radar's), after
    liftoff; each receiver's bias drawn from its prior sigma."""
    ts = nom.telemetry.t_s
    t_rows, r_rows, k_rows, v_rows, c_rows, codes, biases = [], [], [], [], [], [], []
    for rc in receivers:
        period = 1.0 / rc.rate_hz
        kk = np.array([k for k in tel_idx[1:] if abs(ts[k] / period - round(ts[k] / period)) < 1e-6])
        for kind in rc.kinds:
            b = np.zeros(3)
            sig_b = rc.bias_sigma(kind) * bias_factor
            if sig_b > 0:
                b = rng.normal(0.0, sig_b, 3)
                codes.extend(rc.bias_codes(kind))
                biases.extend(b)
            if kk.size == 0:
                continue
            y = observe_fix(kind, ts[kk], x_true[kk], nom.frame, bias=b, jacobians=False).y
            r_e = observe_fix("gnss_position", ts[kk], x_true[kk], nom.frame, jacobians=False).y
            cov = fix_covariance_ecef(r_e, rc.sigma_enu(kind) * noise_factor)
            y = y + np.einsum("fij,fj->fi", np.linalg.cholesky(cov), rng.normal(size=(kk.size, 3)))
            t_rows.append(ts[kk])
            r_rows.append(np.full(kk.size, int(rc.number)))
            k_rows.append(np.full(kk.size, kind, dtype=object))
            v_rows.append(y)
            c_rows.append(cov)
    if not t_rows:
        return None, codes, biases
    t = np.concatenate(t_rows)
    r = np.concatenate(r_rows)
    order = np.lexsort((r, t))
    fx = GnssFixes(t[order], r[order], np.array([str(k) for k in np.concatenate(k_rows)[order]]),
                   np.concatenate(v_rows)[order], np.concatenate(c_rows)[order])
    return fx, codes, biases


def _add_outliers(rng, opts: SimulationOptions, rt, rk, rv, rsig) -> None:
    """Gross outliers (a fraction of the measurements, about ``outlier_sigma``
    random sigmas), in place on ``rv``."""
    if opts.outlier_fraction > 0:
        n_out = int(round(opts.outlier_fraction * rt.size))
        idx = rng.choice(rt.size, n_out, replace=False)
        rv[idx] += rng.choice([-1.0, 1.0], n_out) * rng.uniform(0.7, 1.3, n_out) * opts.outlier_sigma * rsig[idx]
        az = rk[idx] == "azimuth"
        rv[idx[az]] = np.mod(rv[idx[az]], 2.0 * np.pi)


def _mismatch_truth(nom, case: Case, opts: SimulationOptions, rng, g, e, stations):
    """The mismatch truth (analysis/mismatch.py): continuous trajectory,
    telemetry with the left-out sources, every station's channel biases,
    locations and clock. Returns (x_true on the 10 Hz grid, tel_idx, dv_tel,
    loc, bias, timing, truth record)."""
    cfg = mm.check_config(opts.mismatch or MismatchConfig())
    ct = mm.continuous_truth(nom, rng, cfg)
    left, e_left = mm.left_out_draw(case, cfg, rng)
    programs = tuple(p.id for p in g) + left
    e_all = np.concatenate([e, e_left])
    tel_idx, dv_tel = _sample_telemetry(nom, mm.sensed_increments(ct, programs, e_all), opts)
    kinds = {n: _station_observables(st) for n, st in stations.items()}
    loc, bias, clock, codes, vals = mm.station_truth(case, stations, cfg, rng, kinds)
    x_true = ct.x_li[::ct.n_sub]
    record = {"guidance_program": np.array(programs), "guidance_error": e_all, "tracking_code": codes,
              "tracking_bias": vals, "thrust_dispersion": ct.disp[:, 0], "thrust_drift": ct.disp[:, 1]}
    return x_true, tel_idx, dv_tel, loc, bias, (ct.state_at, clock, cfg.jitter_sigma_s), record


def _truth(x_true, record: dict, g_codes, g_bias) -> dict:
    """The flight's /truth: the true states, the drawn values and the receivers' biases."""
    out = {"x_li": x_true, **record}
    out["tracking_code"] = np.concatenate([np.asarray(record["tracking_code"], dtype=np.int64),
                                           np.asarray(g_codes, dtype=np.int64)])
    out["tracking_bias"] = np.concatenate([np.asarray(record["tracking_bias"], dtype=float),
                                           np.asarray(g_bias, dtype=float)])
    return out


def _check_telemetry_limit(t_s, dv_tel, opts: SimulationOptions) -> None:
    """ValueError when the telemetry breaks the flight reader's 20 g rule (what
    reconstruct would refuse, simulate does not write)."""
    bad = telemetry_beyond_limit(t_s, dv_tel)
    if bad is not None:
        cause = (f"the malfunction {opts.malfunction[0]} x {opts.malfunction[1]:g} sigma"
                 if opts.malfunction is not None else "the drawn errors")
        raise ValueError(f"the simulated telemetry would imply {bad[1]:.4g} m/s^2 (> 20 g) at "
                         f"t = {t_s[bad[0]]:g} s, which reconstruct refuses as a unit error: "
                         f"{cause} is beyond any platform; give a smaller factor")


def _mission_setup(opts: SimulationOptions, nom, stations, receivers):
    """The mission's telemetry quantum, nominal, case, stations and receivers:
    (opts, nom, case, stations, receivers)."""
    from ..data import nominal as nominal_mod
    from ..model.cases import receivers_for, stations_for
    from ..model.mission import DEFAULT_MISSION, get_mission
    mission = get_mission(opts.mission)
    own_network = mission.name != DEFAULT_MISSION
    if opts.quantum_m_s is None:
        opts = replace(opts, quantum_m_s=mission.telemetry_quantum_m_s)
    nom = nom or (mission.nominal() if own_network else nominal_mod.load())
    # the report's mission: the case named (default 'reconstruction'); another: its own case
    case = get_case(opts.case if opts.case != "reconstruction" or not own_network else None,
                    mission=mission)
    if own_network and stations is None:
        stations = stations_for(case)
    if not receivers:
        receivers = receivers_for(case)
    return opts, nom, case, stations, receivers


def _check_truth_option(opts: SimulationOptions) -> None:
    if opts.truth not in ("matched", "mismatch"):
        raise ValueError(f"truth = {opts.truth!r}: use 'matched' (the case's own model) or 'mismatch' "
                         "(a richer truth, docs/guide.md)")
    if opts.mismatch is not None and opts.truth != "mismatch":
        raise ValueError("mismatch settings given with truth = 'matched': use truth = 'mismatch'")


def simulate(opts: SimulationOptions | None = None, nom=None, errors: dict | None = None,
             stations=None, receivers=(), **kw) -> Flight:
    """Simulate one flight (keywords override ``opts`` fields).

    ``errors`` optionally sets true values (SI) by program number / tracking
    code; the others are drawn. ``stations`` (optional) replace the case's
    bundled radars (a mission's station objects, with ``number``, ``ident``,
    ``name``, position, ``max_range_m``, ``observables``, ``random_sigma(kind)``
    and ``bias_sigma(error type)``); ``receivers`` add GNSS fixes. ``truth =
    "mismatch"`` draws the truth from the richer model of :mod:`.mismatch`
    (``errors`` then sets guidance values only).
    """
    opts = replace(opts or SimulationOptions(), **kw)
    _check_truth_option(opts)
    opts, nom, case, stations, receivers = _mission_setup(opts, nom, stations, receivers)
    rng = np.random.default_rng(opts.seed)
    g, e, t, w = _draw_truth(case, rng, opts.malfunction, stations)
    if errors:
        for i, p in enumerate(g):
            if p.id in errors:
                e[i] = errors[p.id]
        for i, p in enumerate(t):
            if p.id in errors:
                w[i] = errors[p.id]
    programs = tuple(p.id for p in g)
    ts = nom.telemetry.t_s
    stations = ({s.number: s for s in load_stations() if s.number in case.stations} if stations is None
                else {int(s.number): s for s in stations})
    timing = record = None
    if opts.truth == "mismatch":
        x_true, tel_idx, dv_tel, loc_true, bias_true, timing, record = _mismatch_truth(
            nom, case, opts, rng, g, e, stations)
    else:
        tel_true, x_true, disp = _true_flight(nom, rng, opts.thrust_dispersion)
        tel_idx, dv_tel = _platform_telemetry(nom, tel_true, programs, e, opts)
        loc_true, bias_true = _true_tracking_errors(t, w, stations)
    # radar
    rows_t, rows_s, rows_k, rows_v, rows_sig = _radar_rows(nom, case, opts, rng, stations, x_true,
                                                           tel_idx, loc_true, bias_true, timing)
    if not rows_t:
        raise ValueError(f"case {case.name!r} has no radar visible above the {opts.elevation_mask_deg:g} "
                         f"deg mask (stations {list(case.stations)}, observables "
                         f"{list(case.observables)}): choose a --case with tracking")
    _check_telemetry_limit(ts[tel_idx], dv_tel, opts)
    rt = np.concatenate(rows_t)
    rs = np.concatenate(rows_s)
    rk = np.concatenate(rows_k)
    rv = np.concatenate(rows_v)
    rsig = np.concatenate(rows_sig)
    _add_outliers(rng, opts, rt, rk, rv, rsig)
    order = np.lexsort((rs, rt))
    conv = SIGMA_CONVENTION_FACTOR[case.sigma_convention]
    trk_f = conv * case.tracking_sigma_factor
    gnss, g_codes, g_bias = _gnss_fixes(nom, receivers, rng, x_true, tel_idx,
                                        trk_f * case.random_sigma_factor, trk_f)
    if record is None:
        here = np.array([split_code(p.id)[0] in stations for p in t], dtype=bool)
        record = {"guidance_program": np.array(programs), "guidance_error": e,
                  "tracking_code": np.array([p.id for p, h in zip(t, here) if h], dtype=np.int64),
                  "tracking_bias": w[here], "thrust_dispersion": disp}
    truth = _truth(x_true[tel_idx], record, g_codes, g_bias)
    attrs = {"description": f"pfep-graph simulated flight, seed {opts.seed}, case {case.name}"
                            + (", mismatch truth" if opts.truth == "mismatch" else ""),
             "seed": int(opts.seed), "epoch0_utc": AS512_LIFTOFF_UTC, "truth_model": opts.truth,
             "object_name": "PFEP-GRAPH SIMULATED FLIGHT", "object_id": f"SIMULATION-SEED-{opts.seed}"}
    if opts.malfunction is not None:
        attrs["malfunction"] = f"{opts.malfunction[0]} x {opts.malfunction[1]}"
    return Flight(frame=nom.frame, telemetry=Telemetry(ts[tel_idx], dv_tel), radar_t_s=rt[order],
                  radar_station=rs[order], radar_kind=np.array([str(k) for k in rk[order]]),
                  radar_value=rv[order], radar_sigma=rsig[order],
                  stations={n: (s.lat_rad, s.lon_rad, s.h_m) for n, s in stations.items()},
                  quantum_m_s=opts.quantum_m_s, truth=truth, attrs=attrs,
                  station_ids={n: s.ident for n, s in stations.items()},
                  station_names={n: getattr(s, "label", s.ident) for n, s in stations.items()},
                  receivers={int(r.number): (r.ident, r.name or r.ident) for r in receivers}, gnss=gnss)
