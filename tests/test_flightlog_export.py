"""Log tools on the synthetic flight: truncation, CSV/MAT round trip, identification arrays,
resampling, plots, Foxglove layout."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import flightlog_fixtures as fx
import numpy as np
import pytest
from scipy.io import loadmat

from antx_offboard.errors import LogError
from antx_offboard.flightlog.export import (
    export_log,
    identification_arrays,
    matlab_name,
    resample_tables,
)
from antx_offboard.flightlog.info import list_logs, log_info
from antx_offboard.flightlog.plot import AXIS_PANELS, make_figures
from antx_offboard.flightlog.reader import open_log
from antx_offboard.flightlog.schemas import SCHEMAS, channel_name, raw_message
from antx_offboard.flightlog.tables import read_tables

LAYOUT = Path(__file__).resolve().parents[1] / "configs" / "foxglove" / "antx-offboard.json"


@pytest.fixture(scope="module")
def flight():
    return fx.cached_flight()


@pytest.fixture(scope="module")
def tables(flight):
    with open_log(flight.path) as log:
        return read_tables(log)


def _flat(msg: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in msg.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


# ----------------------------------------------------------------------------- truncation


def test_info_on_the_complete_log(flight):
    info = log_info(flight.path)
    assert info["complete"] and not info["truncated"] and info["data_until_s"] is None
    assert info["experiment"] == "long_sweep" and info["outcome"] == "completed"
    assert info["start_time_utc"] == "2025-12-13T11:56:40.000000Z"
    assert info["software_version"] == "0.1.0"
    assert info["vehicle"]["autopilot"] == "PX4 (synthetic)"
    assert info["vehicle"]["last_mode"] == "OFFBOARD"
    assert info["messages"] == len(flight.events)
    ch = {c["topic"]: c for c in info["channels"]}
    assert ch["/vehicle/attitude"]["messages"] == 5000
    assert ch["/vehicle/attitude"]["rate_hz"] == pytest.approx(250.0, rel=1e-3)
    assert ch["/vehicle/status"]["rate_hz"] == pytest.approx(10.0, rel=1e-3)
    assert [p["phase"] for p in info["phases"]] == ["settle", "excite", "recover", "done"]
    assert info["phases"][1]["start_s"] == pytest.approx(3.0, abs=1e-3)
    assert [(e["kind"], e["action"]) for e in info["safety_events"]] == [("tilt_soft", "WARN")]
    assert info["safety_events"][0]["time_s"] == pytest.approx(10.0, abs=1e-3)
    assert info["loop"]["latency_ms_p99"] == 0.93 and info["link"]["rx_dropped"] == 1
    assert info["duration_s"] == pytest.approx(20.0, abs=1e-3)


@pytest.mark.parametrize("cut", [1, 8, 400, 0.1, 0.37, 0.5, 0.73, 0.999, -25, -1])
def test_info_on_a_log_cut_at_an_arbitrary_byte(flight, tmp_path, cut):
    """Never crashes; reports truncated and the data it holds, which is a prefix of the flight."""
    data = flight.path.read_bytes()
    n = cut if isinstance(cut, int) and cut > 0 else (len(data) + cut if isinstance(cut, int)
                                                      else int(len(data) * cut))
    p = tmp_path / "cut.mcap"
    p.write_bytes(data[:n])
    info = log_info(p)
    assert info["truncated"] and not info["complete"]
    assert info["size_bytes"] == n and info["valid_bytes"] <= n and info["corrupt"] is None
    with open_log(p) as log:
        got = list(log.iter_messages())
    assert info["messages"] == len(got) <= len(flight.events)
    for m, (kind, name, msg, lt, pt) in zip(got, flight.events):
        assert (m.log_time_ns, m.data) == (lt, raw_message(msg) if kind == "raw" else msg)
    if got:
        lts = [m.log_time_ns for m in got]
        assert info["last_log_time_ns"] == max(lts) and info["first_log_time_ns"] == min(lts)
        assert info["data_until_s"] == pytest.approx((max(lts) - min(lts)) / 1e9)
        assert info["experiment"] == "long_sweep"
    if n >= len(data) - 30:  # cut inside the summary section: every message is still there
        assert len(got) == len(flight.events)
    if any(m.topic == "/flight/summary" for m in got):
        assert info["outcome"] == "completed"  # the data section was complete
    else:
        assert info["outcome"] == "unknown (truncated)"


def test_reader_errors_are_one_line(tmp_path):
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "text.mcap").write_text("not an mcap at all\n")
    for name, msg in (("empty.mcap", "empty file"), ("text.mcap", "not an MCAP file"),
                      ("missing.mcap", "no such flight log")):
        with pytest.raises(LogError, match=msg) as e:
            open_log(tmp_path / name)
        assert "\n" not in str(e.value)
    with pytest.raises(LogError, match="is a directory"):
        open_log(tmp_path)


# ----------------------------------------------------------------------------- tables / CSV


def test_tables_equal_logged_values(flight, tables):
    for topic in ("/vehicle/attitude", "/controller", "/vehicle/status", "/excitation",
                  "/safety/event"):
        t = tables[topic]
        exp = flight.expected(topic)
        assert len(t) == len(exp)
        assert t.log_time_ns.tolist() == [lt for lt, _, _ in exp]
        assert t.publish_time_ns.tolist() == [pt for _, pt, _ in exp]
        flats = [_flat(m) for _, _, m in exp]
        for k in flats[0]:
            assert t.columns[k].tolist() == [m[k] for m in flats], (topic, k)
    assert tables["/vehicle/status"].columns["armed"].dtype == bool
    assert tables["/vehicle/status"].columns["custom_mode"].dtype == np.int64
    assert tables.t0_ns == min(lt for _, _, _, lt, _ in flight.events)


def test_csv_round_trip_columns_and_monotonic_times(flight, tmp_path):
    res = export_log(flight.path, "csv", tmp_path)
    names = {p.name for p in res.files}
    assert "attitude.csv" in names and "controller.csv" in names and "rx.csv" not in names
    for topic in ("/vehicle/attitude", "/controller", "/command", "/vehicle/status",
                  "/experiment/phase"):
        name = channel_name(topic)
        with open(tmp_path / f"{name}.csv", newline="") as f:
            rows = list(csv.reader(f))
        header, body = rows[0], rows[1:]
        exp = flight.expected(topic)
        fields = list(_flat(exp[0][2]))
        assert header == ["time_s", "log_time_ns", "publish_time_ns", "sequence"] + [
            f"{name}.{k}" for k in fields]
        assert len(body) == len(exp)
        t = [float(r[0]) for r in body]
        assert all(b >= a for a, b in itertools.pairwise(t)) and t[0] >= 0.0
        for r, (lt, pt, msg) in zip(body, exp):
            assert (int(r[1]), int(r[2])) == (lt, pt)
            flat = _flat(msg)
            for k, cell in zip(fields, r[4:]):
                v = flat[k]
                if isinstance(v, bool):
                    assert cell == str(v)
                elif isinstance(v, (int, float)):
                    assert float(cell) == v  # repr round trip: exact
                else:
                    assert cell == v
    # time_s is seconds from the first message of the flight
    with open(tmp_path / "attitude.csv", newline="") as f:
        first = next(csv.DictReader(f))
    t0 = min(lt for _, _, _, lt, _ in flight.events)
    assert float(first["time_s"]) == pytest.approx((int(first["log_time_ns"]) - t0) / 1e9, abs=1e-12)


def test_csv_topics_by_name_raw_on_request_and_unknown_topic(flight, tmp_path):
    res = export_log(flight.path, "csv", tmp_path, topics=["attitude", "/mavlink/rx"])
    assert [p.name for p in res.files] == ["attitude.csv", "rx.csv"]
    with open(tmp_path / "rx.csv", newline="") as f:
        row = next(csv.DictReader(f))
    assert row["rx.msgids"] == "[30]" and row["rx.len"] == "40"
    with pytest.raises(LogError, match=r"unknown topic '/vehicle/atitude' \(this log has: "):
        export_log(flight.path, "csv", tmp_path, topics=["/vehicle/atitude"])


# ----------------------------------------------------------------------------- MAT


def test_mat_round_trip_structs_and_identification_arrays_line_up(flight, tmp_path):
    res = export_log(flight.path, "mat", tmp_path)
    assert res.ident_axes == ["longitudinal"]
    m = loadmat(res.files[0], simplify_cells=True)
    att = m["attitude"]
    exp = flight.expected("/vehicle/attitude")
    assert att["log_time_ns"].tolist() == [lt for lt, _, _ in exp]
    for k in ("t_s", "roll_rad", "pitch_rad", "q_rad_s"):
        assert att[k].tolist() == [msg[k] for _, _, msg in exp]
    assert np.all(np.diff(att["time_s"]) > 0)
    loaded = loadmat(res.files[0])
    assert loaded["attitude"][0, 0]["q_rad_s"].shape == (5000, 1)  # column vectors
    ctrl = m["controller"]
    assert ctrl["integrators_pitch"].tolist() == [msg["integrators"]["pitch"]
                                                  for _, _, msg in flight.expected("/controller")]
    st = m["status"]
    assert [s.strip() for s in st["mode"]] == ["OFFBOARD"] * 200
    assert st["armed"].all() and st["custom_mode"][0] == 6 << 16
    assert m["event"]["kind"] == "tilt_soft"  # one row: simplify_cells gives the string
    assert m["meta"]["experiment"]["axis"] == "longitudinal"
    assert m["flight_summary"]["outcome"] == "completed"
    assert m["info"]["experiment"] == "long_sweep"
    for name in m:
        if not name.startswith("__"):
            assert matlab_name(name) == name

    # identification arrays: /command ticks, input = command sent, outputs = latest telemetry
    # sample received at or before the tick (computed here by brute force from the events)
    idl = m["ident"]["longitudinal"]
    cmds = flight.expected("/command")
    assert idl["input_name"] == "pitch" and idl["model_input"] == "delta_long"
    assert list(idl["y_names"]) == ["u_m_s", "q_rad_s", "theta_rad"]
    assert idl["u"].tolist() == [c["pitch"] for _, _, c in cmds]
    assert idl["injection"].tolist() == [c["injection_pitch"] for _, _, c in cmds]
    att_t = [lt for lt, _, _ in exp]
    pos = flight.expected("/vehicle/local_position")
    k = 0
    for i, (lt, _, c) in enumerate(cmds[:: 37]):
        i *= 37
        while k + 1 < len(att_t) and att_t[k + 1] <= lt:
            k += 1
        assert att_t[k] <= lt
        assert idl["y"][i, 1] == exp[k][2]["q_rad_s"]
        assert idl["y"][i, 2] == exp[k][2]["pitch_rad"]
        assert idl["y"][i, 0] == pos[k][2]["u_m_s"]
    assert idl["t"][0] == 0.0 and idl["Ts"] == pytest.approx(0.004)
    assert idl["y"].shape == (5000, 3) and idl["u"].shape == (5000,)
    assert idl["excite"].sum() == len(flight.expected("/excitation"))
    settle = [c["pitch"] for _, _, c in cmds if c["t_s"] < fx.SETTLE_S]
    assert idl["u_trim"] == pytest.approx(float(np.median(settle)))
    np.testing.assert_array_equal(idl["u_delta"], idl["u"] - idl["u_trim"])


def test_resampled_export_is_uniform_and_interpolates(flight, tables, tmp_path):
    rs = resample_tables(tables, 100.0)
    t = rs["/vehicle/attitude"]
    d = np.diff(t.log_time_ns)
    assert np.all(np.abs(d - 10_000_000) <= 1) and len(t) == pytest.approx(2000, abs=2)
    src = tables["/vehicle/attitude"]
    x0 = src.log_time_ns[0]
    np.testing.assert_allclose(t.columns["q_rad_s"], np.interp(
        (t.log_time_ns - x0).astype(float), (src.log_time_ns - x0).astype(float),
        src.columns["q_rad_s"]), rtol=1e-12, atol=1e-15)
    assert rs["/safety/event"] is tables["/safety/event"]  # events are not resampled
    res = export_log(flight.path, "mat", tmp_path, resample_hz=100.0)
    m = loadmat(res.files[0], simplify_cells=True)
    idl = m["ident"]["longitudinal"]
    np.testing.assert_allclose(np.diff(idl["t"]), 0.01, atol=1e-9)
    assert idl["Ts"] == pytest.approx(0.01) and m["info"]["resample_hz"] == 100.0
    ia = identification_arrays(tables, ["longitudinal"])["longitudinal"]
    np.testing.assert_allclose(idl["y"][:, 1], np.interp(idl["t"], ia.t, ia.y[:, 1]))


def test_matlab_names():
    taken: set[str] = set()
    assert matlab_name("integrators.roll", taken) == "integrators_roll"
    assert matlab_name("1st", taken) == "x1st"
    assert matlab_name("end", taken) == "end_"
    assert matlab_name("integrators_roll", taken) == "integrators_roll_2"
    assert len(matlab_name("a" * 80)) == 63


# ----------------------------------------------------------------------------- plots


def test_plots_have_the_expected_axes_and_non_empty_lines(flight, tables):
    with open_log(flight.path) as log:
        md = log.metadata
    figs = make_figures(tables, md, "synthetic")
    assert set(figs) == {"longitudinal", "longitudinal_frequency", "overview"}
    fig = figs["longitudinal"]
    assert len(fig.axes) == len(AXIS_PANELS["longitudinal"]) == 5
    for ax in fig.axes:
        data_lines = [ln for ln in ax.lines if len(ln.get_xdata()) > 2]
        assert data_lines, ax.get_ylabel()
        assert all(np.isfinite(np.asarray(ln.get_ydata(), float)).any() for ln in data_lines)
        assert ax.get_ylabel()
        assert len(ax.patches) >= 4  # settle, excite, recover, done shaded
    assert "[deg]" in fig.axes[1].get_ylabel() and "[rad/s]" in fig.axes[4].get_ylabel()
    assert fig.axes[-1].get_xlabel() == "time since flight start [s]"
    top = fig.axes[0]
    assert any("tilt_soft" in t.get_text() for t in top.texts)  # the safety event is marked
    t_ev = (tables["/safety/event"].log_time_ns[0] - tables.t0_ns) / 1e9
    assert sum(1 for ln in top.lines
               if len(ln.get_xdata()) == 2 and np.allclose(ln.get_xdata(), t_ev)) == 1
    freq = figs["longitudinal_frequency"]
    assert len(freq.axes) == 3
    assert all(len(ax.lines) >= 2 for ax in freq.axes)
    assert len(figs["overview"].axes) == 4  # 3 panels + the link-rate twin axis


def test_all_axes_plotted_when_nothing_was_excited(flight, tables):
    quiet = type(tables)(tables.t0_ns, {k: v for k, v in tables.tables.items()
                                        if k != "/excitation"})
    figs = make_figures(quiet, {}, "hover")
    assert set(figs) == {"longitudinal", "lateral", "directional", "vertical", "overview"}
    for axis, panels in AXIS_PANELS.items():
        assert len(figs[axis].axes) == len(panels)


# ----------------------------------------------------------------------------- list / layout


def test_list_logs_one_entry_per_file(flight, tmp_path):
    data = flight.path.read_bytes()
    (tmp_path / "20251213T115640Z_long_sweep.mcap").write_bytes(data)
    (tmp_path / "20251213T120000Z_doublet_u.mcap").write_bytes(data[: len(data) // 2])
    (tmp_path / "20251213T120100Z_x.mcap").write_text("garbage")
    (tmp_path / "notes.txt").write_text("ignored")
    entries = list_logs(tmp_path)
    assert [e["file"] for e in entries] == ["20251213T115640Z_long_sweep.mcap",
                                            "20251213T120000Z_doublet_u.mcap",
                                            "20251213T120100Z_x.mcap"]
    a, b, c = entries
    assert (a["experiment"], a["outcome"], a["duration_s"]) == ("long_sweep", "completed",
                                                                pytest.approx(20.0, abs=1e-3))
    assert b["outcome"] == "truncated" and b["truncated"] and 0 < b["duration_s"] < 20
    assert "not an MCAP" in c["error"]
    with pytest.raises(LogError, match="no such log directory"):
        list_logs(tmp_path / "nope")


def _leaves(node):
    if isinstance(node, str):
        yield node
    else:
        yield from _leaves(node["first"])
        yield from _leaves(node["second"])


def _schema_paths(schema: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, sub in schema.get("properties", {}).items():
        out.add(prefix + k)
        if sub.get("type") == "object":
            out |= _schema_paths(sub, prefix + k + ".")
    return out


def test_foxglove_layout_panels_reference_logged_fields():
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    assert set(_leaves(layout["layout"])) == set(panels)
    kinds = {pid.split("!")[0] for pid in panels}
    assert {"Plot", "StateTransitions", "RawMessages"} <= kinds
    fields = {t: _schema_paths(s.schema) for t, s in SCHEMAS.items()}
    n_paths = 0
    for pid, cfg in panels.items():
        paths = [p["value"] for p in cfg.get("paths", [])]
        if "topicPath" in cfg:
            assert cfg["topicPath"] in SCHEMAS, pid
        for value in paths:
            topic, _, field = value.partition(".")
            assert topic in SCHEMAS and field in fields[topic], (pid, value)
            n_paths += 1
    plots = [c for pid, c in panels.items() if pid.startswith("Plot!")]
    titles = " ".join(c["title"] for c in plots)
    for word in ("u tracking", "v tracking", "w tracking", "yaw tracking", "control inputs"):
        assert word in titles
    assert n_paths >= 30


def test_csv_quotes_strings_that_need_it(tmp_path):
    import csv

    from antx_offboard.flightlog.writer import FlightLog

    p = tmp_path / "x.mcap"
    msg = 'tilt 31.5 deg, "soft"\nlimit'
    with FlightLog(p) as log:
        log.write("/safety/event", {"t_s": 1.0, "kind": "tilt_soft", "action": "HOLD",
                                    "value": float("nan"), "limit": 0.52, "message": msg}, 5)
    export_log(p, "csv", tmp_path / "csv")
    with open(tmp_path / "csv" / "event.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert row["event.message"] == msg and row["event.action"] == "HOLD"
    assert row["event.value"] == "nan" and float(row["event.limit"]) == 0.52


def test_experiment_record_from_metadata_json_and_catalogue(recwarn):
    from antx_offboard.flightlog.axes import (
        CatalogueFallbackWarning,
        excited_axes,
        experiment_record,
    )

    # GIVEN a record that holds the experiment's fields: no catalogue, no warning
    rec = experiment_record({"experiment": {"name": "x", "yaml": '{"axis": "lateral", '
                                            '"kind": "prbs", "channel": "roll"}'}}, "a.mcap")
    assert (rec["axis"], rec["kind"], rec["channel"]) == ("lateral", "prbs", "roll")
    assert not [w for w in recwarn if issubclass(w.category, CatalogueFallbackWarning)]
    # GIVEN the daemon's record (name only): completed from today's catalogue file, with a
    # warning naming the log, the fields taken and the file
    with pytest.warns(CatalogueFallbackWarning) as got:
        rec = experiment_record({"experiment": {"name": "long_sweep", "yaml": "long_sweep"}},
                                "logs/f.mcap")
    assert (rec["axis"], rec["kind"], rec["channel"]) == ("longitudinal", "sweep", "pitch")
    (msg,) = [str(w.message) for w in got]
    assert msg.startswith("logs/f.mcap: took axis=longitudinal, kind=sweep, channel=pitch, "
                          "injection=output of experiment 'long_sweep' from ")
    assert "long_sweep.yaml" in msg and "as it is now" in msg
    # GIVEN a name the catalogue no longer has: the record as logged, and a warning saying so
    with pytest.warns(CatalogueFallbackWarning, match=r"^g\.mcap: .*'gone' cannot be read"):
        assert experiment_record({"experiment": {"name": "gone"}}, "g.mcap") == {"name": "gone"}
    with pytest.warns(CatalogueFallbackWarning, match=r"^x\.mcap: .*lacks axis, kind"):
        assert excited_axes(None, {"experiment": {"name": "x", "channel": "thrust"}},
                            "x.mcap") == ["vertical"]


def test_plot_lines_break_at_data_gaps():
    from antx_offboard.flightlog.plot import _break_gaps

    x = np.array([0.0, 0.004, 0.008, 2.0, 2.004])
    xs, ys = _break_gaps(x, np.arange(5.0))
    assert np.isnan(ys[3]) and xs[3] == pytest.approx(1.004) and len(xs) == 6
    assert np.array_equal(_break_gaps(x[:3], np.ones(3))[1], np.ones(3))
