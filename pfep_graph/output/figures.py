"""Figures (PNG, matplotlib Agg), numbered as the report's where they correspond.

Every axis carries its unit. Files are written atomically.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..data.h5io import atomic_path  # noqa: E402
from ..physics.constants import G0_M_S2  # noqa: E402
from ..physics.frames import udc_R_li  # noqa: E402

plt.rcParams.update({"figure.dpi": 100, "savefig.dpi": 110, "axes.grid": True,
                     "grid.alpha": 0.3, "font.size": 9})


def save(fig, path) -> Path:
    """Save a figure atomically and close it."""
    path = Path(path)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)
    return path


def new(title: str, figsize=(7.0, 4.2)):
    fig, ax = plt.subplots(figsize=figsize)
    ax.set_title(title)
    return fig, ax


# ---------------------------------------------------------------------------
# Section 4: the ascent trajectory
# ---------------------------------------------------------------------------
def fig_4_1_altitude(nom, out_dir) -> Path:
    fig, ax = new("Fig. 4-1  Trajectory altitude vs time")
    ax.plot(nom.t_s, nom.alt_m / 1e3, color="k")
    for name, t in nom.events:
        if t > 0:
            ax.axvline(t, color="0.7", lw=0.6)
    ax.set_xlabel("time from liftoff (s)")
    ax.set_ylabel("geodetic altitude (km)")
    ax.set_xlim(0, nom.t_s[-1])
    return save(fig, Path(out_dir) / "fig_4_1_altitude.png")


def fig_4_2_ground_track(nom, stations, visible_s: dict, out_dir) -> Path:
    fig, ax = new("Fig. 4-2  Trajectory and tracking station locations", figsize=(7.5, 4.8))
    ax.plot(nom.lon_deg, nom.lat_deg, color="k", lw=1.5, label="ground track (0-566 s)")
    for t in (100, 200, 300, 400, 500):
        k = int(np.argmin(np.abs(nom.t_s - t)))
        ax.plot(nom.lon_deg[k], nom.lat_deg[k], "k.", ms=5)
        ax.annotate(f"{t} s", (nom.lon_deg[k], nom.lat_deg[k]), textcoords="offset points",
                    xytext=(0, 5), fontsize=7, ha="center")
    clusters = []  # stations within 1 deg share one label
    for st in stations:
        lon, lat = np.degrees(st.lon_rad), np.degrees(st.lat_rad)
        for c in clusters:
            if abs(c["lon"] - lon) < 1.0 and abs(c["lat"] - lat) < 1.0:
                c["labels"].append(st)
                break
        else:
            clusters.append({"lon": lon, "lat": lat, "labels": [st]})
    for c in clusters:
        for st in c["labels"]:
            ax.plot(np.degrees(st.lon_rad), np.degrees(st.lat_rad), "^", color="tab:red", ms=6)
        text = "\n".join(f"{st.number} {st.name} {st.radar}: {visible_s[st.label]:.0f} s"
                         for st in c["labels"])
        ax.annotate(text, (c["lon"], c["lat"]), textcoords="offset points", xytext=(6, -6),
                    fontsize=6.5, va="top", bbox=dict(boxstyle="round,pad=0.2", fc="white",
                                                      ec="0.8", alpha=0.9))
    ax.set_xlabel("longitude (deg east)")
    ax.set_ylabel("geodetic latitude (deg north)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper left", fontsize=7)
    return save(fig, Path(out_dir) / "fig_4_2_ground_track.png")


def accel_udc(nom):
    """Non-gravitational acceleration in (UP, DR, CR), (N+1, 3), m/s^2."""
    rot = udc_R_li(nom.r_li_m)
    return np.einsum("nij,nj->ni", rot, nom.a_pi_m_s2)


def fig_4_3_acceleration(nom, out_dir) -> Path:
    a = accel_udc(nom) / G0_M_S2
    fig, ax = new("Fig. 4-3  Acceleration levels for the nominal trajectory (non-gravitational)")
    ax.plot(nom.t_s, a[:, 1], label="DR")
    ax.plot(nom.t_s, a[:, 0], label="UP")
    ax.plot(nom.t_s, a[:, 2], label="CR")
    ax.plot(nom.t_s, np.linalg.norm(a, axis=1), "k:", lw=0.8, label="|a|")
    tot = np.linalg.norm(nom.a_pi_m_s2, axis=1)
    ratio = np.abs(nom.a_pi_m_s2[:, 2]) / np.where(tot > 0, tot, 1.0)
    ax.text(0.02, 0.97, f"max |a_CR| / |a| = {ratio.max():.1e}\n(yaw steering keeps the sensed "
            "acceleration\nin the launch plane)", transform=ax.transAxes, va="top", fontsize=7)
    ax.set_ylabel("acceleration (g)")
    ax.set_xlabel("time from liftoff (s)")
    ax.set_xlim(0, nom.t_s[-1])
    ax.legend(fontsize=7, loc="upper right")
    return save(fig, Path(out_dir) / "fig_4_3_acceleration.png")


# ---------------------------------------------------------------------------
# Section 5.1: dispersions without tracking
# ---------------------------------------------------------------------------
def three_sigma_factor(sigma_convention: str) -> float:
    """Multiplier from sqrt(P) to the report's plotted "3 sigma".

    The 1967 program put the tabulated 3-sigma values into P as standard
    deviations, so its "3 sigma" curves are sqrt(P) (factor 1); in the
    physical convention they are 3 sqrt(P).
    """
    return 1.0 if sigma_convention == "report" else 3.0


def three_sigma_label(sigma_convention: str) -> str:
    return ("3σ (report convention: sqrt P)" if sigma_convention == "report"
            else "3σ = 3 sqrt P (physical convention)")


_UDC_FIGS = (  # (figure number, column in sigma_udc, title)
    ("5-3", 2, "position, cross range (CR)"),
    ("5-4", 0, "position, up (UP)"),
    ("5-5", 1, "position, down range (DR)"),
    ("5-6", 3, "velocity, up (UP)"),
    ("5-7", 4, "velocity, down range (DR)"),
    ("5-8", 5, "velocity, cross range (CR)"),
)


def budget_figures(b, out_dir, sigma_convention="report"):
    out = Path(out_dir)
    paths = []
    fig, ax = new("Fig. 5-1  RMS uncertainty in position from the 30 platform error sources (no tracking)")
    ax.plot(b.t_s, b.rmsp_m, "k")
    ax.set_xlabel("time from liftoff (s)")
    ax.set_ylabel("RMSP (m)")
    paths.append(save(fig, out / "fig_5_1_rmsp_no_tracking.png"))
    fig, ax = new("Fig. 5-2  RMS uncertainty in velocity from the 30 platform error sources (no tracking)")
    ax.plot(b.t_s, b.rmsv_m_s, "k")
    ax.set_xlabel("time from liftoff (s)")
    ax.set_ylabel("RMSV (m/s)")
    paths.append(save(fig, out / "fig_5_2_rmsv_no_tracking.png"))
    f3 = three_sigma_factor(sigma_convention)
    for num, col, title in _UDC_FIGS:
        fig, ax = new(f"Fig. {num}  {three_sigma_label(sigma_convention)} of the {title}, no tracking")
        ax.plot(b.t_s, f3 * b.sigma_udc[:, col], "k")
        ax.set_xlabel("time from liftoff (s)")
        ax.set_ylabel(f"{'position (m)' if col < 3 else 'velocity (m/s)'}")
        paths.append(save(fig, out / f"fig_{num.replace('-', '_')}_no_tracking.png"))
    return paths


# ---------------------------------------------------------------------------
# Section 6: estimation with tracking
# ---------------------------------------------------------------------------
_STYLES = ("-", "--", "-.", ":", (0, (5, 1)), (0, (1, 1)))


def _conv_of(runs):
    return next(iter(runs.values())).ls.case.sigma_convention


def fig_position_velocity(runs: dict, out_dir, fig_pos: str, fig_vel: str | None, label: str):
    """RMSP and UP/DR/CR position (and velocity) sigmas against time.

    ``runs`` maps a curve label to a FilterResult. With ``fig_vel`` None,
    position and velocity share one figure (Fig. 6-3 style).
    """
    out = Path(out_dir)
    conv = _conv_of(runs)
    f3 = three_sigma_factor(conv)
    paths = []
    panels = [("position", fig_pos, 0)] + ([("velocity", fig_vel, 3)] if fig_vel else [])
    if fig_vel is None:
        fig, axes = plt.subplots(2, 1, figsize=(7.0, 6.4), sharex=True)
        fig.suptitle(f"Fig. {fig_pos}  Position and velocity uncertainties, {label}")
        groups = [(axes[0], 0, "position"), (axes[1], 3, "velocity")]
        for ax, off, what in groups:
            _pv_axes(ax, runs, off, what, f3, conv)
        axes[1].set_xlabel("time from liftoff (s)")
        paths.append(save(fig, out / f"fig_{fig_pos.replace('-', '_')}.png"))
        return paths
    for what, num, off in panels:
        fig, ax = new(f"Fig. {num}  Variation in {what} uncertainties, {label}")
        _pv_axes(ax, runs, off, what, f3, conv)
        ax.set_xlabel("time from liftoff (s)")
        paths.append(save(fig, out / f"fig_{num.replace('-', '_')}.png"))
    return paths


def _pv_axes(ax, runs, off, what, f3, conv):
    unit = "m" if off == 0 else "m/s"
    colors = ("k", "tab:red", "tab:blue", "tab:green")
    multi = len(runs) > 1
    for n, (name, res) in enumerate(runs.items()):
        rms = res.rmsp_m() if off == 0 else res.rmsv_m_s()
        udc = res.sigma_udc()
        ls_ = _STYLES[n % len(_STYLES)]
        t = res.ls.t_epoch
        lab = f" ({name})" if multi else ""
        ax.semilogy(t[1:], f3 * rms[1:], color="k", ls=ls_, lw=1.6, label=f"{'3 x ' if f3 != 1 else ''}RMS{'P' if off == 0 else 'V'}{lab}")
        if not multi:
            for k, comp in enumerate(("UP", "DR", "CR")):
                ax.semilogy(t[1:], f3 * udc[1:, off + k], color=colors[k + 1], lw=1.0,
                            label=f"{comp} {three_sigma_label(conv)}")
    ax.set_ylabel(f"{what} uncertainty ({unit})")
    ax.legend(fontsize=7)


def fig_source_history(runs: dict, program: int, num: str, out_dir, relative: bool = False):
    """Standard deviation history of one guidance error source, one curve per run."""
    from ..data.report_tables import source_by_key
    src = source_by_key(program)
    conv = _conv_of(runs)
    f3 = three_sigma_factor(conv)
    fig, ax = new(f"Fig. {num}  {three_sigma_label(conv)} uncertainty in {program} "
                  f"({src.kind}, {src.axis})")
    for n, (name, res) in enumerate(runs.items()):
        i = res.ls.param_index(program)
        s = res.sigma[:, 6 + i]
        y = s / s[0] if relative else f3 * s
        ax.plot(res.ls.t_epoch, y, ls=_STYLES[n % len(_STYLES)], lw=1.3, label=name)
    ax.set_xlabel("time from liftoff (s)")
    if relative:
        ax.set_ylabel("sigma / initial sigma")
        ax.set_yscale("log")
    else:
        ax.set_ylabel(f"{three_sigma_label(conv)} ({src.unit_si})")
        if len(runs) > 2:
            ax.set_yscale("log")
    ax.legend(fontsize=7)
    return save(fig, Path(out_dir) / f"fig_{num.replace('-', '_')}.png")


def fig_sweep(num: str, program: int, sigma_factor, rmsp_m, out_dir):
    from ..data.report_tables import source_by_key
    src = source_by_key(program)
    fig, ax = new(f"Fig. {num}  Final RMSP for changes in the initial sigma of {program} ({src.kind}, {src.axis})")
    ax.loglog(sigma_factor, rmsp_m, "k.-")
    ax.axvline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel("initial standard deviation / nominal")
    ax.set_ylabel("final RMSP, no tracking (m)")
    return save(fig, Path(out_dir) / f"fig_{num.replace('-', '_')}.png")


def fig_smoothed_filtered(hist, filt, out_dir, label: str):
    """Smoothed (all data) against filtered (data so far) histories: RMSP and
    the guidance sources of Figs 6-8..6-13."""
    out = Path(out_dir)
    paths = []
    fig, ax = new(f"Smoothed and filtered position uncertainty, {label} (factor graph)")
    t = hist.ls.t_epoch
    ax.semilogy(t[1:], hist.rmsp_m()[1:], "k", label="RMSP smoothed (all data)")
    ax.semilogy(t[1:], filt.rmsp_m()[1:], "k--", label="RMSP filtered (data so far)")
    ax.set_xlabel("time from liftoff (s)")
    ax.set_ylabel("position uncertainty (m)")
    ax.legend(fontsize=7)
    paths.append(save(fig, out / f"graph_{label}_rmsp_smoothed_filtered.png"))
    fig, ax = new(f"Guidance sources: smoothed and filtered sigma / prior, {label}")
    for n, prog in enumerate((16, 17, 18, 19, 20, 21)):
        try:
            i = hist.ls.param_index(prog)
        except KeyError:
            continue
        s0 = hist.ls.params[i].sigma
        line, = ax.plot(t, hist.sigma[:, 6 + i] / s0, lw=1.2, label=f"{prog} smoothed")
        ax.plot(t, filt.sigma[:, 6 + i] / s0, "--", color=line.get_color(), lw=1.0, label=f"{prog} filtered")
    ax.set_xlabel("time from liftoff (s)")
    ax.set_ylabel("sigma / prior sigma")
    ax.legend(fontsize=6, ncol=2)
    paths.append(save(fig, out / f"graph_{label}_sources_smoothed_filtered.png"))
    return paths


# ---------------------------------------------------------------------------
# reconstruction
# ---------------------------------------------------------------------------
def reconstruction_figures(rec, truth, out_dir):
    """Normalised residuals per station and observable; state sigmas (and
    errors against their 3-sigma envelope when the truth is known)."""
    out = Path(out_dir)
    paths = []
    r = rec.residuals
    kinds = ("range", "azimuth", "elevation")
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True)
    fig.suptitle(f"Normalised radar residuals (model - measured) / sigma, case {rec.case.name}")
    for ax, kind in zip(axes, kinds):
        for num in np.unique(r["station"]):
            sel = (r["station"] == num) & (r["kind"] == kind)
            ok = sel & r["used"]
            ax.plot(r["t_s"][ok], r["normalized"][ok], ".", ms=1.5, label=f"{num}")
            bad = sel & ~r["used"]
            if bad.any():
                ax.plot(r["t_s"][bad], np.clip(r["normalized"][bad], -8, 8), "rx", ms=4)
        ax.set_ylabel(f"{kind} (sigma)")
        ax.set_ylim(-8, 8)
        ax.axhline(3, color="0.6", lw=0.6)
        ax.axhline(-3, color="0.6", lw=0.6)
    if r["station"].size:
        axes[0].legend(fontsize=6, ncol=9, title="station (x = edited)", title_fontsize=6)
    else:
        axes[0].text(0.5, 0.5, "no radar data", transform=axes[0].transAxes, ha="center")
    axes[-1].set_xlabel("time from liftoff (s)")
    paths.append(save(fig, out / "residuals.png"))
    from ..estimation.sequential import udc_sigmas
    rot = udc_R_li(rec.x_li[:, :3])
    sig = udc_sigmas(rec.p_x, rec.x_li[:, :3])
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True)
    conv = rec.case.sigma_convention
    fig.suptitle("Best-estimate trajectory: ±3 sqrt(P) envelope" + (" and errors against the truth" if truth
                                                                     else "")
                 + f"\nP: the estimator's covariance, {conv} convention "
                 + ("(tabulated 3σ priors used as 1σ)" if conv == "report" else "(physical 1σ)"), fontsize=9)
    for ax, off, unit in ((axes[0], 0, "m"), (axes[1], 3, "m/s")):
        for k, comp in enumerate(("UP", "DR", "CR")):
            line, = ax.plot(rec.t_s, 3 * sig[:, off + k], lw=1.0, label=f"±3 sqrt(P) {comp}")
            ax.plot(rec.t_s, -3 * sig[:, off + k], lw=1.0, color=line.get_color())
            if truth:
                err = np.einsum("kij,kj->ki", rot, truth["state_error"][:, off:off + 3])[:, k]
                ax.plot(rec.t_s, err, ":", color=line.get_color(), lw=1.0, label=f"error {comp}")
        ax.set_ylabel(f"{'position' if off == 0 else 'velocity'} ({unit})")
        ax.legend(fontsize=6, ncol=3)
    axes[-1].set_xlabel("time from liftoff (s)")
    paths.append(save(fig, out / "state_uncertainty.png"))
    return paths
