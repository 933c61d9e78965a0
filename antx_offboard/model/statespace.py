"""State-space builders per axis (thesis section 3), D = 0, C = I (every state measured).

- longitudinal: x = [u, q, theta],  A = [[X_u, X_q, -g], [M_u, M_q, 0], [0, 1, 0]], B = [X_d, M_d, 0]
- lateral:      x = [v, p, phi],    A = [[Y_v, Y_p,  g], [L_v, L_p, 0], [0, 1, 0]], B = [Y_d, L_d, 0]
- directional:  x = [r, psi],       A = [[N_r, 0], [1, 0]],                          B = [N_d, 0]   (eq. 1)
- vertical:     x = [w],            A = [[Z_w]],                                      B = [Z_d]      (eq. 2)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import Model

__all__ = ["StateSpace", "complete", "directional", "lateral", "longitudinal", "vertical"]


@dataclass(frozen=True)
class StateSpace:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]

    @property
    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    def is_stable(self) -> bool:
        return bool(np.all(self.poles.real < 0))


def _ss(A, B, states, inputs) -> StateSpace:
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n = A.shape[0]
    return StateSpace(A, B, np.eye(n), np.zeros((n, B.shape[1])), tuple(states), tuple(inputs))


def longitudinal(m: Model) -> StateSpace:
    p, g = m.longitudinal, m.g
    A = [[p["X_u"], p["X_q"], -g], [p["M_u"], p["M_q"], 0.0], [0.0, 1.0, 0.0]]
    return _ss(A, [p["X_d"], p["M_d"], 0.0], ("u", "q", "theta"), ("delta_long",))


def lateral(m: Model) -> StateSpace:
    p, g = m.lateral, m.g
    A = [[p["Y_v"], p["Y_p"], g], [p["L_v"], p["L_p"], 0.0], [0.0, 1.0, 0.0]]
    return _ss(A, [p["Y_d"], p["L_d"], 0.0], ("v", "p", "phi"), ("delta_lat",))


def directional(m: Model) -> StateSpace:
    p = m.directional
    return _ss([[p["N_r"], 0.0], [1.0, 0.0]], [p["N_d"], 0.0], ("r", "psi"), ("delta_dir",))


def vertical(m: Model) -> StateSpace:
    p = m.vertical
    return _ss([[p["Z_w"]]], [p["Z_d"]], ("w",), ("delta_vert",))


def complete(m: Model) -> StateSpace:
    """Block-diagonal complete model (thesis 4.1): states u q theta v p phi r psi w."""
    from scipy.linalg import block_diag   # here: scipy.linalg is ~0.25 s of every fly's start-up

    parts = [longitudinal(m), lateral(m), directional(m), vertical(m)]
    A = block_diag(*[s.A for s in parts])
    B = block_diag(*[s.B for s in parts])
    n = A.shape[0]
    return StateSpace(
        A, B, np.eye(n), np.zeros((n, B.shape[1])),
        tuple(x for s in parts for x in s.states), tuple(u for s in parts for u in s.inputs),
    )
