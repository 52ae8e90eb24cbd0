"""Switching functions for the discontinuous term (``sgn`` by default, boundary layers optional)."""

from __future__ import annotations

import math

from smric_cli.kernels import inline


@inline
def sgn(s: float) -> float:
    """Sign with ``sgn(0) = 0`` (as in the C reference)."""
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)


@inline
def switch(s: float, kind: int, phi: float) -> float:
    """``sgn(s)`` (:class:`~smric_cli.controllers.base.Switching` ``SGN``), ``sat(s/phi)`` (``SAT``) or
    ``tanh(s/phi)`` (``TANH``); ``phi > 0`` (checked where options are read)."""
    if kind == 0:
        return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
    if kind == 1:
        v = s / phi
        return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
    return math.tanh(s / phi)
