"""Missions (issue 11 items 1, 3, 4, 5): strict mission files, tr-da1569 as the default with its
Appendix A codes as aliases, gnss-ascent with filter = graph, the information form against
the filter and against re-runs, equivalent observations with neglected parameters against
dense linear algebra, and the commands that take --mission.

Tolerances: 1e-9 relative for filter against graph and for the dense information form
against the filter (the agreement the docs claim); 1e-9 for leave-one-out against a re-run;
1e-9 for equivalent observations against the dense consider covariance.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pfep_graph import cli
from pfep_graph.analysis import mission_report
from pfep_graph.data import load_stations
from pfep_graph.errors import CaseError, MissionError
from pfep_graph.estimation import graph, information, linearize, sequential
from pfep_graph.model.cases import get_case, load_case_file
from pfep_graph.model.mission import bundled_path, get_mission, load_mission_file

TOL = 1e-9


def _rel(a, b):
    sa, sb = np.sqrt(np.diag(a)), np.sqrt(np.diag(b))
    ok = sb > 0
    return float(np.max(np.abs(sa[ok] / sb[ok] - 1.0)))


def _corr(p):
    s = np.sqrt(np.diag(p))
    s = np.where(s > 0, s, 1.0)
    return p / np.outer(s, s)


@pytest.fixture(scope="module")
def gnss():
    m = get_mission("gnss-ascent")
    case = replace(get_case(None, mission=m), output_times_s=(150.0, 300.0))
    return m, case, linearize.build(case, m.nominal())


# --- the report's mission -----------------------------------------------------------------
def test_tr_da1569_is_the_default_and_keeps_table_5_2_bit_for_bit():
    m = get_mission()
    assert m.name == "tr-da1569" and get_case("nominal").mission == "tr-da1569"
    table = load_stations()
    assert [s.number for s in m.stations] == [s.number for s in table] == list(range(1, 10))
    for s, t in zip(m.stations, table):
        for kind, attr in (("range", "random_range_m"), ("azimuth", "random_az_rad"),
                           ("elevation", "random_el_rad")):
            assert s.random_sigma(kind) == getattr(t, attr)
        for et in (1, 3, 4, 7, 8, 9, 10):
            assert s.bias_sigma(et) == t.bias_sigma(et)
        assert (s.lat_rad, s.lon_rad, s.h_m, s.max_range_m, s.label) == \
            (t.lat_rad, t.lon_rad, t.h_m, t.max_range_m, t.label)


def test_appendix_a_codes_are_aliases_of_station_id_and_kind():
    ls = linearize.build(get_case("nominal"), get_mission().nominal())
    par = ls.tracking[ls.param_index(308) - ls.n_guidance]
    assert par.key == ("PAT-FPQ6", "longitude") and par.id == 308
    assert {p.key[0] for p in ls.tracking} <= {s.id for s in get_mission().stations}


# --- strict mission files -------------------------------------------------------------------
def _user_mission(tmp_path, text_edit=None, name=None):
    """A copy of gnss-ascent under another name (one per test: a process remembers a mission
    by its name) with its own stations' ids."""
    name = name or f"t-{tmp_path.name}"
    src = bundled_path("gnss-ascent").read_text(encoding="utf-8")
    nom = (bundled_path("gnss-ascent").parent / "gnss_ascent_nominal.h5").resolve()
    text = (src.replace('name = "gnss-ascent"', f'name = "{name}"')
            .replace('nominal = "gnss_ascent_nominal.h5"', f'nominal = "{nom}"')
            .replace("AND-CBAND", "XYZ-RADAR1").replace("AND-EOTS", "XYZ-OPT1"))
    if text_edit:
        text = text_edit(text)
    p = tmp_path / f"{name}.toml"
    p.write_text(text, encoding="utf-8")
    return p


BAD = [
    (lambda t: t + "\n[extra]\nx = 1\n", ("unknown top-level key", "extra")),
    (lambda t: t.replace("azimuth_deg = 338.6", "azimuth_deg = 338.7"),
     ("[launch] azimuth_deg", "differs")),
    (lambda t: t.replace("latitude_deg = 69.2961", "latitude_deg = 99.0"),
     ("[network.station XYZ-RADAR1] latitude_deg", "<= 90")),
    (lambda t: t.replace("random_sigma = 9.0", "random_sigma = -9.0"),
     ("network.station XYZ-RADAR1.observables.range", "random_sigma", "> 0")),
    (lambda t: t.replace("observables.range =", "observables.doppler ="),
     ("[network.station XYZ-RADAR1] observables.doppler", "unknown observable")),
    (lambda t: t.replace('id = "XYZ-OPT1"', 'id = "XYZ-RADAR1"'), ("[network] station", "twice")),
    (lambda t: t.replace("acc_bias_x = 3e-3", "acc_bias_q = 3e-3"),
     ("[platform] sigma.acc_bias_q", "source name")),
    (lambda t: t.replace('sigma_convention = "physical"', 'sigma_convention = "loose"'),
     ("[platform] sigma_convention", "physical")),
    (lambda t: t.replace("clock_sigma_s = 0.0", "clock_sigma_s = 1e-3"),
     ("[network.station XYZ-RADAR1] clock_sigma_s", "range_rate")),
    (lambda t: t.replace("max_range_m = 3.0e6", "max_range = 3.0e6"),
     ("[network.station #1]", "unknown key", "max_range")),
    (lambda t: t.replace('nominal = "', 'nominal = "/no/such/dir/'), ("[trajectory] nominal", "not found")),
]


@pytest.mark.parametrize("edit,words", BAD, ids=[w[0] for _, w in BAD])
def test_bad_mission_file_names_file_table_and_key(tmp_path, capsys, edit, words):
    p = _user_mission(tmp_path, edit)
    with pytest.raises(MissionError) as exc:
        load_mission_file(p)
    msg = str(exc.value)
    assert msg.startswith(str(p)), msg
    for w in words:
        assert w in msg, (w, msg)
    # the command line: exit 2, one line naming the file
    assert cli.main(["filter", "--mission", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(p) in err[0]


def test_unknown_mission_name_is_exit_2(capsys):
    assert cli.main(["filter", "--mission", "no-such-mission"]) == 2
    assert "unknown mission 'no-such-mission'" in capsys.readouterr().err


def test_report_case_is_refused_on_another_mission():
    with pytest.raises(CaseError, match="'nominal' is a case of mission 'tr-da1569'"):
        get_case("nominal", mission="gnss-ascent")


def test_user_stations_run_a_covariance_study(tmp_path, capsys):
    """A mission file with station ids no bundled mission has: its case, by id in a case file."""
    p = _user_mission(tmp_path)
    m = get_mission(str(p))
    assert [s.id for s in m.stations] == ["XYZ-RADAR1", "XYZ-OPT1"]
    cf = tmp_path / "cases.toml"
    cf.write_text(f'[case.radar_only]\nbase = "{m.name}"\nstations = ["XYZ-RADAR1"]\n'
                  'tracking = [1001, 1002, 1003, 1004, 1007, 1008, 1009]\n'
                  'observables = ["range", "range_rate", "azimuth", "elevation"]\n'
                  'guidance_sigma = { acc_bias_x = 1e-2 }\n', encoding="utf-8")
    c = load_case_file(cf, m)["radar_only"]
    assert c.stations == (10,) and dict(c.guidance_sigma)[10] == 1e-2
    ls = linearize.build(c, m.nominal())
    assert set(ls.obs_station.tolist()) == {10}
    # the per-source sigma (3-sigma, physical convention) replaces the mission's
    assert ls.params[ls.param_index(10)].sigma == pytest.approx(1e-2 / 3, rel=1e-15)
    assert cli.main(["filter", "--mission", str(p), "--case", "radar_only", "--case-file",
                     str(cf), "-q"]) == 0
    assert "case radar_only" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(f'[case.x]\nbase = "{m.name}"\nstations = ["AND-CBAND"]\n', encoding="utf-8")
    with pytest.raises(CaseError, match="no station 'AND-CBAND'"):
        load_case_file(bad, m)


# --- gnss-ascent: the two estimators --------------------------------------------------------
def test_gnss_ascent_filter_equals_graph_at_end_and_output_times(gnss):
    m, case, ls = gnss
    assert {"range", "range_rate", "azimuth", "elevation"} <= set(ls.obs_kind)
    outs = [ls.epoch_index(t) for t in case.output_times_s]
    res = sequential.run(ls, output_epochs=outs)
    sol = graph.solve_covariance(ls)
    pf, pg = res.p_final, sol.full_covariance()
    assert _rel(pg, pf) < TOL
    assert np.max(np.abs(_corr(pg) - _corr(pf))) < TOL
    filt = sol.filtered_history(output_epochs=outs)
    for j in outs:
        assert _rel(filt.p_full[j], res.p_full[j]) < TOL
        assert np.max(np.abs(_corr(filt.p_full[j]) - _corr(res.p_full[j]))) < TOL


# --- the information form -------------------------------------------------------------------
def test_dense_information_form_equals_the_filter(gnss):
    _, _, ls = gnss
    pf = sequential.run(ls).p_final
    pd = information.build(ls).full_covariance()
    assert _rel(pd, pf) < TOL
    assert np.max(np.abs(_corr(pd) - _corr(pf))) < TOL


def test_shares_are_a_partition_of_the_information(gnss):
    _, _, ls = gnss
    form = information.build(ls)
    sh = information.shares(form)
    assert np.all(sh >= 0)
    p = form.covariance()
    col = sh.sum(axis=0)
    informed = col > 0
    assert np.allclose(col[informed], 1.0, atol=1e-12)
    # a component the data do not inform has no shares (not noise / noise): gnss-ascent's
    # accelerometer scale factors 7, 8, 9 keep their prior (separability: unobservable)
    uninformed = {form.names[i] for i in np.flatnonzero(~informed)}
    assert {"7", "8", "9"} <= uninformed, uninformed
    data_part = sum(np.diag(p @ form.group_info(k) @ p) for k in range(len(form.groups))) / np.diag(p)
    assert np.all(data_part[~informed] < information.NO_INFORMATION)
    assert np.all(data_part[informed] >= information.NO_INFORMATION)
    # the exact identity behind them: P = P Lam0 P + sum_k P J_k P
    p = form.covariance()
    total = p @ np.diag(form.lam0) @ p + sum(p @ form.group_info(k) @ p for k in range(len(form.groups)))
    assert np.max(np.abs(np.diag(total) / np.diag(p) - 1)) < 1e-9


def test_leave_one_out_equals_rerunning_without_the_station(gnss):
    """Remove the optical tracker, or keep only the radar's range: the information form's
    answer against the filter re-run on a case without those observations."""
    m, case, ls = gnss
    form = information.build(ls, mission_report.tracker_id(m))
    groups = form.groups
    keep = [i for i, g in enumerate(groups) if g[0] != "AND-EOTS"]
    rerun = sequential.run(linearize.build(replace(case, stations=(10,)), m.nominal())).p_final
    assert _rel(form.full_covariance(keep), rerun) < TOL
    keep = [i for i, g in enumerate(groups) if g[1] == "range"]
    rerun = sequential.run(linearize.build(replace(case, observables=("range",)), m.nominal())).p_final
    n = rerun.shape[0]      # without GNSS fixes the receiver's biases (last) leave the state
    assert _rel(form.full_covariance(keep)[:n, :n], rerun) < TOL


def test_equivalent_observations_with_neglected_sources_against_dense_algebra():
    """The case of issue 11: neglected sources in the case. The update on P_T alone (the old
    one) is off; the exact one equals the dense consider covariance of the case with the
    source's prior variance times k, for estimated and for neglected sources."""
    nom = get_mission().nominal()
    case = replace(get_case("nominal"), name="neg", guidance_neglected=(2, 4),
                   tracking_neglected=(407, 408, 507, 508))
    ls = linearize.build(case, nom)
    pf = sequential.run(ls).p_final
    assert _rel(information.consider_covariance(ls), pf) < TOL
    neg = sequential.neglected_indices(ls)
    for src, k in ((17, 0.1), (17, 10.0), (2, 0.1), (301, 10.0)):
        i = 6 + ls.param_index(src)
        par = ls.params[i - 6]
        p_k = sequential.equivalent_observation(pf, i, par.sigma**2, k, neg)
        if par.kind == "guidance":
            from pfep_graph.data import source_by_key
            c_k = replace(case, guidance_sigma=((src, source_by_key(src).sigma * np.sqrt(k)),))
        else:
            c_k = replace(case, tracking_sigma=((src, par.sigma * np.sqrt(k)),))
        dense = information.consider_covariance(linearize.build(c_k, nom))
        assert _rel(p_k, dense) < TOL, (src, k)
    # the plain rank-one update on P_T is what the issue found off (0.6 % at k = 0.1 there)
    i = 6 + ls.param_index(17)
    old = sequential.equivalent_observation(pf, i, ls.params[i - 6].sigma**2, 0.1)
    c_k = replace(case, guidance_sigma=((17, 0.174e-3 * np.sqrt(0.1)),))
    assert _rel(old, information.consider_covariance(linearize.build(c_k, nom))) > 1e-3


# --- the command line -----------------------------------------------------------------------
def test_missions_command_lists_the_bundled(capsys):
    assert cli.main(["missions"]) == 0
    out = capsys.readouterr().out
    assert "tr-da1569:" in out and "gnss-ascent:" in out and "AND-CBAND" in out


def test_run_gnss_ascent_writes_the_sections_and_the_mission(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["run", "--mission", "gnss-ascent", "--out", str(out), "-q"]) == 0
    s = json.loads((out / "summary.json").read_text())
    for sec in ("trajectory", "budget", "filter", "graph", "reconstruction", "mission"):
        assert sec in s, sec
    assert s["graph"]["max_rel_sigma_diff_vs_filter"] <= TOL
    assert s["graph"]["max_abs_corr_diff_vs_filter"] <= TOL
    mis = s["mission"]
    assert mis["name"] == "gnss-ascent"
    assert mis["stations"] == ["AND-CBAND", "AND-EOTS", "ELN-GNSS"]
    assert mis["observables"] == ["range", "range_rate", "azimuth", "elevation", "gnss_position",
                                  "gnss_velocity"]
    assert s["reconstruction"]["converged"]
    scen = {r["scenario"]: r for r in mis["leave_one_out"]}
    assert scen["all tracking"]["rmsp_end_m"] == pytest.approx(s["filter"]["rmsp_end_m"], rel=TOL)
    assert scen["no tracking"]["rmsp_end_m"] == pytest.approx(s["budget"]["rmsp_end_m"], rel=TOL)
    assert scen["radar alone"]["rmsp_end_m"] > scen["GNSS and radar"]["rmsp_end_m"] >= \
        scen["all tracking"]["rmsp_end_m"]
    assert scen["GNSS alone"]["rmsp_end_m"] > scen["GNSS and radar"]["rmsp_end_m"]
    for src, by in mis["information_share"].items():
        assert sum(by.values()) == pytest.approx(1.0, abs=1e-9) or sum(by.values()) == 0.0
    assert (out / "mission_information.md").is_file() and (out / "report.html").is_file()


def test_sweep_command_both_estimators_and_rerun(tmp_path, capsys):
    cf = tmp_path / "neg.toml"
    cf.write_text('[case.neg]\nbase = "nominal"\nguidance_neglected = [2, 4]\n'
                  'tracking_neglected = "location"\n', encoding="utf-8")
    assert cli.main(["sweep", "--case", "neg", "--case-file", str(cf), "--source", "17",
                     "--k", "0.1,1,10", "--out", str(tmp_path), "-q"]) == 0
    rows = (tmp_path / "sweep_neg_17.csv").read_text().splitlines()
    assert len(rows) == 4 and (tmp_path / "sweep_neg_17.png").is_file()
    for line in rows[1:]:
        v = dict(zip(rows[0].split(","), line.split(",")))
        f, g, r = (float(v[k]) for k in ("rmsp_filter_m", "rmsp_graph_m", "rmsp_rerun_m"))
        assert abs(f / r - 1) < TOL and abs(g / r - 1) < TOL
        assert float(v["max_rel_sigma_diff_vs_rerun"]) < TOL
    assert cli.main(["sweep", "--source", "17", "--k", "0,1", "--out", str(tmp_path)]) == 2
    assert "--k" in capsys.readouterr().err
    # an empty element is a typo, not "skip": refused, nothing run
    assert cli.main(["sweep", "--source", "17", "--k", "1,,2", "--out", str(tmp_path / "e")]) == 2
    assert "--k" in capsys.readouterr().err and not (tmp_path / "e").exists()


def test_covariance_commands_take_mission(tmp_path, capsys):
    for argv in (["filter"], ["compare"], ["marginals", "--source", "10"],
                 ["linearize", "--out", str(tmp_path / "l.h5")], ["cases"]):
        assert cli.main(argv + ["--mission", "gnss-ascent", "-q"]) == 0, argv
    out = capsys.readouterr().out
    assert "gnss-ascent" in out


def test_bundled_mission_file_by_path_is_the_bundled_mission(tmp_path):
    p = tmp_path / "gnss-ascent.toml"
    shutil.copy(bundled_path("gnss-ascent"), p)
    nom = (bundled_path("gnss-ascent").parent / "gnss_ascent_nominal.h5").resolve()
    p.write_text(p.read_text().replace('nominal = "gnss_ascent_nominal.h5"', f'nominal = "{nom}"'))
    assert get_mission(str(p)) == get_mission("gnss-ascent")
    p.write_text(p.read_text().replace("random_sigma = 9.0", "random_sigma = 8.0"))
    get_mission.__globals__["_REGISTRY"].pop(str(p), None)
    with pytest.raises(MissionError, match="already the name of"):
        get_mission(str(p))
    assert Path(get_mission("gnss-ascent").nominal_path).is_file()


def test_reference_trajectory_from_a_flights_telemetry(tmp_path, capsys):
    """[trajectory] flight = FILE: the trajectory the flight's telemetry implies from the pad.
    On the nominal's own telemetry it is the nominal (defined the same way, docs/design.md,
    "Nominal ascent"); on a simulated flight it is that flight's telemetry-implied track, whose
    distance from the nominal is the flight's dispersion (km), not zero."""
    from pfep_graph.data import nominal
    nom = nominal.load()
    again = nominal.from_telemetry(nom.frame, nom.telemetry)
    assert np.max(np.abs(again.x_li - nom.x_li)) < 1e-6
    assert np.max(np.abs(again.alt_m - nom.alt_m)) < 1e-6
    fl = tmp_path / "fl.h5"
    assert cli.main(["simulate", "--seed", "3", "--out", str(fl), "-q"]) == 0
    text = ('[mission]\nname = "t-from-flight"\n[launch]\nlatitude_deg = 28.6082888\n'
            'longitude_deg = -80.604114\nazimuth_deg = 91.503\n[trajectory]\nflight = "fl.h5"\n'
            '[platform]\nsources = [1, 2, 10, 17]\n[[network.station]]\nid = "CAPE-R"\n'
            'latitude_deg = 28.48\nlongitude_deg = -80.58\nmax_range_m = 5e6\n'
            'observables.range = { random_sigma = 10.0, bias_sigma = 20.0 }\n'
            'observables.range_rate = { random_sigma = 0.1 }\n')
    p = tmp_path / "m.toml"
    p.write_text(text, encoding="utf-8")
    m = get_mission(str(p))
    ref = m.nominal()
    d = np.max(np.linalg.norm(ref.r_li_m - nom.r_li_m, axis=1))
    assert 10.0 < d < 1e5, d
    ls = linearize.build(get_case(None, mission=m), ref)
    res = sequential.run(ls)
    assert _rel(graph.solve_covariance(ls).full_covariance(), res.p_final) < TOL
    both = tmp_path / "both.toml"
    both.write_text(text.replace('flight = "fl.h5"', 'flight = "fl.h5"\nnominal = "x.h5"')
                    .replace("t-from-flight", "t-both"), encoding="utf-8")
    with pytest.raises(MissionError, match=r"\[trajectory\]: give one of nominal"):
        load_mission_file(both)


# --- GNSS and flights of a mission ----------------------------------------------------------
def test_gnss_alone_radar_alone_both_equal_reruns(gnss):
    """gnss-ascent's leave-one-out rows 'GNSS alone', 'radar alone' and 'GNSS and radar'
    against the filter re-run on cases with only those observations."""
    m, case, ls = gnss
    assert {"gnss_position", "gnss_velocity"} <= set(ls.obs_kind)
    form = information.build(ls, mission_report.tracker_id(m))
    scen = dict(mission_report.scenarios(m, form))
    nom = m.nominal()
    reruns = {
        "GNSS alone": replace(case, stations=(), observables=("gnss_position", "gnss_velocity")),
        "radar alone": replace(case, stations=(10,),
                               observables=("range", "range_rate", "azimuth", "elevation")),
        "GNSS and radar": replace(case, stations=(10,)),
    }
    for name, c in reruns.items():
        p = sequential.run(linearize.build(c, nom)).p_final
        n = p.shape[0]      # without GNSS fixes the receiver's biases (last) leave the state
        assert _rel(form.full_covariance(scen[name])[:n, :n], p) < TOL, name
    rows = {r["scenario"]: r for r in mission_report.leave_one_out(m, form)}
    assert rows["GNSS and radar"]["rmsp_end_m"] < rows["radar alone"]["rmsp_end_m"]


def test_flight_with_own_station_ids_reconstructs_only_with_its_mission(tmp_path, capsys):
    """A flight whose stations no bundled mission has: reconstructed with the mission file that
    defines them; refused, naming the station, by the report's mission and by gnss-ascent."""
    p = _user_mission(tmp_path)
    fl = tmp_path / "f.h5"
    assert cli.main(["simulate", "--mission", str(p), "--seed", "2", "--out", str(fl), "-q"]) == 0
    from pfep_graph.data import flight
    f = flight.read_file(fl)
    assert set(f.station_ids.values()) == {"XYZ-RADAR1", "XYZ-OPT1"} and f.n_fixes > 0
    assert cli.main(["reconstruct", "--mission", str(p), str(fl), "--out", str(tmp_path / "r"),
                     "-q"]) == 0
    out = capsys.readouterr().out
    assert "converged" in out and "against the truth" in out
    for other in ([], ["--mission", "gnss-ascent"]):
        assert cli.main(["reconstruct", *other, str(fl), "--out", str(tmp_path / "r2"), "-q"]) == 2
        err = capsys.readouterr().err
        assert "the flight's station 'XYZ-" in err and "is not a tracker of mission" in err, err
    assert not (tmp_path / "r2").exists()
