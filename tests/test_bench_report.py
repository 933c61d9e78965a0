"""The benchmark harness's pure parts: ratios and verdicts of the headline, the lockstep figures
from a capture, the harness's and the pymavlink floor's options. No sockets, no clock.

Expected numbers are worked out by hand in the comments.
"""

from __future__ import annotations

import math

import pytest

from bench.pymavlink_floor import interval_us, parse, parse_connect
from bench.report import all_of, headline, ratio, ratios, table, verdict
from bench.run import QUICK_SKIP, client_rates, parse_args
from bench.tap import Capture, analyse_lockstep, window_done

OFFBOARD = 6 << 16          # PX4 custom_mode: main mode 6 in bits 16-23
MANUAL = 1 << 16


def test_ratio_and_verdict() -> None:
    assert ratio(0.3, 0.15) == pytest.approx(2.0)
    assert ratio(1, 4) == pytest.approx(0.25)
    for a, b in ((None, 1.0), (1.0, None), (1.0, 0.0), (math.nan, 1.0), (1.0, math.inf), ("1", 2.0)):
        assert ratio(a, b) is None
    assert verdict(9.9, "<=", 10.0) == "PASS"
    assert verdict(10.0, "<=", 10.0) == "PASS"
    assert verdict(10.0, "<", 10.0) == "MISS"
    assert verdict(15.0, ">=", 15.0) == "PASS"
    assert verdict(14.9, ">=", 15.0) == "MISS"
    assert verdict(None, "<", 1.0) == "-"
    assert verdict(math.nan, "<", 1.0) == "-"
    assert all_of("PASS", "PASS") == "PASS"
    assert all_of("PASS", "MISS") == "MISS"
    assert all_of("-", "MISS") == "MISS"
    assert all_of("PASS", "-") == "-"


def _results() -> dict:
    return {
        "machine": {"cpu": "x", "cores": 2, "memory_gb": 1.0, "os": "Linux", "python": "3.11"},
        "date": "d", "command": "python -m bench --quick",
        "closed_loop": [
            {"target_hz": 250.0, "cpu_pct": 8.0, "cpu_ms_per_tick": 0.32, "latency_ms_p50": 0.3,
             "latency_ms_p99": 0.45, "achieved_hz": 250.0, "deadline_miss_pct": 0.1, "background_cpu_pct": 3.0},
            {"target_hz": 500.0, "deadline_miss_pct": 1.5, "achieved_hz": 495.0, "cpu_pct": 16.0},
        ],
        "floor": [{"target_hz": 250.0, "cpu_pct": 4.0, "latency_ms_p50": 0.12, "latency_ms_p99": 0.3,
                   "achieved_hz": 250.0, "deadline_miss_pct": 0.0},
                  {"target_hz": 500.0, "deadline_miss_pct": 0.5, "achieved_hz": 500.0}],
        "mavsdk": [{"target_hz": 250.0, "cpu_pct": 20.0, "cpu_ms_per_tick": 0.8, "latency_ms_p50": 0.5,
                    "latency_ms_p99": 1.0, "achieved_hz": 250.0, "deadline_miss_pct": 0.2}],
        "lockstep": [{"target_hz": 1000.0, "achieved_hz": 995.0, "keep_up": 0.995, "unanswered_pct": 0.5,
                      "realtime_factor": 3.0}],
        "controller_step_us": {"per_stage": {"rates": {"p99": 41.0, "cpu_p99": 39.0, "controller_only_p99": 24.0}}},
        "long_sweep_lockstep": {"wall_s": 6.5, "flight_s": 106.0, "realtime_factor": 106.0 / 6.5},
        "emulator": {"cases": [{"rate_hz": 250.0, "ctrl_hz": 250.0, "rtf": 39.0, "sim_s": 10.0, "wall_s": 0.256}]},
    }


def test_headline_rows() -> None:
    rows = {h["figure"]: h for h in headline(_results())}
    cpu = rows["CPU at 250 Hz, daemon + log writer"]
    assert cpu["verdict"] == "PASS"                       # 8 % <= 10 %
    vs = rows["CPU at 250 Hz vs MAVSDK native, same run"]
    assert vs["ratio_value"] == pytest.approx(0.4)        # 8 / 20
    assert vs["verdict"] == "PASS" and vs["ratio"] == "0.40x MAVSDK"
    p50 = rows["latency p50 at 250 Hz vs the pymavlink floor"]
    assert p50["ratio_value"] == pytest.approx(2.5)       # 0.3 / 0.12 > 2
    assert p50["verdict"] == "MISS"
    assert rows["latency p99 at 250 Hz"]["verdict"] == "PASS"            # 0.45 <= 0.5
    m5 = rows["500 Hz real time: deadline misses"]
    assert m5["verdict"] == "MISS" and m5["ratio_value"] == pytest.approx(3.0)   # 1.5 % vs 0.5 %
    assert rows["1000 Hz in lockstep: the loop keeps up (vehicle time)"]["verdict"] == "PASS"
    tick = rows["control tick p99 (safety + sequencer + controller), rates stage"]
    assert tick["verdict"] == "MISS" and tick["ratio_value"] == pytest.approx(41.0 / 24.0)   # over the step
    assert rows["Controller.step p99, rates stage"]["verdict"] == "PASS"      # 24 < 25
    ls = rows["fly --experiment long_sweep --lockstep, end to end"]
    assert ls["verdict"] == "PASS"                        # 6.5 s <= 7 s and x16.3 >= x15
    assert rows["emulator alone, lockstep, physics 250 Hz / control 250 Hz"]["verdict"] == "MISS"   # x39


def test_headline_unmeasured_rows_are_dashes() -> None:
    res = {"machine": {}, "closed_loop": [{"target_hz": 250.0, "error": "never reached OFFBOARD"}]}
    for h in headline(res):
        assert h["verdict"] == "-", h["figure"]


def test_ratios_per_rate_and_table() -> None:
    res = _results()
    rt = ratios(res["closed_loop"], res["mavsdk"])
    (r250,) = rt["per_rate"]                              # MAVSDK flown at 250 Hz only
    assert r250["cpu"] == pytest.approx(0.4)
    assert r250["latency_p50"] == pytest.approx(0.6)      # 0.3 / 0.5
    assert r250["latency_p99"] == pytest.approx(0.45)
    res["ratios"] = {"mavsdk": rt, "floor": ratios(res["closed_loop"], res["floor"])}
    text = table(res)
    assert "| CPU at 250 Hz vs MAVSDK native, same run | <= 0.5x | 8.0 % (0.320 ms/tick) |" in text
    assert "| pymavlink floor | 250 |" in text
    assert "| antx (ours) | 1000 | 995.0 | 0.995 |" in text


def _capture(answer_every: int = 1) -> Capture:
    """1000 Hz samples in lockstep at x2 real time: sample k at wall 0.5 ms * k, vehicle 1 ms * k;
    each answered 0.1 ms later (every ``answer_every``-th); OFFBOARD from sample 1000 on."""
    cap = Capture()
    for k in range(10000):
        t = 1_000_000_000 + k * 500_000
        cap.attitude.append(t)
        cap.attitude_boot_ms.append(k)
        if k % answer_every == 0:
            cap.setpoints.append(t + 100_000)
        if k % 100 == 0:
            cap.heartbeats.append((t + 1, OFFBOARD if k >= 1000 else MANUAL))
    return cap


def test_analyse_lockstep_keeps_up() -> None:
    row = analyse_lockstep(_capture(), 1000.0, duration_s=4.0, skip_s=3.0)
    # OFFBOARD heartbeat just after sample 1000 -> first sample in OFFBOARD is 1001 (boot 1001 ms);
    # window boot 4001 .. 8001 ms: samples 4001..8001, 4000 intervals, 4 vehicle s, 2 wall s
    assert row["sim_s"] == pytest.approx(4.0)
    assert row["wall_s"] == pytest.approx(2.0)
    assert row["realtime_factor"] == pytest.approx(2.0)
    assert row["setpoints"] == 4000                      # answers to samples 4001..8000
    assert row["achieved_hz"] == pytest.approx(1000.0)
    assert row["keep_up"] == pytest.approx(1.0)
    assert row["unanswered_pct"] == pytest.approx(0.0)


def test_analyse_lockstep_half_answered() -> None:
    row = analyse_lockstep(_capture(answer_every=2), 1000.0, duration_s=4.0, skip_s=3.0)
    assert row["keep_up"] == pytest.approx(0.5)          # 2000 answers in 4 vehicle s
    assert row["unanswered_pct"] == pytest.approx(50.0)


def test_analyse_lockstep_no_offboard() -> None:
    cap = Capture(attitude=[1, 2], attitude_boot_ms=[1, 2], heartbeats=[(1, MANUAL)])
    assert analyse_lockstep(cap, 1000.0, 4.0)["error"] == "never reached OFFBOARD"


def test_window_done() -> None:
    cap = _capture()
    t_on = 1_000_000_000 + 1000 * 500_000 + 1
    assert not window_done(Capture(), 10**19, 4.0)
    # real time: OFFBOARD + 3 s + 4 s + 1.5 s margin
    assert not window_done(cap, t_on + 8_499_999_999, 4.0, 3.0)
    assert window_done(cap, t_on + 8_500_000_000, 4.0, 3.0)
    # lockstep: vehicle time; the last sample is boot 9999 ms >= 1001 + 8500
    assert window_done(cap, 0, 4.0, 3.0, lockstep=True)
    assert not window_done(cap, 0, 6.0, 3.0, lockstep=True)     # needs boot >= 1001 + 10500


def test_floor_options() -> None:
    assert parse_connect("udpin://0.0.0.0:14540") == ("0.0.0.0", 14540)
    assert parse_connect("udpin:127.0.0.1:5000") == ("127.0.0.1", 5000)
    for bad in ("tcp://h:1", "udpin://0.0.0.0", "udpin://h:x", "udpin://h:0", "udpin://:5"):
        with pytest.raises(ValueError, match="--connect"):
            parse_connect(bad)
    a = parse(["--connect", "udpin://0.0.0.0:1234", "--rate", "250", "--duration", "5", "--climb", "3"])
    assert (a.rate, a.duration, a.climb, a.altitude) == (250.0, 5.0, 3.0, 2.5)
    assert interval_us(250.0) == pytest.approx(4000.0)


@pytest.mark.parametrize("argv", [["--connect", "tcp://x:1"], ["--rate", "0"], ["--rate", "nan"],
                                  ["--climb", "-1"], ["--duration", "-2"]])
def test_floor_bad_options(argv: list[str], capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as e:
        parse(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("pymavlink_floor.py: error: --")


def test_harness_options() -> None:
    q = parse_args(["--quick"])
    assert (q.rates, q.lockstep_rates, q.duration, q.quiet_wait) == ([250.0, 500.0], [1000.0], 4.0, 5.0)
    assert QUICK_SKIP <= q.skip and "long_sweep" not in q.skip
    f = parse_args([])
    assert (f.rates, f.duration, f.quiet_wait, f.skip) == ([100.0, 250.0, 500.0, 1000.0], 8.0, 30.0, set())
    assert parse_args(["--quick", "--duration", "6", "--rates", "250"]).duration == 6.0
    assert client_rates("mavsdk", [250.0, 500.0], quick=True) == [250.0]
    assert client_rates("floor", [250.0, 500.0], quick=True) == [250.0, 500.0]
    assert client_rates("mavsdk", [250.0, 500.0], quick=False) == [250.0, 500.0]


@pytest.mark.parametrize("argv", [["--rates", "250,x"], ["--rates", "-5"], ["--skip", "nope"],
                                  ["--quick", "--full"], ["--duration", "0"]])
def test_harness_bad_options(argv: list[str], capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as e:
        parse_args(argv)
    assert e.value.code == 2
    assert "error:" in capsys.readouterr().err
