"""Robust stability analysis of the loop (thesis section 5). Pure: no I/O, no clock.

- :func:`preflight` (``fly``'s check): nominal linear loop, stable with margins? ~0.1 s.
- :func:`analyze_nominal`: closed-loop poles, loop-at-a-time gain/phase/delay/disk margins.
- :func:`monte_carlo`: N plants drawn from the sigmas: stability, damping, margins, nu-gap.
- :func:`loop_mu`: structured singular value over the sigma box (SLICOT AB13MD).
- :func:`analyze`: all of it; :func:`to_json` / :func:`to_markdown` render the report.
"""

from .linear import analyze_nominal, linearize_controller
from .montecarlo import inverted_open_loop, monte_carlo
from .mu import loop_mu
from .nugap import b_margin, nugap
from .preflight import PreflightResult, preflight
from .report import Analysis, analyze, to_json, to_markdown

__all__ = [
    "Analysis",
    "PreflightResult",
    "analyze",
    "analyze_nominal",
    "b_margin",
    "inverted_open_loop",
    "linearize_controller",
    "loop_mu",
    "monte_carlo",
    "nugap",
    "preflight",
    "to_json",
    "to_markdown",
]
