"""Generate the reference trajectory of the bundled mission gnss-ascent.

An Electron-class two-stage ascent from Andøya (69.29 N, 16.02 E) toward a sun-synchronous
orbit (docs/design.md, "Mission gnss-ascent"): 13 t at liftoff, a first stage of 190 kN
for 152 s, a 3 s coast at staging, a second stage of 25.8 kN to 1 s before cutoff. The
generator is the project's 3-DOF ascent model (pfep_graph/physics/ascent.py) with this
vehicle's phases, mass drops and drag area; the pre-IGM tilt program is the generator's own
(scaled to this vehicle's time line) and the linear-tangent constants are solved by
shooting for a 7.79 km/s, zero flight-path-angle cutoff at r = 6563 km. Deterministic.

    python scripts/generate_gnss_ascent.py [--out datasets/missions/gnss_ascent_nominal.h5]
"""
from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path

from pfep_graph.data import nominal
from pfep_graph.physics.ascent import AscentConfig, Phase, cutoff_residuals, solve_guidance

OUT = Path(__file__).resolve().parent.parent / "datasets" / "missions" / "gnss_ascent_nominal.h5"

# Andøya Spaceport (Nordmela), public coordinates rounded to 1e-4 deg; azimuth of a
# sun-synchronous (97.4 deg) orbit from 69.29 N: sin(az) = cos(i) / cos(lat) -> 338.6 deg
PAD_LAT_DEG, PAD_LON_DEG, AZIMUTH_DEG = 69.2943, 16.0207, 338.6
PHASES = (
    Phase("stage 1 (9 x 21 kN class)", 0.0, 152.0, thrust_n=1.90e5, mdot_kg_s=60.86),
    Phase("stage 2 (1 x 25.8 kN vacuum)", 155.0, 1.0e9, thrust_n=2.58e4, mdot_kg_s=7.67),
)
DROPS = ((152.0, 950.0, "stage 1 separation"), (184.0, 50.0, "fairing jettison"))


def config() -> AscentConfig:
    return AscentConfig(pad_lat_deg=PAD_LAT_DEG, pad_lon_deg=PAD_LON_DEG, pad_h_m=0.0,
                        azimuth_deg=AZIMUTH_DEG, m0_kg=13000.0, t_end_s=520.0,
                        t_vertical_s=8.0, t_tilt_arrest_s=147.0, t_igm_s=160.0,
                        phases=PHASES, drops=DROPS, drag_area_m2=1.13,
                        igm_a=1.0, igm_b_per_s=3.0e-3, target_r_m=6563366.0,
                        target_v_m_s=7793.0429)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)
    cfg = solve_guidance(config(), log=print)
    # the reference ends 1 s before second-stage cutoff (the powered ascent; the report's
    # ends before S-IVB cutoff too), on the 0.1 s grid
    _, raw = cutoff_residuals(cfg)
    cfg = replace(cfg, t_end_s=math.floor(raw.t_cutoff_s * 10.0) / 10.0 - 1.0)
    nom = nominal.build(cfg)
    nom.attrs["provenance"] = ("pfep-graph scripts/generate_gnss_ascent.py: 3-DOF Electron-class "
                               "two-stage ascent from Andøya (docs/design.md, Mission gnss-ascent)")
    nominal.write(nom, args.out)
    print(f"wrote {args.out}: {nom.t_s.size} samples to {nom.t_s[-1]} s, altitude "
          f"{nom.alt_m[-1] / 1e3:.1f} km, A = {cfg.igm_a:.10f}, B = {cfg.igm_b_per_s:.12e} /s")


if __name__ == "__main__":
    main()
