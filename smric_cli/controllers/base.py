"""What a controller is to the rest of smric.

A controller is a :class:`ControllerSpec` (registered by name) that builds a :class:`ControlLaw`
for given gains and options.  A control law is continuous-time maths in three kernels:

* ``init(m, ref, g, xc)``: internal state at start;
* ``output(t, m, ref, xc, g, u, diag)``: control ``u`` and diagnostics;
* ``deriv(t, m, ref, xc, g, dxc)``: internal-state derivative.

``m`` is the plant's measurement vector, ``ref`` is ``(r, r', r'')`` flattened, ``g`` the gain
vector.  A sampled controller (hardware, ZOH simulation) advances ``xc`` by forward Euler with the
measured period; a continuous one (``period = 0``) has ``xc`` integrated with the plant.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from smric_cli.kernels import TrigSplit
from smric_cli.errors import ConfigError
from smric_cli.validate import number

#: Codes of the switching functions, as stored in a gain vector.
SWITCHING = {"sgn": 0.0, "sat": 1.0, "tanh": 2.0}


@dataclass(frozen=True)
class LawCore:
    """Scalar cores of a law's kernels, for the specialised loops (:mod:`smric_cli.sim.codegen`).

    ``init(m, ref, g) -> xc``, ``output(t, m, ref, xc, g) -> (u, diag)`` and
    ``deriv(t, m, ref, xc, g) -> dxc`` over tuples of floats (``g`` is the gain array); module-level
    functions compiled with :func:`smric_cli.kernels.inline`.  ``trig`` optionally splits ``output``'s
    sines and cosines out, for the vectorised batch (:class:`smric_cli.kernels.TrigSplit`).
    """

    init: Callable[..., tuple[float, ...]]
    output: Callable[..., tuple[tuple[float, ...], tuple[float, ...]]]
    deriv: Callable[..., tuple[float, ...]]
    trig: "TrigSplit | None" = None


@dataclass(frozen=True)
class ControlLaw:
    """A built controller: kernels plus the resolved gain vector.

    Attributes
    ----------
    name
        Registry name.
    gains
        Resolved gains and option codes, by name, in kernel order.
    states, diagnostics
        Names of the internal states and of the diagnostic outputs.  Diagnostics named
        ``sigma*`` are sliding variables, ``dhat*`` disturbance estimates, ``V`` the Lyapunov
        function ``sigma^T sigma / 2``.
    needs_ydot
        Whether ``output`` reads measured output derivatives (so the loop must provide them).
    estimates
        What ``dhat*`` estimates, for plots and reports.
    core
        Optional scalar cores of the kernels: the fast path of the simulation loops.
    """

    name: str
    gains: dict[str, float]
    states: tuple[str, ...]
    diagnostics: tuple[str, ...]
    init: Callable[..., None]
    output: Callable[..., None]
    deriv: Callable[..., None]
    needs_ydot: bool = True
    estimates: str = ""
    core: LawCore | None = None

    @property
    def gain_vector(self) -> np.ndarray:
        return np.array(list(self.gains.values()), dtype=np.float64)


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller: defaults, checks and a builder.

    Attributes
    ----------
    name, description, plants
        Registry name, one line, and the plants it is written for.
    gains
        Default gains (chosen values are documented in ``configs/``).
    options
        Default options with their allowed values (``None``: any positive number).
    build_law
        ``build_law(gains, options) -> ControlLaw`` with validated, complete inputs.
    """

    name: str
    description: str
    plants: tuple[str, ...]
    gains: Mapping[str, float]
    options: Mapping[str, Any] = field(default_factory=dict)
    choices: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    build_law: Callable[[dict[str, float], dict[str, Any]], ControlLaw] | None = None
    nonnegative: bool = True

    def build(self, gains: Mapping[str, Any] | None = None, options: Mapping[str, Any] | None = None,
              where: str = "controller") -> ControlLaw:
        """Validate ``gains`` and ``options`` against the defaults and build the law.

        Raises
        ------
        ConfigError
            Unknown key, non-number, non-finite or negative gain, or an option outside its choices.
        """
        resolved = dict(self.gains)
        for key, value in (gains or {}).items():
            if key not in resolved:
                raise ConfigError(f"unknown gain {key!r} for {self.name}; known: {', '.join(resolved)}",
                                  f"{where}.gains")
            resolved[key] = number(value, f"{where}.gains.{key}", nonneg=self.nonnegative)
        opts = dict(self.options)
        for key, value in (options or {}).items():
            if key not in opts:
                raise ConfigError(f"unknown option {key!r} for {self.name}; known: {', '.join(opts) or '(none)'}",
                                  f"{where}.options")
            if key in self.choices:
                if value not in self.choices[key]:
                    raise ConfigError(f"{value!r} is not one of {', '.join(self.choices[key])}",
                                      f"{where}.options.{key}")
            else:
                value = number(value, f"{where}.options.{key}", nonneg=True)
            opts[key] = value
        assert self.build_law is not None
        return self.build_law(resolved, opts)
