"""Kernel tooling shared by plants, sensors and control laws: jit helpers, signatures, trig splits.

Plants and laws import this package; neither imports the other's package for infrastructure.
"""

from smric_cli.kernels.jit import (CTRL_DERIV, CTRL_INIT, CTRL_OUTPUT, HAVE_NUMBA, MEASURE, RHS, inline,
                                   is_compiled, kernel)
from smric_cli.kernels.trig import TrigSplit

__all__ = ["CTRL_DERIV", "CTRL_INIT", "CTRL_OUTPUT", "HAVE_NUMBA", "MEASURE", "RHS", "TrigSplit", "inline",
           "is_compiled", "kernel"]
