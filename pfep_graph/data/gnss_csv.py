"""GNSS fixes as CSV (docs/schemas.md, "GNSS fixes CSV"): read strictly, written exactly.

One fix a row, a header row naming the columns (any order, no others)::

    t_s,receiver,kind,x,y,z,cov_xx,cov_xy,cov_xz,cov_yy,cov_yz,cov_zz

* time: ``t_s`` (s from liftoff) or ``utc`` (a CCSDS UTC time code, e.g.
  ``1972-12-07T05:35:10.5Z``, converted with the liftoff epoch); exactly one of the two;
* ``receiver``: the receiver identifier (letters, digits, ``_.:-``; 1-32 characters);
* ``kind``: ``gnss_position`` (x, y, z the ECEF position, m) or ``gnss_velocity`` (x, y, z
  the ECEF velocity relative to the rotating Earth, m/s);
* ``cov_*``: the upper triangle of the fix's 3 x 3 ECEF covariance (m^2 or m^2/s^2),
  symmetric positive definite.

Blank lines and lines starting with ``#`` are skipped. Every problem is a DataFileError
naming the file, the row (line number), the column and the fix.
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from ..physics.observables import FIX_KINDS, whitening
from .h5io import atomic_write_text

VALUE_COLUMNS = ("x", "y", "z")
COV_COLUMNS = ("cov_xx", "cov_xy", "cov_xz", "cov_yy", "cov_yz", "cov_zz")
_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.:-]{0,31}")
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
DOC = "docs/schemas.md, section 'GNSS fixes CSV'"


@dataclass(frozen=True)
class GnssCsv:
    """Fixes as read: ``t_s`` (F,) s from liftoff, ``receiver`` (F,) identifiers,
    ``kind`` (F,), ``value`` (F, 3), ``covariance`` (F, 3, 3), ``line`` (F,) line numbers."""

    t_s: np.ndarray
    receiver: np.ndarray
    kind: np.ndarray
    value: np.ndarray
    covariance: np.ndarray
    line: np.ndarray


def _header(path: Path, row: list, lineno: int) -> tuple:
    cols = [c.strip() for c in row]
    times = [c for c in cols if c in ("t_s", "utc")]
    need = ("receiver", "kind") + VALUE_COLUMNS + COV_COLUMNS
    missing = [c for c in need if c not in cols]
    unknown = [c for c in cols if c not in need + ("t_s", "utc")]
    if len(times) != 1 or missing or unknown or len(set(cols)) != len(cols):
        raise DataFileError(f"{path}: line {lineno}: header {','.join(cols)!r}: expected the columns "
                            f"t_s (or utc),{','.join(need)} in any order, each once"
                            + (f"; missing {', '.join(missing)}" if missing else "")
                            + (f"; unknown {', '.join(unknown)}" if unknown else "")
                            + (" ; give t_s or utc, not both" if len(times) == 2 else "")
                            + f" ({DOC})")
    return cols, times[0]


def _number(path, lineno, col, text) -> float:
    try:
        v = float(text)
    except ValueError:
        raise DataFileError(f"{path}: line {lineno}, column {col!r} = {text!r} is not a number "
                            f"({DOC})") from None
    if not math.isfinite(v):
        raise DataFileError(f"{path}: line {lineno}, column {col!r} = {text!r} is not finite")
    return v


def _row(path, lineno, cols, tcol, row, epoch0_s):
    if len(row) != len(cols):
        raise DataFileError(f"{path}: line {lineno}: {len(row)} fields for {len(cols)} columns; give "
                            "one value per column")
    rec = {c: v.strip() for c, v in zip(cols, row)}
    if tcol == "t_s":
        t = _number(path, lineno, "t_s", rec["t_s"])
    else:
        if epoch0_s is None:
            raise DataFileError(f"{path}: line {lineno}: column 'utc' needs the UTC of liftoff: give "
                                "--epoch0 (or a flight with epoch0_utc), or use a t_s column")
        from .ccsds.kvn import _parse_epoch, _seconds

        try:
            t = _seconds(_parse_epoch(rec["utc"]), epoch0_s)
        except ValueError as exc:
            raise DataFileError(f"{path}: line {lineno}, column 'utc' = {rec['utc']!r}: {exc}") from None
    if not _ID.fullmatch(rec["receiver"]):
        raise DataFileError(f"{path}: line {lineno}, column 'receiver' = {rec['receiver']!r}: a receiver "
                            "identifier is 1-32 letters, digits and '_.:-', starting with a letter or digit")
    if rec["kind"] not in FIX_KINDS:
        raise DataFileError(f"{path}: line {lineno}, column 'kind' = {rec['kind']!r}: use "
                            f"{' or '.join(FIX_KINDS)}")
    val = [_number(path, lineno, c, rec[c]) for c in VALUE_COLUMNS]
    norm = math.sqrt(sum(v * v for v in val))
    if rec["kind"] == "gnss_position" and not 6.2e6 <= norm <= 1e8:
        raise DataFileError(f"{path}: line {lineno}, columns x, y, z: |r| = {norm:.6g}: a position fix is "
                            "an ECEF position in m (6.2e6..1e8 m from the Earth's centre)")
    if rec["kind"] == "gnss_velocity" and norm > 2e4:
        raise DataFileError(f"{path}: line {lineno}, columns x, y, z: |v| = {norm:.6g}: a velocity fix "
                            "is an ECEF velocity in m/s (at most 2e4 m/s)")
    cov = np.zeros((3, 3))
    for c, (i, j) in zip(COV_COLUMNS, _UPPER):
        cov[i, j] = cov[j, i] = _number(path, lineno, c, rec[c])
    try:
        whitening(cov)
    except ValueError:
        raise DataFileError(f"{path}: line {lineno}, columns cov_*: the covariance is not positive "
                            f"definite (eigenvalues {np.round(np.linalg.eigvalsh(cov), 6).tolist()}); give "
                            "the upper triangle of a 3 x 3 covariance in m^2 (position) or m^2/s^2") from None
    return t, rec["receiver"], rec["kind"], val, cov


def read(path, epoch0_utc: str | None = None) -> GnssCsv:
    """Read a GNSS fixes CSV (module docstring); ``epoch0_utc`` converts a ``utc`` column."""
    path = Path(path)
    if not path.is_file():
        raise DataFileError(f"{path}: GNSS fixes CSV not found (or not a regular file)")
    epoch0_s = None
    if epoch0_utc is not None:
        from .ccsds.kvn import _epoch0

        epoch0_s = _epoch0(epoch0_utc)            # (datetime, fraction): the liftoff origin
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{path}: not ASCII text ({exc}); write the CSV as plain ASCII") from None
    rows = [(i + 1, r) for i, r in enumerate(csv.reader(lines))
            if r and not (len(r) == 1 and not r[0].strip()) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise DataFileError(f"{path}: no header row; the first line names the columns ({DOC})")
    cols, tcol = _header(path, rows[0][1], rows[0][0])
    out = [_row(path, ln, cols, tcol, r, epoch0_s) for ln, r in rows[1:]]
    if not out:
        raise DataFileError(f"{path}: no fixes after the header")
    t, rc, kind, val, cov = zip(*out)
    return GnssCsv(np.array(t), np.array(rc, dtype=str), np.array(kind, dtype=str), np.array(val),
                   np.array(cov), np.array([ln for ln, _ in rows[1:]]))


def write(path, t_s, receiver, kind, value, covariance) -> None:
    """Write fixes as a GNSS fixes CSV (t_s column; 17 significant digits: exact)."""
    head = ",".join(("t_s", "receiver", "kind") + VALUE_COLUMNS + COV_COLUMNS)
    out = ["# pfep-graph GNSS fixes (ECEF, SI): docs/schemas.md, 'GNSS fixes CSV'", head]
    for t, r, k, v, c in zip(t_s, receiver, kind, value, covariance):
        nums = [t, *v, *(c[i, j] for i, j in _UPPER)]
        f = [repr(float(x)) for x in nums]
        out.append(",".join([f[0], str(r), str(k), *f[1:]]))
    atomic_write_text(path, "\n".join(out) + "\n")
