"""Data that cannot mislead (issue 10 item 6) and the Monte Carlo / simulate / OEM
leftovers of issue 13.

Duplicate radar measurements are refused (never counted twice); editing that removes
more than the stated fraction of a station's data or of all data fails (exit 1); a
flight without epoch0_utc reconstructs without its OEM; every uncertainty states its
sigma convention; the OEM names what was flown or says it is unknown; Monte Carlo
counts only estimation failures as non-convergence and says what its statistics leave
out; Ctrl-C in montecarlo is one line.
"""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from pfep_graph.analysis import montecarlo, simulate
from pfep_graph.analysis import tdm_interchange as interchange
from pfep_graph.cli import main
from pfep_graph.data import flight
from pfep_graph.errors import ConvergenceError, EditingError, InputError
from pfep_graph.estimation import data_checks, reconstruct


@pytest.fixture(scope="module")
def sim():
    return simulate.simulate(seed=0)


@pytest.fixture(scope="module")
def files(tmp_path_factory, sim):
    d = tmp_path_factory.mktemp("integrity")
    h5 = d / "flight.h5"
    flight.write(sim, h5)
    tdm = d / "tracking.tdm"
    interchange.flight_to_tdm(sim, tdm)
    return d, h5, tdm


def _cli(argv, capsys):
    rc = main(list(argv) + ["--quiet"])
    out, err = capsys.readouterr()
    return rc, out, [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("[")]


# --- duplicates ----------------------------------------------------------------------------
def _with_duplicate(sim, i=100):
    cat = lambda a: np.concatenate([a, a[i:i + 1]])        # noqa: E731
    return dataclasses.replace(sim, radar_t_s=cat(sim.radar_t_s), radar_station=cat(sim.radar_station),
                               radar_kind=cat(sim.radar_kind), radar_value=cat(sim.radar_value),
                               radar_sigma=cat(sim.radar_sigma))


def test_a_flight_file_with_a_repeated_measurement_is_refused(sim, tmp_path, capsys):
    p = tmp_path / "dup.h5"
    flight.write(_with_duplicate(sim), p)
    rc, _, err = _cli(["reconstruct", str(p), "--out", str(tmp_path / "rec")], capsys)
    assert rc == 2 and len(err) == 1, err
    assert "dup.h5:/radar" in err[0] and "more than once" in err[0] and "keep one" in err[0]
    assert not (tmp_path / "rec").exists()


def test_reconstruct_refuses_a_duplicate_in_memory(sim):
    with pytest.raises(InputError, match="more than once"):
        reconstruct.reconstruct(_with_duplicate(sim, 7))


def test_tdm_import_append_twice_is_refused(files, tmp_path, capsys):
    d, h5, tdm = files
    # the TDM holds the flight's own measurements: appending it counts every one twice
    rc, _, err = _cli(["tdm-import", str(h5), str(tdm), "--out", str(tmp_path / "x.h5"), "--append"], capsys)
    assert rc == 2 and len(err) == 1, err
    assert "already in the flight" in err[0] and "--append" in err[0]
    assert not (tmp_path / "x.h5").exists()
    # without --append the radar data are replaced: nothing doubled
    rc, _, err = _cli(["tdm-import", str(h5), str(tdm), "--out", str(tmp_path / "y.h5")], capsys)
    assert rc == 0, err
    assert flight.read_file(tmp_path / "y.h5").n_obs == flight.read_file(h5).n_obs


def test_a_tdm_that_repeats_a_segment_is_refused(files, tmp_path, capsys):
    d, h5, tdm = files
    text = tdm.read_text()
    start, stop = text.index("META_START"), text.index("DATA_STOP") + len("DATA_STOP")
    rep = tmp_path / "rep.tdm"
    rep.write_text(text.rstrip("\n") + "\n" + text[start:stop] + "\n")      # the first segment again
    rc, _, err = _cli(["tdm-import", str(h5), str(rep), "--out", str(tmp_path / "z.h5")], capsys)
    assert rc == 2 and len(err) == 1 and "rep.tdm" in err[0] and "more than once" in err[0], err


# --- editing ----------------------------------------------------------------------------
def _bad_station(sim, station=4, kind="range", size=40.0):
    v = sim.radar_value.copy()
    sel = (sim.radar_station == station) & (sim.radar_kind == kind)
    v[sel] += size * sim.radar_sigma[sel] * np.sin(np.arange(sel.sum()) / 5.0)
    return dataclasses.replace(sim, radar_value=v)


def test_editing_most_of_a_station_is_a_failure_not_converged(sim, tmp_path, capsys):
    bad = _bad_station(sim)
    with pytest.raises(EditingError, match="station 4"):
        reconstruct.reconstruct(bad)
    p = tmp_path / "bad.h5"
    flight.write(bad, p)
    rc, out, err = _cli(["reconstruct", str(p), "--out", str(tmp_path / "rec")], capsys)
    assert rc == 1 and len(err) == 1 and "25 %" in err[0] and "converged" not in out, (out, err)


def test_editing_more_than_a_tenth_of_all_data_fails(sim):
    # the rule on the edit mask itself: 11 % of every station is under the station limit
    used = np.ones(sim.n_obs, dtype=bool)
    used[::9] = False                                          # 11 % of every station
    with pytest.raises(EditingError, match="of all"):
        data_checks.check_edited_fraction(sim, used, 5.0)
    used[:] = True
    used[::11] = False                                         # 9 %: accepted
    data_checks.check_edited_fraction(sim, used, 5.0)


def test_a_few_outliers_are_still_edited_and_converge():
    fl = simulate.simulate(seed=3, outlier_fraction=0.01)
    rec = reconstruct.reconstruct(fl, robust="huber")
    assert rec.converged and 0.005 * fl.n_obs < len(rec.edited) < 0.02 * fl.n_obs


# --- epoch0, OEM object, conventions -----------------------------------------------------------
def test_reconstruct_without_epoch0_skips_the_oem_and_says_how(files, tmp_path, capsys):
    d, h5, _ = files
    p = tmp_path / "no_epoch.h5"
    p.write_bytes(h5.read_bytes())
    with h5py.File(p, "a") as f:
        del f.attrs["epoch0_utc"]
    rc, out, err = _cli(["reconstruct", str(p), "--out", str(tmp_path / "rec")], capsys)
    assert rc == 0, err
    s = json.loads((tmp_path / "rec" / "reconstruction.json").read_text())
    assert not (tmp_path / "rec" / "trajectory.oem").exists() and "trajectory.oem" not in s["files"]
    assert any("--epoch0" in w and "no trajectory.oem" in w for w in s["warnings"])
    assert any("--epoch0" in ln for ln in err)
    html = (tmp_path / "rec" / "report.html").read_text()
    assert "no trajectory.oem" in html and "Warnings" in html
    rc, _, err = _cli(["reconstruct", str(p), "--out", str(tmp_path / "rec2"), "--epoch0",
                       "1972-12-07T05:33:00Z"], capsys)
    assert rc == 0 and (tmp_path / "rec2" / "trajectory.oem").exists()


def _oem_meta(path):
    kv = {}
    for ln in path.read_text().splitlines():
        if "=" in ln:
            k, v = ln.split("=", 1)
            kv.setdefault(k.strip(), v.strip())
    return kv


def test_oem_object_comes_from_the_flight_or_the_options_never_invented(files, tmp_path, capsys):
    d, h5, _ = files
    rc, _, err = _cli(["reconstruct", str(h5), "--out", str(tmp_path / "a")], capsys)
    kv = _oem_meta(tmp_path / "a" / "trajectory.oem")
    assert (kv["OBJECT_NAME"], kv["OBJECT_ID"]) == ("PFEP-GRAPH SIMULATED FLIGHT", "SIMULATION-SEED-0")
    rc, _, err = _cli(["reconstruct", str(h5), "--out", str(tmp_path / "b"), "--object-id", "1972-096A",
                       "--object-name", "AS-512"], capsys)
    kv = _oem_meta(tmp_path / "b" / "trajectory.oem")
    assert (kv["OBJECT_NAME"], kv["OBJECT_ID"]) == ("AS-512", "1972-096A")
    p = tmp_path / "anon.h5"
    p.write_bytes(h5.read_bytes())
    with h5py.File(p, "a") as f:
        del f.attrs["object_id"], f.attrs["object_name"]
    rc, _, err = _cli(["reconstruct", str(p), "--out", str(tmp_path / "c")], capsys)
    kv = _oem_meta(tmp_path / "c" / "trajectory.oem")
    assert (kv["OBJECT_NAME"], kv["OBJECT_ID"]) == ("UNKNOWN", "UNKNOWN")
    assert any("--object-id" in ln for ln in err)


def test_no_module_invents_an_object_id():
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "pfep_graph"
    import re
    # a literal object name or id handed to the OEM writer (docstring examples aside)
    pat = re.compile(r"object_(id|name)\s*=\s*['\"]")
    hits = [p for p in root.rglob("*.py") if pat.search(p.read_text())]
    assert not hits, hits


def test_every_uncertainty_written_states_its_convention(files, tmp_path, capsys):
    d, h5, _ = files
    rc, out, _ = _cli(["reconstruct", str(h5), "--out", str(tmp_path / "r")], capsys)
    assert "report convention" in out
    s = json.loads((tmp_path / "r" / "reconstruction.json").read_text())
    assert s["sigma_convention"] == "report" and "tabulated" in s["sigma_convention_note"]
    with h5py.File(tmp_path / "r" / "reconstruction.h5") as f:
        assert "report convention" in f.attrs["sigma_convention"]
    assert "report convention" in (tmp_path / "r" / "trajectory.oem").read_text()


def test_figures_label_sqrt_p_and_three_sqrt_p_differently(monkeypatch, tmp_path):
    """The budget-style figures plot sqrt(P) (report convention) or 3 sqrt(P) (physical); the
    reconstruction's envelope is 3 sqrt(P): no two of them carry the same label."""
    from pfep_graph.output import figures as figs
    texts = {}

    def grab(fig, path):
        parts = [fig._suptitle.get_text() if fig._suptitle else ""]
        for ax in fig.axes:
            parts += [ax.get_title(), ax.get_ylabel()]
            if ax.get_legend() is not None:
                parts += [t.get_text() for t in ax.get_legend().get_texts()]
        texts[path.name] = " | ".join(parts)
        import matplotlib.pyplot as plt
        plt.close(fig)
        return path
    assert figs.three_sigma_label("report") != figs.three_sigma_label("physical")
    monkeypatch.setattr(figs, "save", grab)
    rec = reconstruct.reconstruct(simulate.simulate(seed=0))
    figs.reconstruction_figures(rec, None, tmp_path)
    env = texts["state_uncertainty.png"]
    assert "3 sqrt(P)" in env and "report convention" in env and "3 sigma" not in env


# --- simulate, Monte Carlo ----------------------------------------------------------------
def test_simulate_refuses_what_reconstruct_would_reject(tmp_path, capsys):
    rc, _, err = _cli(["simulate", "--malfunction", "17:1e6", "--out", str(tmp_path / "f.h5")], capsys)
    assert rc == 2 and len(err) == 1 and "20 g" in err[0] and "malfunction 17" in err[0], err
    assert not (tmp_path / "f.h5").exists()


def test_montecarlo_counts_only_estimation_failures(monkeypatch):
    cfg = montecarlo.MonteCarloConfig()

    def fails(exc):
        def f(*a, **k):
            raise exc
        return f
    monkeypatch.setattr(reconstruct, "reconstruct", fails(ConvergenceError("did not converge")))
    r = montecarlo.run_one(1000, cfg)
    assert r["converged"] is False and r["error"].startswith("ConvergenceError")
    monkeypatch.setattr(reconstruct, "reconstruct", fails(ZeroDivisionError("a bug")))
    with pytest.raises(ZeroDivisionError):
        montecarlo.run_one(1000, cfg)


def test_statistics_state_what_they_exclude():
    ok = montecarlo.run_one(1000, montecarlo.MonteCarloConfig())
    runs = {1000: ok, 1001: {"seed": 1001, "converged": False, "error": "ConvergenceError: x", "seconds": 1.0},
            1002: {"seed": 1002, "converged": False, "error": "EditingError: y", "seconds": 1.0}}
    st = montecarlo.statistics(runs)
    assert st["excluded"]["count"] == 2 and st["excluded"]["seeds"] == [1001, 1002]
    assert st["excluded"]["reasons"] == {"ConvergenceError": 1, "EditingError": 1}
    assert "left out" in st["excluded"]["rule"]
    assert np.isfinite(st["nees_trajectory_mean"])


def test_read_runs_without_config_is_input_error(tmp_path, capsys):
    p = tmp_path / "mc.h5"
    montecarlo._write(p, montecarlo.MonteCarloConfig(), {})
    with h5py.File(p, "a") as f:
        del f.attrs["config_json"]
    with pytest.raises(InputError, match="config_json"):
        montecarlo.read_runs(p)
    rc, _, err = _cli(["montecarlo", "--runs", "1", "--out", str(p)], capsys)
    assert rc == 2 and len(err) == 1 and "config_json" in err[0]


def test_robust_help_says_what_it_does():
    from pfep_graph.cli import build_parser
    import argparse
    subs = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for cmd in ("montecarlo", "reconstruct"):
        act = next(a for a in subs.choices[cmd]._actions if "--robust" in a.option_strings)
        assert act.help and "Huber" in act.help


def test_ctrl_c_in_montecarlo_is_one_line(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "pfep_graph", "montecarlo", "--runs", "400", "--out",
                          str(tmp_path / "mc.h5")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, env=env)
    t0 = time.monotonic()
    line = ""
    while "Monte Carlo" not in line and time.monotonic() - t0 < 120:   # the workers run flights
        line = p.stderr.readline()
    time.sleep(1.0)
    os.killpg(p.pid, signal.SIGINT)        # as a terminal's Ctrl-C: the whole process group
    try:
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    lines = [ln for ln in err.splitlines() if ln.strip() and "Monte Carlo " not in ln and not ln.startswith("[")]
    assert p.returncode == 130, err[-2000:]
    assert "Traceback" not in err and len(lines) == 1 and "interrupted" in lines[0], err[-2000:]


def test_montecarlo_refuses_flights_simulate_refuses(tmp_path, capsys):
    rc, _, err = _cli(["montecarlo", "--runs", "1", "--malfunction", "17:1e6", "--out", str(tmp_path / "mc.h5"),
                       "--workers", "1"], capsys)
    assert rc == 2 and len(err) == 1 and "20 g" in err[0], err
