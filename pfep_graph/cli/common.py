"""What the commands share: the parser class, common options, option checks, exit codes."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from ..errors import InputError

EXIT_OK, EXIT_ESTIMATION, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


class Parser(argparse.ArgumentParser):
    """argparse with exit code 2 and one readable line on a usage error."""

    def error(self, message):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def add_common(p):
    p.add_argument("--quiet", "-q", action="store_true", help="print no progress")
    p.add_argument("--debug", action="store_true", help="show the traceback of an error")


def add_dask(p, what):
    p.add_argument("--workers", type=int, default=1,
                   help=f"run the {what} as Dask tasks on a local cluster of this many worker processes "
                        "(default 1: in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help=f"run the {what} on an existing Dask scheduler, e.g. tcp://host:8786")
    add_dashboard(p)


def add_dashboard(p):
    p.add_argument("--dashboard", action="store_true",
                   help="serve the local Dask cluster's dashboard (needs bokeh) on 127.0.0.1, a free "
                        "port, printed (default: no dashboard; nothing listens beyond 127.0.0.1)")


def add_mission(p):
    """``--mission NAME|FILE`` (docs/schemas.md, "Mission file")."""
    p.add_argument("--mission", default=None, metavar="NAME|FILE",
                   help="bundled mission (see 'pfep-graph missions') or a TOML mission file "
                        "(default: tr-da1569, the report's)")


def add_case_options(p, case_help="named case (see 'pfep-graph cases'; default: the mission's "
                     "own, 'nominal' for tr-da1569)", default=None):
    """``--mission``, ``--case`` and ``--case-file`` (the case of a covariance command)."""
    add_mission(p)
    p.add_argument("--case", default=default, help=case_help)
    p.add_argument("--case-file", type=Path, default=None, help="TOML file defining more cases")


def sub(subs, name, help_, example, description=""):
    """A command's parser, with the common options and an example in its help."""
    p = subs.add_parser(name, help=help_, description=(description or help_),
                        epilog="example:\n  " + example,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common(p)
    return p


def _check_writable(path: Path, option: str, start: Path) -> None:
    """The nearest existing folder at or above ``start`` (where ``path`` will be
    created) must be a folder this process may write into."""
    try:
        here = start.absolute()
        while not os.path.lexists(here) and here != here.parent:
            here = here.parent
        if not here.is_dir():
            raise InputError(f"{option} {path}: {here} is a file, not a folder; give a path in a "
                             "folder you can write to")
        if not os.access(here, os.W_OK | os.X_OK):
            why = "read-only file system" if os.statvfs(here).f_flag & os.ST_RDONLY else \
                "no write permission"
            raise InputError(f"{option} {path}: the folder {here} is not writable ({why}); give a "
                             "path in a folder you can write to")
    except OSError as exc:
        raise InputError(f"{option} {path}: cannot be checked ({exc.strerror or exc}); give a path "
                         "in a folder you can write to") from None


def out_folder(path: Path | None, option: str = "--out") -> None:
    """An output folder must be a folder (or not exist yet) in a writable place: checked
    before any work so that nothing is computed, or written, in vain."""
    if path is None:
        return
    if path.exists() and not path.is_dir():
        raise InputError(f"{option} {path}: is an existing file, not a folder; give a folder "
                         "(it is created if missing)")
    _check_writable(path, option, path)


def out_file(path: Path | None, option: str = "--out") -> None:
    """An output file must not be a folder, and its folder must be writable (checked first)."""
    if path is None:
        return
    if path.is_dir():
        raise InputError(f"{option} {path}: is a folder; give the name of a file to write")
    _check_writable(path, option, path.parent)


def seed_arg(value: int, option: str, count: int = 1) -> int:
    """A random seed (or the first of ``count`` consecutive seeds): an integer in
    [0, 2**64 - 1], what numpy's generators and the HDF5 seed attribute take."""
    last = value + count - 1
    if value < 0 or last > 2**64 - 1:
        span = "" if count == 1 else f" (and the {count - 1} seeds after it)"
        raise InputError(f"{option} {value}{span}: a seed is an integer from 0 to 2**64 - 1 = "
                         f"{2**64 - 1}")
    return value


def check_workers(args):
    if args.workers < 1:
        raise InputError(f"--workers {args.workers}: give at least one worker process")


def rate(value: float, option: str, what: str) -> float:
    """A rate in Hz that divides the 10 Hz telemetry grid."""
    step = 10.0 / value if np.isfinite(value) and value > 0 else float("nan")
    if not np.isfinite(step) or abs(step - round(step)) > 1e-9 or round(step) < 1:
        raise InputError(f"{option} {value:g}: {what} must be a positive rate dividing the 10 Hz "
                         "telemetry (10, 5, 2, 1, 0.5, ... Hz)")
    return float(value)


def epoch0_arg(text: str | None, option: str = "--epoch0") -> str | None:
    from ..data.ccsds import check_epoch0
    return None if text is None else check_epoch0(text, option)


def liftoff_utc(given: str | None, fl, flight_path, required: bool = False) -> str | None:
    """The UTC of liftoff for a command on flight ``fl`` (read from ``flight_path``):
    ``--epoch0`` (``given``) or the flight's own ``epoch0_utc``. A ``--epoch0`` naming
    another instant than the flight's own is refused: the flight's times count from
    its own liftoff, so data converted with the other would shift silently (by a
    whole number of telemetry steps, the snapping check would not see it). With
    ``required``, a flight without either is refused naming the file."""
    from ..data.ccsds.kvn import _epoch0
    own = fl.attrs.get("epoch0_utc") or None
    if given is not None:
        epoch0_arg(given)
        if own is not None and _epoch0(given) != _epoch0(own):
            raise InputError(f"{flight_path}: --epoch0 {given} is not the flight's own epoch0_utc {own} "
                             "(its times count from that liftoff); leave out --epoch0, or give the "
                             "same instant")
        return given
    if own is None and required:
        raise InputError(f"{flight_path} has no epoch0_utc attribute: give --epoch0 (UTC of liftoff)")
    return own


def malfunction(text: str | None):
    """--malfunction SOURCE:FACTOR as (program, factor), or None."""
    if not text:
        return None
    try:
        src, fac = text.split(":")
        mal = (int(src), float(fac))
    except ValueError:
        raise InputError(f"--malfunction {text!r}: use SOURCE:FACTOR, e.g. 1:10") from None
    if not np.isfinite(mal[1]):
        raise InputError(f"--malfunction {text!r}: FACTOR must be a finite number of sigmas")
    return mal


def check_malfunction_source(text, mal, truth_case: str) -> None:
    """The --malfunction source must be a guidance source of the truth case."""
    from ..model.cases import get_case
    truth = get_case(truth_case)
    if mal is not None and mal[0] not in truth.guidance:
        raise InputError(f"--malfunction {text!r}: source {mal[0]} is not in the truth case "
                         f"{truth.name!r} (its sources: {list(truth.guidance)})")


def case_system(args, progress):
    """The --case (and --case-file) of a command, linearised about the nominal."""
    from ..estimation import linearize
    from ..model.cases import get_case
    from ..model.mission import get_mission

    mission = get_mission(getattr(args, "mission", None))
    case = get_case(args.case, args.case_file, mission)
    progress.info(f"linearising case {case.name!r} of mission {mission.name!r}")
    return case, linearize.build(case, mission.nominal())
