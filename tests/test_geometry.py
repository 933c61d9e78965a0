"""antx_offboard.geometry against scipy.spatial.transform.Rotation (an independent implementation)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from antx_offboard import geometry as G

rng = np.random.default_rng(7)
# random attitudes away from the ZYX singularity, plus a few edge cases
EULERS = [tuple(x) for x in np.column_stack([
    rng.uniform(-math.pi, math.pi, 40), rng.uniform(-1.5, 1.5, 40), rng.uniform(-math.pi, math.pi, 40)])]
EULERS += [(0.0, 0.0, 0.0), (0.3, -0.2, 3.1), (-2.9, 0.1, -3.0)]
VECS = [tuple(v) for v in rng.normal(size=(len(EULERS), 3))]


def _scipy(e):
    # ZYX intrinsic = 'ZYX' uppercase with (yaw, pitch, roll); as_matrix is body -> world
    return Rotation.from_euler("ZYX", [e[2], e[1], e[0]])


def _wxyz(r: Rotation) -> np.ndarray:
    x, y, z, w = r.as_quat()
    return np.array([w, x, y, z])


def _same_quat(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return np.allclose(a, b, atol=1e-12) or np.allclose(a, -b, atol=1e-12)


@pytest.mark.parametrize("e", EULERS)
def test_euler_quat_dcm_match_scipy(e):
    r = _scipy(e)
    assert _same_quat(G.euler_to_quat(*e), _wxyz(r))
    assert np.allclose(G.euler_to_dcm(*e), r.as_matrix(), atol=1e-12)
    assert np.allclose(G.quat_to_dcm(G.euler_to_quat(*e)), r.as_matrix(), atol=1e-12)
    roll, pitch, yaw = G.quat_to_euler(*_wxyz(r))
    assert np.allclose([yaw, pitch, roll], r.as_euler("ZYX"), atol=1e-9)


@pytest.mark.parametrize("e,v", list(zip(EULERS, VECS)))
def test_frame_changes_match_scipy(e, v):
    r = _scipy(e)
    q = G.euler_to_quat(*e)
    assert np.allclose(G.body_to_ned(*e, *v), r.apply(v), atol=1e-12)
    assert np.allclose(G.ned_to_body(*e, *v), r.inv().apply(v), atol=1e-12)
    assert np.allclose(G.quat_rotate(q, v), r.apply(v), atol=1e-12)
    assert np.allclose(G.quat_rotate_inv(q, v), r.inv().apply(v), atol=1e-12)
    assert np.allclose(G.quat_body_z(q), r.as_matrix()[:, 2], atol=1e-12)
    assert np.allclose(G.gravity_body(q, 9.81), r.inv().apply([0, 0, 9.81]), atol=1e-12)


# each Shepperd branch: trace > 0, then R00, R11, R22 largest (rotations of ~180 deg about x, y, z)
DCM_CASES = EULERS + [(3.0, 0.05, 0.1), (3.1, 0.1, 3.0), (0.1, 0.05, 3.0), (math.pi, 0.0, 0.0),
                      (0.0, 0.0, math.pi)]


@pytest.mark.parametrize("e", DCM_CASES)
def test_dcm_to_quat_matches_scipy(e):
    r = _scipy(e)
    q = G.dcm_to_quat(tuple(tuple(row) for row in r.as_matrix()))
    assert _same_quat(q, _wxyz(Rotation.from_matrix(r.as_matrix())))
    assert q[0] >= 0.0


def test_dcm_to_quat_takes_every_branch():
    # the cases above reach each of Shepperd's four branches (trace > 0, else largest diagonal)
    picked = set()
    for e in DCM_CASES:
        m = _scipy(e).as_matrix()
        picked.add(0 if np.trace(m) > 0 else 1 + int(np.argmax(np.diag(m))))
    assert picked == {0, 1, 2, 3}


def test_qmul_qconj_qcanon_match_scipy():
    for a, b in zip(EULERS, EULERS[::-1]):
        ra, rb = _scipy(a), _scipy(b)
        assert _same_quat(G.qmul(G.euler_to_quat(*a), G.euler_to_quat(*b)), _wxyz(ra * rb))
        assert _same_quat(G.qconj(G.euler_to_quat(*a)), _wxyz(ra.inv()))
        assert G.qcanon(tuple(-_wxyz(ra)))[0] >= 0.0


def test_quat_derivative_integrates_to_scipy_rotation():
    # constant body rate w for T: q(T) = q0 (x) exp(0.5 w T), i.e. scipy's q0 * from_rotvec(w T)
    q = G.euler_to_quat(0.2, -0.4, 1.0)
    w = (0.7, -1.1, 0.4)
    T, n = 1.0, 2000
    h = T / n
    for _ in range(n):   # RK4 on the kinematics
        k1 = G.quat_derivative(q, w)
        k2 = G.quat_derivative(tuple(a + 0.5 * h * b for a, b in zip(q, k1)), w)
        k3 = G.quat_derivative(tuple(a + 0.5 * h * b for a, b in zip(q, k2)), w)
        k4 = G.quat_derivative(tuple(a + h * b for a, b in zip(q, k3)), w)
        q = tuple(a + h / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(q, k1, k2, k3, k4))
    expect = _scipy((0.2, -0.4, 1.0)) * Rotation.from_rotvec(np.array(w) * T)
    assert _same_quat(np.round(q, 9), np.round(_wxyz(expect), 9))


def test_quat_between_maps_src_to_dst():
    for v, u in itertools.pairwise(VECS):
        s, d = G.unit(v), G.unit(u)
        q = G.quat_between(s, d)
        assert np.allclose(G.quat_rotate(q, s), d, atol=1e-9)
    s = (1.0, 0.0, 0.0)
    assert np.allclose(G.quat_rotate(G.quat_between(s, (-1.0, 0.0, 0.0)), s), (-1, 0, 0), atol=1e-9)


def test_wrap_pi_and_vectors():
    for a in np.linspace(-20, 20, 101):
        w = G.wrap_pi(a)
        assert -math.pi <= w < math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
    assert G.wrap_pi(math.pi) == -math.pi
    a, b = (1.0, 2.0, 3.0), (-2.0, 0.5, 4.0)
    assert np.allclose(G.cross(a, b), np.cross(a, b))
    assert G.dot(a, b) == pytest.approx(float(np.dot(a, b)))
    assert G.norm(a) == pytest.approx(float(np.linalg.norm(a)))
    assert G.unit((0.0, 0.0, 0.0)) == (0.0, 0.0, 1.0)
