"""GNSS fixes CSV (docs/schemas.md, "GNSS fixes CSV"): gnss-export then gnss-import returns the
fixes bit for bit; a CSV written by hand (csv module, utc time tags, other column order) reads
to the same fixes; bad CSVs are refused with the file, line and column (exit 2, nothing written);
a fix given twice is refused.
"""
from __future__ import annotations

import csv
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest

from pfep_graph import cli
from pfep_graph.data import flight
from test_flight_v2 import RECEIVER, simulate, station_by_number

EPOCH0 = datetime(1972, 12, 7, 5, 33, 0, tzinfo=timezone.utc)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    f = simulate(seed=5, stations=[station_by_number(1)], receivers=(RECEIVER,))
    d = tmp_path_factory.mktemp("gnss_csv")
    p = d / "flight.h5"
    flight.write(f, p)
    return flight.read_file(p), p


def test_export_import_bit_for_bit(sim, tmp_path):
    f, p = sim
    c = tmp_path / "fixes.csv"
    assert cli.main(["gnss-export", str(p), "--out", str(c), "--quiet"]) == 0
    out = tmp_path / "back.h5"
    assert cli.main(["gnss-import", str(p), str(c), "--out", str(out), "--quiet"]) == 0
    b = flight.read_file(out)
    for name in ("t_s", "receiver", "kind", "value", "covariance"):
        np.testing.assert_array_equal(getattr(b.gnss, name), getattr(f.gnss, name), err_msg=name)
    assert b.receivers == f.receivers and b.truth is None
    np.testing.assert_array_equal(b.radar_value, f.radar_value)


def _hand_written(f, path, rows=None):
    """The flight's fixes written with the csv module alone: utc time tags (datetime),
    columns in another order."""
    cols = ["receiver", "utc", "kind", "cov_zz", "cov_yz", "cov_yy", "cov_xz", "cov_xy", "cov_xx",
            "z", "y", "x"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        fh.write("# written by hand\n")
        w.writerow(cols)
        idx = range(len(f.gnss)) if rows is None else rows
        for i in idx:
            t = EPOCH0 + timedelta(seconds=float(f.gnss.t_s[i]))
            c = f.gnss.covariance[i]
            v = f.gnss.value[i]
            w.writerow(["GNSS-1", t.strftime("%Y-%m-%dT%H:%M:%S.%fZ"), f.gnss.kind[i],
                        *(repr(float(x)) for x in (c[2, 2], c[1, 2], c[1, 1], c[0, 2], c[0, 1], c[0, 0],
                                                   v[2], v[1], v[0]))])


def _without_epoch0(src, dst):
    import shutil

    import h5py
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as h:
        del h.attrs["epoch0_utc"]
    return dst


def test_epoch0_given_is_kept_and_a_conflicting_one_refused(sim, tmp_path, capsys):
    """A flight without epoch0_utc: `gnss-import --epoch0` converts the utc tags with it and
    writes it into the new flight (so that its exports and OEM use the same liftoff). A flight
    with its own epoch0_utc refuses another instant one whole second later (which the snapping
    check cannot see at 1 Hz: every fix would land on the wrong sample), naming the flight."""
    f, p = sim
    c = tmp_path / "hand.csv"
    _hand_written(f, c)
    bare = _without_epoch0(p, tmp_path / "bare.h5")
    assert "epoch0_utc" not in flight.read_file(bare).attrs
    out = tmp_path / "back.h5"
    assert cli.main(["gnss-import", str(bare), str(c), "--out", str(out), "--epoch0",
                     "1972-12-07T05:33:00Z", "--quiet"]) == 0
    b = flight.read_file(out)
    assert b.attrs["epoch0_utc"] == "1972-12-07T05:33:00Z"
    np.testing.assert_array_equal(b.gnss.t_s, f.gnss.t_s)
    capsys.readouterr()
    bad = tmp_path / "shifted.h5"
    rc = cli.main(["gnss-import", str(p), str(c), "--out", str(bad), "--epoch0", "1972-12-07T05:33:01Z",
                   "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and not bad.exists() and len(err) == 1
    assert p.name in err[0] and "--epoch0 1972-12-07T05:33:01Z" in err[0] and "epoch0_utc" in err[0]
    # the same instant written differently is the flight's own: accepted
    assert cli.main(["gnss-import", str(p), str(c), "--out", str(bad), "--epoch0",
                     "1972-12-07T05:33:00.000Z", "--quiet"]) == 0


def test_hand_written_csv_with_utc(sim, tmp_path):
    """An independently written CSV (utc tags to 1 us, columns reordered) reads to the same
    fixes; times snap to the telemetry samples."""
    f, p = sim
    c = tmp_path / "hand.csv"
    _hand_written(f, c)
    out = tmp_path / "back.h5"
    assert cli.main(["gnss-import", str(p), str(c), "--out", str(out), "--quiet"]) == 0
    b = flight.read_file(out)
    np.testing.assert_array_equal(b.gnss.t_s, f.gnss.t_s)
    np.testing.assert_array_equal(b.gnss.value, f.gnss.value)
    np.testing.assert_array_equal(b.gnss.covariance, f.gnss.covariance)


def test_append_and_duplicates(sim, tmp_path, capsys):
    """--append adds fixes and keeps /truth; appending fixes the flight already has is
    refused naming the line (a fix counted twice would shrink the uncertainty)."""
    f, p = sim
    first, second = tmp_path / "a.csv", tmp_path / "b.csv"
    n = len(f.gnss)
    _hand_written(f, first, range(0, n // 2))
    _hand_written(f, second, range(n // 2, n))
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    assert cli.main(["gnss-import", str(p), str(first), "--out", str(a), "--quiet"]) == 0
    assert cli.main(["gnss-import", str(a), str(second), "--out", str(b), "--append", "--quiet"]) == 0
    fb = flight.read_file(b)
    np.testing.assert_array_equal(fb.gnss.value, f.gnss.value)
    capsys.readouterr()
    bad = tmp_path / "bad.h5"
    rc = cli.main(["gnss-import", str(b), str(second), "--out", str(bad), "--append", "--quiet"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and len(err) == 1 and "b.csv: line 3" in err[0] and "second" in err[0]
    assert not bad.exists()


HEAD = "t_s,receiver,kind,x,y,z,cov_xx,cov_xy,cov_xz,cov_yy,cov_yz,cov_zz"
ROW = "100.0,GNSS-1,gnss_position,1000000.0,-5500000.0,3000000.0,9,0,0,9,0,36"


@pytest.mark.parametrize("text,mentions", [
    (HEAD.replace(",cov_zz", "") + "\n" + ROW, ("line 1", "missing cov_zz")),
    (HEAD + ",extra\n" + ROW + ",1", ("line 1", "unknown extra")),
    (HEAD + "\n" + ROW.replace("1000000.0", "abc"), ("line 2", "column 'x'", "'abc'")),
    (HEAD + "\n" + ROW.replace("gnss_position", "gnss_clock"), ("line 2", "column 'kind'")),
    (HEAD + "\n" + ROW.replace(",9,0,0,9,0,36", ",9,10,0,9,0,36"), ("line 2", "positive definite")),
    (HEAD + "\n" + ROW.replace("GNSS-1", "bad id"), ("line 2", "column 'receiver'")),
    (HEAD + "\n" + ROW.replace("100.0,", "100.05,"), ("line 2", "telemetry sample")),
    (HEAD + "\n" + ROW.replace("100.0,", "9000.0,"), ("line 2", "outside the telemetry")),
    (HEAD + "\n" + ROW.replace("GNSS-1", "CNV-FPS16"), ("CNV-FPS16", "station")),
    (HEAD + "\n" + ROW.replace("1000000.0,-5500000.0,3000000.0", "1000.0,-5500.0,3000.0"),
     ("line 2", "columns x, y, z", "in m")),
    (HEAD.replace("t_s", "utc") + "\n" + ROW.replace("100.0", "1972-13-07T05:35:00Z"),
     ("line 2", "column 'utc'")),
    ("# only a comment\n", ("no header row",)),
    (HEAD + "\n", ("no fixes",)),
])
def test_bad_csv_is_refused(sim, tmp_path, capsys, text, mentions):
    _, p = sim
    c = tmp_path / "bad.csv"
    c.write_text(text)
    out = tmp_path / "out.h5"
    rc = cli.main(["gnss-import", str(p), str(c), "--out", str(out), "--quiet"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and len(err) == 1, err
    for m in mentions:
        assert m in err[0], (m, err[0])
    assert not out.exists()
