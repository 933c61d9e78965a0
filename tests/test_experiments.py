"""Experiment catalogue, YAML validation, the phase sequencer and `antx-offboard experiments`.

Expected values are typed in from the issue/brief (names, channels, 0.5 m/s, 30 deg, bands) or
computed here by hand / with scipy, not read back from the code under test.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import signal as ss

from antx_offboard.cli import main
from antx_offboard.config import SafetyLimits
from antx_offboard.errors import ConfigError
from antx_offboard.experiments import (
    Injection,
    Phase,
    Reference,
    Sequencer,
    SequencerState,
)
from antx_offboard.files import catalogue, experiment_names, load_experiment
from antx_offboard.paths import experiments_dir

EXPECTED = {
    # name: (axis, channel, injection, kind)
    "long_sweep": ("longitudinal", "pitch", "output", "sweep"),
    "lat_sweep": ("lateral", "roll", "output", "sweep"),
    "dir_prbs": ("directional", "yaw", "output", "prbs"),
    "vert_prbs": ("vertical", "thrust", "output", "prbs"),
    "doublet_u": ("longitudinal", "u", "reference", "doublet"),
    "doublet_v": ("lateral", "v", "reference", "doublet"),
    "doublet_w": ("vertical", "w", "reference", "doublet"),
    "yaw_doublet": ("directional", "yaw_angle", "reference", "doublet"),
}
REPO = Path(__file__).resolve().parent.parent
# the console script of the interpreter running the tests (/work/venv/bin/antx-offboard here)
ANTX = Path(sys.executable).parent / "antx-offboard"


# --------------------------------------------------------------------------- catalogue


def test_catalogue_is_the_issue_list():
    assert sorted(experiment_names()) == sorted(EXPECTED)
    cat = catalogue()
    assert [e.name for e in cat] == sorted(EXPECTED)
    for e in cat:
        assert (e.axis, e.channel, e.injection, e.kind) == EXPECTED[e.name], e.name
        assert e.trim == "hover_hold"
        assert e.total_s == pytest.approx(e.settle_s + e.signal.duration_s + e.recover_s)
        assert e.excite_s == e.signal.duration_s
        assert set(e.amplitude) == {"rates", "torque"}


def test_sweeps_are_long_quadratic_and_cover_the_band():
    for name in ("long_sweep", "lat_sweep"):
        e = load_experiment(name)
        assert e.signal.type == "quadratic_sweep"
        assert 60.0 <= e.excite_s <= 90.0
        assert e.band_hz == (0.5, 15.0)
        assert e.signal.fade_in_s > 0 and e.signal.fade_out_s > 0
        assert e.amplitude == {"rates": 0.6, "torque": 0.015}
        # the designed law reaches both ends of the band
        assert e.signal.frequency_hz(0.0) == 0.5 and e.signal.frequency_hz(e.excite_s) == 15.0


def test_prbs_and_doublet_parameters():
    d = load_experiment("dir_prbs")
    assert d.amplitude == {"rates": 0.8, "torque": 0.04}
    assert d.excite_s == pytest.approx(d.signal.periods * (2**d.signal.order - 1) * d.signal.bit_s)
    v = load_experiment("vert_prbs")
    assert v.amplitude == {"rates": 0.04, "torque": 0.04}  # thrust: same in both stages
    for ch in "uvw":
        e = load_experiment(f"doublet_{ch}")
        assert abs(e.amplitude["rates"]) == 0.5 and e.amplitude["rates"] == e.amplitude["torque"]
        assert (e.signal.pulse_s, e.settle_s, e.recover_s) == (3.0, 3.0, 6.0)
    assert load_experiment("doublet_w").amplitude["rates"] == -0.5  # w down: climb first
    y = load_experiment("yaw_doublet")
    assert y.amplitude["rates"] == pytest.approx(math.pi / 6)  # 30 deg


def test_limits_are_valid_safety_limit_overrides():
    names = {f.name for f in fields(SafetyLimits)}
    for e in catalogue():
        assert set(e.limits) <= names, e.name
        merged = replace(SafetyLimits(), **e.limits)
        assert merged.tilt_soft_deg < merged.tilt_hard_deg
        assert merged.speed_soft_m_s < merged.speed_hard_m_s


def test_load_by_path_equals_load_by_name():
    for path in sorted(experiments_dir().glob("*.yaml")):
        by_path = load_experiment(path)
        by_name = load_experiment(path.stem)
        assert by_path.to_dict() == by_name.to_dict()
        json.dumps(by_name.to_dict())  # JSON-ready


def test_unknown_experiment_lists_the_known_ones():
    with pytest.raises(ConfigError) as exc:
        load_experiment("long_swep")
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith("unknown experiment 'long_swep' (known: ")
    for name in EXPECTED:
        assert name in msg
    assert "did you mean 'long_sweep'" in msg


def test_catalogue_follows_the_config_dir(tmp_path, monkeypatch):
    exp = tmp_path / "experiments"
    exp.mkdir()
    monkeypatch.setenv("ANTX_CONFIG_DIR", str(tmp_path))
    with pytest.raises(ConfigError, match=r"unknown experiment 'doublet_u' \(known: none in "):
        load_experiment("doublet_u")
    good = yaml.safe_load((REPO / "configs/experiments/doublet_u.yaml").read_text())
    (exp / "doublet_u.yaml").write_text(yaml.safe_dump(good))
    assert [e.name for e in catalogue()] == ["doublet_u"]
    bad = dict(good, name="broken", settle_s="long")
    (exp / "broken.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError) as exc:
        catalogue()
    assert str(exc.value).endswith("broken.yaml: settle_s: expected a number, got 'long'")


# --------------------------------------------------------------------------- malformed files


def _base(name: str = "long_sweep") -> dict:
    return yaml.safe_load((REPO / f"configs/experiments/{name}.yaml").read_text())


def _edit(data: dict, path: str, value) -> dict:
    keys = path.split(".")
    d = data
    for k in keys[:-1]:
        d = d[k]
    if value is _DELETE:
        del d[keys[-1]]
    else:
        d[keys[-1]] = value
    return data


class _Delete:
    """The marker "delete this field"; a stable repr keeps test ids equal across xdist workers."""

    def __repr__(self) -> str:
        return "<deleted>"


_DELETE = _Delete()

MALFORMED = [
    # (base, edited field, new value, field named in the error, problem fragment)
    ("long_sweep", "signal.f_start_hz", "a", "signal.f_start_hz", "expected a number, got 'a'"),
    ("long_sweep", "signal.f_end_hz", -3, "signal.f_end_hz", "must be > 0 Hz"),
    ("long_sweep", "signal.type", "chirp", "signal.type", "unknown signal type 'chirp'"),
    ("long_sweep", "signal.duration_s", _DELETE, "signal.duration_s", "missing"),
    ("long_sweep", "signal.f_stop_hz", 15, "signal.f_stop_hz", "unknown parameter"),
    ("long_sweep", "signal.fade_in_s", 79.0, "signal.fade_out_s", "exceeds duration_s"),
    ("long_sweep", "signal.amplitude", 0.1, "signal.amplitude", "top level"),
    ("long_sweep", "signal.vertex_zero", "yes", "signal.vertex_zero", "expected true/false"),
    ("long_sweep", "signal", [1, 2], "signal", "expected a mapping"),
    ("long_sweep", "axis", "lateral", "axis", "does not match channel 'pitch'"),
    ("long_sweep", "axis", _DELETE, "axis", "missing"),
    ("long_sweep", "channel", "elevator", "channel", "'elevator' is not one of"),
    ("long_sweep", "injection", "reference", "injection", "does not match channel"),
    ("long_sweep", "trim", "ground", "trim", "'ground' is not one of hover_hold"),
    ("long_sweep", "amplitude", 0.015, "amplitude", "expected a mapping {rates"),
    ("long_sweep", "amplitude.torque", _DELETE, "amplitude.torque", "missing"),
    ("long_sweep", "amplitude.torque", 2.0, "amplitude.torque", "outside (0, 1]"),
    ("long_sweep", "amplitude.rates", "x", "amplitude.rates", "expected a number"),
    ("long_sweep", "amplitude.servo", 1.0, "amplitude.servo", "unknown output stage"),
    ("long_sweep", "settle_s", -1, "settle_s", "outside 0..600 s"),
    ("long_sweep", "recover_s", _DELETE, "recover_s", "missing"),
    ("long_sweep", "limits.tilt_sofft_deg", 10, "limits.tilt_sofft_deg", "unknown safety limit"),
    ("long_sweep", "limits.tilt_soft_deg", "x", "limits.tilt_soft_deg", "expected a number"),
    ("long_sweep", "limits.tilt_soft_deg", 0.5, "limits.tilt_soft_deg", "below the minimum 1.0 deg"),
    ("long_sweep", "limits.tilt_soft_deg", 50, "limits.tilt_soft_deg", "must be less than tilt_hard_deg"),
    ("long_sweep", "limits", [1], "limits", "expected a mapping"),
    ("long_sweep", "gain", 3, "gain", "unknown field"),
    ("long_sweep", "name", "other", "name", "does not match the file name"),
    ("long_sweep", "description", 3, "description", "expected a string"),
    ("vert_prbs", "signal.order", 7.5, "signal.order", "expected an integer"),
    ("vert_prbs", "signal.bit_s", 0, "signal.bit_s", "must be > 0 s"),
    ("vert_prbs", "amplitude", 0.9, "amplitude", "outside (0, 0.5]"),
    ("doublet_u", "amplitude", 0, "amplitude", "must be non-zero"),
    ("doublet_u", "amplitude_deg", 30, "amplitude_deg", "only for channel yaw_angle"),
    ("doublet_u", "signal.pulse_s", "3s", "signal.pulse_s", "expected a number, got '3s'"),
    ("yaw_doublet", "amplitude", 0.5, "amplitude", "amplitude_deg"),
    ("yaw_doublet", "amplitude_deg", _DELETE, "amplitude_deg", "missing"),
]


@pytest.mark.parametrize("base, edit, value, field, problem", MALFORMED,
                         ids=[f"{m[0]}:{m[1]}={m[2]!r}" for m in MALFORMED])
def test_malformed_yaml_gives_one_line_error_naming_file_and_field(tmp_path, base, edit, value,
                                                                    field, problem):
    data = _edit(_base(base), edit, value)
    f = tmp_path / f"{base}.yaml"
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as exc:
        load_experiment(f)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{f}: {field}: "), msg
    assert problem in msg, msg


def test_the_example_message_exactly(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "configs/experiments").mkdir(parents=True)
    f = tmp_path / "configs/experiments/x.yaml"
    f.write_text(yaml.safe_dump(_edit(dict(_base(), name="x"), "signal.f_start_hz", "a")))
    with pytest.raises(ConfigError) as exc:
        load_experiment("configs/experiments/x.yaml")
    assert str(exc.value) == "configs/experiments/x.yaml: signal.f_start_hz: expected a number, got 'a'"


@pytest.mark.parametrize("text, problem", [
    ("signal: [1,\n", "not valid YAML at line"),
    ("", "expected a mapping"),
    ("- 1\n- 2\n", "expected a mapping"),
])
def test_unparseable_files(tmp_path, text, problem):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_experiment(f)
    assert str(exc.value).startswith(f"{f}: ") and problem in str(exc.value)
    with pytest.raises(ConfigError, match="experiment file not found"):
        load_experiment(tmp_path / "missing.yaml")


# --------------------------------------------------------------------------- sequencer


def _hand_taper(t, dur, tin, tout):
    if t < tin:
        return math.sin(math.pi * t / (2 * tin)) ** 2
    if t > dur - tout:
        return math.sin(math.pi * (dur - t) / (2 * tout)) ** 2
    return 1.0


def test_phase_boundaries_exactly():
    seq = Sequencer(load_experiment("doublet_u"), "rates")  # settle 3, doublet 2 x 3 s, recover 6
    s0 = seq.start(100.0)
    # GIVEN the schedule 100 settle | 103 excite (+0.5) | 106 (-0.5) | 109 recover | 115 done
    cases = [
        (100.0, Phase.SETTLE, 0.0, 0.0),
        (102.999, Phase.SETTLE, 2.999, 0.0),
        (103.0, Phase.EXCITE, 0.0, 0.5),
        (105.999, Phase.EXCITE, 2.999, 0.5),
        (106.0, Phase.EXCITE, 3.0, -0.5),
        (108.999, Phase.EXCITE, 5.999, -0.5),
        (109.0, Phase.RECOVER, 0.0, 0.0),
        (114.999, Phase.RECOVER, 5.999, 0.0),
        (115.0, Phase.DONE, 0.0, 0.0),
        (130.0, Phase.DONE, 15.0, 0.0),
    ]
    for t, phase, pt, u in cases:
        tick = seq.step(s0, t)
        assert tick.phase is phase, t
        assert tick.phase_time_s == pytest.approx(pt, abs=1e-9), t
        assert tick.elapsed_s == pytest.approx(t - 100.0), t
        assert tick.reference == Reference(u_m_s=u), t
        assert tick.injection == Injection()
        assert tick.progress == pytest.approx(min(1.0, (t - 100.0) / 15.0)), t
    assert seq.step(s0, 99.0).phase is Phase.SETTLE  # before the start: clamped to 0


def test_boundaries_land_on_the_right_tick_with_float_time():
    # 250 Hz ticks t_k = k / 250: the phase must switch on the tick whose nominal time is the
    # boundary, although t_k - t0 is not exact in binary floating point.
    e = load_experiment("doublet_v")
    seq = Sequencer(e, "torque")
    rate, k0 = 250, 7
    state = seq.start(k0 / rate)
    first = {}
    for k in range(k0, k0 + int(e.total_s * rate) + 5):
        tick = seq.step(state, k / rate)
        state = tick.state
        first.setdefault(tick.phase, k - k0)
    assert first == {Phase.SETTLE: 0, Phase.EXCITE: 750, Phase.RECOVER: 2250, Phase.DONE: 3750}


def test_a_whole_run_changes_phase_exactly_at_each_transition():
    e = load_experiment("yaw_doublet")
    seq = Sequencer(e, "rates")
    state = seq.initial()
    tick = seq.step(state, 0.0)
    assert (tick.phase, tick.changed, tick.reference, tick.injection) == (Phase.IDLE, False, Reference(), Injection())
    state = seq.start(1.0)
    changes, phases, progress = [], [], []
    amp = math.radians(30.0)
    for k in range(0, 4000):
        t = 1.0 + k * 0.004
        tick = seq.step(state, t)
        state = tick.state
        if tick.changed:
            changes.append((k, tick.phase))
        phases.append(tick.phase)
        progress.append(tick.progress)
        if tick.phase is Phase.EXCITE:
            expected = amp if tick.phase_time_s < 3.0 else -amp
            assert tick.reference == Reference(yaw_offset_rad=expected)
            assert tick.value == expected and tick.frequency_hz is None
        else:
            assert tick.reference == Reference() and tick.value == 0.0
    assert changes == [(0, Phase.SETTLE), (750, Phase.EXCITE), (2250, Phase.RECOVER), (3750, Phase.DONE)]
    assert np.all(np.diff(progress) >= 0) and progress[0] == 0.0 and progress[-1] == 1.0


@pytest.mark.parametrize("stage, amp", [("torque", 0.015), ("rates", 0.6)])
def test_output_injection_per_stage_is_the_sweep(stage, amp):
    e = load_experiment("long_sweep")
    seq = Sequencer(e, stage)
    state = seq.start(0.0)
    sig = e.signal
    for pt in (0.0, 1.5, 10.0, 41.3, 77.9, 79.0):
        tick = seq.step(state, e.settle_s + pt)
        assert tick.phase is Phase.EXCITE
        # independent: scipy chirp (sine phase) times the hand raised-cosine taper
        chirp = ss.chirp(pt, 0.5, 80.0, 15.0, method="quadratic", phi=-90)
        expected = amp * _hand_taper(pt, 80.0, 3.0, 2.0) * float(chirp)
        assert tick.injection.pitch == pytest.approx(expected, abs=1e-12)
        assert (tick.injection.roll, tick.injection.yaw, tick.injection.thrust) == (0, 0, 0)
        assert tick.reference == Reference()
        assert tick.frequency_hz == pytest.approx(0.5 + 14.5 * (pt / 80.0) ** 2)
    assert sig.amplitude == 1.0  # the experiment's own signal is the unit shape


@pytest.mark.parametrize("name, stage, field, amp", [
    ("lat_sweep", "torque", "roll", 0.015),
    ("dir_prbs", "rates", "yaw", 0.8),
    ("dir_prbs", "torque", "yaw", 0.04),
    ("vert_prbs", "rates", "thrust", 0.04),
    ("vert_prbs", "torque", "thrust", 0.04),
])
def test_each_output_channel_lands_on_its_field(name, stage, field, amp):
    e = load_experiment(name)
    seq = Sequencer(e, stage)
    state = seq.start(0.0)
    vals = []
    for k in range(2000):
        tick = seq.step(state, e.settle_s + k * 0.0137)
        inj = tick.injection
        vals.append(getattr(inj, field))
        assert sum(abs(getattr(inj, f)) for f in ("roll", "pitch", "yaw", "thrust")) == abs(vals[-1])
    assert max(np.abs(vals)) == pytest.approx(amp)
    if e.kind == "prbs":
        assert set(np.round(np.abs(vals), 12)) == {amp}


@pytest.mark.parametrize("name, field", [("doublet_u", "u_m_s"), ("doublet_v", "v_m_s"),
                                         ("doublet_w", "w_m_s")])
def test_velocity_doublets_are_references(name, field):
    e = load_experiment(name)
    for stage in ("rates", "torque"):
        seq = Sequencer(e, stage)
        s = seq.start(0.0)
        a = e.amplitude[stage]
        assert getattr(seq.step(s, 3.5).reference, field) == a
        assert getattr(seq.step(s, 6.5).reference, field) == -a
        assert seq.step(s, 6.5).injection == Injection()


def test_abort_zeroes_everything_and_is_final():
    e = load_experiment("long_sweep")
    seq = Sequencer(e, "torque")
    state = seq.start(10.0)
    state = seq.step(state, 30.0).state
    assert state.phase is Phase.EXCITE
    aborted = seq.abort(state, 30.5)
    assert aborted.phase is Phase.ABORTED and aborted.aborted_in is Phase.EXCITE
    t1 = seq.step(aborted, 30.5)
    assert (t1.phase, t1.changed, t1.injection, t1.reference) == (Phase.ABORTED, True, Injection(), Reference())
    assert t1.progress == pytest.approx(20.5 / e.total_s)
    t2 = seq.step(t1.state, 200.0)  # long after the planned end: still aborted, not done
    assert (t2.phase, t2.changed, t2.phase_time_s) == (Phase.ABORTED, False, pytest.approx(169.5))
    assert t2.progress == t1.progress
    assert seq.abort(t2.state, 201.0) == t2.state  # a second abort changes nothing
    done = seq.step(seq.start(0.0), 1e3).state
    assert seq.abort(done, 1e3 + 1) == done  # nothing to abort once done
    idle = seq.abort(seq.initial(), 5.0)
    assert seq.step(idle, 6.0).phase is Phase.ABORTED


def test_replay_is_deterministic():
    e = load_experiment("dir_prbs")
    seq = Sequencer(e, "rates")
    state = seq.start(2.0)
    log = []
    t = 2.0
    for k in range(int(e.total_s * 100) + 50):
        t = 2.0 + k * 0.01
        tick = seq.step(state, t)
        log.append((state, t, tick))
        state = tick.state
        if k == 3000:
            state = seq.abort(state, t)
    # replay any tick from the state it started from, with a new sequencer, in any order
    seq2 = Sequencer(load_experiment("dir_prbs"), "rates")
    rng = np.random.default_rng(0)
    for i in rng.permutation(len(log))[:800]:
        s, t, tick = log[i]
        assert seq2.step(s, t) == tick
        assert seq.step(s, t) == tick
    assert isinstance(log[0][0], SequencerState)


def test_time_going_backwards_does_not_go_back_a_phase():
    seq = Sequencer(load_experiment("doublet_u"), "rates")
    s = seq.step(seq.start(0.0), 10.0).state
    assert s.phase is Phase.RECOVER
    tick = seq.step(s, 4.0)
    assert tick.phase is Phase.RECOVER and tick.reference == Reference() and not tick.changed


def test_bad_inputs():
    e = load_experiment("doublet_u")
    with pytest.raises(ConfigError, match="output stage 'servo'"):
        Sequencer(e, "servo")
    seq = Sequencer(e, "rates")
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError):
            seq.step(seq.start(0.0), bad)
        with pytest.raises(ValueError):
            seq.start(bad)


# --------------------------------------------------------------------------- CLI


def test_cli_table(capsys):
    assert main(["experiments"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:5] == ["NAME", "AXIS", "CHANNEL", "INJECTION", "SIGNAL"]
    rows = {line.split()[0]: line for line in out[1:]}
    assert set(rows) == set(EXPECTED)
    for name, (axis, channel, *_rest) in EXPECTED.items():
        assert f" {axis} " in rows[name] and f" {channel} " in rows[name]
    assert "quadratic_sweep" in rows["long_sweep"] and "88 s" in rows["long_sweep"]
    assert "0.5-15 Hz" in rows["long_sweep"]
    assert "15 s" in rows["doublet_u"] and "30 deg" in rows["yaw_doublet"]


def test_cli_json_matches_catalogue(capsys):
    assert main(["experiments", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    cat = {e.name: e for e in catalogue()}
    assert [d["name"] for d in data] == sorted(EXPECTED)
    for d in data:
        e = cat[d["name"]]
        assert (d["axis"], d["channel"], d["injection"], d["kind"]) == EXPECTED[d["name"]]
        assert d["total_s"] == pytest.approx(e.settle_s + e.excite_s + e.recover_s)
        assert d["band_hz"] == list(e.band_hz)
        assert d["signal"]["type"] == e.signal.type


def test_cli_named_and_unknown(capsys, tmp_path):
    assert main(["experiments", "doublet_u", "--json"]) == 0
    assert [d["name"] for d in json.loads(capsys.readouterr().out)] == ["doublet_u"]
    assert main(["experiments", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown experiment 'nope'" in err and "long_sweep" in err
    f = tmp_path / "long_sweep.yaml"
    f.write_text(yaml.safe_dump(_edit(_base(), "signal.f_start_hz", "a")))
    assert main(["experiments", str(f)]) == 2
    err = capsys.readouterr().err
    assert err == f"antx-offboard: error: {f}: signal.f_start_hz: expected a number, got 'a'\n"


def test_cli_subprocess_json():
    exe = ANTX if ANTX.exists() else shutil.which("antx-offboard")
    assert exe, "the antx-offboard console script is not installed"
    res = subprocess.run([str(exe), "experiments", "--json"], capture_output=True, text=True,
                         timeout=60, cwd=REPO)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert sorted(d["name"] for d in data) == sorted(EXPECTED)
