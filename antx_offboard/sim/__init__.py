"""The plants: identified ANT-X model in nonlinear rigid-body kinematics (``plant``), and PX4
SIH's default quad-X as physics (``quadx``). Pure, fixed-step, one interface.

One plant, three users: the core's closed-loop tests, the emulator, the analysis campaigns.
"""

from .plant import (
    NoiseParams,
    Plant,
    PlantParams,
    PlantState,
    RateGains,
    RateLoop,
    measure,
)
from .quadx import QuadXParams, QuadXPlant, QuadXState

__all__ = ["NoiseParams", "Plant", "PlantParams", "PlantState", "QuadXParams", "QuadXPlant", "QuadXState",
           "RateGains", "RateLoop", "measure"]
