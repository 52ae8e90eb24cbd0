"""Kernel tooling shared by plants, sensors and control laws: jit helpers and trig splits.

Plants and laws import this package; neither imports the other's package for infrastructure.
"""

from smric_cli.kernels.jit import HAVE_NUMBA, inline, is_compiled
from smric_cli.kernels.trig import TrigSplit

__all__ = ["HAVE_NUMBA", "TrigSplit", "inline", "is_compiled"]
