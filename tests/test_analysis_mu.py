"""Structured singular value bounds (analysis.mu) against exhaustive search over the box."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from antx_offboard.analysis.mu import loop_mu, mu_bounds
from antx_offboard.files import load_config, load_model
from antx_offboard.model.params import AXES, AxisModel
from antx_offboard.paths import default_model_path


def _true_real_mu(M: np.ndarray) -> float:
    """1 / smallest alpha with det(I - alpha M diag(delta)) = 0 for some |delta_i| <= 1.
    det(I - M diag(delta)) is affine in each delta_i (multilinear), so over the box it is
    smallest at a vertex; det = 1 at delta = 0: singular inside alpha*box iff the minimum over
    the vertices is <= 0. Bisection on alpha."""
    n = M.shape[0]
    verts = np.array(list(itertools.product((-1.0, 1.0), repeat=n)))

    def singular(a: float) -> bool:
        return min(np.linalg.det(np.eye(n) - a * M @ np.diag(v)).real for v in verts) <= 0.0

    hi = 1.0
    while not singular(hi):
        hi *= 2.0
        if hi > 1e6:
            return 0.0
    lo = 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if singular(mid) else (mid, hi)
    return 1.0 / hi


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_bounds_bracket_exhaustive_real_mu(seed):
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((3, 3))
    true = _true_real_mu(M)
    up, lo = mu_bounds(M[None].astype(complex), n_dirs=64)
    assert lo[0] <= true * (1 + 1e-9)
    assert up[0] >= true * (1 - 1e-6)
    assert up[0] >= lo[0]


def test_upper_above_lower_on_a_complex_sweep():
    rng = np.random.default_rng(7)
    A, B = rng.standard_normal((4, 4)), rng.standard_normal((4, 4))
    w = np.linspace(0.0, 3.0, 25)
    Mw = np.stack([A + 1j * wk * B / (1 + wk) for wk in w])
    up, lo = mu_bounds(Mw, n_dirs=64)
    assert np.all(up >= lo - 1e-12)
    # at w = 0 M is real: the vertex search finds a positive lower bound
    assert lo[0] > 0.0


def test_thesis_loop_mu_brackets_and_is_robust():
    cfg = load_config().controller
    model = load_model(default_model_path())
    r = loop_mu(model, cfg, output="torque")
    assert r.available
    assert np.all(r.upper >= r.lower - 1e-9)
    assert 0.0 < r.peak_lower <= r.peak_upper < 1.0 and r.robust
    assert r.sigma_scale_limit == pytest.approx(1.0 / r.peak_upper)
    assert "N_d" in r.params and "Y_p" not in r.params  # Y_p = 0: no sigma in absolute terms


def test_no_sigmas_is_a_result_not_a_crash():
    cfg = load_config().controller
    model = load_model(default_model_path())
    axes = {a: AxisModel(a, {k: dataclasses.replace(p, sigma_pct=0.0)
                             for k, p in model.axis(a).params.items()}) for a in AXES}
    m0 = dataclasses.replace(model, rate_loop=None, **axes)
    r = loop_mu(m0, cfg, output="torque")
    assert not r.available and not r.robust and "no sigmas" in r.reason
