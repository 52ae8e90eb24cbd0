"""Time signals for disturbances and references, built from TOML specs.

A channel's spec is one of

* a number: a constant;
* a preset name: ``"paper"`` (the paper's profile of that channel, (2)-(3)), ``"zero"``;
* a table with ``type`` = ``constant | step | ramp | sine | square | smooth_square | smooth_step | random |
  piecewise | sum`` (``smooth_step``: a prefiltered step, one quintic transition);
* a list of specs: their sum.

Signals are evaluated over whole time grids with numpy (they depend on time only), together with
their first two derivatives for references (steps, squares and random holds count as flat between
jumps).  Random signals are seeded and bounded, so runs are reproducible.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from smric_cli.errors import ConfigError
from smric_cli.validate import number, whole


class Signal(ABC):
    """A scalar function of time with its derivatives."""

    @abstractmethod
    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        """Value (``order=0``) or ``order``-th derivative at the times ``t``."""

    def orders(self, t: np.ndarray, n: int) -> list[np.ndarray]:
        """``[self(t, 0), ..., self(t, n - 1)]``; a signal whose derivatives share work overrides it
        (with the same operations, so the same bits)."""
        return [self(t, o) for o in range(n)]


@dataclass(frozen=True)
class Constant(Signal):
    value: float

    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        return np.full(np.shape(t), self.value if order == 0 else 0.0)


@dataclass(frozen=True)
class Step(Signal):
    time: float
    value: float
    initial: float = 0.0

    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        if order:
            return np.zeros(np.shape(t))
        return np.where(np.asarray(t) < self.time, self.initial, self.value)


@dataclass(frozen=True)
class Ramp(Signal):
    slope: float
    start: float = 0.0

    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        t = np.asarray(t)
        if order == 0:
            return np.where(t < self.start, 0.0, self.slope * (t - self.start))
        if order == 1:
            return np.where(t < self.start, 0.0, self.slope)
        return np.zeros(t.shape)


@dataclass(frozen=True)
class Sine(Signal):
    """``amplitude sin(omega t + phase) + offset`` (``omega`` in rad/s)."""

    amplitude: float
    omega: float
    phase: float = 0.0
    offset: float = 0.0

    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        arg = self.omega * np.asarray(t, dtype=np.float64) + self.phase
        if order == 0 and isinstance(arg, np.ndarray) and arg.ndim:  # in place: amplitude * sin(arg) + offset
            np.sin(arg, out=arg)
            np.multiply(self.amplitude, arg, out=arg)
            return np.add(arg, self.offset, out=arg)
        if order == 0:
            return self.amplitude * np.sin(arg) + self.offset
        if order == 1:
            return self.amplitude * self.omega * np.cos(arg)
        return -self.amplitude * self.omega**2 * np.sin(arg)


@dataclass(frozen=True)
class Square(Signal):
    """Square wave between ``offset - amplitude`` and ``offset + amplitude``."""

    amplitude: float
    period: float
    duty: float = 0.5
    offset: float = 0.0

    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        if order:
            return np.zeros(np.shape(t))
        frac = np.mod(np.asarray(t, dtype=np.float64), self.period) / self.period
        return np.where(frac < self.duty, self.offset + self.amplitude, self.offset - self.amplitude)


@dataclass(frozen=True)
class SmoothSquare(Signal):
    """A square wave between ``low`` and ``high`` whose edges are quintic (minimum-jerk) transitions.

    ``initial`` until ``start`` (default: the middle), then a transition of ``rise`` seconds to
    ``high`` at ``start``, to ``low`` at ``start + period/2``, to ``high`` at ``start + period``, ...
    Each transition is ``a + (b - a) q(tau)``, ``q = 10 tau^3 - 15 tau^4 + 6 tau^5``,
    ``tau = (t - t_n)/rise``: the first and second derivatives are continuous and exact (orders 1, 2).
    """

    low: float
    high: float
    period: float
    rise: float
    start: float = 0.0
    initial: float = math.nan

    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        return self.orders(t, order + 1)[order]

    def orders(self, t: np.ndarray, n: int) -> list[np.ndarray]:
        """The value and derivatives up to ``n - 1`` from one pass over the transitions (shared by all)."""
        t = np.asarray(t, dtype=np.float64)
        half = 0.5 * self.period
        init = 0.5 * (self.low + self.high) if math.isnan(self.initial) else self.initial
        n_edge = np.floor((t - self.start) / half) if math.isfinite(half) else np.zeros(t.shape)  # one step: 0
        even = np.mod(n_edge, 2) == 0
        after = np.where(even, self.high, self.low)
        before = np.where(n_edge == 0, init, np.where(even, self.low, self.high))
        tau = np.clip((t - self.start - (n_edge * half if math.isfinite(half) else 0.0)) / self.rise, 0.0, 1.0)
        d = after - before
        pre = t < self.start
        out = []
        for order in range(n):
            if order == 0:
                q = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
                v = before + d * q
            elif order == 1:
                v = d * 30.0 * tau * tau * (1.0 - tau) ** 2 / self.rise
            else:
                v = d * 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / self.rise ** 2
            out.append(np.where(pre, init if order == 0 else 0.0, v))
        return out


@dataclass(frozen=True)
class Random(Signal):
    """Seeded, bounded random levels held for ``interval`` seconds, uniform in ``[-bound, bound]``."""

    bound: float
    interval: float
    seed: int = 0
    offset: float = 0.0

    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        if order or t.size == 0:
            return np.zeros(t.shape)
        idx = np.floor(np.maximum(t, 0.0) / self.interval).astype(np.int64)
        levels = np.random.default_rng(self.seed).uniform(-self.bound, self.bound, int(idx.max()) + 1)
        return self.offset + levels[idx]


@dataclass(frozen=True)
class Piecewise(Signal):
    """``pieces[i]`` on ``[breaks[i-1], breaks[i])`` (``len(pieces) == len(breaks) + 1``)."""

    breaks: tuple[float, ...]
    pieces: tuple[Signal, ...]

    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        which = np.searchsorted(np.asarray(self.breaks), t, side="right")
        out = np.zeros(t.shape)
        for i, piece in enumerate(self.pieces):
            sel = which == i
            if np.any(sel):
                out[sel] = piece(t[sel], order)
        return out


@dataclass(frozen=True)
class Sum(Signal):
    terms: tuple[Signal, ...]

    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        out = np.zeros(np.shape(t))
        for term in self.terms:
            out = out + term(t, order)
        return out


def paper_w1() -> Signal:
    """(2): 0 on [0,4), 2 on [4,8), 0.6 sin(pi t / 2) + 2 after."""
    return Piecewise((4.0, 8.0), (Constant(0.0), Constant(2.0), Sine(0.6, math.pi / 2, 0.0, 2.0)))


def paper_w2() -> Signal:
    """(3): 0 on [0,4), -3 on [4,8), -0.8 sin(pi t + pi/2) - 3 after."""
    return Piecewise((4.0, 8.0), (Constant(0.0), Constant(-3.0), Sine(-0.8, math.pi, math.pi / 2, -3.0)))


_PRESETS = {"paper-w1": paper_w1, "paper-w2": paper_w2, "zero": lambda: Constant(0.0)}

_FIELDS: dict[str, tuple[type, tuple[str, ...], tuple[str, ...]]] = {
    # type: (class, required, optional)
    "constant": (Constant, ("value",), ()),
    "step": (Step, ("time", "value"), ("initial",)),
    "ramp": (Ramp, ("slope",), ("start",)),
    "sine": (Sine, ("amplitude",), ("omega", "frequency", "phase", "offset")),
    "square": (Square, ("amplitude", "period"), ("duty", "offset")),
    "random": (Random, ("bound", "interval"), ("seed", "offset")),
    "smooth_square": (SmoothSquare, ("low", "high", "period", "rise"), ("start", "initial")),
    "smooth_step": (SmoothSquare, ("time", "value", "rise"), ("initial",)),
}


def parse_signal(spec: Any, where: str, channel: str = "") -> Signal:
    """Build a :class:`Signal` from a TOML value.

    Parameters
    ----------
    spec
        Number, preset name, table or list (see the module docstring).
    where
        Config location for error messages, e.g. ``"disturbance.w1"``.
    channel
        Channel name; ``"paper"`` resolves to ``"paper-<channel>"``.

    Raises
    ------
    ConfigError
        On an unknown type or preset, a missing or unknown field, or a non-finite number.
    """
    if isinstance(spec, bool):
        raise ConfigError(f"expected a number, preset name or table, got {spec!r}", where)
    if isinstance(spec, (int, float)):
        return Constant(number(spec, where))
    if isinstance(spec, str):
        name = f"paper-{channel}" if spec == "paper" else spec
        if name not in _PRESETS:
            known = ", ".join(["paper"] + [p for p in _PRESETS if not p.startswith("paper")])
            raise ConfigError(f"unknown signal preset {spec!r} for channel {channel!r}; known: {known}", where)
        return _PRESETS[name]()
    if isinstance(spec, list):
        return Sum(tuple(parse_signal(s, f"{where}[{i}]", channel) for i, s in enumerate(spec)))
    if not isinstance(spec, dict):
        raise ConfigError(f"expected a number, preset name, table or list, got {type(spec).__name__}", where)
    kind = spec.get("type")
    if kind == "sum":
        _only(spec, {"type", "terms"}, where)
        terms = spec.get("terms")
        if not isinstance(terms, list) or not terms:
            raise ConfigError("a sum needs a non-empty list 'terms'", where)
        return parse_signal(terms, f"{where}.terms", channel)
    if kind == "piecewise":
        _only(spec, {"type", "breaks", "pieces"}, where)
        breaks = [number(b, f"{where}.breaks") for b in spec.get("breaks", [])]
        pieces = spec.get("pieces", [])
        if not isinstance(pieces, list) or len(pieces) != len(breaks) + 1 or breaks != sorted(breaks):
            raise ConfigError("piecewise needs increasing 'breaks' and one more 'pieces' than breaks", where)
        return Piecewise(tuple(breaks), tuple(parse_signal(p, f"{where}.pieces[{i}]", channel)
                                              for i, p in enumerate(pieces)))
    if kind not in _FIELDS:
        raise ConfigError(f"unknown signal type {kind!r}; known: {', '.join(sorted(_FIELDS) + ['piecewise', 'sum'])}",
                          f"{where}.type")
    cls, required, optional = _FIELDS[kind]
    _only(spec, {"type", *required, *optional}, where)
    missing = [k for k in required if k not in spec]
    if missing:
        raise ConfigError(f"{kind} signal needs {', '.join(missing)}", where)
    args = {k: (whole(spec[k], f"{where}.{k}") if k == "seed" else number(spec[k], f"{where}.{k}"))
            for k in (*required, *optional) if k in spec}
    if kind == "sine":
        if "omega" in args and "frequency" in args:
            raise ConfigError("give either omega (rad/s) or frequency (Hz), not both", where)
        args["omega"] = args.pop("omega", 2 * math.pi * args.pop("frequency", 1.0 / (2 * math.pi)))
    for positive in ("period", "interval", "rise"):
        if positive in args and args[positive] <= 0:
            raise ConfigError(f"{positive} must be > 0, got {args[positive]}", f"{where}.{positive}")
    if kind == "smooth_step":  # a prefiltered step: one quintic transition from initial to value at time
        value = args.pop("value")
        args.update(low=value, high=value, period=math.inf, start=args.pop("time"),
                    initial=args.pop("initial", 0.0))
    if kind == "smooth_square" and args["rise"] > args["period"] / 2:
        raise ConfigError(f"rise ({args['rise']} s) must fit in half a period ({args['period'] / 2} s)", f"{where}.rise")
    return cls(**args)


def _only(spec: dict[str, Any], allowed: set[str], where: str) -> None:
    extra = sorted(set(spec) - allowed)
    if extra:
        raise ConfigError(f"unknown key(s) {', '.join(extra)}; allowed: {', '.join(sorted(allowed))}", where)


def reference_table(signals: Sequence[Signal], times: np.ndarray, preview: float | None = None) -> np.ndarray:
    """The reference rows a law reads at ``times``: ``(r, r', r'')`` of every output, then, for a law
    with a ``preview`` [s] (:attr:`~smric_cli.controllers.base.ControlLaw.preview`), the same at
    ``times + preview`` (a reference is a programme: the simulation and the rig know it ahead).
    For the ticks of a sampled loop use :func:`tick_references` (one evaluation, whole periods).
    """
    if preview is None:
        return np.ascontiguousarray(table(signals, times, orders=3))
    ahead = times + _checked(preview)
    return np.ascontiguousarray(np.hstack([table(signals, times, orders=3), table(signals, ahead, orders=3)]))


def _checked(preview: float) -> float:
    if not (math.isfinite(preview) and preview >= 0):
        raise ValueError(f"a preview is a number of seconds >= 0, got {preview}")
    return preview


def preview_ticks(preview: float | None, period: float) -> int:
    """A preview in whole periods, ``round(preview / period)`` (0 without one)."""
    return 0 if preview is None else int(round(_checked(preview) / period))


def tick_references(signals: Sequence[Signal], n_ticks: int, period: float, preview: float | None = None) -> np.ndarray:
    """:func:`reference_table` at the ticks ``k period``, ``k < n_ticks``, of a sampled loop: with a preview,
    row ``k``'s second block is row ``k + s`` of one evaluation over ``n_ticks + s`` ticks, ``s`` =
    :func:`preview_ticks` (the signals are evaluated once, not twice)."""
    if preview is None:
        return np.ascontiguousarray(table(signals, np.arange(n_ticks) * period, orders=3))
    s = preview_ticks(preview, period)
    full = table(signals, np.arange(n_ticks + s) * period, orders=3)
    w = full.shape[1]
    out = np.empty((n_ticks, 2 * w))
    out[:, :w] = full[:n_ticks]
    out[:, w:] = full[s:s + n_ticks]
    return out


def table(signals: Sequence[Signal], times: np.ndarray, orders: int = 1) -> np.ndarray:
    """Evaluate channels at ``times``: shape ``(len(times), orders * len(signals))``.

    Columns are grouped by derivative order: all values, then all first derivatives, ...
    """
    out = np.empty((times.size, orders * len(signals)))
    for i, sig in enumerate(signals):
        if type(sig) is Constant:  # written straight into its columns: no temporary
            for o in range(orders):
                out[:, o * len(signals) + i] = sig.value if o == 0 else 0.0
            continue
        for o, values in enumerate(sig.orders(times, orders)):
            out[:, o * len(signals) + i] = values
    return out
