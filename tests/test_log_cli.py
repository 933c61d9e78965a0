"""`antx-offboard log info | export | plot | list` through antx_offboard.cli.main."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import flightlog_fixtures as fx
import pytest
from scipy.io import loadmat

from antx_offboard.cli import main
from antx_offboard.errors import LogError


@pytest.fixture()
def logdir(tmp_path) -> Path:
    f = fx.cached_flight()
    d = tmp_path / "logs"
    d.mkdir()
    shutil.copy(f.path, d / f.path.name)
    data = f.path.read_bytes()
    (d / "20251213T120000Z_killed.mcap").write_bytes(data[: int(len(data) * 0.6)])
    return d


def _run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_info_text_and_json(capsys, logdir):
    rc, out, err = _run(capsys, "log", "info", str(logdir / "20251213T115640Z_long_sweep.mcap"))
    assert rc == 0 and err == ""
    for text in ("experiment: long_sweep", "outcome: completed", "/vehicle/attitude",
                 "tilt_soft -> WARN", "latency p50 0.41 / p99 0.93 ms", "settle@0.00s"):
        assert text in out
    assert "TRUNCATED" not in out
    rc, out, _ = _run(capsys, "log", "info", str(logdir / "20251213T120000Z_killed.mcap"),
                      "--json")
    info = json.loads(out)
    assert rc == 0 and info["truncated"] and info["data_until_s"] > 5.0
    rc, out, _ = _run(capsys, "log", "info", str(logdir / "20251213T120000Z_killed.mcap"))
    assert rc == 0 and "TRUNCATED" in out and "data up to the last complete record" in out


def test_export_csv_and_mat_next_to_the_log(capsys, logdir):
    log = logdir / "20251213T115640Z_long_sweep.mcap"
    rc, out, err = _run(capsys, "log", "export", str(log), "--format", "csv",
                        "--topics", "attitude", "/command")
    files = out.split()
    assert rc == 0 and [Path(f).name for f in files] == ["attitude.csv", "command.csv"]
    assert all(Path(f).parent == logdir / log.stem for f in files)
    rc, out, err = _run(capsys, "log", "export", str(log), "--format", "mat", "--out",
                        str(logdir / "mat"), "--resample", "50")
    assert rc == 0 and out.strip() == str(logdir / "mat" / f"{log.stem}.mat")
    m = loadmat(out.strip(), simplify_cells=True)
    assert m["ident"]["longitudinal"]["Ts"] == pytest.approx(0.02)
    rc, out, err = _run(capsys, "log", "export", str(logdir / "20251213T120000Z_killed.mcap"),
                        "--format", "csv", "--out", str(logdir / "k"))
    assert rc == 0 and "truncated" in err and (logdir / "k" / "attitude.csv").exists()


def test_plot_writes_pngs(capsys, logdir):
    log = logdir / "20251213T115640Z_long_sweep.mcap"
    rc, out, _ = _run(capsys, "log", "plot", str(log), "--out", str(logdir / "png"))
    assert rc == 0
    names = sorted(Path(p).name for p in out.split())
    assert names == ["longitudinal.png", "longitudinal_frequency.png", "overview.png"]
    for p in out.split():
        assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_of_a_log_naming_only_its_experiment_warns_where_the_fields_came_from(
        capsys, tmp_path):
    # GIVEN a log whose experiment record holds the name only (as the daemon writes it)
    from antx_offboard.config import LogConfig
    from antx_offboard.flightlog.writer import FlightLog

    path = tmp_path / "20251213T120000Z_long_sweep.mcap"
    md = {**fx.METADATA, "experiment": {"name": "long_sweep", "yaml": "long_sweep"}}
    with FlightLog(path, md, LogConfig(queue_size=100_000), start_time=fx.START) as log:
        fx.write_events(log, fx.flight_events(8.0, raw=False))
    # WHEN it is plotted
    rc, out, err = _run(capsys, "log", "plot", str(path), "--out", str(tmp_path / "png"))
    # THEN one warning line names the log, the fields and the catalogue file they came from
    assert rc == 0 and "longitudinal_frequency.png" in out
    (line,) = [x for x in err.splitlines() if x.startswith("antx-offboard: warning:")]
    assert line.startswith(f"antx-offboard: warning: {path}: took axis=longitudinal, kind=sweep, "
                           "channel=pitch, injection=output of experiment 'long_sweep' from ")
    assert line.endswith("long_sweep.yaml as it is now (the log does not record them)")


def test_list(capsys, logdir):
    (logdir / "20251213T120100Z_junk.mcap").write_text("junk")
    rc, out, _ = _run(capsys, "log", "list", str(logdir))
    lines = out.splitlines()
    assert rc == 0 and len(lines) == 3
    assert "long_sweep" in lines[0] and "completed" in lines[0] and "20.0 s" in lines[0]
    assert "2025-12-13 11:56:40" in lines[0] and "MB" in lines[0]
    assert "truncated" in lines[1]
    assert "error" in lines[2] and "not an MCAP file" in lines[2]
    rc, out, _ = _run(capsys, "log", "list", str(logdir), "--json")
    assert rc == 0 and len(json.loads(out)) == 3


@pytest.mark.parametrize("setup, argv, message", [
    (lambda d: (d / "e.mcap").write_bytes(b""), ["log", "info", "{d}/e.mcap"], "empty file"),
    (lambda d: (d / "t.mcap").write_text("hello"), ["log", "info", "{d}/t.mcap"],
     "not an MCAP file"),
    (None, ["log", "info", "{d}/missing.mcap"], "no such flight log"),
    (None, ["log", "export", "{log}", "--format", "csv", "--topics", "/nope"],
     "unknown topic '/nope'"),
    (lambda d: (d / "p.mcap").write_bytes(b"\x00" * 64), ["log", "plot", "{d}/p.mcap"],
     "not an MCAP file"),
    (None, ["log", "list", "{d}/nodir"], "no such log directory"),
])
def test_bad_input_is_a_one_line_error(capsys, logdir, setup, argv, message):
    if setup:
        setup(logdir)
    log = logdir / "20251213T115640Z_long_sweep.mcap"
    argv = [a.format(d=logdir, log=log) for a in argv]
    rc, out, err = _run(capsys, *argv)
    assert rc == LogError.exit_code and out == ""
    assert err.count("\n") == 1 and err.startswith("antx-offboard: error: ") and message in err
    assert "Traceback" not in err


def test_usage_errors_exit_2(capsys, logdir):
    log = str(logdir / "20251213T115640Z_long_sweep.mcap")
    for argv in (["log", "export", log, "--format", "xls"],
                 ["log", "export", log, "--format", "csv", "--resample", "0"],
                 ["log", "export", log]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error:" in err
    assert _run(capsys, "log")[0] == 2
