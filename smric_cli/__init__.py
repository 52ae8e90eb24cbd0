"""smric: sliding mode control with a robust internal-loop compensator (SMRIC).

The package holds the core (controllers, simulation, logs, reports) and the ``smric`` CLI.
Plant models live in the top-level ``plants`` package, transports in ``drivers``.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("smric")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+source"

__all__ = ["__version__"]
