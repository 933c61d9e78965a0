"""Post-flight grey-box identification (thesis section 3): pure core, no I/O.

    from antx_offboard.ident import AxisData, identify_axis, validate_axis, to_model
    res = identify_axis(AxisData("longitudinal", t, u, {"q": q, "u": ub}, Ts), start_model)
    res.parameters["M_d"].value, res.parameters["M_d"].sigma_pct, res.fit["q"].vaf_pct

Frequency-domain output error for longitudinal/lateral (``freqdomain``), time-domain output
error for directional/vertical and the rate loop (``timedomain``), Cramér-Rao sigmas, VAF and
NRMSE (``stats``), the quad-X allocation inversion for motor outputs (``allocation``).
"""

from .api import (
    AXIS_ALIASES,
    DEFAULT_OUTPUTS,
    RATE_OUTPUT,
    identify_axis,
    to_model,
    validate_axis,
)
from .freqdomain import IdentError, excited_band, frequency_response
from .stats import cramer_rao, nrmse, vaf_pct
from .types import AxisData, AxisResult, Estimate, FreqResponse, OutputFit, TimeHistory

__all__ = [
    "AXIS_ALIASES", "DEFAULT_OUTPUTS", "RATE_OUTPUT", "AxisData", "AxisResult", "Estimate",
    "FreqResponse", "IdentError", "OutputFit", "TimeHistory", "cramer_rao", "excited_band",
    "frequency_response", "identify_axis", "nrmse", "to_model", "validate_axis", "vaf_pct",
]
