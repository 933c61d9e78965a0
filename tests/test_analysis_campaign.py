"""`antx-offboard analyze campaign`: closed-loop flights over perturbed plants and wind seeds.

Pure part (antx_offboard.analysis.campaign): the cases are reproducible by seed; a case flown
by run_case is the building block's flight (fly_in_process) on the draw the case names; with
zero mismatch and no wind every sample is the same flight; summarize counts and percentiles
pinned by hand. Shell (commands/analyze_campaign): local processes and a Dask LocalCluster give
the same summary for the same seed; the JSON keys; one-line errors for bad input.
A few short doublet_w flights in all (about 0.5 s each).
"""

from __future__ import annotations

import json
import socket
from dataclasses import replace

import numpy as np
import pytest

from antx_offboard.analysis.campaign import campaign_cases, run_case, summarize, to_markdown
from antx_offboard.cli import build_parser, main
from antx_offboard.commands import analyze, analyze_campaign
from antx_offboard.commands.analyze_campaign import execute
from antx_offboard.files import load_config, load_experiment, load_model
from antx_offboard.paths import default_model_path
from antx_offboard.supervisor.inprocess import fly_in_process

EXP = "doublet_w"


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def model():
    return load_model(default_model_path())


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --------------------------------------------------------------------------- cases


def test_cases_are_reproducible_by_seed_and_share_draws_across_experiments():
    a = campaign_cases(["doublet_u", "doublet_w"], samples=3, wind_seeds=2, wind_m_s=4.0, seed=5)
    b = campaign_cases(["doublet_u", "doublet_w"], samples=3, wind_seeds=2, wind_m_s=4.0, seed=5)
    c = campaign_cases(["doublet_u", "doublet_w"], samples=3, wind_seeds=2, wind_m_s=4.0, seed=6)
    assert a == b and a != c
    assert len(a) == 2 * 3 * 2 and [x.index for x in a] == list(range(12))
    # every (sample, wind seed) pair once per experiment, the same draws for both experiments
    u = [(x.sample, x.mismatch_seed, x.wind_seed, x.wind_from_deg) for x in a if x.experiment == "doublet_u"]
    w = [(x.sample, x.mismatch_seed, x.wind_seed, x.wind_from_deg) for x in a if x.experiment == "doublet_w"]
    assert u == w and len(set(u)) == 6
    assert len({x.mismatch_seed for x in a}) == 3 and len({x.wind_seed for x in a}) == 2
    assert all(0.0 <= x.wind_from_deg < 360.0 and x.wind_m_s == 4.0 for x in a)


@pytest.mark.parametrize("kwargs", [{"vehicle": "x500"}, {"samples": 0}, {"wind_seeds": 0},
                                    {"wind_m_s": -1.0}, {"sigma_scale": float("nan")}])
def test_cases_reject_bad_input(kwargs):
    with pytest.raises(ValueError):
        campaign_cases([EXP], **kwargs)


# --------------------------------------------------------------------------- one case


def test_a_case_is_the_building_blocks_flight_on_its_draw(cfg, model):
    # GIVEN a case with mismatch and wind; WHEN run_case flies it
    (case,) = campaign_cases([EXP], samples=1, wind_m_s=3.0, seed=2)
    r = run_case(case, cfg, model, {EXP: load_experiment(EXP)})
    # THEN it is fly_in_process on Model.perturbed(default_rng(mismatch_seed)) with its wind seed
    truth = model.perturbed(np.random.default_rng(case.mismatch_seed), 1.0)
    ref = fly_in_process(cfg, model, load_experiment(EXP), truth=truth, seed=case.wind_seed,
                         wind_m_s=3.0, wind_from_deg=case.wind_from_deg)
    assert r["outcome"] == ref.outcome.value == "completed" and r["completed"] and not r["trip"]
    assert r["max_tilt_deg"] == pytest.approx(ref.max_tilt_deg, abs=0)
    assert r["tracking"]["w"]["rms_error"] == pytest.approx(ref.tracking["w"]["rms_error"], abs=0)
    assert r["events"] == [e.kind for e in ref.events]
    json.dumps(r, allow_nan=False)       # plain JSON, no numpy scalars, no NaN


def test_zero_mismatch_and_no_wind_gives_identical_flights(cfg, model):
    cases = campaign_cases([EXP], samples=3, wind_seeds=1, wind_m_s=0.0, sigma_scale=0.0, seed=9)
    rs = execute(cases, cfg, model, workers=1, progress=False)
    strip = [{k: v for k, v in r.items() if k not in ("index", "sample")} for r in rs]
    assert strip[0] == strip[1] == strip[2]
    s = summarize(rs)[EXP]
    assert s["runs"] == 3 and s["fraction_completed"] == 1.0
    ov = s["tracking"]["w"]["overshoot_pct"]
    assert ov["p50"] == ov["p95"] == ov["max"] == rs[0]["tracking"]["w"]["overshoot_pct"]


# --------------------------------------------------------------------------- summarize


def _res(i, exp, outcome, tilt, ov, events=()):
    return {"index": i, "experiment": exp, "outcome": outcome, "trip": "loss_of_control" in events,
            "max_tilt_deg": tilt, "events": ["takeover", *events],
            "tracking": {} if ov is None else {"u": {"rms_error": 0.1, "overshoot_pct": ov,
                                                     "rise_time_s": None}}}


def test_summarize_counts_and_percentiles_by_hand():
    rs = [_res(3, "a", "completed", 4.0, 3.0), _res(0, "a", "completed", 2.0, 1.0),
          _res(2, "a", "unstable", 25.0, None, ("loss_of_control",)),
          _res(1, "a", "completed", 3.0, 2.0), _res(4, "a", "completed", 1.0, 4.0),
          _res(5, "b", "aborted", 9.0, None, ("soft_limit",))]
    s = summarize(reversed(rs))           # order of arrival does not matter
    a = s["a"]
    assert a["runs"] == 5 and a["outcomes"] == {"completed": 4, "unstable": 1}
    assert a["fraction_completed"] == 0.8 and a["worst_max_tilt_deg"] == 25.0
    assert a["loss_of_control"] == 1 and a["trips"] == 1 and a["errors"] == 0
    assert a["safety_events"] == {"loss_of_control": 1}
    # overshoot over the 4 flights that define it, [1, 2, 3, 4]: p50 = 2.5, p95 = 3 + 0.85 = 3.85
    assert a["tracking"]["u"]["overshoot_pct"] == {"p50": 2.5, "p95": pytest.approx(3.85), "max": 4.0}
    assert a["tracking"]["u"]["rise_time_s"] == {"p50": None, "p95": None, "max": None}
    assert s["b"]["fraction_completed"] == 0.0 and s["b"]["tracking"] == {}
    md = to_markdown(s, {"vehicle": "antx"})
    assert "| a | 5 | 80.0% |" in md and "| b | 1 | 0.0% |" in md


# --------------------------------------------------------------------------- executors, CLI


def test_local_processes_and_a_dask_cluster_give_the_same_summary(cfg, model, capsys):
    from distributed import LocalCluster

    # GIVEN 4 flights with mismatch and wind; local: 2 processes through the API
    cases = campaign_cases([EXP], samples=2, wind_seeds=2, wind_m_s=2.0, seed=4)
    local = execute(cases, cfg, model, workers=2, progress=False)
    # WHEN the same campaign runs on a Dask LocalCluster through the CLI
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        rc = main(["analyze", "campaign", "--experiments", EXP, "--samples", "2",
                   "--wind-seeds", "2", "--wind", "2", "--seed", "4",
                   "--scheduler", cluster.scheduler_address, "--json"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    # THEN the JSON has the keys, and the same cases and summary as the local run
    assert {"cases", "summary", "scheduler", "wall_s"} <= set(report) and "workers" not in report
    assert report["scheduler"] == cluster.scheduler_address and report["wall_s"] > 0
    assert report["cases"] == json.loads(json.dumps(local))
    assert report["summary"] == json.loads(json.dumps(summarize(local)))
    assert report["summary"][EXP]["runs"] == 4


def test_cli_json_keys_and_out_files_on_local_processes(tmp_path, capsys):
    rc = main(["analyze", "campaign", "--experiments", EXP, "--samples", "1", "--workers", "1",
               "--sigma-scale", "0", "--json", "--out", str(tmp_path)])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) == {"setup", "cases", "summary", "workers", "wall_s"}
    assert report["workers"] == 1 and len(report["cases"]) == 1
    assert set(report["summary"][EXP]) >= {"runs", "outcomes", "fraction_completed",
                                           "worst_max_tilt_deg", "loss_of_control", "tracking"}
    assert json.loads((tmp_path / "campaign.json").read_text())["summary"] == report["summary"]
    assert "| doublet_w | 1 | 100.0% |" in (tmp_path / "campaign.md").read_text()


def test_analyze_without_campaign_is_the_linear_analysis_unchanged():
    p = build_parser()
    a = p.parse_args(["analyze", "--samples", "10", "--json"])
    assert a.func is analyze._run and a.samples == 10 and a.analyze_command is None
    c = p.parse_args(["analyze", "campaign", "--samples", "3"])
    assert c.func is analyze_campaign._run and c.samples == 3


@pytest.mark.parametrize("argv, needle", [
    (["--experiments", "dublet_w"], "unknown experiment 'dublet_w' (known: dir_prbs, doublet_u"),
    (["--scheduler", "nonsense"], "--scheduler 'nonsense': bad address"),
    (["--scheduler", "foo://1.2.3.4:1"], "--scheduler 'foo://1.2.3.4:1': bad address"),
    (["--scheduler", "tcp://127.0.0.1:PORT"], "cannot connect"),
    (["--model", "/nonexistent/m.yaml"], "/nonexistent/m.yaml"),
])
def test_bad_input_is_one_line_and_non_zero(argv, needle, capsys):
    argv = [a.replace("PORT", str(_free_port())) for a in argv]
    rc = main(["analyze", "campaign", "--samples", "1", *argv])
    err = capsys.readouterr().err
    assert rc != 0 and needle in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("arg", [["--samples", "0"], ["--wind", "-2"], ["--workers", "x"]])
def test_bad_numbers_are_argparse_one_liners(arg, capsys):
    with pytest.raises(SystemExit) as e:
        main(["analyze", "campaign", *arg])
    err = capsys.readouterr().err
    assert e.value.code == 2 and len(err.strip().splitlines()) == 1, err


def test_sih_quadx_cases_draw_the_quadx_physics(cfg):
    # the NDI with the sih_quadx model on PX4 SIH's quad, 5 % mass/inertia/thrust mismatch
    sih = load_model(default_model_path().parent / "sih_quadx.yaml")
    (case,) = campaign_cases([EXP], vehicle="sih_quadx", samples=1, seed=1)
    r = run_case(case, cfg, sih, {EXP: load_experiment(EXP)})
    from antx_offboard.sim import QuadXParams

    q = QuadXParams().perturbed(np.random.default_rng(case.mismatch_seed), 1.0)
    ref = fly_in_process(cfg, sih, load_experiment(EXP), vehicle="sih_quadx", quadx=q,
                         seed=case.wind_seed)
    assert r["vehicle"] == "sih_quadx" and r["outcome"] == ref.outcome.value
    assert r["max_tilt_deg"] == pytest.approx(ref.max_tilt_deg, abs=0)
    assert replace(case, sigma_scale=0.0) != case


def test_a_flight_that_raises_is_an_error_result_not_a_crash(cfg, model):
    (case,) = campaign_cases(["no_such_experiment"], samples=1)
    r = run_case(case, cfg, model, {EXP: load_experiment(EXP)})
    assert r["outcome"] == "error" and "no_such_experiment" in r["error"]
    s = summarize([r])["no_such_experiment"]
    assert s["errors"] == 1 and s["fraction_completed"] == 0.0 and s["worst_max_tilt_deg"] is None
