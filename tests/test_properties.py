"""Property tests of the readers: round trips, and corruption that must be
reported as the package's own error (never another exception type).

Every draw is reproducible: hypothesis runs derandomized (a fixed seed per
test) and numpy generators are seeded from hypothesis-drawn integers.
"""
from __future__ import annotations

import csv
import io
import itertools
from dataclasses import replace
from functools import lru_cache

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from pfep_graph.data import flight
from pfep_graph.data import report_tables as data
from pfep_graph.analysis import simulate
from pfep_graph.model.cases import Case, load_case_file, named_cases, validate
from pfep_graph.physics.dynamics import Telemetry
from pfep_graph.errors import CaseError, DataFileError

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])
_COUNTER = itertools.count()     # distinct file names: the CSV readers are lru_cached by path


@lru_cache(maxsize=1)
def _base_flight():
    """A simulated flight as read back from its file (so every value is one
    the file format can hold)."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "base.h5"
        flight.write(simulate.simulate(seed=0), p, version=1)   # the layout _UNITS names
        return flight.read_file(p), p.read_bytes()


def _fresh(tmp_path_factory, suffix):
    return tmp_path_factory.getbasetemp() / f"prop_{next(_COUNTER)}{suffix}"


# ---------------------------------------------------------------------------
# flight files
# ---------------------------------------------------------------------------
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), keep=st.floats(0.05, 1.0),
       sigma_scale=st.floats(1e-3, 1e3), dv_scale=st.floats(-0.1, 0.1))
def test_flight_round_trip(tmp_path_factory, seed, keep, sigma_scale, dv_scale):
    """write then read_file returns the same flight: SI arrays bit for bit;
    angles stored in degrees within a few ulp (one division and one
    multiplication by DEG_RAD)."""
    base, _ = _base_flight()
    rng = np.random.default_rng(seed)
    rows = np.flatnonzero(rng.random(base.n_obs) < keep)
    axis_scale = 1.0 + dv_scale * rng.uniform(-1.0, 1.0, 3)       # within +-10 % per axis
    fl = replace(base, telemetry=Telemetry(base.telemetry.t_s, base.telemetry.dv_pi_m_s * axis_scale),
                 radar_t_s=base.radar_t_s[rows], radar_station=base.radar_station[rows],
                 radar_kind=base.radar_kind[rows], radar_value=base.radar_value[rows],
                 radar_sigma=base.radar_sigma[rows] * sigma_scale)
    p = _fresh(tmp_path_factory, ".h5")
    flight.write(fl, p)
    back = flight.read_file(p)
    np.testing.assert_array_equal(back.telemetry.t_s, fl.telemetry.t_s)
    np.testing.assert_array_equal(back.telemetry.dv_pi_m_s, fl.telemetry.dv_pi_m_s)
    for name in ("radar_t_s", "radar_station", "radar_kind", "radar_value", "radar_sigma"):
        np.testing.assert_array_equal(getattr(back, name), getattr(fl, name), err_msg=name)
    assert back.quantum_m_s == fl.quantum_m_s
    assert back.attrs == fl.attrs
    assert sorted(back.stations) == sorted(fl.stations)
    for n in fl.stations:      # deg in the file, rad inside: 4 ulp
        np.testing.assert_allclose(back.stations[n], fl.stations[n], rtol=1e-15, atol=0)
    for k in ("lat_rad", "lon_rad", "h_m", "azimuth_rad"):
        np.testing.assert_allclose(getattr(back.frame, k), getattr(fl.frame, k), rtol=1e-15, atol=0)
    for k, v in fl.truth.items():
        if k in back.truth:
            np.testing.assert_array_equal(back.truth[k], v, err_msg=k)
    p.unlink()


_FLOAT_DATASETS = ("telemetry/t_s", "telemetry/dv_pi_m_s", "radar/t_s", "radar/value", "radar/sigma",
                   "stations/lat_deg", "stations/lon_deg", "stations/h_m", "truth/x_li",
                   "truth/guidance_error", "truth/tracking_bias")
_UNITS = ("telemetry/t_s", "telemetry/dv_pi_m_s", "radar/t_s", "radar/station", "radar/value",
          "radar/sigma", "stations/number", "stations/lat_deg", "stations/lon_deg", "stations/h_m",
          "truth/x_li", "truth/guidance_program", "truth/guidance_error", "truth/tracking_code",
          "truth/tracking_bias")
_UNIT_TEXT = st.text(st.characters(exclude_characters="\x00", exclude_categories=("Cs",)), max_size=12)


# physically impossible values: (dataset or @attribute, value); "radar/value:KIND" puts the
# value in a row of that observable, "radar/t_s" adds it (moving a time off the 0.1 s grid)
_ABSURD = (("radar/station", 1.5), ("radar/station", 0), ("stations/number", 0),
           ("stations/number", 10), ("stations/lat_deg", 500.0), ("stations/lon_deg", -400.0),
           ("stations/h_m", 1e9), ("radar/sigma", 0.0), ("radar/sigma", -1.0),
           ("telemetry/dv_pi_m_s", 1e4), ("radar/value:azimuth", 50.0),
           ("radar/value:elevation", 5.0), ("radar/value:range", -5.0), ("radar/t_s", 0.05),
           ("@telemetry_quantum_m_s", -0.05), ("@telemetry_quantum_m_s", np.nan),
           ("@launch_lat_deg", 200.0), ("@epoch0_utc", "yesterday"), ("@schema_version", 1.5))


def _corruptions():
    nan = st.tuples(st.just("nan"), st.sampled_from(_FLOAT_DATASETS), st.integers(0, 2**31),
                    st.sampled_from([np.nan, np.inf, -np.inf]))
    absurd = st.sampled_from(_ABSURD).flatmap(
        lambda nv: st.tuples(st.just("absurd"), st.just(nv[0]), st.integers(0, 2**31), st.just(nv[1])))
    shuffle = st.tuples(st.just("shuffle"), st.just("telemetry/t_s"), st.integers(0, 2**31),
                        st.just(None))
    units = st.tuples(st.just("units"), st.sampled_from(_UNITS), st.integers(0, 2**31), _UNIT_TEXT)
    return st.one_of(nan, shuffle, units, absurd)


def _corrupt(f: h5py.File, how, name, seed, value):
    rng = np.random.default_rng(seed)
    if how == "absurd":
        if name.startswith("@"):
            f.attrs[name[1:]] = value
            return
        name, _, kind = name.partition(":")
        a = f[name][()].astype(float) if isinstance(value, float) else f[name][()]
        rows = np.flatnonzero(f["radar/kind"][()] == kind.encode()) if kind else np.arange(len(a))
        i = rng.choice(rows)
        a[i] = a[i] + value if name == "radar/t_s" else value
        attrs = dict(f[name].attrs)
        del f[name]
        f[name] = a
        f[name].attrs.update(attrs)
        return
    ds = f[name]
    if how == "units":
        expected = ds.attrs["units"]
        expected = expected.decode() if isinstance(expected, bytes) else expected
        ds.attrs["units"] = value if value != expected else value + "x"
        return
    a = ds[()]
    if how == "nan":
        a.reshape(-1)[rng.integers(a.size)] = value
    else:                       # a permutation that moves something
        perm = rng.permutation(a.size)
        if np.all(perm == np.arange(a.size)):
            perm = perm[::-1]
        a = a[perm]
    ds[...] = a


@SETTINGS
@given(corruption=_corruptions())
def test_flight_corruption_raises_data_file_error(tmp_path_factory, corruption):
    """One corrupted dataset (a NaN/inf at a random index, a shuffled time
    axis, a changed units string, a physically impossible value) is a
    DataFileError naming the file and the dataset or attribute."""
    _, raw = _base_flight()
    how, name, seed, value = corruption
    p = _fresh(tmp_path_factory, ".h5")
    p.write_bytes(raw)
    with h5py.File(p, "r+") as f:
        _corrupt(f, how, name, seed, value)
    with pytest.raises(DataFileError) as exc:
        flight.read_file(p)
    assert p.name in str(exc.value)
    if how != "shuffle":
        where = name.split(":")[0]
        assert (where[1:] if where.startswith("@") else f"/{where}") in str(exc.value)
    p.unlink()


# ---------------------------------------------------------------------------
# TOML case files
# ---------------------------------------------------------------------------
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def _toml(name: str, table: dict) -> str:
    return f"[case.{name}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in table.items())


_TRACKING = data.all_tracking_codes()
_RATES_HZ = (0.5, 1.0, 2.0, 5.0, 10.0)      # divisors of the 10 Hz telemetry rate


def _subset(pool):
    return st.lists(st.sampled_from(pool), unique=True, max_size=len(pool))


@st.composite
def _case_tables(draw):
    """A random table over the documented keys, every value valid."""
    t: dict = {}
    base = draw(st.one_of(st.none(), st.sampled_from(sorted(named_cases()))))
    if base is not None:
        t["base"] = base
    b = named_cases()[base] if base else Case("x")
    opt = lambda: draw(st.booleans())       # noqa: E731 - include this key?
    if opt():
        t["description"] = draw(st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=30))
    telemetry = draw(st.booleans()) if opt() else b.telemetry
    if telemetry != b.telemetry or opt():
        t["telemetry"] = telemetry
    if not telemetry:
        t["guidance"], t["guidance_neglected"] = [], []
    elif opt():
        g = draw(_subset(list(range(1, 31))))
        t["guidance"] = g
        t["guidance_neglected"] = draw(_subset(g)) if g else []
        if opt():
            t["drop_guidance"] = draw(_subset(list(range(1, 31))))
    if opt():
        trk = draw(st.one_of(st.just("all"), _subset(list(_TRACKING))))
        t["tracking"] = trk
        codes = list(_TRACKING) if trk == "all" else trk
        t["tracking_neglected"] = draw(st.one_of(st.sampled_from(["measurement", "location"]),
                                                 _subset(codes) if codes else st.just([])))
    for k in ("guidance_sigma_factor", "tracking_sigma_factor", "random_sigma_factor"):
        if opt():
            t[k] = draw(st.floats(1e-3, 1e3))
    for k in ("telemetry_psd_m2_s3", "thrust_psd_m2_s3"):
        if opt():
            t[k] = draw(st.one_of(st.integers(0, 1000), st.floats(0.0, 1e3)))
    if opt():      # the initial state: known (both 0) or uncertain in both halves
        known = draw(st.booleans())
        for k in ("initial_position_sigma_m", "initial_velocity_sigma_m_s"):
            t[k] = 0 if known else draw(st.one_of(st.integers(1, 1000), st.floats(1e-3, 1e3)))
    rate = draw(st.sampled_from(_RATES_HZ)) if opt() else b.rate_hz
    if rate != b.rate_hz or opt():
        t["rate_hz"] = rate
    if opt() or any(abs(x * rate - round(x * rate)) > 1e-9 for x in b.output_times_s):
        # epochs of the case: multiples of 1 / rate inside the 565.985 s nominal flight
        t["output_times_s"] = [k / rate for k in draw(st.lists(st.integers(0, int(565 * rate)),
                                                               max_size=4, unique=True))]
    if opt():
        t["stations"] = draw(_subset(list(range(1, 10))))
    if opt():
        t["observables"] = draw(st.lists(st.sampled_from(["range", "azimuth", "elevation"]),
                                         unique=True, min_size=1))
    if opt():
        t["elevation_mask_deg"] = draw(st.floats(0.0, 89.9))
    if opt():
        t["sigma_convention"] = draw(st.sampled_from(["report", "physical"]))
    if opt():
        t["g_sensitive_scale"] = draw(st.one_of(st.just("inferred"), st.floats(1e-3, 1e3)))
    if opt():
        t["perfect_endpoint"] = draw(st.booleans())
    return t


@SETTINGS
@given(table=_case_tables(), name=st.from_regex(r"[A-Za-z][A-Za-z0-9_-]{0,15}", fullmatch=True))
def test_valid_case_tables_load(tmp_path_factory, table, name):
    """A table of valid values over the allowed keys loads into a Case that
    validates and carries the values given (built-in names are refused: see
    tests/test_case_file_rules.py)."""
    assume(name not in named_cases())
    p = _fresh(tmp_path_factory, ".toml")
    p.write_text(_toml(name, table))
    cases = load_case_file(p)
    c = cases[name]
    assert isinstance(c, Case) and c.name == name
    validate(c)
    for k in ("rate_hz", "telemetry", "elevation_mask_deg", "sigma_convention", "perfect_endpoint",
              "description", "guidance_sigma_factor"):
        if k in table:
            assert getattr(c, k) == table[k], k
    if "stations" in table:
        assert c.stations == tuple(table["stations"])
    if "guidance" in table:
        assert set(c.guidance) == set(table["guidance"]) - set(table.get("drop_guidance", []))
    p.unlink()


_ANY_TOML = st.recursive(
    st.one_of(st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
              st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=12)),
    lambda inner: st.lists(inner, max_size=4), max_leaves=8)


def _is_int(x):
    return isinstance(x, int) and not isinstance(x, bool)


@SETTINGS
@given(table=_case_tables(), key=st.sampled_from(sorted(
    {f for f in Case.__dataclass_fields__} - {"name", "report_refs"} | {"base", "drop_guidance"})),
    value=_ANY_TOML)
def test_case_values_of_any_type(tmp_path_factory, table, key, value):
    """Any TOML value for a known key: a CaseError naming the file, or a Case
    whose fields hold what the schema says (ints, never bools, in the code
    lists; finite positive factors)."""
    p = _fresh(tmp_path_factory, ".toml")
    p.write_text(_toml("c", {**table, key: value}))
    try:
        c = load_case_file(p)["c"]
    except CaseError as exc:
        assert p.name in str(exc)
    else:
        validate(c)
        for k in ("guidance", "guidance_neglected", "tracking", "tracking_neglected", "stations"):
            assert all(_is_int(x) for x in getattr(c, k)), (k, getattr(c, k))
        for k in ("rate_hz", "guidance_sigma_factor", "tracking_sigma_factor", "random_sigma_factor"):
            v = getattr(c, k)
            assert not isinstance(v, bool) and np.isfinite(v) and v > 0, (k, v)
        assert all(not isinstance(t, bool) and np.isfinite(t) for t in c.output_times_s)
    p.unlink()


_ALLOWED = {f for f in Case.__dataclass_fields__} - {"name", "report_refs"} | {"base", "drop_guidance"}


@SETTINGS
@given(key=st.from_regex(r"[A-Za-z0-9_-]{1,24}", fullmatch=True).filter(lambda k: k not in _ALLOWED),
       table=_case_tables())
def test_unknown_case_key_is_named(tmp_path_factory, key, table):
    """Any key outside the schema is a CaseError that names it."""
    p = _fresh(tmp_path_factory, ".toml")
    p.write_text(_toml("c", {**table, key: 1}))
    with pytest.raises(CaseError) as exc:
        load_case_file(p)
    assert f"unknown key(s) {key};" in str(exc.value)
    assert p.name in str(exc.value)
    p.unlink()


# ---------------------------------------------------------------------------
# bundled CSV tables
# ---------------------------------------------------------------------------
# (reader, numeric columns, text columns that must not be empty)
_READERS = {
    "error_sources.csv": (data.load_error_sources, ("program", "sigma"), ("name", "kind", "unit")),
    "stations.csv": (data.load_stations, ("station", "lat_deg_n", "lon_deg_w", "alt_ft",
                                          "random_range_ft", "random_az_mrad", "random_el_mrad",
                                          "loc_lat_ft", "loc_lon_ft", "loc_alt_ft", "bias_range_ft",
                                          "bias_az_mrad", "bias_el_mrad", "max_range_nmi"),
                     ("name", "radar")),
}
_CELL_TEXT = st.one_of(
    st.sampled_from(["", " ", "nan", "inf", "-inf", "1e400", "abc", "-1", "0", "1.5", "1,2", '"',
                     "true", "\x00", "x" * 200_000]),      # past csv.field_size_limit()
    st.text(max_size=10))


def _table(name):
    with open(data.dataset_path(name), newline="", encoding="utf-8") as fh:
        return list(csv.reader(fh))


def _write(rows):
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


@SETTINGS
@given(name=st.sampled_from(sorted(_READERS)), row=st.integers(0, 10**6), col=st.integers(0, 10**6),
       text=_CELL_TEXT)
def test_csv_cell_corruption_raises_data_file_error_only(tmp_path_factory, name, row, col, text):
    """Any text in any cell: the reader loads or raises DataFileError, never
    another exception; garbage in a numeric column is always an error."""
    reader, numeric, named = _READERS[name]
    rows = _table(name)
    r = 1 + row % (len(rows) - 1)          # a data row (row 0 is the header)
    c = col % len(rows[0])
    rows[r][c] = text
    p = _fresh(tmp_path_factory, ".csv")
    p.write_text(_write(rows), encoding="utf-8")
    must_fail = (rows[0][c] in numeric and text.strip() in ("", "nan", "inf", "-inf", "1e400", "abc",
                                                            "1,2", "true")) \
        or (rows[0][c] in named and not text.strip()) or len(text) > csv.field_size_limit()
    try:
        reader(str(p))
    except DataFileError as exc:
        assert str(p) in str(exc)
    else:
        assert not must_fail, f"{rows[0][c]} = {text!r} was accepted"
    p.unlink()


@SETTINGS
@given(name=st.sampled_from(sorted(_READERS)), cut=st.floats(0.0, 1.0),
       junk=st.binary(max_size=8))
def test_csv_byte_damage_raises_data_file_error_only(tmp_path_factory, name, cut, junk):
    """A file cut short and/or with junk bytes spliced in: DataFileError or a
    clean load, never another exception."""
    reader = _READERS[name][0]
    raw = data.dataset_path(name).read_bytes()
    k = int(cut * len(raw))
    p = _fresh(tmp_path_factory, ".csv")
    p.write_bytes(raw[:k] + junk + raw[k:] if junk else raw[:k])
    try:
        reader(str(p))
    except DataFileError as exc:
        assert str(p) in str(exc)
    p.unlink()
