"""antx-offboard: NDI offboard control, identification and robust analysis for PX4 quadrotors.

Built from the ANT-X thesis (Politecnico di Milano, "Multicopter UAV control via dynamic
inversion", 2023-24): grey-box models of Tables 1-4, NDI law of section 4, Table 5 gains.
"""

# The one place the version is written: pyproject.toml reads it from here (setuptools'
# ``dynamic`` attr, by parsing this file). A literal, not importlib.metadata: that import is
# ~45 ms of CPU in each of the daemon, emulator, log-writer and CLI processes of a flight.
__version__ = "0.1.0"

__all__ = ["__version__"]
