"""Excitation signals for identification experiments (thesis section 3). Pure.

Each signal is a frozen dataclass of its parameters and a pure function of the time since the
excitation started: ``signal(t_s) -> float`` (scalar, for the control tick) and
``signal.samples(t) -> ndarray`` (vectorised), zero outside ``[0, duration_s]``; plus
``duration_s``, ``band_hz`` (designed band ``(f_lo, f_hi)`` [Hz]) and ``amplitude``. Sweeps also
give their instantaneous frequency, ``frequency_hz(t_s)`` / ``frequencies_hz(t)``.

- :class:`QuadraticSweep`, :class:`LinearSweep`, :class:`LogSweep`: scipy.signal.chirp laws with
  raised-cosine fade-in/fade-out;
- :class:`Prbs`: maximum-length sequence (scipy.signal.max_len_seq), +-amplitude;
- :class:`Doublet`, :class:`Multistep3211`: multistep inputs.

:func:`make_signal` builds one from an experiment file's ``signal:`` mapping.
"""

from __future__ import annotations

import typing
from dataclasses import fields
from typing import Any, Mapping

from .base import Signal, SignalParameterError, fade_envelope, fade_envelope_samples
from .prbs import Prbs
from .steps import Doublet, Multistep, Multistep3211, multistep_spectrum
from .sweeps import LinearSweep, LogSweep, QuadraticSweep, Sweep

__all__ = [
    "SIGNAL_TYPES",
    "Doublet",
    "LinearSweep",
    "LogSweep",
    "Multistep",
    "Multistep3211",
    "Prbs",
    "QuadraticSweep",
    "Signal",
    "SignalParameterError",
    "Sweep",
    "fade_envelope",
    "fade_envelope_samples",
    "make_signal",
    "multistep_spectrum",
    "signal_parameters",
]

#: ``type:`` name in experiment files -> signal class.
SIGNAL_TYPES: dict[str, type] = {
    cls.type: cls for cls in (QuadraticSweep, LinearSweep, LogSweep, Prbs, Doublet, Multistep3211)
}


def signal_parameters(type_name: str) -> dict[str, tuple[str, bool]]:
    """Parameters of a signal type: ``{name: (type annotation, required)}``."""
    cls = SIGNAL_TYPES[type_name]
    hints = typing.get_type_hints(cls)
    out = {}
    for f in fields(cls):
        if not f.init:
            continue
        required = f.default is f.default_factory  # both MISSING
        out[f.name] = (getattr(hints[f.name], "__name__", str(hints[f.name])), required)
    return out


def make_signal(type_name: Any, params: Mapping[str, Any]) -> Signal:
    """Build a signal from its ``type`` name and parameters.

    Raises :class:`SignalParameterError` naming the offending parameter (``type`` for an unknown
    type, the parameter name for an unknown, missing or out-of-range one).
    """
    if not isinstance(type_name, str) or type_name not in SIGNAL_TYPES:
        raise SignalParameterError(
            "type", f"unknown signal type {type_name!r} (known: {', '.join(SIGNAL_TYPES)})")
    spec = signal_parameters(type_name)
    for key in params:
        if key not in spec:
            raise SignalParameterError(
                str(key), f"unknown parameter of {type_name} (known: {', '.join(spec)})")
    kwargs: dict[str, Any] = {}
    for name, (ann, required) in spec.items():
        if name not in params:
            if required:
                raise SignalParameterError(name, f"missing (required by {type_name})")
            continue
        value = params[name]
        if ann == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise SignalParameterError(name, f"expected a number, got {value!r}")
            value = float(value)
        elif ann == "int":
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or (isinstance(value, float) and not value.is_integer())):
                raise SignalParameterError(name, f"expected an integer, got {value!r}")
            value = int(value)
        elif ann == "bool" and not isinstance(value, bool):
            raise SignalParameterError(name, f"expected true/false, got {value!r}")
        kwargs[name] = value
    return SIGNAL_TYPES[type_name](**kwargs)
