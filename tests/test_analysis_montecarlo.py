"""Monte Carlo and open-loop uncertainty (analysis.montecarlo)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from antx_offboard.analysis.linear import analyze_nominal
from antx_offboard.analysis.montecarlo import draw_specs, inverted_open_loop, monte_carlo
from antx_offboard.files import load_config, load_model
from antx_offboard.model.params import AXES, AxisModel
from antx_offboard.paths import default_model_path


@pytest.fixture(scope="module")
def setup():
    return load_config().controller, load_model(default_model_path())


def _no_sigmas(model):
    axes = {a: AxisModel(a, {k: dataclasses.replace(p, sigma_pct=0.0)
                             for k, p in model.axis(a).params.items()}) for a in AXES}
    return dataclasses.replace(model, **axes)


def test_zero_sigmas_give_identical_stable_samples(setup):
    cfg, model = setup
    m0 = _no_sigmas(model)
    r = monte_carlo(m0, cfg, output="torque", samples=20, seed=3, step_samples=5)
    assert r.samples == 20 and r.fraction_stable == 1.0
    np.testing.assert_allclose(r.spectral_radius, r.spectral_radius[0], rtol=0, atol=0)
    np.testing.assert_array_equal(np.sort_complex(r.poles[7]), np.sort_complex(r.poles[0]))
    np.testing.assert_allclose(r.nu_gap, 0.0, atol=1e-6)
    assert r.fraction_guaranteed == 1.0
    nom, _ = analyze_nominal(m0, cfg, output="torque", channels=())
    np.testing.assert_allclose(np.sort_complex(r.poles[0]), np.sort_complex(nom.poles), atol=1e-9)
    for v in r.disk_margin.values():
        np.testing.assert_allclose(v, v[0], rtol=1e-12)
        assert v[0] > 0.3


def test_reproducible_by_seed_and_seed_matters(setup):
    cfg, model = setup
    a = monte_carlo(model, cfg, output="torque", samples=15, seed=11, step_samples=0)
    b = monte_carlo(model, cfg, output="torque", samples=15, seed=11, step_samples=0)
    c = monte_carlo(model, cfg, output="torque", samples=15, seed=12, step_samples=0)
    np.testing.assert_array_equal(a.spectral_radius, b.spectral_radius)
    np.testing.assert_array_equal(a.nu_gap, b.nu_gap)
    assert not np.array_equal(a.spectral_radius, c.spectral_radius)


def test_draws_follow_the_sigmas(setup):
    _cfg, model = setup
    specs = draw_specs(model, "torque", 4000, seed=5)
    nd = np.array([s.values["N_d"] for s in specs])
    p = model.directional.params["N_d"]
    assert np.mean(nd) == pytest.approx(p.value, rel=3 * p.sigma_pct / 100 / np.sqrt(4000) + 1e-4)
    assert np.std(nd) == pytest.approx(p.sigma, rel=0.05)


def test_inverted_open_loop_pole_moves_by_the_hand_formula(setup):
    _cfg, model = setup
    ol = inverted_open_loop(model, samples=200, seed=0)
    assert ol.nominal == {"roll": 0.0, "pitch": 0.0, "yaw": 0.0, "w": 0.0}
    # yaw: r' = N_r r + N_d d, d = (nu - N_r^ r)/N_d^ ; +1 sigma on N_r moves the pole by sigma
    nr = model.directional.params["N_r"]
    assert ol.one_sigma["yaw"]["N_r"] == pytest.approx(nr.sigma)
    # +1 sigma on N_d: pole = N_r - (N_d + s)/N_d N_r = -s/N_d N_r
    nd = model.directional.params["N_d"]
    assert ol.one_sigma["yaw"]["N_d"] == pytest.approx(-nd.sigma / nd.value * nr.value)
    # yaw is the most uncertain inverted axis of the ANT-X (the thesis's finding)
    assert max(ol.spread, key=lambda a: ol.spread[a]["std"]) == "yaw"


def test_structured_graphs_equal_the_generic_factorization(setup):
    from antx_offboard.analysis.linear import build_plant, delay_chain_length
    from antx_offboard.analysis.montecarlo import _graphs_structured
    from antx_offboard.analysis.nugap import graphs, unit_circle_grid

    _cfg, model = setup
    specs = draw_specs(model, "rates", 4, seed=2)  # rate_loop delays: a delay line of 3-4 slots
    L = delay_chain_length(specs, 0.004)
    ps = [build_plant(s, 0.004, L) for s in specs]
    A = np.stack([p.A for p in ps]); B = np.stack([p.B for p in ps])
    z = np.exp(1j * unit_circle_grid(0.004, 120) * 0.004)
    g1 = graphs(A, B, ps[0].C, z)
    g2 = _graphs_structured(A, B, ps[0].C, z, ps[0].n_airframe, L)
    np.testing.assert_allclose(g2, g1, atol=1e-10)
