"""Scalar helpers of the rendered sensor code (inlined into the generated loops)."""

from __future__ import annotations

import math

from smric_cli.kernels import inline


@inline
def count(x: float, q: float) -> float:
    """Encoder reading of position ``x`` [rad] with step ``q`` [rad/count]; ``q = 0``: ``x`` itself."""
    return math.floor(x / q + 0.5) if q > 0.0 else x


@inline
def decode(c: float, q: float) -> float:
    """Position [rad] of encoder reading ``c``; ``q = 0``: ``c`` itself."""
    return c * q if q > 0.0 else c


@inline
def tustin_derivative(first: bool, pos: float, prev: float, v_prev: float, dt: float, tau_d: float) -> float:
    """One step of ``s / (tau_d s + 1)`` by Tustin's rule over the measured period ``dt`` (``v_0 = 0``)."""
    if first:
        return 0.0
    return ((2.0 * tau_d - dt) * v_prev + 2.0 * (pos - prev)) / (2.0 * tau_d + dt)
