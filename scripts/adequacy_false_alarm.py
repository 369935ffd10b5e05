"""Measured false-alarm rate of the model-adequacy tests (issue 10 item 2).

    python scripts/adequacy_false_alarm.py [--flights 200] [--seed0 5000] [--alpha 0.01]
                                          [--source simulate|independent] [--out fa.json]

Flights whose truth the default estimation model covers (``simulate``: the package's simulator
with its default truth, every bias, location and clock of every station; ``independent``: the
generator of tests/independent, which imports nothing of the package), each reconstructed with
the default case: the fraction of flights with any flag against the stated family-wise rate,
the fraction per test, and the distribution of the whole-fit p-values (uniform when the model
fits). Prints one line per 20 flights and a summary; writes JSON to ``--out``.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def _flights(source: str, seeds, work: Path):
    if source == "simulate":
        from pfep_graph.analysis import simulate
        for s in seeds:
            yield s, simulate.simulate(seed=s)
    else:
        from independent import flightgen

        from pfep_graph.data import flight as flight_mod
        for s in seeds:
            p = flightgen.write(flightgen.generate(s), work / f"fa_{s}.h5")
            yield s, flight_mod.read_file(p)
            p.unlink()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=200)
    ap.add_argument("--seed0", type=int, default=5000)
    ap.add_argument("--alpha", type=float, default=0.01)
    ap.add_argument("--source", choices=("simulate", "independent"), default="simulate")
    ap.add_argument("--case", default="reconstruction")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    from pfep_graph.estimation import reconstruct
    rows = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for s, fl in _flights(a.source, range(a.seed0, a.seed0 + a.flights), Path(tmp)):
            rec = reconstruct.reconstruct(fl, a.case, false_alarm_rate=a.alpha)
            ad = rec.adequacy
            rows.append({"seed": s, "p_value": ad["p_value"], "tests": ad["tests"],
                         "flags": [{k: f.get(k) for k in ("station", "observable", "test", "statistic")}
                                   for f in ad["flags"]]})
            if len(rows) % 20 == 0:
                frac = np.mean([bool(r["flags"]) for r in rows])
                print(f"{len(rows)} flights: flagged {frac:.3f} ({time.perf_counter() - t0:.0f} s)", flush=True)
    flagged = np.array([bool(r["flags"]) for r in rows])
    by_test = {t: float(np.mean([any(f["test"] == t for f in r["flags"]) for r in rows]))
               for t in ("chi_square", "mean", "serial_correlation")}
    pv = np.array([r["p_value"] for r in rows])
    n = len(rows)
    out = {"source": a.source, "case": a.case, "flights": n, "stated_rate": a.alpha,
           "flagged_fraction": float(flagged.mean()),
           "binomial_sd": float(np.sqrt(a.alpha * (1 - a.alpha) / n)),
           "within_factor_2": bool(a.alpha / 2 <= flagged.mean() <= 2 * a.alpha),
           "fraction_by_test": by_test,
           "p_value_deciles": [float(q) for q in np.quantile(pv, np.linspace(0.1, 0.9, 9))],
           "fraction_p_below_0.1": float(np.mean(pv < 0.1)), "seconds": time.perf_counter() - t0,
           "runs": rows}
    print(json.dumps({k: v for k, v in out.items() if k != "runs"}, indent=1))
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
