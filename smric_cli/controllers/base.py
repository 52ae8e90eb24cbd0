"""What a controller is to the rest of smric.

A controller is a :class:`ControllerSpec` (registered by name) that builds a :class:`ControlLaw`
for given gains and options.  A control law is maths in three scalar cores (:class:`LawCore`):

* ``init(m, ref, g) -> xc``: internal state at the first tick;
* ``output(t, m, ref, xc, g) -> (u, diag)``: control ``u`` and diagnostics;
* ``deriv(t, m, ref, xc, g) -> dxc``: internal-state rate of continuous-time states; a sampled
  controller advances them by forward Euler, ``xc + dt dxc``, over the measured period ``dt``;
* or ``update(t, dt, m, ref, xc, u, diag, g) -> xc_next``: difference equations over the measured
  period (discrete-time states as real controllers have them: filters discretised exactly,
  observers of the actuators driven by the input ``u`` the law just gave; ``diag`` is that output's
  diagnostics, so what the output computed, e.g. sigma, is not computed again).  A law with ``update``
  runs only sampled (a continuous-time simulation has no ``dt``).

``m`` is the sensor's measurement, ``ref`` is ``(r, r', r'')`` flattened, ``g`` the law's
:attr:`ControlLaw.record`: a ``NamedTuple`` of its gains and typed options, read by name.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from smric_cli.errors import ConfigError
from smric_cli.kernels import TrigSplit
from smric_cli.validate import number


class Switching(enum.IntEnum):
    """Switching function of the discontinuous term (a typed option, stored by name in configs)."""

    SGN = 0
    SAT = 1
    TANH = 2


#: Config names of :class:`Switching`.
SWITCHING = {"sgn": Switching.SGN, "sat": Switching.SAT, "tanh": Switching.TANH}


@dataclass(frozen=True)
class LawCore:
    """A law's maths as scalar cores, imported by the generated loops (:mod:`smric_cli.loopgen`).

    ``init(m, ref, g) -> xc``, ``output(t, m, ref, xc, g) -> (u, diag)`` and
    ``deriv(t, m, ref, xc, g) -> dxc`` or ``update(t, dt, m, ref, xc, u, diag, g) -> xc_next`` over tuples of
    floats (``g`` is the law's record; ``u`` the applied input and ``diag`` the output's diagnostics of the
    same tick, so that an update reuses what the output computed, e.g. sigma); module-level
    functions, compiled with :func:`smric_cli.kernels.inline` or plain Python.  ``trig`` optionally
    splits ``output``'s sines and cosines out, for the vectorised batch (:class:`smric_cli.kernels.TrigSplit`).
    """

    init: Callable[..., tuple[float, ...]]
    output: Callable[..., tuple[tuple[float, ...], tuple[float, ...]]]
    deriv: Callable[..., tuple[float, ...]] | None = None
    trig: "TrigSplit | None" = None
    update: Callable[..., tuple[float, ...]] | None = None

    def __post_init__(self) -> None:
        if (self.deriv is None) == (self.update is None):
            raise ValueError("a LawCore has exactly one of deriv (continuous states) and update (difference equations)")


@dataclass(frozen=True)
class ControlLaw:
    """A built controller: its cores and its resolved gains and options.

    Attributes
    ----------
    name
        Registry name.
    gains
        Resolved gains, by name (what a config's ``[controllers.<name>.gains]`` holds).
    options
        Resolved options, as config values (``switching = "sat"``, ``surface = "measured"``).
    record
        The ``NamedTuple`` the cores read (gains and options by name; options as typed enums).
    states, diagnostics
        Names of the internal states and of the diagnostic outputs.  Diagnostics named
        ``sigma*`` are sliding variables, ``dhat*`` disturbance estimates, ``V`` the Lyapunov
        function ``sigma^T sigma / 2``.
    needs_ydot
        Whether ``output`` reads measured output derivatives (so an ideal sensor must provide them).
    estimates
        What ``dhat*`` estimates, for plots and reports.
    preview
        ``None``: ``ref`` is ``(r, r', r'')`` per output at the tick.  A number ``P >= 0`` [s]: after
        those, the same at ``t + P`` (in whole periods on a sampled loop;
        :func:`smric_cli.signals.tick_references`), so that a feed-forward can start a move before it is due.
    core
        The scalar cores.
    """

    name: str
    gains: dict[str, float]
    options: dict[str, Any]
    record: Any
    states: tuple[str, ...]
    diagnostics: tuple[str, ...]
    core: LawCore
    needs_ydot: bool = True
    estimates: str = ""
    preview: float | None = None

    def ref_width(self, n_outputs: int) -> int:
        """Length of the ``ref`` the cores read: ``(r, r', r'')`` per output, twice with a preview."""
        return 3 * n_outputs * (1 if self.preview is None else 2)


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
                allowed = self.choices[key]
                if type(value) is not type(allowed[0]) or value not in allowed:  # noqa: E721 - True is not 1
                    shown = ", ".join(str(a).lower() if isinstance(a, bool) else repr(a) for a in allowed)
                    raise ConfigError(f"{value!r} is not one of {shown}", f"{where}.options.{key}")
            else:
                value = number(value, f"{where}.options.{key}", positive=True)
            opts[key] = value
        assert self.build_law is not None
        return self.build_law(resolved, opts)
