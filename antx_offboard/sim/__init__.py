"""The plant: identified ANT-X model in nonlinear rigid-body kinematics. Pure, fixed-step.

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

__all__ = ["NoiseParams", "Plant", "PlantParams", "PlantState", "RateGains", "RateLoop", "measure"]
