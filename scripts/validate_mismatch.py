"""Acceptance of the mismatch truth (issue 10 item 3) over many flights each.

    python scripts/validate_mismatch.py [--runs 200] [--workers 2] [--seed0 5000]
                                        [--parts abc] [--out validation/mismatch]

(a) mismatch truth (``--truth mismatch``, default settings), default estimation model
    (case ``reconstruction``): mean NEES of the final state and of the whole trajectory
    (each flight's NEES averaged over its epochs) inside the two-sided 95 % band of
    chi^2(6 N) / N;
(b) the same truth estimated with the report's pruned model (case
    ``reconstruction_report``): the fraction of flights the model-adequacy tests flag
    (>= 95 % required) and the fraction whose flags name a station with true biases the
    model leaves out;
(c) today's matched case (``--truth matched``, truth and estimation case
    ``reconstruction``): still consistent (NEES of the final state and over the trajectory
    inside the band).

Each part is a ``pfep-graph montecarlo`` run (resumable HDF5 in ``--out``); the statistics
and a markdown table (the figures and their bands) go to ``--out/mismatch_study.json`` and
``.md``. Exit status 0 when every requirement holds, 1 otherwise. About 2 s a flight on one
worker (simulation 0.8 s with the 0.01 s truth, reconstruction about 1 s).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

PARTS = {
    "a": ("mismatch truth, default model", dict(truth_case="reconstruction", case="reconstruction",
                                                  truth_model="mismatch")),
    "b": ("mismatch truth, report's pruned model", dict(truth_case="reconstruction", case="reconstruction_report",
                                                        truth_model="mismatch")),
    "c": ("matched truth, default model", dict(truth_case="reconstruction", case="reconstruction",
                                               truth_model="matched")),
}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=200)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed0", type=int, default=5000)
    p.add_argument("--parts", default="abc", help="which parts to run (letters a, b, c)")
    p.add_argument("--out", type=Path, default=Path("validation/mismatch"))
    return p.parse_args(argv)


def _verdict(part: str, st: dict) -> dict:
    """The requirement of one part and whether it holds."""
    if part in ("a", "c"):
        ok = bool(st.get("nees_state_inside")) and bool(st.get("nees_trajectory_inside"))
        return {"requirement": "mean NEES of the final state and over the trajectory inside the 95 % band",
                "holds": ok}
    frac = st.get("adequacy_flagged_fraction", float("nan"))
    names = st.get("adequacy_flag_names_left_out_station_fraction", float("nan"))
    return {"requirement": ">= 95 % of flights flagged, the flag naming a station whose biases were left out",
            "holds": bool(frac >= 0.95 and names >= 0.95)}


def _row(part, title, st, v, seconds) -> str:
    band = st.get("nees_state_interval", [float("nan")] * 2)
    return (f"| ({part}) {title} | {st['converged']}/{st['runs']} | {st.get('nees_state_mean', float('nan')):.2f} | "
            f"{st.get('nees_trajectory_mean', float('nan')):.2f} | {band[0]:.2f}..{band[1]:.2f} | "
            f"{100 * st.get('adequacy_flagged_fraction', float('nan')):.1f} % | "
            f"{100 * st.get('adequacy_flag_names_left_out_station_fraction', float('nan')):.1f} % | "
            f"{100 * st.get('adequacy_suggests_left_out_code_fraction', float('nan')):.1f} % | "
            f"{'yes' if v['holds'] else '**no**'} | {seconds:.0f} |")


def main(argv=None) -> int:
    args = parse_args(argv)
    from pfep_graph.analysis import montecarlo
    from pfep_graph.output.progress import Progress
    args.out.mkdir(parents=True, exist_ok=True)
    progress = Progress()
    results, rows = {}, []
    for part in args.parts:
        title, kw = PARTS[part]
        cfg = montecarlo.MonteCarloConfig(seed0=args.seed0, **kw)
        t0 = time.perf_counter()
        runs = montecarlo.run(args.runs, args.out / f"part_{part}.h5", cfg, n_workers=args.workers,
                              progress=progress)
        seconds = time.perf_counter() - t0
        st = montecarlo.statistics(runs)
        v = _verdict(part, st)
        results[part] = {"title": title, "config": kw, "statistics": st, "verdict": v,
                         "wall_s_this_invocation": seconds}
        rows.append(_row(part, title, st, v, seconds))
        print(rows[-1], flush=True)
    head = ("| part | converged | mean NEES final (6-D) | mean NEES over the trajectory | 95 % band | "
            "flagged by adequacy tests | flag names a left-out station | suggests a left-out parameter | "
            "holds | wall s |\n"
            "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|")
    md = (f"Mismatch-truth acceptance, {args.runs} flights per part, seeds {args.seed0}.."
          f"{args.seed0 + args.runs - 1} (scripts/validate_mismatch.py)\n\n" + head + "\n" + "\n".join(rows) + "\n")
    (args.out / "mismatch_study.md").write_text(md)
    (args.out / "mismatch_study.json").write_text(json.dumps(results, indent=1, default=float))
    print(md)
    return 0 if all(r["verdict"]["holds"] for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
