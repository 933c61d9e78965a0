"""Log tools on a log written by a real `antx-offboard fly` run (doublet_u, lockstep, bundled
emulator over UDP: tests/conftest.py doublet_u_flight, the catalogue's doublet_u flight). The reference values come from the
mcap library's own reader (tests/e2e.py read_log), not from ours."""

from __future__ import annotations

import csv
import itertools
import shutil
from pathlib import Path

import flightlog_fixtures as fx
import numpy as np
import pytest
from e2e import read_log
from scipy.io import loadmat

from antx_offboard.cli import main
from antx_offboard.flightlog.info import log_info
from antx_offboard.flightlog.plot import AXIS_PANELS, make_figures
from antx_offboard.flightlog.reader import open_log
from antx_offboard.flightlog.schemas import RAW_TOPICS, SCHEMAS, channel_name
from antx_offboard.flightlog.tables import read_tables

#: the flight is conftest's doublet_u_flight, shared with tests/test_fly_e2e.py: one worker
#: flies it once (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("doublet_u_flight")


@pytest.fixture(scope="module")
def flown(doublet_u_flight):
    path = Path(doublet_u_flight.summary["log"])
    return path, read_log(path)


def test_every_message_the_daemon_wrote_matches_its_schema(flown):
    path, ref = flown
    assert set(ref) <= set(SCHEMAS)
    problems = {}
    for topic, msgs in ref.items():
        if topic in RAW_TOPICS:
            continue
        for _lt, _pt, m in msgs:
            p = fx.schema_problems(topic, m)
            if p:
                problems.setdefault(topic, p)
    assert problems == {}
    with open_log(path) as log:
        got = {t: [(m.log_time_ns, m.publish_time_ns, m.data) for m in log.messages(t)]
               for t in ref if t not in RAW_TOPICS}
    for t, msgs in got.items():
        assert msgs == ref[t], t


def test_the_log_records_the_experiment_as_flown(flown):
    # axis, kind, channel and injection come from the log itself: no catalogue fallback warning
    import warnings

    from antx_offboard.flightlog.axes import experiment_record

    path, _ref = flown
    with open_log(path) as log:
        metadata = log.metadata
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = experiment_record(metadata, log=path)
    assert (rec["name"], rec["axis"], rec["kind"], rec["channel"], rec["injection"]) == (
        "doublet_u", "longitudinal", "doublet", "u", "reference")


def test_info_export_and_identification_arrays_on_the_real_log(flown, tmp_path):
    path, ref = flown
    info = log_info(path)
    assert info["complete"] and info["experiment"] == "doublet_u"
    assert info["outcome"] == "completed" and info["messages"] == sum(map(len, ref.values()))
    assert main(["log", "export", str(path), "--format", "csv", "--out", str(tmp_path)]) == 0
    assert main(["log", "export", str(path), "--format", "mat", "--out", str(tmp_path)]) == 0
    for topic in ("/vehicle/attitude", "/command", "/vehicle/status"):
        with open(tmp_path / f"{channel_name(topic)}.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        assert [int(r["log_time_ns"]) for r in rows] == [lt for lt, _, _ in ref[topic]]
        t = [float(r["time_s"]) for r in rows]
        assert all(b >= a for a, b in itertools.pairwise(t))
        key = next(k for k, v in ref[topic][0][2].items() if isinstance(v, float))
        assert [float(r[f"{channel_name(topic)}.{key}"]) for r in rows] == [
            m[key] for _, _, m in ref[topic]]
    m = loadmat(tmp_path / f"{path.stem}.mat", simplify_cells=True)
    assert m["attitude"]["q_rad_s"].tolist() == [x["q_rad_s"] for _, _, x in ref["/vehicle/attitude"]]
    idl = m["ident"]["longitudinal"]  # doublet_u excites u -> the longitudinal axis
    cmd = ref["/command"]
    assert idl["u"].tolist() == [c["pitch"] for _, _, c in cmd]
    att = ref["/vehicle/attitude"]
    att_t = np.array([lt for lt, _, _ in att])
    for i in range(0, len(cmd), 53):  # nearest previous telemetry sample, by brute force
        k = int(np.flatnonzero(att_t <= cmd[i][0])[-1])
        assert idl["y"][i, 1] == att[k][2]["q_rad_s"] and idl["y"][i, 2] == att[k][2]["pitch_rad"]
    assert np.all(np.diff(idl["t"]) > 0)


def test_plots_and_truncated_copy_of_the_real_log(flown, tmp_path):
    path, ref = flown
    with open_log(path) as log:
        tables = read_tables(log, [t for t in log.topics if t not in RAW_TOPICS])
        md = log.metadata
    figs = make_figures(tables, md, path.stem)
    assert "longitudinal" in figs and "overview" in figs
    assert len(figs["longitudinal"].axes) == len(AXIS_PANELS["longitudinal"])
    for ax in figs["longitudinal"].axes:
        assert any(len(ln.get_xdata()) > 2 for ln in ax.lines), ax.get_ylabel()
    cut = tmp_path / "cut.mcap"
    shutil.copy(path, cut)
    with open(cut, "r+b") as f:
        f.truncate(int(path.stat().st_size * 0.55))
    info = log_info(cut)
    assert info["truncated"] and 0 < info["messages"] < sum(map(len, ref.values()))
    assert info["data_until_s"] > 0 and info["outcome"] == "unknown (truncated)"
