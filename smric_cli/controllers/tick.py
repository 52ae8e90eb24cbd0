"""``Controller``: one controller tick callable from Python, for the real-time loop (simple-pid style).

It is the very ``TICK`` of the generated loop module (:mod:`smric_cli.loopgen`, a room below both
the laws and the simulators) that ``smric sim`` runs (sensor host side, law
output, saturation, the law's state update over the *measured* period), compiled once and called
with preallocated arrays, so a tick allocates nothing.  ``step(t, dt, raw, ref)`` takes the raw
readings of the transport (encoder counts, or the ideal sensor's values) and returns the
saturated input; states, measurement and diagnostics of the last tick stay readable.

With ``dt`` equal to :attr:`Controller.nominal_dt` on every tick (the period the simulation uses,
``h * substeps``), the sequence of inputs equals ``smric sim``'s bit for bit
(``tests/test_tick.py``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from smric_cli import loopgen

if TYPE_CHECKING:  # pragma: no cover
    from smric_plants.base import Plant
    from smric_cli.controllers.base import ControlLaw
    from smric_cli.sensors import SensorModel


class Controller:
    """A law and its sensor's host side, ticked from Python.

    Parameters
    ----------
    plant, law, sensor
        The plant (for its input limits and sizes), the built law, the sensor model.
    period, substeps
        Controller period [s] and the simulation's RK4 substeps per period: together they give
        :attr:`nominal_dt` exactly as the simulation computes it.

    Attributes
    ----------
    k
        Ticks taken since :meth:`reset` (the law initialises its state at ``k = 0``).
    m, xc, ss, u_cmd, u, diag
        Views of the last tick's measurement, law states used, sensor states, unsaturated and
        saturated input, diagnostics (overwritten by the next tick; copy to keep).
    """

    def __init__(self, plant: "Plant", law: "ControlLaw", sensor: "SensorModel", period: float,
                 substeps: int = 1) -> None:
        self._mod = loopgen.loops_for(plant, law, sensor)  # plain-Python cores run as Python
        self._step = self._mod.step
        self.plant, self.law, self.sensor = plant, law, sensor
        self.nominal_dt = (period / substeps) * substeps
        self._g = law.record
        self._sp = sensor.params
        self._lo = np.array(plant.u_min, dtype=np.float64)
        self._hi = np.array(plant.u_max, dtype=np.float64)
        nm, nxc, nss, nu = len(sensor.measurements), len(law.states), len(sensor.states), len(plant.inputs)
        self._st = np.zeros(nxc + nss)
        self._out = np.zeros(nm + nxc + nss + 2 * nu + len(law.diagnostics))
        o = np.cumsum([0, nm, nxc, nss, nu, nu, len(law.diagnostics)])
        self.m, self.xc, self.ss, self.u_cmd, self.u, self.diag = (self._out[o[i]:o[i + 1]] for i in range(6))
        self.k = 0
        self.finite = True

    @property
    def states(self) -> tuple[str, ...]:
        """Names of :attr:`xc` then :attr:`ss` (the logged controller states)."""
        return tuple(self.law.states) + tuple(self.sensor.states)

    def reset(self) -> None:
        """Back to the first tick: the law and sensor states start again from their initial values."""
        self.k = 0
        self._st[:] = 0.0
        self._out[:] = 0.0
        self.finite = True

    def step(self, t: float, dt: float, raw: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """One tick: ``raw`` readings and ``ref = (r, r', r'')`` flattened in (then the same ``law.preview``
        s ahead, for a law with a preview: :func:`smric_cli.signals.tick_references`), saturated ``u`` out.

        ``dt`` is the measured period since the previous tick (the law's states advance over it).
        A non-finite unsaturated input leaves :attr:`finite` False (the caller stops safely).
        """
        self.finite = self._step(self.k, t, dt, raw, ref, self._st, self._g, self._sp, self._lo, self._hi,
                                 self._out)
        self.k += 1
        return self.u
