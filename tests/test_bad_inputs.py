"""Bad inputs: a clear message, exit code 2, and nothing written.

The contract (input-hardening issue): every bad input gives one readable line
on stderr naming what is wrong and where (file, dataset/field/keyword/option),
no traceback (those appear only with ``--debug``), exit code 2, and no output
file or folder content created or modified.

Each case below builds its inputs in ``tmp_path`` (a good flight simulated
once per module, corrupted copies made with h5py, a good TDM exported from
it, small TOML case files) and returns the command line, the --out path and
the strings the error line must contain. :func:`_check_rejected` snapshots
every file under ``tmp_path`` (name and bytes) before the run and requires
the same snapshot after it: no output, no temporary file left behind, and a
pre-existing good file at --out byte-identical.
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest

from pfep_graph import cli
from pfep_graph.analysis import tdm_interchange as interchange, simulate
from pfep_graph.data import flight
from pfep_graph.errors import DataFileError, InputError

G0_M_S2 = 9.80665                       # standard gravity (CGPM 1901), for the 100 g case


@dataclass(frozen=True)
class Good:
    """The good inputs every case starts from (read-only: cases copy them)."""

    h5: Path          # flight file, simulate(seed=0)
    tdm: Path         # its radar data as a TDM (tdm-export)


@dataclass
class Call:
    """A command line expected to be rejected."""

    argv: list
    out: Path | None              # the --out path (must not appear, or stay byte-identical)
    mentions: tuple               # strings the one error line must contain


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Good:
    d = tmp_path_factory.mktemp("good")
    fl = simulate.simulate(seed=0)
    h5 = d / "good_flight.h5"
    # the version 1 layout (station numbers), which the edits below address; version 2
    # (station identifiers, GNSS) has its own cases in tests/test_flight_v2.py
    flight.write(fl, h5, version=1)
    tdm = d / "good_tracking.tdm"
    interchange.flight_to_tdm(fl, tdm)
    return Good(h5=h5, tdm=tdm)


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def _replace(f: h5py.File, name: str, data) -> None:
    """Replace dataset ``name`` by ``data``, keeping its attributes (units)."""
    attrs = dict(f[name].attrs)
    del f[name]
    f[name] = data
    for k, v in attrs.items():
        f[name].attrs[k] = v


def _first(f: h5py.File, kind: bytes) -> int:
    """Row of the first radar measurement of one observable."""
    return int(np.flatnonzero(f["radar/kind"][()] == kind)[0])


def _flight(tmp_path: Path, good: Good, edit=None, name: str = "flight.h5") -> Path:
    """A copy of the good flight in tmp_path, edited in place with h5py."""
    p = tmp_path / name
    shutil.copy(good.h5, p)
    if edit is not None:
        with h5py.File(p, "r+") as f:
            edit(f)
    return p


def _reconstruct(edit, *mentions):
    """A case: `reconstruct` of the good flight corrupted by ``edit``."""
    def make(tmp_path, good):
        p = _flight(tmp_path, good, edit)
        out = tmp_path / "rec"
        return Call(["reconstruct", str(p), "--out", str(out)], out, (p.name, *mentions))
    return make


def _reconstruct_bytes(data: bytes | None, *mentions, folder=False):
    """A case: `reconstruct` of a file holding ``data`` (None: no file at all)."""
    def make(tmp_path, good):
        p = tmp_path / "flight.h5"
        if folder:
            p.mkdir()
        elif data is not None:
            p.write_bytes(data(good) if callable(data) else data)
        out = tmp_path / "rec"
        return Call(["reconstruct", str(p), "--out", str(out)], out, (p.name, *mentions))
    return make


def _tdm_import(old: str | None, new: str | None, *mentions, extra=(), keep_out=False):
    """A case: `tdm-import` of the good flight with the good TDM edited
    (``old`` -> ``new``, first occurrence) and extra options. With
    ``keep_out`` a good flight file already sits at --out and must survive."""
    def make(tmp_path, good):
        text = good.tdm.read_text()
        if old is not None:
            assert old in text, old
            text = text.replace(old, new, 1)
        tdm = tmp_path / "tracking.tdm"
        tdm.write_text(text)
        out = tmp_path / "new_flight.h5"
        if keep_out:
            shutil.copy(good.h5, out)
        return Call(["tdm-import", str(good.h5), str(tdm), "--out", str(out), *extra], out,
                    tuple(m.replace("{tdm}", tdm.name) for m in mentions))
    return make


def _toml(text: str | bytes, command: str, *mentions, case="a"):
    """A case: a TOML case file given to `cases`, `filter` (with --out) or
    `linearize`."""
    def make(tmp_path, good):
        p = tmp_path / "my_cases.toml"
        if isinstance(text, bytes):
            p.write_bytes(text)
        else:
            p.write_text(text)
        if command == "cases":
            return Call(["cases", "--case-file", str(p)], None, (p.name, *mentions))
        out = tmp_path / ("filter_out" if command == "filter" else "linear.h5")
        return Call([command, "--case", case, "--case-file", str(p), "--out", str(out)], out,
                    (p.name, *mentions))
    return make


def _argv(argv, out_name, *mentions, existing_out=None):
    """A case: a plain command line; ``{out}`` in argv is tmp_path / out_name.
    ``existing_out`` = "dir" or "file" makes --out exist beforehand."""
    def make(tmp_path, good):
        out = tmp_path / out_name if out_name else None
        if existing_out == "dir":
            out.mkdir()
        elif existing_out == "file":
            shutil.copy(good.h5, out)
        args = [str(out) if a == "{out}" else str(good.h5) if a == "{good}" else a for a in argv]
        return Call(args, out, mentions)
    return make


def _snapshot(root: Path) -> dict:
    """Every file and folder under root: relative path -> bytes (None for folders)."""
    return {str(p.relative_to(root)): (None if p.is_dir() else p.read_bytes())
            for p in sorted(root.rglob("*"))}


def _run(argv) -> int:
    """cli.main in-process; an argparse usage error exits with its code."""
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return exc.code


def _check_rejected(tmp_path, capsys, call: Call):
    before = _snapshot(tmp_path)
    rc = _run([*call.argv, "--quiet"])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("[")]
    assert "Traceback" not in err, err
    assert rc == 2, f"exit code {rc}; stderr: {err}"
    assert len(lines) == 1, f"expected one error line, got: {err!r}"
    for m in call.mentions:
        assert m in lines[0], f"{m!r} not in the error line {lines[0]!r}"
    after = _snapshot(tmp_path)
    assert after == before, f"files changed: {sorted(set(after) ^ set(before)) or 'contents'}"
    if call.out is not None and call.out.name not in before:
        assert not call.out.exists()
    return lines[0]


# ---------------------------------------------------------------------------
# the cases
# ---------------------------------------------------------------------------
def _set_attr(name, value):
    def edit(f):
        f.attrs[name] = value
    return edit


def _del(name):
    def edit(f):
        del f[name]
    return edit


def _edit_array(name, fn):
    def edit(f):
        a = f[name][()]
        _replace(f, name, fn(f, a))
    return edit


def _at(i, v):
    def fn(f, a):
        a = a.copy()
        a[i] = v
        return a
    return fn


def _at_kind(kind: bytes, v):
    def fn(f, a):
        a = a.copy()
        a[_first(f, kind)] = v
        return a
    return fn


def _swap(i, j):
    def fn(f, a):
        a = a.copy()
        a[i], a[j] = a[j], a[i]
        return a
    return fn


def _units(name, units):
    def edit(f):
        if units is None:
            del f[name].attrs["units"]
        else:
            f[name].attrs["units"] = units
    return edit


def _hundred_g(f, a):
    """An increment implying 100 g over the 0.1 s telemetry interval 20."""
    a = a.copy()
    h_s = float(np.diff(f["telemetry/t_s"][()])[20])
    a[20, 0] = 100.0 * G0_M_S2 * h_s
    return a


FLIGHT_CASES = [
    pytest.param(_reconstruct_bytes(b"", "empty"), id="empty-file"),
    pytest.param(_reconstruct_bytes(lambda g: g.h5.read_bytes()[: g.h5.stat().st_size // 2],
                                    "truncated"), id="truncated-hdf5"),
    pytest.param(_reconstruct_bytes(b"time,dv\n0,1\n", "not a readable HDF5"), id="text-file"),
    pytest.param(_reconstruct_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64), "not a readable HDF5"),
                 id="png-bytes"),
    pytest.param(_reconstruct_bytes(None, "is a folder", folder=True), id="directory"),
    pytest.param(_reconstruct_bytes(None, "not found"), id="missing-file"),
    pytest.param(_reconstruct(_set_attr("schema", "results"), "'schema'", "flight"), id="wrong-schema"),
    pytest.param(_reconstruct(_set_attr("schema_version", 7), "schema_version", "7"),
                 id="unsupported-schema-version"),
    pytest.param(_reconstruct(_set_attr("schema_version", 1.5), "schema_version"),
                 id="fractional-schema-version"),
    pytest.param(_reconstruct(_del("radar"), "/radar"), id="missing-group-radar"),
    pytest.param(_reconstruct(_del("telemetry/dv_pi_m_s"), "/telemetry/dv_pi_m_s", "missing"),
                 id="missing-dataset-dv"),
    pytest.param(_reconstruct(_del("radar/sigma"), "/radar/sigma", "missing"),
                 id="missing-dataset-sigma"),
    pytest.param(_reconstruct(_units("telemetry/dv_pi_m_s", "km"), "/telemetry/dv_pi_m_s", "'km'",
                              "'m/s'"), id="units-km-for-m_s"),
    pytest.param(_reconstruct(_units("radar/value", None), "/radar/value", "units"),
                 id="units-missing"),
    pytest.param(_reconstruct(_edit_array("telemetry/dv_pi_m_s", _at((10, 1), np.nan)),
                              "/telemetry/dv_pi_m_s", "NaN"), id="nan-telemetry"),
    pytest.param(_reconstruct(_edit_array("radar/value", _at(5, np.inf)), "/radar/value", "inf"),
                 id="inf-radar-value"),
    pytest.param(_reconstruct(_edit_array("radar/t_s", _at(5, np.nan)), "/radar/t_s", "NaN"),
                 id="nan-radar-time"),
    pytest.param(_reconstruct(_edit_array("telemetry/t_s", _swap(10, 11)), "/telemetry/t_s",
                              "decreasing", "index 11"), id="telemetry-time-decreasing"),
    pytest.param(_reconstruct(_edit_array("telemetry/t_s", lambda f, a: np.r_[a[:11], a[10:-1]]),
                              "/telemetry/t_s", "duplicate"), id="telemetry-duplicate-epoch"),
    pytest.param(_reconstruct(_edit_array("telemetry/t_s", lambda f, a: a + 1.0), "/telemetry/t_s",
                              "t = 0"), id="telemetry-not-from-zero"),
    pytest.param(_reconstruct(_edit_array("telemetry/dv_pi_m_s", lambda f, a: a[:, :2]),
                              "/telemetry/dv_pi_m_s", "shape", "3)"), id="dv-two-columns"),
    pytest.param(_reconstruct(_edit_array("radar/station", lambda f, a: _at(3, 7.5)(f, a.astype(float))),
                              "/radar/station",
                              "7.5", "integer"), id="station-number-not-integer"),
    pytest.param(_reconstruct(_edit_array("radar/station", _at(3, 12)), "/radar/station", "12",
                              "/stations"), id="radar-station-not-in-stations"),
    pytest.param(_reconstruct(_edit_array("radar/kind", _at(3, b"doppler")), "/radar/kind[3]",
                              "doppler"), id="unknown-radar-kind"),
    pytest.param(_reconstruct(_edit_array("radar/kind", lambda f, a: a.reshape(-1, 1)),
                              "/radar/kind", "shape"), id="radar-kind-2d"),
    pytest.param(_reconstruct(_edit_array("radar/sigma", _at(3, 0.0)), "/radar/sigma[3]", "> 0"),
                 id="zero-sigma"),
    pytest.param(_reconstruct(_edit_array("radar/sigma", _at(3, -1.0)), "/radar/sigma[3]", "> 0"),
                 id="negative-sigma"),
    pytest.param(_reconstruct(_edit_array("telemetry/dv_pi_m_s", _hundred_g),
                              "/telemetry/dv_pi_m_s", "interval 20", "m/s^2"), id="dv-implies-100g"),
    pytest.param(_reconstruct(_edit_array("radar/value", _at_kind(b"range", -5.0)), "/radar/value[",
                              "range"), id="negative-range"),
    pytest.param(_reconstruct(_edit_array("radar/value", _at_kind(b"elevation", 5.0)),
                              "/radar/value[", "elevation", "radians"), id="elevation-5-rad"),
    pytest.param(_reconstruct(_edit_array("radar/value", _at_kind(b"azimuth", 50.0)),
                              "/radar/value[", "azimuth", "radians"), id="azimuth-50-rad"),
    pytest.param(_reconstruct(_edit_array("radar/t_s", _at(-1, 1.0e5)), "/radar/t_s", "outside"),
                 id="radar-after-telemetry"),
    pytest.param(_reconstruct(_edit_array("radar/t_s", _at(0, -5.0)), "/radar/t_s[0]", "outside"),
                 id="radar-before-liftoff"),
    pytest.param(_reconstruct(_edit_array("radar/t_s", lambda f, a: np.r_[a[:4], a[4] + 0.05, a[5:]]),
                              "/radar/t_s[4]", "telemetry sample"), id="radar-off-telemetry-grid"),
    pytest.param(_reconstruct(_set_attr("launch_lat_deg", 200.0), "launch_lat_deg", "200"),
                 id="launch-latitude-200"),
    pytest.param(_reconstruct(_set_attr("launch_lat_deg", "north"), "launch_lat_deg", "north"),
                 id="launch-latitude-text"),
    pytest.param(_reconstruct(_set_attr("telemetry_quantum_m_s", np.nan), "telemetry_quantum_m_s"),
                 id="quantum-nan"),
    pytest.param(_reconstruct(_set_attr("telemetry_quantum_m_s", -0.05), "telemetry_quantum_m_s"),
                 id="quantum-negative"),
    pytest.param(_reconstruct(_set_attr("epoch0_utc", "yesterday"), "epoch0_utc", "yesterday"),
                 id="epoch0-attribute-garbage"),
    pytest.param(_reconstruct(_edit_array("stations/lat_deg", _at(0, 500.0)), "/stations/lat_deg[0]",
                              "500"), id="station-latitude-500"),
    pytest.param(_reconstruct(_edit_array("stations/h_m", _at(0, 1.0e9)), "/stations/h_m[0]"),
                 id="station-height-absurd"),
    pytest.param(_reconstruct(lambda f: (_edit_array("stations/number", _at(0, 0))(f),
                                         _edit_array("radar/station",
                                                     lambda f, a: np.where(a == 1, 0, a))(f)),
                              "/stations/number[0]", "1-9"), id="station-number-0"),
    pytest.param(_reconstruct(_edit_array("truth/guidance_error", lambda f, a: a[:-1]),
                              "/truth/guidance_error", "/truth/guidance_program"),
                 id="truth-lengths-differ"),
]


def _tdm_export_bad_flight(tmp_path, good):
    p = _flight(tmp_path, good, _edit_array("radar/value", _at(2, np.nan)))
    out = tmp_path / "x.tdm"
    return Call(["tdm-export", str(p), "--out", str(out)], out, (p.name, "/radar/value"))


def _tdm_import_bad_flight(tmp_path, good):
    p = _flight(tmp_path, good, _del("telemetry"))
    out = tmp_path / "new.h5"
    return Call(["tdm-import", str(p), str(good.tdm), "--out", str(out)], out, (p.name, "/telemetry"))


def _tdm_import_no_epoch0(tmp_path, good):
    """A flight without epoch0_utc and a --epoch0 an hour late: the TDM's records fall outside
    the telemetry, named as such (not as a snapping problem)."""
    p = _flight(tmp_path, good, lambda f: f.attrs.__delitem__("epoch0_utc"))
    out = tmp_path / "new.h5"
    return Call(["tdm-import", str(p), str(good.tdm), "--out", str(out), "--epoch0", "1972-12-07T06:33:00Z"],
                out, (good.tdm.name, "--epoch0", "outside the telemetry"))


def _epoch0_conflict(command: str, data: str | None = None):
    """A case: ``command`` on a flight with its own epoch0_utc and a --epoch0 one second
    later (a shift the snapping checks cannot see at 1 Hz): refused naming the flight file,
    --epoch0 and the flight's epoch0_utc."""
    def make(tmp_path, good):
        p = _flight(tmp_path, good)
        args = [command, str(p)]
        if data == "{tdm}":
            args.append(str(good.tdm))
        elif data == "{csv}":
            c = tmp_path / "fixes.csv"
            c.write_text("t_s,receiver,kind,x,y,z,cov_xx,cov_xy,cov_xz,cov_yy,cov_yz,cov_zz\n")
            args.append(str(c))
        out = tmp_path / ("rec" if command == "reconstruct" else "out.tdm" if command == "tdm-export"
                          else "new.h5")
        return Call(args + ["--out", str(out), "--epoch0", "1972-12-07T05:33:01Z"], out,
                    (p.name, "--epoch0 1972-12-07T05:33:01Z", "epoch0_utc"))
    return make


INTERCHANGE_CASES = [
    pytest.param(_tdm_export_bad_flight, id="tdm-export-nan-flight"),
    pytest.param(_argv(["tdm-export", "{good}", "--out", "{out}", "--epoch0", "yesterday"], "x.tdm",
                       "--epoch0", "yesterday"), id="tdm-export-bad-epoch0"),
    pytest.param(_argv(["tdm-export", "{good}", "--out", "{out}", "--spacecraft",
                        "CAPE_KENNEDY_FPS-16"], "x.tdm", "spacecraft", "CAPE_KENNEDY_FPS-16"),
                 id="tdm-export-spacecraft-is-a-station"),
    pytest.param(_argv(["tdm-export", "{good}", "--out", "{out}"], "tdm_folder", "tdm_folder",
                       "is a folder", existing_out="dir"), id="tdm-export-out-is-folder"),
    pytest.param(_tdm_import_bad_flight, id="tdm-import-flight-without-telemetry"),
    pytest.param(_tdm_import("RANGE_UNITS = km", "RANGE_UNITS = km\nFOO_BAR = 1", "{tdm}", "line",
                             "FOO_BAR"), id="tdm-unknown-meta-keyword"),
    pytest.param(_tdm_import("ANGLE_TYPE = AZEL", "ANGLE_TYPE = RADEC", "{tdm}", "ANGLE_TYPE", "RADEC",
                             keep_out=True), id="tdm-angle-type-radec"),
    pytest.param(_tdm_import("RANGE = 1972-12-07T05:33:26.000000", "RANGE = 1972-13-07T05:33:26.000000",
                             "{tdm}", "line", "1972-13-07"), id="tdm-bad-epoch"),
    pytest.param(_tdm_import("PARTICIPANT_1 = CAPE_KENNEDY_FPS-16", "PARTICIPANT_1 = NOWHERE_RADAR",
                             "{tdm}", "PARTICIPANT_1", "NOWHERE_RADAR"), id="tdm-unknown-participant"),
    pytest.param(_tdm_import("RANGE = 1972-12-07T05:33:25.000000 ", "RANGE = 1972-12-07T05:33:25.000000 x",
                             "{tdm}", "line 21", "is not a number"),
                 id="tdm-measurement-not-a-number"),
    pytest.param(_tdm_import("RANGE = 1972-12-07T05:33:26.000000", "RANGE = 1972-12-07T05:33:26.050000",
                             "{tdm}", "--snap"), id="tdm-record-off-telemetry-grid"),
    pytest.param(_tdm_import(None, None, "--epoch0", "yesterday", extra=("--epoch0", "yesterday"),
                             keep_out=True), id="tdm-import-bad-epoch0"),
    pytest.param(_tdm_import_no_epoch0, id="tdm-import-epoch0-hour-late"),
    pytest.param(_epoch0_conflict("tdm-import", "{tdm}"), id="tdm-import-epoch0-not-the-flights"),
    pytest.param(_epoch0_conflict("gnss-import", "{csv}"), id="gnss-import-epoch0-not-the-flights"),
    pytest.param(_epoch0_conflict("tdm-export"), id="tdm-export-epoch0-not-the-flights"),
    pytest.param(_epoch0_conflict("reconstruct"), id="reconstruct-epoch0-not-the-flights"),
    pytest.param(_tdm_import(None, None, "--station", "12", extra=("--station", "CAPE_KENNEDY_FPS-16=12")),
                 id="tdm-import-station-12"),
    pytest.param(_tdm_import(None, None, "--station", "MILA", extra=("--station", "MILA")),
                 id="tdm-import-station-no-number"),
    pytest.param(_tdm_import(None, None, "--snap", extra=("--snap", "-1")), id="tdm-import-negative-snap"),
]

_BASE = '[case.a]\nbase = "nominal"\n'
CASE_FILE_CASES = [
    pytest.param(_toml(_BASE + "guidanse = [1, 2]\n", "cases", "[case.a]", "guidanse"),
                 id="toml-unknown-key"),
    pytest.param(_toml(_BASE + 'rate_hz = "fast"\n', "cases", "rate_hz", "fast"), id="toml-wrong-type"),
    pytest.param(_toml('[case.a]\nbase = "nominall"\n', "cases", "base", "nominall"),
                 id="toml-unknown-base"),
    pytest.param(_toml('[case.a]\nbase = ["nominal"]\n', "cases", "base"), id="toml-base-not-a-string"),
    pytest.param(_toml('[case.a\nrate_hz = 1.0\n', "cases", "not valid TOML", "line 1"),
                 id="toml-syntax"),
    pytest.param(_toml(b"\xff\xfe[case.a]\n", "cases", "not valid TOML"), id="toml-not-utf8"),
    pytest.param(_toml('[case.a]\nguidance = [1, 31]\n', "cases", "guidance", "31"),
                 id="toml-guidance-31"),
    pytest.param(_toml('[case.a]\nguidance = [true]\n', "cases", "guidance", "True"),
                 id="toml-guidance-bool"),
    pytest.param(_toml('[case.a]\ntracking = [101, 1099]\n', "cases", "tracking", "1099"),
                 id="toml-tracking-1099"),
    pytest.param(_toml('[case.a]\ntracking = [101.5]\n', "cases", "tracking", "101.5"),
                 id="toml-tracking-float"),
    pytest.param(_toml(_BASE + "rate_hz = 3.0\n", "filter", "rate_hz", "3"), id="toml-rate-3hz"),
    pytest.param(_toml(_BASE + "output_times_s = [1.05]\n", "filter", "output_times_s", "1.05"),
                 id="toml-output-time-off-grid"),
    pytest.param(_toml(_BASE + "output_times_s = [1000.0]\n", "linearize", "output_times_s", "1000"),
                 id="toml-output-time-after-flight"),
    pytest.param(_toml(_BASE + "g_sensitive_scale = inf\n", "cases", "g_sensitive_scale"),
                 id="toml-g-sensitive-inf"),
    pytest.param(_toml(_BASE + 'drop_guidance = "2,3"\n', "cases", "drop_guidance"),
                 id="toml-drop-guidance-string"),
    pytest.param(_toml('[case."../../escaped"]\nbase = "nominal"\n', "filter", "../../escaped",
                       case="../../escaped"), id="toml-case-name-path-traversal"),
    pytest.param(_toml('rate_hz = 1.0\n', "cases", "rate_hz", "[case.NAME]"), id="toml-top-level-key"),
]

OPTION_CASES = [
    pytest.param(_argv(["filter", "--case", "nope", "--out", "{out}"], "f_out", "'nope'"),
                 id="filter-unknown-case"),
    pytest.param(_argv(["linearize", "--case", "nope", "--out", "{out}"], "lin.h5", "'nope'"),
                 id="linearize-unknown-case"),
    pytest.param(_argv(["reconstruct", "{good}", "--out", "{out}", "--case", "nope"], "rec", "'nope'"),
                 id="reconstruct-unknown-case"),
    pytest.param(_argv(["reconstruct", "{good}", "--out", "{out}", "--robust", "tukey"], "rec",
                       "--robust", "tukey"), id="reconstruct-robust-choice"),
    pytest.param(_argv(["simulate", "--out", "{out}", "--malfunction", "1-10"], "sim.h5",
                       "--malfunction", "1-10"), id="simulate-malfunction-format"),
    pytest.param(_argv(["simulate", "--out", "{out}", "--malfunction", "99:10"], "sim.h5",
                       "malfunction", "99"), id="simulate-malfunction-unknown-source"),
    pytest.param(_argv(["simulate", "--out", "{out}", "--outliers", "2.0"], "sim.h5", "--outliers", "2.0"),
                 id="simulate-outliers-2"),
    pytest.param(_argv(["simulate", "--out", "{out}", "--quantum", "-0.1"], "sim.h5", "--quantum", "-0.1"),
                 id="simulate-negative-quantum"),
    pytest.param(_argv(["simulate", "--out", "{out}", "--dropouts", "1.5"], "sim.h5", "--dropouts"),
                 id="simulate-dropouts-1.5"),
    pytest.param(_argv(["simulate", "--out", "{out}", "--seed", "abc"], "sim.h5", "--seed", "abc"),
                 id="simulate-seed-not-int"),
    pytest.param(_argv(["simulate", "--out", "{out}"], "sim_folder", "sim_folder", "is a folder",
                       existing_out="dir"), id="simulate-out-is-folder"),
    pytest.param(_argv(["simulate", "--out", "{out}", "--case", "nope"], "sim.h5", "'nope'",
                       existing_out="file"), id="simulate-unknown-case-keeps-out"),
    pytest.param(_argv(["montecarlo", "--runs", "0", "--out", "{out}"], "mc.h5", "--runs", "0"),
                 id="montecarlo-runs-0"),
    pytest.param(_argv(["marginals", "--case", "nominal", "--source", "999", "--out", "{out}"], "marg",
                       "999"), id="marginals-unknown-source"),
    pytest.param(_argv(["marginals", "--case", "nominal", "--epoch", "1e6", "--out", "{out}"], "marg",
                       "--epoch", "outside"), id="marginals-epoch-outside-flight"),
    pytest.param(_argv(["marginals", "--case", "nominal", "--epoch", "soon", "--out", "{out}"], "marg",
                       "--epoch", "soon"), id="marginals-epoch-not-a-time"),
]

# Option checks that live in cli.py (another change): they were strict-xfail gaps
# (--rate 0: ZeroDivisionError, exit 3; --rate -1: accepted, file written;
# reconstruct --epoch0 garbage: exit 3 after OUT/ was written; --out naming a
# file: FileExistsError, exit 3) until cli.py gained its up-front checks.
CLI_OPTION_CASES = [
    pytest.param(_argv(["simulate", "--out", "{out}", "--rate", "0"], "sim.h5", "--rate"),
                 id="simulate-rate-0"),
    pytest.param(_argv(["simulate", "--out", "{out}", "--rate", "-1"], "sim.h5", "--rate"),
                 id="simulate-rate-negative"),
    pytest.param(_argv(["simulate", "--out", "{out}", "--rate", "nan"], "sim.h5", "--rate"),
                 id="simulate-rate-nan"),
    pytest.param(_argv(["reconstruct", "{good}", "--out", "{out}", "--epoch0", "yesterday"], "rec",
                       "--epoch0", "yesterday"), id="reconstruct-bad-epoch0"),
    pytest.param(_argv(["reconstruct", "{good}", "--out", "{out}", "--edit-sigma", "-1"], "rec",
                       "--edit-sigma"), id="reconstruct-negative-edit-sigma"),
    pytest.param(_argv(["reconstruct", "{good}", "--out", "{out}"], "rec_is_a_file", "rec_is_a_file",
                       existing_out="file"), id="reconstruct-out-is-file"),
    pytest.param(_argv(["filter", "--case", "nominal", "--out", "{out}"], "filter_is_a_file",
                       "filter_is_a_file", existing_out="file"), id="filter-out-is-file"),
]

ALL_CASES = FLIGHT_CASES + INTERCHANGE_CASES + CASE_FILE_CASES + OPTION_CASES + CLI_OPTION_CASES


@pytest.mark.parametrize("make", ALL_CASES)
def test_bad_input_is_rejected_cleanly(make, good, tmp_path, capsys):
    """Exit 2, one line naming file and dataset/field/keyword/option, no
    traceback, nothing written (see the module docstring)."""
    _check_rejected(tmp_path, capsys, make(tmp_path, good))


def test_at_least_thirty_distinct_cases():
    ids = [p.id for p in ALL_CASES]
    assert len(set(ids)) == len(ids)
    assert len(ids) >= 30


def test_debug_raises_the_exception(good, tmp_path):
    """--debug turns the one-line message into the raised exception (with its
    traceback), here for a NaN in the telemetry."""
    p = _flight(tmp_path, good, _edit_array("telemetry/dv_pi_m_s", _at((3, 0), np.nan)))
    out = tmp_path / "rec"
    with pytest.raises(DataFileError, match="dv_pi_m_s"):
        cli.main(["reconstruct", str(p), "--out", str(out), "--debug", "--quiet"])
    assert not out.exists()


def test_debug_raises_for_an_option_error(tmp_path):
    out = tmp_path / "sim.h5"
    with pytest.raises(InputError, match="--outliers"):
        cli.main(["simulate", "--out", str(out), "--outliers", "2.0", "--debug"])
    assert not out.exists()


def test_good_inputs_still_pass(good, tmp_path, capsys):
    """The hardening must not reject the good files the cases start from: the
    flight reads back, and a TDM round trip through tdm-import succeeds."""
    fl = flight.read_file(good.h5)
    out = tmp_path / "imported.h5"
    rc = cli.main(["tdm-import", str(good.h5), str(good.tdm), "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    back = flight.read_file(out)
    assert back.n_obs == fl.n_obs
    np.testing.assert_array_equal(back.radar_t_s, fl.radar_t_s)


def test_process_exit_code_and_stderr(good, tmp_path):
    """One case through a real process: exit status 2 and no traceback."""
    import subprocess
    import sys

    bad = tmp_path / "flight.h5"
    bad.write_bytes(b"")
    out = tmp_path / "rec"
    p = subprocess.run([sys.executable, "-m", "pfep_graph.cli", "reconstruct", str(bad), "--out",
                        str(out), "--quiet"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert [ln for ln in p.stderr.splitlines() if ln.strip()] == [
        f"pfep-graph reconstruct: error: {bad}: file is empty; expected an HDF5 file"]
    assert not out.exists()


def test_half_known_initial_state_is_refused(tmp_path, capsys):
    """A case with the position known exactly but not the velocity (or the
    reverse) is refused when the case file is read, naming both fields."""
    p = tmp_path / "cases.toml"
    p.write_text('[case.a]\nbase = "nominal"\ninitial_position_sigma_m = 10.0\n')
    assert cli.main(["cases", "--case-file", str(p)]) == 2
    err = capsys.readouterr().err
    assert "initial_position_sigma_m" in err and "initial_velocity_sigma_m_s" in err
