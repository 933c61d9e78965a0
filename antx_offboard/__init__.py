"""antx-offboard: NDI offboard control, identification and robust analysis for PX4 quadrotors.

Built from the ANT-X thesis (Politecnico di Milano, "Multicopter UAV control via dynamic
inversion", 2023-24): grey-box models of Tables 1-4, NDI law of section 4, Table 5 gains.
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("antx-offboard")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+src"

__all__ = ["__version__"]
