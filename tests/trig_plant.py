"""A test plant whose right-hand side needs a sine and a cosine of different states.

The numerical example needs only ``sin x1``; this variant adds ``0.1 cos(x3)`` to ``x2'`` so that the
batch loop's TrigSplit path is exercised with two angles and both vector functions.  Its signals
match the example's, so the example's controllers run on it unchanged.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from plants.base import PlantCore
from smric_cli.kernels import TrigSplit
from plants.example import PLANT as EXAMPLE
from plants.example.dynamics import measure, measure_core
from smric_cli.kernels import RHS, inline, kernel

Vec = tuple[float, ...]


@inline
def trig_args(t: float, x: Vec, p: np.ndarray) -> tuple[float, float]:
    return (x[0], x[2])


@inline
def rhs_given(t: float, x: Vec, u: Vec, w: Vec, p: np.ndarray, trig: tuple[float, float]) -> Vec:
    x1 = x[0]
    x2 = x[1]
    return (-p[0] * x1 + p[1] * (x1 * x2) + p[2] * x[2] + p[8] * w[0],
            p[3] * trig[0] + 0.1 * trig[1] + p[4] * (x2 * x2) + p[5] * x[3] + p[9] * w[1],
            x[3] + p[6] * u[0],
            p[7] * u[1])


@inline
def rhs_core(t: float, x: Vec, u: Vec, w: Vec, p: np.ndarray) -> Vec:
    a = trig_args(t, x, p)
    return rhs_given(t, x, u, w, p, (math.sin(a[0]), math.cos(a[1])))


@kernel(RHS)
def rhs(t: float, x: np.ndarray, u: np.ndarray, w: np.ndarray, p: np.ndarray, dx: np.ndarray) -> None:
    d = rhs_core(t, (x[0], x[1], x[2], x[3]), (u[0], u[1]), (w[0], w[1]), p)
    for i in range(4):
        dx[i] = d[i]


PLANT = dataclasses.replace(
    EXAMPLE, name="trig-test", description="the example plus 0.1 cos(x3) in x2' (tests only)", rhs=rhs,
    measure=measure,
    core=PlantCore(rhs=rhs_core, measure=measure_core,
                   trig=TrigSplit(args=trig_args, funcs=("sin", "cos"), given=rhs_given)))
