"""Model package: thesis Tables 1-4 and the per-axis state spaces (section 3)."""

from pathlib import Path

import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose

from antx_offboard.errors import ConfigError
from antx_offboard.model import complete, directional, lateral, load_model, longitudinal, vertical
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
