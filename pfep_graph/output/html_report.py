"""HTML reports a person reads: ``pfep-graph run`` and ``pfep-graph reconstruct``.

Self-contained pages (CSS inline, figures as relative links beside the page),
written atomically. The reproduction report lives in :mod:`pfep_graph.analysis.reproduction`.
"""
from __future__ import annotations

import html
import math
from pathlib import Path

from .._version import __version__
from ..data.h5io import atomic_write_text

CSS = """body{font-family:system-ui,Arial,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.6em}h2{border-bottom:1px solid #aaa;margin-top:2em}table{border-collapse:collapse;margin:0.5em 0 1.2em;font-size:0.85em}
th,td{border:1px solid #ccc;padding:2px 7px;vertical-align:top}th{background:#f3f3f3}td.n{text-align:right;font-family:monospace}
img{max-width:48%;margin:0.3em;border:1px solid #ddd}.note{background:#f6f6f6;padding:0.5em 0.8em;border-left:3px solid #888}
.flag{color:#b00;font-weight:bold}code{background:#f3f3f3;padding:0 3px}"""


def fmt(x) -> str:
    """A value as table text: a float that has at most 6 significant digits in
    full (565.985 s, 91.503 deg), any other to 4 significant digits, scientific
    outside 1e-3..1e5; blank for None; lists joined; yes/no for booleans."""
    if x is None:
        return ""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if x == 0 or not math.isfinite(x):
            return str(x)
        a = abs(x)
        if 1e-3 <= a < 1e6 and float(f"{x:.6g}") == x:
            return f"{x:.6g}"
        return f"{x:.4g}" if 1e-3 <= a < 1e5 else f"{x:.3e}"
    if isinstance(x, (list, tuple)):
        return ", ".join(fmt(v) for v in x)
    return str(x)


class Page:
    """A minimal HTML page builder."""

    def __init__(self, title: str):
        self.title = title
        self.parts = [f"<h1>{html.escape(title)}</h1>",
                      f"<p>pfep-graph {html.escape(__version__)}</p>"]

    def h2(self, text, anchor=None):
        a = f" id='{html.escape(anchor)}'" if anchor else ""
        self.parts.append(f"<h2{a}>{html.escape(text)}</h2>")

    def p(self, text, cls=None):
        c = f" class='{cls}'" if cls else ""
        self.parts.append(f"<p{c}>{html.escape(text)}</p>")

    def raw(self, s):
        self.parts.append(s)

    def table(self, rows, columns=None, headers=None):
        if not rows:
            self.p("(none)")
            return
        columns = columns or list(rows[0].keys())
        headers = headers or columns
        out = ["<table><tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in headers) + "</tr>"]
        for r in rows:
            cells = []
            for c in columns:
                v = r.get(c, "")
                num = isinstance(v, (int, float)) and not isinstance(v, bool)
                cls = " class='n'" if num else ""
                cells.append(f"<td{cls}>{html.escape(fmt(v))}</td>")
            out.append("<tr>" + "".join(cells) + "</tr>")
        out.append("</table>")
        self.parts.append("".join(out))

    def kv(self, d: dict, keys=None):
        keys = keys or list(d.keys())
        self.table([{"quantity": k, "value": d[k]} for k in keys if k in d])

    def figures(self, names, prefix=""):
        for n in names:
            if str(n).endswith(".png"):
                src = html.escape(f"{prefix}{n}")
                self.parts.append(f"<a href='{src}'><img src='{src}' alt='{html.escape(str(n))}'></a>")

    def write(self, path):
        doc = (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(self.title)}</title>"
               f"<style>{CSS}</style></head><body>" + "\n".join(self.parts) + "</body></html>\n")
        atomic_write_text(path, doc)
        return Path(path)


def run_report(summary: dict, out_dir) -> Path:
    """The main job's report: one page over every section of summary.json."""
    name = summary.get("mission", {}).get("name", "tr-da1569")
    pg = Page("pfep-graph: nominal Saturn V-class ascent, PFEP reproduction, factor graph, "
              "reconstruction" if name == "tr-da1569" else f"pfep-graph: mission {name}")
    pg.p("Post-flight reconstruction of a powered ascent from inertial-platform telemetry and radar "
         "tracking in one GTSAM factor graph, and the 1967 Powered Flight Error Propagation Program "
         "(TR-DA1569) reproduced. Units SI unless stated; figure numbers are the report's where they "
         "correspond.", "note")
    t = summary.get("trajectory", {})
    if t:
        pg.h2("1. The nominal ascent (report Section 4)", "trajectory")
        pg.kv(t, ["t_end_s", "altitude_end_m", "speed_inertial_end_m_s", "max_nongrav_accel_first_stage_g",
                  "max_nongrav_accel_second_stage_g", "max_crossrange_accel_ratio", "launch_azimuth_deg",
                  "elevation_mask_deg"])
        pg.table([{"radar": k, "seconds above the mask": v} for k, v in t.get("visible_s", {}).items()])
        pg.figures(t.get("figures", []))
    b = summary.get("budget", {})
    if b:
        pg.h2("2. Dispersions without tracking (Section 5.1, Table 5-1)", "budget")
        pg.kv(b, ["rmsp_end_m", "rmsv_end_m_s", "sigma_up_dr_cr_end_m", "largest_position_direction",
                  "g_sensitive_scale_inferred"])
        rank = html.escape(", ".join(str(x) for x in b.get("rank", [])[:10]))
        pg.raw(f"<p>Ranking, largest first: {rank}, ... The full table beside the report's is "
               "<a href='table_5_1_budget.md'>table_5_1_budget.md</a> (also "
               "<a href='table_5_1_budget.csv'>table_5_1_budget.csv</a>).</p>")
        expl = b.get("explanations", {})
        if expl:
            pg.table([{"source": k, "why it differs from Table 5-1 by more than 3x": v} for k, v in expl.items()])
        pg.figures(b.get("figures", []))
    f = summary.get("filter", {})
    if f:
        pg.h2("3. The sequential PFEP, nominal case (Section 6.1, Appendix A)", "filter")
        pg.kv(f, ["rmsp_end_m", "rmsv_end_m_s", "rms_up_dr_cr_end_m", "n_observations"])
        pg.table([{"pair": k, "correlation": v} for k, v in f.get("corr", {}).items()])
        pg.table([{"source": k, "percent decrease": v} for k, v in f.get("percent_decrease", {}).items()])
        pg.p("The Appendix A style printout is nominal_printout.txt; every number of the report beside "
             "ours is in reproduction/reproduction.html.")
    g = summary.get("graph", {})
    if g:
        pg.h2("4. The full-flight factor graph", "graph")
        pg.kv(g, ["rmsp_end_m", "rmsv_end_m_s", "max_rel_sigma_diff_vs_filter", "max_abs_corr_diff_vs_filter",
                  "mid_epoch_s", "rmsp_mid_smoothed_m", "rmsp_mid_filtered_m", "timings_s"])
        sep = g.get("separability", {})
        rows = [{"inseparable group": ", ".join(gr["sources"]),
                 "calibrate one of": ", ".join(gr["calibrate_one_of"]),
                 "combination (SI)": ", ".join(f"{k}: {v:+.3f}" for k, v in gr.get("combination_si", {}).items())}
                for gr in sep.get("groups", [])]
        pg.p("Separability from the information the measurements carry (independent of the priors): "
             "groups of error sources the data cannot tell apart, and the calibration that separates them.")
        pg.table(rows)
        pg.figures([x for x in g.get("files", []) if str(x).endswith(".png")])
    r = summary.get("reconstruction", {})
    if r:
        pg.h2("5. Reconstruction of a simulated flight", "reconstruction")
        pg.kv(r, ["seed", "iterations", "converged", "chi2_per_dof", "edited", "flagged_sources",
                  "position_error_end_m", "velocity_error_end_m_s", "nees_state_end", "rmsp_end_m", "seconds"])
        ma = r.get("model_adequacy")
        if ma:
            pg.p(f"{r.get('model', '')}. Model adequacy: whole-fit p = {fmt(ma['p_value'])}; "
                 f"{len(ma['flags'])} of {ma['tests']} tests failed at a family-wise false-alarm rate of "
                 f"{fmt(ma['false_alarm_rate'])}" + "".join(f"; {f['station']} {f['observable']} "
                                                           f"{f['test']}: {f['suggest']}" for f in ma["flags"]))
        pg.p("Details: reconstruction/report.html.")
        pg.figures([x.split("/", 1)[1] for x in r.get("files", []) if str(x).endswith(".png")],
                   prefix="reconstruction/")
    rep = summary.get("reproduction", {})
    if rep:
        pg.h2("6. The report reproduced", "reproduction")
        pg.raw("<p><a href='reproduction/reproduction.html'>reproduction/reproduction.html</a>: every "
               "number TR-DA1569 publishes beside ours, with the ratio and why they differ.</p>")
        rows = [{"table": k, "numbers": v.get("n_ratios"), "median ratio": v.get("median_ratio"),
                 "within 25 %": v.get("within_25pct"), "within 2x": v.get("within_2x")}
                for k, v in rep.get("tables", {}).items() if v.get("n_ratios")]
        pg.table(rows)
    _mission_section(pg, summary.get("mission", {}))
    return pg.write(Path(out_dir) / "report.html")


def _adequacy_section(pg: Page, summary: dict) -> None:
    """Model adequacy: the whole-fit test and the flags (estimation/adequacy.py)."""
    a = summary.get("model_adequacy")
    if not a:
        return
    pg.h2("Model adequacy", "model_adequacy")
    pg.p(f"Whole fit: chi-square {fmt(a['chi2'])} on {a['dof']} degrees of freedom, p = {fmt(a['p_value'])}. "
         f"{a['tests']} tests (the whole fit; per station and observable the mean residual and the lag-1 "
         f"autocorrelation) at a family-wise false-alarm rate of {fmt(a['false_alarm_rate'])} "
         f"({a['correction']}: {fmt(a['per_test_level'])} per test). Residuals are whitened by each "
         "measurement's radar sigma.", "note")
    if a["flags"]:
        pg.p(f"{len(a['flags'])} test(s) failed: the model does not fit these data.", "warn")
        pg.table([{k: f.get(k) for k in ("station", "observable", "test", "statistic", "p_value", "suggest")}
                  for f in a["flags"]])
    else:
        pg.p("Every test passes.")


def _model_section(pg: Page, summary: dict) -> None:
    """The estimation model: every parameter and why it is there; separability."""
    pg.h2("Estimation model", "model")
    pg.p(summary.get("model", ""))
    pg.table([{k: p[k] for k in ("id", "name", "estimated", "reason")} for p in summary.get("parameters", [])])
    if summary.get("held_at_zero"):
        pg.table(summary["held_at_zero"])
    sep = summary.get("separability", {})
    pg.p("Combinations the data cannot separate (separability diagnostics, information ratio below "
         "1e-9; the calibration of one member would separate each):")
    pg.table([{"sources": ", ".join(g["sources"]), "information ratio": g["information_ratio"],
               "calibrate one of": ", ".join(g["calibrate_one_of"])} for g in sep.get("groups", [])])


def _mission_section(pg, mis: dict) -> None:
    """Section 7 of the run's page: the mission's information shares and leave-one-out."""
    if not mis:
        return
    pg.h2("7. The mission's tracking: information shares and leave-one-out", "mission")
    pg.kv(mis, ["name", "stations", "observables", "case"])
    pg.p("Which tracker and observable carries the information about each parameter, and the "
         "final uncertainty with trackers or kinds of tracking removed, from the information "
         "form (not re-runs): mission_information.md, information_shares.csv, leave_one_out.csv.")
    pg.table([{"scenario": r["scenario"], "RMSP end (m)": r["rmsp_end_m"],
               "RMSV end (m/s)": r["rmsv_end_m_s"]} for r in mis.get("leave_one_out", [])])


def reconstruction_report(rec, summary: dict, stats: list, screen: list, out_dir) -> Path:
    """The page of one reconstruction: convergence, estimates, residuals, edits."""
    pg = Page(f"pfep-graph reconstruction: {rec.flight.attrs.get('description', 'flight')}")
    pg.h2("Convergence")
    pg.kv(summary, ["case", "iterations", "converged", "chi2", "dof", "chi2_per_dof", "edited", "rmsp_end_m",
                    "rmsv_end_m_s", "seconds", "position_error_end_m", "velocity_error_end_m_s",
                    "nees_state_end", "nees_guidance"])
    pg.table([{"iteration": h["iteration"], "cost": h["cost"], "largest position step (m)": h["max_step_position_m"],
               "largest velocity step (m/s)": h["max_step_velocity_m_s"],
               "largest bias step (prior sigma)": h["max_step_bias_sigma"]} for h in rec.history])
    _adequacy_section(pg, summary)
    _model_section(pg, summary)
    pg.h2("Guidance error sources: estimate, sigma and the malfunction screen (Section 6.5)")
    pg.p("z = |estimate| / sqrt(spec sigma^2 + sigma^2): the estimate in units of the spread a healthy "
         "component would show; flagged when z > 3.", "note")
    pg.table([{"source": s["source"], "name": s["name"], "estimate": s["estimate"], "sigma": s["sigma"],
               "spec sigma": s["spec_sigma"], "z": s["z"], "flagged": s["flagged"]} for s in screen])
    pg.h2("Tracking biases")
    pg.table([{"code": p.id, "name": p.name, "estimate": float(rec.estimate[i]), "sigma": float(rec.sigma[i]),
               "prior sigma": p.sigma, "unit": p.unit} for i, p in enumerate(rec.params) if p.kind == "tracking"])
    pg.h2("Normalised residuals per station and observable")
    pg.table(stats)
    pg.h2("Edited residuals (beyond the editing threshold)")
    pg.table(rec.edited[:200])
    if len(rec.edited) > 200:
        pg.p(f"... and {len(rec.edited) - 200} more (reconstruction.h5, residuals/used)")
    pg.h2("Figures")
    pg.figures([f for f in summary.get("files", []) if f.endswith(".png")])
    files = summary.get("files", [])
    pg.p("Files: reconstruction.h5 (trajectory, covariances, estimates, residuals), "
         + ("trajectory.oem (CCSDS OEM with covariance), " if "trajectory.oem" in files else
            "no trajectory.oem (the UTC of liftoff is unknown: see the warnings), ")
         + "estimates.md, residual_statistics.csv, reconstruction.json.")
    if summary.get("warnings"):
        pg.h2("Warnings")
        for w in summary["warnings"]:
            pg.p(w)
    return pg.write(Path(out_dir) / "report.html")
