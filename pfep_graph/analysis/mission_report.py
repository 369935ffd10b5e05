"""The mission sections of ``pfep-graph run --mission``: who carries the information.

Section ``mission``: the mission's name, trackers and observables; the **information share**
of each tracker and observable in each error source, and the **leave-one-out** table (the
final uncertainty with each tracker or kind of tracking removed, and with each kind of tracker
alone), both from the dense information form (:mod:`pfep_graph.estimation.information`), not
by rerunning. Also the generic budget section of a mission other than the report's (the
report's own is Table 5-1's, :func:`pfep_graph.analysis.main_job.budget_section`).
"""
from __future__ import annotations

import csv
import io
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..data.h5io import atomic_write_text
from ..estimation import information
from ..estimation.linearize import build
from ..output.progress import SILENT, Progress

RADAR_KINDS = ("range", "range_rate")           # a station measuring one of these is a radar
GNSS_KINDS = ("gnss_position", "gnss_velocity")


def tracker_class(mission, tracker: str) -> str:
    """'GNSS', 'radar' (measures range or range rate) or 'optical' (angles only)."""
    if any(g.ident == tracker for g in mission.gnss):
        return "GNSS"
    st = mission.station(tracker)
    return "radar" if any(k in RADAR_KINDS for k in st.kinds) else "optical"


def tracker_id(mission):
    ids = {s.number: s.id for s in mission.stations}
    ids.update({g.number: g.ident for g in mission.gnss})
    return lambda num: ids.get(num, str(num))


def scenarios(mission, form) -> list:
    """(name, kept group indices) of the leave-one-out table."""
    groups = form.groups
    allg = list(range(len(groups)))
    trackers = list(dict.fromkeys(t for t, _ in groups))
    kinds = list(dict.fromkeys(k for _, k in groups))
    out = [("all tracking", allg)]
    for t in trackers:
        out.append((f"without {t}", [i for i in allg if groups[i][0] != t]))
    if len(kinds) > 1:
        for k in kinds:
            out.append((f"without {k}", [i for i in allg if groups[i][1] != k]))
    classes = list(dict.fromkeys(tracker_class(mission, t) for t in trackers))
    if len(classes) > 1:
        for c in classes:
            out.append((f"{c} alone", [i for i in allg if tracker_class(mission, groups[i][0]) == c]))
        if {"GNSS", "radar"} <= set(classes) and len(classes) > 2:
            out.append(("GNSS and radar", [i for i in allg if tracker_class(
                mission, groups[i][0]) in ("GNSS", "radar")]))
    if len(trackers) > 1 and len(classes) < len(trackers):
        for t in trackers:
            out.append((f"{t} alone", [i for i in allg if groups[i][0] == t]))
    out.append(("no tracking", []))
    return out


def leave_one_out(mission, form) -> list:
    """Rows of the leave-one-out table: final RMSP, RMSV and every source's sigma."""
    rows = []
    for name, keep in scenarios(mission, form):
        p = form.full_covariance(keep)
        s = np.sqrt(np.maximum(np.diag(p), 0.0))
        row = {"scenario": name, "rmsp_end_m": float(np.sqrt(np.trace(p[:3, :3]))),
               "rmsv_end_m_s": float(np.sqrt(np.trace(p[3:6, 3:6])))}
        row.update({f"sigma_{par.label}": float(s[6 + i]) for i, par in enumerate(form.ls.params)})
        rows.append(row)
    return rows


def _csv(rows) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def _markdown(mission, ls, share, groups, loo) -> str:
    labels = [f"{t} {k}" for t, k in groups]
    md = [f"# Mission {mission.name}: information shares and leave-one-out", "",
          "Information share of each tracker and observable in each parameter: "
          "(P J_k P)_ii / sum_k (P J_k P)_ii from the information form "
          "(docs/design.md, \"Information shares\"); rows sum to 1; '-': the tracking carries no "
          "information on the parameter (its posterior is its prior).", "",
          "| parameter | name | " + " | ".join(labels) + " |",
          "|---|---|" + "---:|" * len(labels)]
    n_x0 = share.shape[1] - len(ls.params)
    for i, par in enumerate(ls.params):
        col = share[:, n_x0 + i]
        cells = [f"{v:.3f}" for v in col] if col.sum() > 0 else ["-"] * len(labels)
        md.append(f"| {par.label} | {par.name} | " + " | ".join(cells) + " |")
    md += ["", "Leave-one-out: the final uncertainty with trackers or kinds of tracking removed "
           "(the information form without their terms, not a re-run).", "",
           "| scenario | RMSP end (m) | RMSV end (m/s) |", "|---|---:|---:|"]
    md += [f"| {r['scenario']} | {r['rmsp_end_m']:.3f} | {r['rmsv_end_m_s']:.5f} |" for r in loo]
    return "\n".join(md) + "\n"


def mission_section(mission, ls, out_dir, progress: Progress = SILENT) -> dict:
    """Section ``mission`` (see the module docstring)."""
    progress.info(f"mission {mission.name}: information shares and leave-one-out")
    form = information.build(ls, tracker_id(mission))
    share = shares_by_param = information.shares(form)
    loo = leave_one_out(mission, form)
    out = Path(out_dir)
    labels = [f"{t} {k}" for t, k in form.groups]
    rows = []
    for i, name in enumerate(form.names):
        r = {"parameter": name}
        r.update({lab: float(shares_by_param[k, i]) for k, lab in enumerate(labels)})
        rows.append(r)
    atomic_write_text(out / "information_shares.csv", _csv(rows))
    atomic_write_text(out / "leave_one_out.csv", _csv(loo))
    atomic_write_text(out / "mission_information.md", _markdown(mission, ls, share, form.groups, loo))
    trackers = [s.id for s in mission.stations] + [g.ident for g in mission.gnss]
    n_x0 = form.n_x0
    return {
        "name": mission.name,
        "stations": trackers,
        "observables": list(mission.observables),
        "case": ls.case.name,
        "information_share": {par.label: {lab: float(share[k, n_x0 + i]) for k, lab in enumerate(labels)}
                              for i, par in enumerate(ls.params)},
        "leave_one_out": [{k: v for k, v in r.items() if not k.startswith("sigma_")}
                          | {"sigma": {k[6:]: v for k, v in r.items() if k.startswith("sigma_")}}
                          for r in loo],
        "files": ["information_shares.csv", "leave_one_out.csv", "mission_information.md"],
    }


def budget_section(mission, case, nom, out_dir, progress: Progress = SILENT) -> dict:
    """Section ``budget`` of a mission other than the report's: its platform sources
    propagated without tracking (the report's Table 5-1 comparison belongs to tr-da1569)."""
    from ..output import figures
    from . import budget as bud

    progress.info(f"budget: the {len(case.guidance)} platform error sources of {mission.name} "
                  "without tracking")
    nt = replace(case, name=f"{case.name}-no-tracking", tracking=(), tracking_neglected=(),
                 stations=(), description=f"{mission.name}: platform errors, no tracking")
    b = bud.compute(build(nt, nom))
    figs = figures.budget_figures(b, Path(out_dir), case.sigma_convention)
    end = b.sigma_udc[-1]
    return {
        "rmsp_end_m": float(b.rmsp_m[-1]),
        "rmsv_end_m_s": float(b.rmsv_m_s[-1]),
        "sigma_up_dr_cr_end_m": [float(v) for v in end[:3]],
        "largest_position_direction": ["UP", "DR", "CR"][int(np.argmax(end[:3]))],
        "rmspp_m": {str(p): float(v) for p, v in zip(b.programs, b.rmspp_m)},
        "rank": b.rank(),
        "figures": [p.name for p in figs],
    }
