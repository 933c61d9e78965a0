"""nu-gap and b(P, C) (analysis.nugap) against brute-force frequency sweeps."""

from __future__ import annotations

import control
import numpy as np
import pytest

from antx_offboard.analysis.nugap import (
    b_margin,
    graph,
    nugap,
    nugap_graphs,
    unit_circle_grid,
)

DT = 0.01


def _ss(num, den):
    s = control.tf2ss(control.tf(num, den, DT))
    return np.asarray(s.A), np.asarray(s.B), np.asarray(s.C)


def _brute_chordal(num1, den1, num2, den2, n=20000):
    w = np.linspace(1e-7, np.pi / DT, n)  # z = 1 itself: the integrator's pole
    z = np.exp(1j * w * DT)
    p1 = np.polyval(num1, z) / np.polyval(den1, z)
    p2 = np.polyval(num2, z) / np.polyval(den2, z)
    return np.max(np.abs(p1 - p2) / np.sqrt((1 + abs(p1) ** 2) * (1 + abs(p2) ** 2)))


CASES = [
    (([1.0], [1.0, -0.5]), ([1.3], [1.0, -0.6])),
    (([0.2, 0.1], [1.0, -1.2, 0.5]), ([0.25, 0.05], [1.0, -1.1, 0.45])),
    (([0.05], [1.0, -1.0]), ([0.06], [1.0, -0.99])),   # integrator vs a slow stable pole
    (([0.5], [1.0, -0.9]), ([0.8], [1.0, -1.05])),     # stable vs unstable, winding ok
]


@pytest.mark.parametrize("p1,p2", CASES)
def test_nugap_matches_brute_force_chordal_distance(p1, p2):
    a = _ss(*p1)
    b = _ss(*p2)
    d = nugap(*a, *b, DT, n=3000)
    assert d == pytest.approx(_brute_chordal(*p1, *p2), rel=2e-3, abs=1e-4)


def test_nugap_zero_symmetric_bounded():
    a, b = _ss(*CASES[1][0]), _ss(*CASES[1][1])
    assert nugap(*a, *a, DT) == pytest.approx(0.0, abs=1e-6)
    assert nugap(*a, *b, DT) == pytest.approx(nugap(*b, *a, DT), rel=1e-9)
    far = _ss([5.0], [1.0, 1.5])  # pole at -1.5: unstable, different sign: winding fails
    d = nugap(*a, *far, DT)
    assert 0.0 <= d <= 1.0


def test_winding_condition_gives_one():
    # P1 = 1/(z - 0.5), P2 = -P1: det(G2~ G1) = |M1|^2 (1 - |P1|^2) changes sign where |P1|
    # crosses 1 (|P1| goes from 2 to 2/3): a zero on the circle, delta_nu = 1
    a = _ss([1.0], [1.0, -0.5])
    b = _ss([-1.0], [1.0, -0.5])
    z = np.exp(1j * unit_circle_grid(DT, 2000) * DT)
    d, kappa, ok = nugap_graphs(graph(*a, z), graph(*b, z))
    assert not ok and d == 1.0 and kappa.max() <= 1.0


def test_graph_is_normalized():
    a = _ss(*CASES[2][0])
    z = np.exp(1j * unit_circle_grid(DT, 200) * DT)
    G = graph(*a, z).G
    gg = np.conj(np.swapaxes(G, 1, 2)) @ G
    np.testing.assert_allclose(gg, np.broadcast_to(np.eye(1), gg.shape), atol=1e-9)


def test_b_margin_siso_matches_formula():
    # SISO: b = min_w |1 - C P| / sqrt((1 + |P|^2)(1 + |C|^2))
    num, den = [0.1], [1.0, -0.9]
    w = np.linspace(1e-3, np.pi / DT, 4000)
    z = np.exp(1j * w * DT)
    P = (np.polyval(num, z) / np.polyval(den, z))[:, None, None]
    K = np.full_like(P, -2.0)  # u = -2 y: negative feedback, closed-loop pole 0.9 - 0.2 = 0.7
    b, _ = b_margin(P, K, stable=True)
    ref = np.min(np.abs(1 - K[:, 0, 0] * P[:, 0, 0])
                 / np.sqrt((1 + abs(P[:, 0, 0]) ** 2) * (1 + abs(K[:, 0, 0]) ** 2)))
    assert b == pytest.approx(ref, rel=1e-9)
    assert b_margin(P, K, stable=False)[0] == 0.0
