"""Dynamics of the numerical example (1), parametrised for Monte Carlo.

``x1' = -a1 x1 + a2 x1 x2 + a3 x3 + kw1 w1``
``x2' = a4 sin x1 + a5 x2^2 + a6 x4 + kw2 w2``
``x3' = x4 + b1 u1``,  ``x4' = b2 u2``,  ``y = (x1, x2)``.

All parameters are 1 nominally, which gives the paper's plant.  The expressions keep the
operation order of ``shared/bench/reference_loop.c`` so that the nominal plant reproduces the C
reference bit for bit (a factor 1.0 is exact in IEEE arithmetic).

The maths is written once, in the scalar cores ``rhs_given`` (the right-hand side with
``sin x1`` passed in, for batches that vectorise the sine: :class:`smric_cli.kernels.TrigSplit`) and
``measure_core``.  ``rhs_core`` is ``rhs_given`` at ``math.sin(x1)``, and the array kernels ``rhs``
and ``measure`` (the generic interface of :mod:`smric_cli.kernels`) only unpack and pack around them.
"""

from __future__ import annotations

import math

import numpy as np

from smric_cli.kernels import MEASURE, RHS, inline, kernel

#: Parameter names, in kernel order.
PARAM_NAMES = ("a1", "a2", "a3", "a4", "a5", "a6", "b1", "b2", "kw1", "kw2")

Vec = tuple[float, ...]


#: What ``rhs_given`` takes of ``trig_args``: the sine.
TRIG_FUNCS = ("sin",)


@inline
def trig_args(t: float, x: Vec, p: np.ndarray) -> tuple[float]:
    """The one angle whose sine (1) needs: ``x1``."""
    return (x[0],)


@inline
def rhs_given(t: float, x: Vec, u: Vec, w: Vec, p: np.ndarray, trig: tuple[float]) -> Vec:
    """State derivative of plant (1), with ``trig[0] = sin x1``."""
    x1 = x[0]
    x2 = x[1]
    return (-p[0] * x1 + p[1] * (x1 * x2) + p[2] * x[2] + p[8] * w[0],
            p[3] * trig[0] + p[4] * (x2 * x2) + p[5] * x[3] + p[9] * w[1],
            x[3] + p[6] * u[0],
            p[7] * u[1])


@inline
def rhs_core(t: float, x: Vec, u: Vec, w: Vec, p: np.ndarray) -> Vec:
    """State derivative of plant (1)."""
    return rhs_given(t, x, u, w, p, (math.sin(trig_args(t, x, p)[0]),))


@inline
def measure_core(t: float, x: Vec, dx: Vec, p: np.ndarray) -> Vec:
    """Full state plus an ideal differentiator of the outputs: ``m = (x1..x4, y1', y2')``."""
    return (x[0], x[1], x[2], x[3], dx[0], dx[1])


@kernel(RHS)
def rhs(t: float, x: np.ndarray, u: np.ndarray, w: np.ndarray, p: np.ndarray, dx: np.ndarray) -> None:
    d = rhs_core(t, (x[0], x[1], x[2], x[3]), (u[0], u[1]), (w[0], w[1]), p)
    for i in range(4):
        dx[i] = d[i]


@kernel(MEASURE)
def measure(t: float, x: np.ndarray, dx: np.ndarray, p: np.ndarray, m: np.ndarray) -> None:
    v = measure_core(t, (x[0], x[1], x[2], x[3]), (dx[0], dx[1], dx[2], dx[3]), p)
    for i in range(6):
        m[i] = v[i]
