"""The sizes a generated loop module is written for, its batch block width, and flat law records."""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover - types only: the loop generator sits below plants, laws and sensors
    from smric_plants.base import Plant
    from smric_cli.controllers.base import ControlLaw
    from smric_cli.sensors.model import SensorModel

#: Plants per ``block`` of the batch loop, a multiple of every SIMD width of :mod:`~smric_cli.kernels.vecmath`.
#: Measured on one core (numerical example, ric-ismc): 16 lanes 24, 64 lanes 31, 256 lanes 23 M
#: plant-steps/s; fewer lanes leave the per-tick work unamortised, more spill out of L1.
LANES = 64


@dataclass(frozen=True)
class Sizes:
    """Lengths of the tuples the loops pass around."""

    nx: int         # plant states
    nu: int         # inputs
    nw: int         # disturbances
    nm: int         # measurements
    nr: int         # reference values (r, r', r'' per output; twice for a law with a preview)
    nxc: int        # law states
    nd: int         # law diagnostics
    ny: int         # outputs
    nraw: int = 0   # raw sensor readings
    nss: int = 0    # sensor host states
    delay: int = 0  # sensor delay [ticks]


def sizes_of(plant: "Plant", law: "ControlLaw", sensor: "SensorModel") -> Sizes:
    """The :class:`Sizes` of ``plant`` under ``law`` measured by ``sensor``."""
    return Sizes(nx=plant.n_states, nu=len(plant.inputs), nw=len(plant.disturbances),
                 nm=len(sensor.measurements), nr=law.ref_width(len(plant.outputs)), nxc=len(law.states),
                 nd=len(law.diagnostics), ny=len(plant.outputs), nraw=len(sensor.raw_names),
                 nss=len(sensor.states), delay=sensor.delay)


def flatten(record: Any) -> tuple[Any, ...]:
    """The scalars of a (possibly nested) record, depth first: what a parallel loop can take.

    numba's parallel loops cannot take nested tuples as arguments, so ``batch`` takes the law's
    record flattened and ``block`` rebuilds it (:meth:`~smric_cli.loopgen.context.Gen.rebuild`).
    """
    out: list[Any] = []
    for v in record:
        out.extend(flatten(v) if isinstance(v, tuple) else (v,))
    return tuple(out)


def as_row(record: Any) -> list[float]:
    """:func:`flatten` as floats (bools 1/0, ints exact): a record as one row of the batch's per-variant
    arrays, which the generated ``block`` casts back field by field (:meth:`~smric_cli.loopgen.context.Gen.rebuild_row`)."""
    out = []
    for v in flatten(record):
        if not isinstance(v, numbers.Real) or (isinstance(v, numbers.Integral) and abs(int(v)) > 2 ** 53):
            raise TypeError(f"a batch record holds numbers only, got {v!r}")
        out.append(float(v))
    return out
