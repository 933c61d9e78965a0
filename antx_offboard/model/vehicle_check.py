"""Is this model the vehicle? Signs read from the vehicle's own parameters. Pure.

Two checks a flight-test engineer would make before trusting an inversion:

- hover thrust: the vehicle's MPC_THR_HOVER against the model's g/|Z_d| (the model's control
  derivative Z_d fixes the thrust that carries the weight); beyond ``hover_tol`` (relative) the
  vertical inversion is wrong by as much, and so, most likely, is the rest of the model;
- rate loop: the vehicle's MC_*RATE_{P,I,D,K} against those the model's ``rate_loop`` was
  identified with (``rate_loop.gains``); beyond ``gain_tol`` the rates stage inverts a loop the
  vehicle no longer has.
"""

from __future__ import annotations

from collections.abc import Mapping

from .params import Model

__all__ = ["vehicle_mismatch"]


def vehicle_mismatch(model: Model, params: Mapping[str, float], hover_tol: float = 0.1,
                     gain_tol: float = 0.2) -> list[str]:
    """One line per sign that ``model`` is not the vehicle whose ``params`` these are (empty
    when none). Parameters the vehicle did not report are not checked."""
    out: list[str] = []
    ht = params.get("MPC_THR_HOVER")
    if ht is not None and ht > 0:
        mh = model.hover_thrust
        if abs(ht - mh) > hover_tol * mh:
            out.append(f"hover thrust: the vehicle's MPC_THR_HOVER is {ht:.2f}, model '{model.name}' "
                       f"has g/|Z_d| = {mh:.2f}")
    rl = model.rate_loop
    if rl is not None and rl.gains:
        off = []
        for name, v in rl.gains.items():
            got = params.get(name)
            if got is None:
                continue
            ref = abs(v) if v else 1.0
            if abs(got - v) > gain_tol * ref and abs(got - v) > 1e-6:
                off.append(f"{name} {got:g} (identified with {v:g})")
        if off:
            out.append("rate loop retuned since the model's rate_loop was identified: " + ", ".join(off))
    return out
