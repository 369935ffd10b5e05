"""The ``pfep-graph`` parser (every command, in the order of ``--help``) and :func:`main`."""
from __future__ import annotations

import argparse
import sys
import textwrap
import warnings

from .._version import __version__
from ..errors import EstimationError, InputError
from ..output.progress import Progress
from . import covariance_commands as cov
from . import flight_commands as flt
from . import interchange_commands as tdm
from . import report_commands as rep
from .common import EXIT_ESTIMATION, EXIT_INPUT, EXIT_INTERNAL, EXIT_OK, Parser

# command -> (adds its parser, runs it), in the order of `pfep-graph --help`
COMMANDS = {
    "run": (rep.add_run, rep.cmd_run),
    "budget": (cov.add_budget, cov.cmd_budget),
    "filter": (cov.add_filter, cov.cmd_filter),
    "study": (rep.add_study, rep.cmd_study),
    "cases": (cov.add_cases, cov.cmd_cases),
    "missions": (cov.add_missions, cov.cmd_missions),
    "reproduce": (rep.add_reproduce, rep.cmd_reproduce),
    "marginals": (cov.add_marginals, cov.cmd_marginals),
    "compare": (cov.add_compare, cov.cmd_compare),
    "sweep": (cov.add_sweep, cov.cmd_sweep),
    "simulate": (flt.add_simulate, flt.cmd_simulate),
    "reconstruct": (flt.add_reconstruct, flt.cmd_reconstruct),
    "montecarlo": (flt.add_montecarlo, flt.cmd_montecarlo),
    "tdm-import": (tdm.add_tdm_import, tdm.cmd_tdm_import),
    "tdm-export": (tdm.add_tdm_export, tdm.cmd_tdm_export),
    "gnss-import": (tdm.add_gnss_import, tdm.cmd_gnss_import),
    "gnss-export": (tdm.add_gnss_export, tdm.cmd_gnss_export),
    "linearize": (cov.add_linearize, cov.cmd_linearize),
}


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="pfep-graph",
        description=textwrap.dedent("""\
            Post-flight reconstruction of a launch vehicle's powered ascent from inertial
            platform telemetry and radar tracking in one GTSAM factor graph, and a faithful
            reproduction of the 1967 Powered Flight Error Propagation Program (TR-DA1569)."""),
        epilog="example:\n  pfep-graph run --out results/",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"pfep-graph {__version__}")
    subs = p.add_subparsers(dest="command", metavar="<command>", parser_class=Parser)
    for add, _ in COMMANDS.values():
        add(subs)
    return p


def _one_line_warning(command: str):
    """A ``warnings.showwarning`` that prints one line naming the command (``--debug``
    shows Python's own form, with the file and line)."""
    def show(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).split())
        print(f"pfep-graph {command}: warning: {text} ({category.__name__})", file=sys.stderr)
    return show


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_INPUT
    progress = Progress(quiet=getattr(args, "quiet", False))
    debug = getattr(args, "debug", False)
    try:
        with warnings.catch_warnings():
            if not debug:       # a library's warning is one line of ours, not its raw form
                warnings.showwarning = _one_line_warning(args.command)
            return COMMANDS[args.command][1](args, progress)
    except InputError as exc:
        if debug:
            raise
        print(f"pfep-graph {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except EstimationError as exc:
        if debug:
            raise
        print(f"pfep-graph {args.command}: estimation failed: {exc}", file=sys.stderr)
        return EXIT_ESTIMATION
    except BrokenPipeError:          # output piped into e.g. `head`, which stopped reading
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except KeyboardInterrupt:
        print(f"pfep-graph {args.command}: interrupted; finished outputs are complete, "
              "nothing half-written was left", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - last-resort handler of the CLI
        if debug:
            raise
        print(f"pfep-graph {args.command}: internal error: {exc.__class__.__name__}: {exc} "
              "(rerun with --debug for the traceback and please report it)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
