"""Identified ANT-X model: parameters (value + sigma %), per-axis state space, YAML I/O.

Thesis section 3, equations of the longitudinal, lateral, directional (1) and vertical (2)
models; Tables 1-4. Pure: no I/O (the
file is read and written by :mod:`antx_offboard.files`).
"""

from .params import (
    AXES,
    AXIS_PARAMS,
    RATE_AXES,
    AxisModel,
    G,
    Model,
    Parameter,
    RateLoopAxis,
    RateLoopModel,
    model_from_dict,
    model_to_dict,
)
from .statespace import StateSpace, complete, directional, lateral, longitudinal, vertical

__all__ = [
    "AXES",
    "AXIS_PARAMS",
    "G",
    "AxisModel",
    "Model",
    "Parameter",
    "RATE_AXES",
    "RateLoopAxis",
    "RateLoopModel",
    "StateSpace",
    "complete",
    "directional",
    "lateral",
    "longitudinal",
    "model_from_dict",
    "model_to_dict",
    "vertical",
]
