"""Model package: thesis Tables 1-4 and the per-axis state spaces (section 3)."""

import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose

from antx_offboard.errors import ConfigError
from antx_offboard.files import load_model
from antx_offboard.model import complete, directional, lateral, longitudinal, vertical
from antx_offboard.paths import default_model_path

G = 9.80665


@pytest.fixture(scope="module")
def model():
    return load_model(default_model_path())


def test_tables_1_to_4_values_and_sigmas(model):
    # Typed in from the thesis tables, not read back from the YAML.
    expected = {
        "X_u": (-0.1015, 21.448), "X_q": (-0.043954, 18.86), "X_d": (6.8626, 5.7967),
        "M_u": (3.191, 7.8898), "M_q": (0.72024, 13.919), "M_d": (574.61, 0.99916),
        "Y_v": (-0.27567, 15.543), "Y_p": (0.0, 90.737), "Y_d": (-2.645, 16.391),
        "L_v": (3.7846, 9.1561), "L_p": (1.1364, 10.333), "L_d": (686.6, 0.81786),
        "N_r": (-17.981, 3.1124), "N_d": (257.06, 1.7156),
        "Z_w": (-0.615141, 1.9633), "Z_d": (-23.748, 0.3948),
    }
    for name, (value, sigma) in expected.items():
        p = model._param(name)
        assert p.value == value, name
        assert p.sigma_pct == sigma, name


def test_hover_thrust_is_g_over_Zd(model):
    assert_allclose(model.hover_thrust, 9.80665 / 23.748)
    assert 0.41 < model.hover_thrust < 0.42


def test_longitudinal_matrices_and_open_loop_instability(model):
    ss = longitudinal(model)
    A = np.array([[-0.1015, -0.043954, -G], [3.191, 0.72024, 0], [0, 1, 0]])
    assert_allclose(ss.A, A)
    assert_allclose(ss.B.ravel(), [6.8626, 574.61, 0])
    # poles cross-checked against numpy on the hand-typed matrix

    roots = np.roots(np.poly(A))
    assert_allclose(np.sort_complex(roots), np.sort_complex(ss.poles), rtol=1e-9)
    assert np.max(ss.poles.real) > 0, "thesis: longitudinal dynamics are unstable"
    assert not ss.is_stable()


def test_lateral_matrices_and_open_loop_instability(model):
    ss = lateral(model)
    assert_allclose(ss.A, [[-0.27567, 0.0, G], [3.7846, 1.1364, 0], [0, 1, 0]])
    assert_allclose(ss.B.ravel(), [-2.645, 686.6, 0])
    assert np.max(ss.poles.real) > 0


def test_directional_and_vertical_are_stable_or_marginal(model):
    d, v = directional(model), vertical(model)
    assert_allclose(sorted(d.poles.real), [-17.981, 0.0])
    assert_allclose(v.poles, [-0.615141])


def test_complete_model_is_block_diagonal(model):
    c = complete(model)
    assert c.A.shape == (9, 9) and c.B.shape == (9, 4)
    assert c.states == ("u", "q", "theta", "v", "p", "phi", "r", "psi", "w")
    assert_allclose(c.A[:3, 3:], 0)
    assert_allclose(c.B[8, 3], -23.748)


def test_perturbed_models_follow_sigmas_and_are_seeded(model):
    a = model.perturbed(np.random.default_rng(7))
    b = model.perturbed(np.random.default_rng(7))
    assert a.values() == b.values()
    draws = np.array([model.perturbed(np.random.default_rng(s)).value("M_q") for s in range(2000)])
    assert_allclose(draws.mean(), 0.72024, rtol=0.02)
    assert_allclose(draws.std(), 0.72024 * 0.13919, rtol=0.06)
    assert model.shifted({"M_d": 1.0}).value("M_d") == pytest.approx(574.61 * (1 + 0.0099916))


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d["longitudinal"].pop("M_d"), "longitudinal.M_d"),
        (lambda d: d["lateral"]["L_p"].update(value="fast"), "lateral.L_p.value"),
        (lambda d: d.pop("vertical"), "vertical"),
        (lambda d: d["directional"]["N_d"].update(value=0), "directional.N_d.value"),
        (lambda d: d["vertical"]["Z_w"].update(sigma_pct=-1), "vertical.Z_w.sigma_pct"),
    ],
)
def test_malformed_model_names_file_and_field(tmp_path: Path, mutate, field):
    data = yaml.safe_load(default_model_path().read_text())
    mutate(data)
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as exc:
        load_model(bad)
    msg = str(exc.value)
    assert str(bad) in msg and field in msg and "\n" not in msg


def test_missing_and_invalid_model_files(tmp_path: Path):
    with pytest.raises(ConfigError, match="not found"):
        load_model(tmp_path / "nope.yaml")
    (tmp_path / "x.yaml").write_text("longitudinal: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_model(tmp_path / "x.yaml")


# --------------------------------------------------------------------------- rate_loop block

_RATE_LOOP = {
    "roll": {"tau_s": {"value": 0.05, "unit": "s", "sigma_pct": 4.0}, "delay_s": {"value": 0.008, "sigma_pct": 10.0}},
    "pitch": {"tau_s": 0.05, "delay_s": 0.008},
    "yaw": {"tau_s": {"value": 0.12}, "delay_s": {"value": 0.0}},
    "gains": {"MC_ROLLRATE_P": 0.15},
}


def _with_rate_loop(rl):
    import copy

    from antx_offboard.model import model_to_dict
    from antx_offboard.paths import default_model_path

    d = model_to_dict(load_model(default_model_path()))
    d["rate_loop"] = copy.deepcopy(rl)
    return d


def test_rate_loop_block_loads_and_round_trips():
    from antx_offboard.model import model_from_dict, model_to_dict

    m = model_from_dict(_with_rate_loop(_RATE_LOOP), "x.yaml")
    assert m.rate_loop is not None
    assert m.rate_loop.roll.tau_s.value == 0.05 and m.rate_loop.roll.tau_s.sigma_pct == 4.0
    assert m.rate_loop.pitch.delay_s.unit == "s" and m.rate_loop.yaw.tau_s.value == 0.12
    assert m.rate_loop.gains == {"MC_ROLLRATE_P": 0.15}
    again = model_from_dict(model_to_dict(m), "y.yaml")
    assert again.rate_loop == m.rate_loop
    assert "rate_loop" not in m.meta


def test_model_without_rate_loop_has_none():
    from antx_offboard.model import model_from_dict, model_to_dict
    from antx_offboard.paths import default_model_path

    d = model_to_dict(load_model(default_model_path()))
    d.pop("rate_loop", None)
    assert model_from_dict(d, "x.yaml").rate_loop is None


@pytest.mark.parametrize("mutate, needle", [
    (lambda rl: rl.pop("yaw"), "rate_loop.yaw: missing section"),
    (lambda rl: rl["roll"].pop("delay_s"), "rate_loop.roll.delay_s: missing parameter"),
    (lambda rl: rl["pitch"].update(tau_s=0.0), "rate_loop.pitch.tau_s.value: must be > 0"),
    (lambda rl: rl["pitch"].update(delay_s=-0.01), "rate_loop.pitch.delay_s.value: must be >= 0"),
    (lambda rl: rl["roll"].update(bandwidth=3), "rate_loop.roll.bandwidth: unknown field"),
    (lambda rl: rl["roll"].update(tau_s="fast"), "rate_loop.roll.tau_s: expected a number"),
])
def test_rate_loop_errors_name_the_field(mutate, needle):
    import copy

    from antx_offboard.errors import ConfigError
    from antx_offboard.model import model_from_dict

    rl = copy.deepcopy(_RATE_LOOP)
    mutate(rl)
    with pytest.raises(ConfigError, match=re.escape(needle)):
        model_from_dict(_with_rate_loop(rl), "m.yaml")


def test_vehicle_mismatch_hover_thrust_and_rate_gains():
    from antx_offboard.model import model_from_dict
    from antx_offboard.model.vehicle_check import vehicle_mismatch

    m = load_model(default_model_path())                       # g/|Z_d| = 9.80665/23.748 = 0.413
    assert vehicle_mismatch(m, {"MPC_THR_HOVER": 0.42}) == []    # within 10 %
    (line,) = vehicle_mismatch(m, {"MPC_THR_HOVER": 0.50})       # the SIH quad's
    assert "MPC_THR_HOVER is 0.50" in line and "0.41" in line
    d = _with_rate_loop(_RATE_LOOP)                               # identified with MC_ROLLRATE_P 0.15
    mm = model_from_dict(d, "x.yaml")
    assert vehicle_mismatch(mm, {"MC_ROLLRATE_P": 0.16}) == []
    (line,) = vehicle_mismatch(mm, {"MC_ROLLRATE_P": 0.25})
    assert "MC_ROLLRATE_P 0.25 (identified with 0.15)" in line
    assert vehicle_mismatch(mm, {}) == []
