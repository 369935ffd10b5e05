"""The main job and the report: ``run``, ``study``, ``reproduce``."""
from __future__ import annotations

from pathlib import Path

from .common import EXIT_OK, add_dask, add_mission, check_workers, out_folder, sub


# --- run ---------------------------------------------------------------------------------
def add_run(subs):
    r = sub(subs, "run", "run the main job on the bundled defaults",
            "pfep-graph run --out results/",
            "Run the main job on the bundled defaults: the nominal ascent and every "
            "capability's section, written to OUT/summary.json with figures and tables.")
    r.add_argument("--out", type=Path, default=None,
                   help="output folder (default: ./pfep-graph-output)")
    add_mission(r)


def cmd_run(args, progress):
    from ..analysis.main_job import DEFAULT_OUT, run

    out = args.out if args.out is not None else DEFAULT_OUT
    out_folder(out)
    if args.out is None:
        progress.info(f"no --out given: writing to {out.resolve()}")
    from ..model.mission import get_mission
    mission = get_mission(args.mission)
    run(out, progress, mission=mission)
    print(f"pfep-graph run: results in {out.resolve()}")
    return EXIT_OK


# --- study -------------------------------------------------------------------------------
def add_study(subs):
    st = sub(subs, "study", "run one of the report's studies (figures and numbers)",
             "pfep-graph study improved_tracking --out studies/")
    from ..analysis.studies import STUDIES
    st.add_argument("names", nargs="+", choices=sorted(STUDIES) + ["all"], metavar="NAME",
                    help="one or more studies, or 'all': " + ", ".join(sorted(STUDIES)))
    st.add_argument("--out", type=Path, default=Path("pfep-graph-studies"),
                    help="output folder (default: ./pfep-graph-studies)")
    st.add_argument("--estimator", choices=("sequential", "graph"), default="sequential",
                    help="estimator of every case of the study (default sequential)")
    add_dask(st, "studies")


def cmd_study(args, progress):
    from ..analysis.studies import STUDIES, run_studies
    from ..data import nominal

    out_folder(args.out)
    check_workers(args)
    names = list(STUDIES) if "all" in args.names else list(dict.fromkeys(args.names))
    done = run_studies(names, nominal.load(), args.out, progress, estimator=args.estimator,
                       scheduler=args.scheduler, n_workers=args.workers,
                       dashboard=args.dashboard)
    for st in done:
        print(f"{st.title}: {len(st.figures)} figures, {len(st.rows)} numbers beside the report's, "
              f"in {args.out / st.name}")
    return EXIT_OK


# --- reproduce ---------------------------------------------------------------------------
def add_reproduce(subs):
    rp = sub(subs, "reproduce", "reproduce every number of the report beside ours (HTML + Markdown)",
             "pfep-graph reproduce --out reproduction/")
    rp.add_argument("--out", type=Path, default=Path("pfep-graph-reproduction"),
                    help="output folder (default: ./pfep-graph-reproduction)")
    add_dask(rp, "studies")


def cmd_reproduce(args, progress):
    from ..analysis import reproduction
    from ..data import nominal

    out_folder(args.out)
    check_workers(args)
    _, rows, summ = reproduction.build(nominal.load(), args.out, progress, scheduler=args.scheduler,
                                       n_workers=args.workers, dashboard=args.dashboard)
    print(f"{len(rows)} numbers beside the report's in {args.out / 'reproduction.html'} "
          f"(and reproduction.md, reproduction.csv)")
    return EXIT_OK
