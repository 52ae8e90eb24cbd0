"""Dynamics of the numerical example (1), parametrised for Monte Carlo.

``x1' = -a1 x1 + a2 x1 x2 + a3 x3 + kw1 w1``
``x2' = a4 sin x1 + a5 x2^2 + a6 x4 + kw2 w2``
``x3' = x4 + b1 u1``,  ``x4' = b2 u2``,  ``y = (x1, x2)``.

All parameters are 1 nominally, which gives the paper's plant.  The expressions keep the
operation order of the C reference (``smric_cli/bench/reference_loop.c``) so that the nominal plant reproduces the C
reference bit for bit (a factor 1.0 is exact in IEEE arithmetic).

The maths is written once, in the scalar cores ``rhs_given`` (the right-hand side with
``sin x1`` passed in, for batches that vectorise the sine: :class:`smric_cli.kernels.TrigSplit`) and
``measure_core``; ``rhs_core`` is ``rhs_given`` at ``math.sin(x1)``.  Parameters are read by name
from a :class:`Params` record.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from smric_cli.kernels import inline


class Params(NamedTuple):
    """Coefficients of (1), all 1 nominally (dimensionless)."""

    a1: float = 1.0   #: -a1 x1 in x1'
    a2: float = 1.0   #: a2 x1 x2 in x1'
    a3: float = 1.0   #: a3 x3 in x1'
    a4: float = 1.0   #: a4 sin x1 in x2'
    a5: float = 1.0   #: a5 x2^2 in x2'
    a6: float = 1.0   #: a6 x4 in x2'
    b1: float = 1.0   #: input gain of u1
    b2: float = 1.0   #: input gain of u2
    kw1: float = 1.0  #: gain of w1
    kw2: float = 1.0  #: gain of w2


#: Parameter names, in record order.
PARAM_NAMES = Params._fields

Vec = tuple[float, ...]


#: What ``rhs_given`` takes of ``trig_args``: the sine.
TRIG_FUNCS = ("sin",)


@inline
def trig_args(t: float, x: Vec, p: Params) -> tuple[float]:
    """The one angle whose sine (1) needs: ``x1``."""
    return (x[0],)


@inline
def rhs_given(t: float, x: Vec, u: Vec, w: Vec, p: Params, trig: tuple[float]) -> Vec:
    """State derivative of plant (1), with ``trig[0] = sin x1``."""
    x1 = x[0]
    x2 = x[1]
    return (-p.a1 * x1 + p.a2 * (x1 * x2) + p.a3 * x[2] + p.kw1 * w[0],
            p.a4 * trig[0] + p.a5 * (x2 * x2) + p.a6 * x[3] + p.kw2 * w[1],
            x[3] + p.b1 * u[0],
            p.b2 * u[1])


@inline
def rhs_core(t: float, x: Vec, u: Vec, w: Vec, p: Params) -> Vec:
    """State derivative of plant (1)."""
    return rhs_given(t, x, u, w, p, (math.sin(trig_args(t, x, p)[0]),))


@inline
def measure_core(t: float, x: Vec, dx: Vec, p: Params) -> Vec:
    """Full state plus an ideal differentiator of the outputs: ``m = (x1..x4, y1', y2')``."""
    return (x[0], x[1], x[2], x[3], dx[0], dx[1])


#: The nominal plant (all coefficients 1): what the example's laws are designed on.
NOMINAL = Params()


@inline
def nominal_drift(x: Vec, sin_x1: float) -> tuple[float, float]:
    """``(f1, f2)`` of the nominal plant, the drift of the outputs (14): plant (1) at nominal, ``u = w = 0``."""
    d = rhs_given(0.0, x, (0.0, 0.0), (0.0, 0.0), NOMINAL, (sin_x1,))
    return (d[0], d[1])


@inline
def nominal_b(x: Vec, f: tuple[float, float], cos_x1: float) -> tuple[float, float]:
    """``b = L_f^2 h`` of (14) on the nominal plant, from its drift ``f``."""
    return ((x[1] - 1.0) * f[0] + x[0] * f[1] + x[3], f[0] * cos_x1 + 2.0 * x[1] * f[1])
