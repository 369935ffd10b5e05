"""Monte Carlo acceptance of a mission (issue 11): seeded flights of the mission simulated and
reconstructed with its own case, mean NEES against the two-sided 95 % chi-square band.

    python scripts/validate_mission.py [--mission gnss-ascent] [--runs 200] [--workers 2]
                                       [--out mission_mc.h5]

Each flight: `simulate --mission M --seed S` (the mission's platform errors, station biases,
locations and clocks and GNSS receiver biases drawn from its priors; thrust dispersion,
quantised telemetry, dropouts) and `reconstruct --mission M` (every bias of every tracker).
Prints the statistics (also OUT with the suffix .json): mean NEES of the final 6-D state and of
the guidance-error vector, each with its band, and the converged count. Resumable (OUT keeps
the finished runs).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from pfep_graph.data.json_writer import write_json


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mission", default="gnss-ascent")
    p.add_argument("--runs", type=int, default=200)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed0", type=int, default=5000)
    p.add_argument("--out", type=Path, default=Path("mission_mc.h5"))
    args = p.parse_args(argv)
    from pfep_graph.analysis import montecarlo
    cfg = montecarlo.MonteCarloConfig(mission=args.mission, seed0=args.seed0)
    t0 = time.perf_counter()
    runs = montecarlo.run(args.runs, args.out, cfg, n_workers=args.workers)
    st = montecarlo.statistics(runs)
    st["wall_s"] = time.perf_counter() - t0
    st["mission"] = args.mission
    write_json(args.out.with_suffix(".json"), st)
    print(f"mission {args.mission}: {st['converged']}/{st['runs']} converged in {st['wall_s']:.0f} s")
    print(f"  mean NEES final state {st['nees_state_mean']:.3f} in {st['nees_state_interval']}: "
          f"{st['nees_state_inside']}")
    print(f"  mean NEES guidance ({st['nees_guidance_dim']}-D) {st['nees_guidance_mean']:.3f} in "
          f"{st['nees_guidance_interval']}: {st['nees_guidance_inside']}")


if __name__ == "__main__":
    main()
