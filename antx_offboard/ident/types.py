"""Data and result types of the identification core (frozen dataclasses, SI units)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

__all__ = ["AxisData", "AxisResult", "Estimate", "FreqResponse", "OutputFit", "TimeHistory"]


@dataclass(frozen=True)
class AxisData:
    """Measured data of one axis over the excitation window, uniformly sampled.

    ``u`` is the total control input on the axis (normalized torque/thrust deviation from trim,
    or the rate setpoint for a rate-loop axis), ``y`` maps model state names (``u``, ``q``,
    ``theta``, ``v``, ``p``, ``phi``, ``r``, ``w``; rate axes: ``p``/``q``/``r``) to the measured
    deviations from trim. ``t`` [s] from the window start, ``Ts`` [s] the sample period.
    ``band_hint_hz``: the excitation band the experiment was designed for (None: from the input
    spectrum).
    """

    axis: str
    t: np.ndarray
    u: np.ndarray
    y: Mapping[str, np.ndarray]
    Ts: float
    source: str = ""
    band_hint_hz: tuple[float, float] | None = None
    input_name: str = ""

    @property
    def duration_s(self) -> float:
        return float(len(self.u) * self.Ts)


@dataclass(frozen=True)
class Estimate:
    """One estimated (or fixed) parameter: value [unit], Cramér-Rao 1-sigma (absolute)."""

    name: str
    value: float
    unit: str
    sigma: float
    fixed: bool = False
    flagged: bool = False

    @property
    def sigma_pct(self) -> float:
        """100 sigma / |value| (inf for a zero value that was estimated, 0 when fixed)."""
        if self.fixed:
            return 0.0
        if self.value == 0.0:
            return float("inf")
        return 100.0 * self.sigma / abs(self.value)


@dataclass(frozen=True)
class OutputFit:
    """Fit of one output: VAF [%] and NRMSE (-)."""

    vaf_pct: float
    nrmse: float


@dataclass(frozen=True)
class FreqResponse:
    """Measured (spectral estimate) and model frequency response of one output, for reports."""

    f_hz: np.ndarray
    measured: np.ndarray  #: complex, output/input
    model: np.ndarray  #: complex, output/input
    coherence: np.ndarray  #: squared coherence (0..1)
    used: np.ndarray  #: bool, frequencies used in the fit


@dataclass(frozen=True)
class TimeHistory:
    """Measured and model output over the window (long/lat: band-limited to the fit band)."""

    t: np.ndarray
    u: np.ndarray
    measured: Mapping[str, np.ndarray]
    model: Mapping[str, np.ndarray]


@dataclass(frozen=True)
class AxisResult:
    """Outcome of ``identify_axis``.

    ``parameters`` holds the model-file parameters of the axis (thesis names; rate axes:
    ``tau_s``, ``delay_s``), ``extra`` the input-dynamics parameters that are not in the model
    file (``delay_s`` equivalent time delay, ``tau_act_s`` actuator lag) and nuisance terms.
    """

    axis: str
    method: str  #: "frequency" | "time"
    parameters: Mapping[str, Estimate]
    extra: Mapping[str, Estimate]
    fit: Mapping[str, OutputFit]
    band_hz: tuple[float, float] | None
    outputs: tuple[str, ...]
    n_samples: int
    duration_s: float
    sigma_threshold_pct: float
    freq: Mapping[str, FreqResponse] = field(default_factory=dict)
    time: TimeHistory | None = None
    coherence_mean: Mapping[str, float] = field(default_factory=dict)
    refit: bool = False  #: True when flagged parameters were fixed at zero and re-estimated

    @property
    def flagged(self) -> list[str]:
        return [k for k, e in self.parameters.items() if e.flagged]
