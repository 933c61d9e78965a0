"""Vinnicombe nu-gap metric and the generalized stability margin b(P, C), discrete time.

Written by hand (python-control has neither; MATLAB's ``gapmetric``/``ncfmargin`` are the
anchor). Plants x[k+1] = A x + B u, y = C x (strictly proper, as every plant here is, with its
transport delay). With the normalized right coprime factorization P = N M^-1, G = [N; M]
(G~ G = I on the unit circle, G stable):

    delta_nu(P1, P2) = max_w sin(largest principal angle between G1 and G2)
                     = max_w sqrt(1 - sigma_min(G2^H G1)^2)        (the chordal distance)

if det(G2~ G1) has no zero on the unit circle and winding number 0 about the origin, else 1
(Vinnicombe, "Uncertainty and Feedback", 2001, ch. 3). Factors in discrete time: X the
stabilizing DARE solution of (A, B, C'C, I), R = I + B'XB, F = -R^-1 B'XA,
N = (A+BF, B R^-1/2, C, 0), M = (A+BF, B R^-1/2, F, R^-1/2). Poles on the unit circle
(integrators) are fine: the factors stay finite there.

b(P, C) in the positive-feedback convention u = C y (our controllers carry their own sign):
b = 1 / max_w sigma_max([P; I] (I - C P)^-1 [-C, I]) for an internally stable loop, else 0.
delta_nu(P0, P) < b(P0, C) guarantees [P, C] stable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Graph",
    "b_margin",
    "chordal_distance",
    "dare",
    "graph",
    "graphs",
    "nugap",
    "nugap_graphs",
    "unit_circle_grid",
    "winding_ok",
]


def unit_circle_grid(dt: float, n: int = 300, wmin: float = 1e-3) -> np.ndarray:
    """Frequencies [rad/s] on [0, pi/dt], 0 and Nyquist included (for the winding number)."""
    nyq = math.pi / dt
    return np.concatenate([[0.0], np.logspace(math.log10(wmin), math.log10(nyq), n - 2)[:-1],
                           [nyq * 0.9995, nyq]])


@dataclass(frozen=True)
class Graph:
    """Normalized right graph symbol G = [N; M] on a grid: ``G`` (nw, p + m, m)."""

    G: np.ndarray
    p: int
    m: int

    @property
    def N(self) -> np.ndarray:
        return self.G[:, : self.p]

    @property
    def M(self) -> np.ndarray:
        return self.G[:, self.p:]

    def plant(self) -> np.ndarray:
        """P = N M^-1 on the grid (nw, p, m) (inf-like where M is singular)."""
        return np.linalg.solve(np.swapaxes(self.M, 1, 2), np.swapaxes(self.N, 1, 2)).swapaxes(1, 2)


def dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, iters: int = 60) -> np.ndarray:
    """Stabilizing solution of X = A'XA - A'XB(I + B'XB)^-1 B'XA + Q for stacked (..., n, n)
    problems at once, by the structure-preserving doubling algorithm (Chu, Fan, Lin 2005):
    A_{k+1} = A_k W A_k, G_{k+1} = G_k + A_k W G_k A_k', H_{k+1} = H_k + A_k' H_k W A_k with
    W = (I + G_k H_k)^-1, G_0 = B B', H_0 = Q; H_k -> X quadratically. Written by hand: scipy's
    solve_discrete_are solves one problem per call (ms each), this one all samples together."""
    Ak = np.array(A, float)
    G = B @ np.swapaxes(B, -1, -2)
    H = np.array(Q, float)
    eye = np.eye(A.shape[-1])
    for _ in range(iters):
        W = np.linalg.inv(eye + G @ H)
        AW = Ak @ W
        Gn = G + AW @ G @ np.swapaxes(Ak, -1, -2)
        Hn = H + np.swapaxes(Ak, -1, -2) @ H @ W @ Ak
        Ak = AW @ Ak
        done = np.max(np.abs(Hn - H)) <= 1e-12 * max(1.0, float(np.max(np.abs(Hn))))
        G, H = 0.5 * (Gn + np.swapaxes(Gn, -1, -2)), 0.5 * (Hn + np.swapaxes(Hn, -1, -2))
        if done:
            break
    return H


def graphs(A: np.ndarray, B: np.ndarray, C: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Normalized right graph symbols [N; M] of stacked plants (S, n, n), (S, n, m), C (p, n)
    or (S, p, n) at points ``z``: (S, nw, p + m, m)."""
    A = np.asarray(A, float); B = np.asarray(B, float); C = np.asarray(C, float)
    S, n, m = B.shape
    Cs = np.broadcast_to(C, (S,) + C.shape[-2:])
    p = Cs.shape[1]
    X = dare(A, B, np.swapaxes(Cs, 1, 2) @ Cs)
    Bt = np.swapaxes(B, 1, 2)
    R = np.eye(m) + Bt @ X @ B
    F = -np.linalg.solve(R, Bt @ X @ A)
    w, V = np.linalg.eigh(R)
    Rm12 = (V * w[:, None, :] ** -0.5) @ np.swapaxes(V, 1, 2)
    AF = A + B @ F
    BR = B @ Rm12
    Cg = np.concatenate([Cs, F], axis=1)  # (S, p+m, n)
    Dg = np.concatenate([np.zeros((S, p, m)), Rm12], axis=1)
    Z = np.asarray(z, complex)
    M = Z[None, :, None, None] * np.eye(n) - AF[:, None]  # (S, nw, n, n)
    Xs = np.linalg.solve(M, np.broadcast_to(BR[:, None], (S, len(Z), n, m)).astype(complex))
    return Cg[:, None] @ Xs + Dg[:, None]


def graph(A: np.ndarray, B: np.ndarray, C: np.ndarray, z: np.ndarray) -> Graph:
    """Normalized right coprime factors of the discrete plant (A, B, C, 0) at points ``z``."""
    A = np.asarray(A, float); B = np.asarray(B, float); C = np.asarray(C, float)
    G = graphs(A[None], B[None], C, z)[0]
    return Graph(G, C.shape[0], B.shape[1])


def winding_ok(det: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """det(G2~ G1) on the half circle (..., nw): nonzero and winding number 0."""
    nz = np.all(np.abs(det) > tol, axis=-1)
    ph = np.unwrap(np.angle(det), axis=-1)
    wno = 2.0 * (ph[..., -1] - ph[..., 0]) / (2.0 * math.pi)
    return nz & (np.abs(wno) < 0.5)


def nugap_graphs(G1: Graph, G2: Graph, tol: float = 1e-9) -> tuple[float, np.ndarray, bool]:
    """(delta_nu, chordal distance per grid point, winding condition holds). The grid must be
    :func:`unit_circle_grid` (0 to Nyquist, dense enough to follow the phase of the determinant)."""
    K = np.conj(np.swapaxes(G2.G, 1, 2)) @ G1.G  # (nw, m, m)
    s = np.linalg.svd(K, compute_uv=False)
    smin = np.clip(s[:, -1], 0.0, 1.0)
    kappa = np.sqrt(np.clip(1.0 - smin**2, 0.0, 1.0))
    # full circle = twice the half circle for real systems (conjugate symmetry)
    ok = bool(winding_ok(np.linalg.det(K), tol))
    return (float(np.max(kappa)) if ok else 1.0), kappa, ok


def chordal_distance(P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """Pointwise chordal distance of two frequency responses (nw, p, m):
    sigma_max((I + P2 P2^H)^-1/2 (P2 - P1) (I + P1^H P1)^-1/2)."""
    out = np.empty(P1.shape[0])
    for k in range(P1.shape[0]):
        a, b = P1[k], P2[k]
        L = _inv_sqrt(np.eye(b.shape[0]) + b @ b.conj().T)
        Rr = _inv_sqrt(np.eye(a.shape[1]) + a.conj().T @ a)
        out[k] = np.linalg.norm(L @ (b - a) @ Rr, 2)
    return out


def _inv_sqrt(H: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(H)
    return (V * w ** -0.5) @ V.conj().T


def nugap(A1, B1, C1, A2, B2, C2, dt: float, n: int = 400) -> float:
    """delta_nu of two discrete plants (A, B, C, 0) with sample time ``dt`` [s]."""
    z = np.exp(1j * unit_circle_grid(dt, n) * dt)
    return nugap_graphs(graph(A1, B1, C1, z), graph(A2, B2, C2, z))[0]


def b_margin(P: np.ndarray, K: np.ndarray, stable: bool) -> tuple[float, np.ndarray]:
    """b(P, C) from frequency responses P (nw, p, m) and C = K (nw, m, p), u = K y.
    ``stable``: the closed loop [P, K] is internally stable (else b = 0)."""
    nw, _p, m = P.shape
    Im = np.eye(m)
    Sinv = np.linalg.inv(Im - K @ P)  # (nw, m, m)
    left = np.concatenate([P @ Sinv, Sinv], axis=1)  # [P; I](I - CP)^-1  (nw, p+m, m)
    right = np.concatenate([-K, np.broadcast_to(Im, (nw, m, m))], axis=2)  # [-C, I] (m, p+m)
    H = left @ right
    s = np.linalg.svd(H, compute_uv=False)[:, 0]
    inv = 1.0 / s
    return (float(np.min(inv)) if stable else 0.0), inv
