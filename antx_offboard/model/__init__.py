"""Identified ANT-X model: parameters (value + sigma %), per-axis state space, YAML I/O.

Thesis section 3, equations of the longitudinal, lateral, directional (1) and vertical (2)
models; Tables 1-4. Pure: no I/O except the explicit ``load_model`` / ``save_model``.
"""

from .params import (
    AXES,
    AXIS_PARAMS,
    G,
    AxisModel,
    Model,
    Parameter,
    RATE_AXES,
    RateLoopAxis,
    RateLoopModel,
    load_model,
    model_from_dict,
    model_to_dict,
    save_model,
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
    "load_model",
    "longitudinal",
    "model_from_dict",
    "model_to_dict",
    "save_model",
    "vertical",
]
