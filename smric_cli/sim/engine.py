"""``simulate``: one closed-loop run, returning one :class:`SimResponse` (python-control style)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from smric_plants.base import Plant
from smric_cli.controllers.base import ControlLaw
from smric_cli.errors import ConfigError
from smric_cli.sensors import SensorModel, build_sensor
from smric_cli.signals import Signal, preview_ticks, reference_table, table, tick_references
from smric_cli import loopgen


@dataclass(frozen=True)
class Scenario:
    """Everything about a run except the plant and controller.

    Attributes
    ----------
    duration
        Simulated time [s].
    period
        Controller period ``dt`` [s]; ``0`` for a continuous controller (recomputed every stage).
    substeps
        RK4 plant steps per controller period (or the step is ``period / substeps``).
    step
        RK4 step for a continuous controller (``period == 0``) [s].
    disturbances, references
        One signal per plant disturbance and per output.
    x0, params
        Initial state and the plant parameter vector actually simulated.
    """

    duration: float
    period: float
    substeps: int
    disturbances: Sequence[Signal]
    references: Sequence[Signal]
    x0: np.ndarray
    params: np.ndarray
    step: float = 1e-4

    def check(self, plant: Plant) -> None:
        """Raise :class:`ConfigError` for a scenario that cannot run on ``plant``."""
        for name, value in (("duration", self.duration), ("period", self.period), ("step", self.step)):
            if not math.isfinite(value) or value < 0 or (name != "period" and value == 0):
                raise ConfigError(f"must be a positive finite number, got {value}", f"sim.{name}")
        if self.substeps < 1:
            raise ConfigError(f"must be an integer >= 1, got {self.substeps}", "sim.substeps")
        if len(self.disturbances) != len(plant.disturbances):
            raise ConfigError(f"needs {len(plant.disturbances)} channels {plant.disturbances}", "disturbance")
        if len(self.references) != len(plant.outputs):
            raise ConfigError(f"needs {len(plant.outputs)} channels {plant.outputs}", "reference")
        if self.x0.shape != (plant.n_states,) or not np.all(np.isfinite(self.x0)):
            raise ConfigError(f"needs {plant.n_states} finite values", "plant.x0")


@dataclass
class SimResponse:
    """The result of :func:`simulate`: one row per controller tick.

    ``completed`` is False when the run stopped early because the state went non-finite; the
    rows up to ``len(t)`` are what was computed.
    """

    plant: Plant
    law: ControlLaw
    scenario: Scenario
    sensor: SensorModel
    t: np.ndarray
    x: np.ndarray
    m: np.ndarray
    xc: np.ndarray
    u_cmd: np.ndarray
    u: np.ndarray
    diag: np.ndarray
    w: np.ndarray
    ref: np.ndarray
    completed: bool = True
    message: str = ""
    loop: str = "compiled"

    @property
    def compiled(self) -> bool:
        """Whether numba ran it, not the Python path."""
        return self.loop == "compiled"

    @property
    def y(self) -> np.ndarray:
        return self.x[:, list(self.plant.output_index)]


LOOPS = ("auto", "compiled", "python")


def _stage_times(n_steps: int, h: float) -> np.ndarray:
    """RK4 stage times, row ``3 j + s`` = ``t_j``, ``t_j + h/2``, ``t_j + h`` (plus the end time)."""
    j = np.arange(n_steps) * h
    out = np.empty(3 * n_steps + 1)
    out[0:3 * n_steps:3] = j
    out[1:3 * n_steps:3] = j + 0.5 * h
    out[2:3 * n_steps:3] = j + h
    out[-1] = n_steps * h
    return out


#: The most memory a run's tables may take [bytes], unless the machine has less (then half of it).
TABLE_LIMIT = 8 * 2 ** 30


def check_table_size(n_bytes: float, what: str, where: str = "sim.duration",
                     advice: str = "shorten the run, lengthen the controller period or use fewer substeps") -> None:
    """Refuse, before anything is allocated, a run whose tables would not fit in memory.

    Raises
    ------
    ConfigError
        Naming the size needed, the limit, and what to change.
    """
    try:
        phys = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        phys = 2 * TABLE_LIMIT
    limit = min(TABLE_LIMIT, phys // 2)
    if n_bytes > limit:
        raise ConfigError(f"{what} would need {n_bytes / 2 ** 30:.1f} GiB of tables (limit {limit / 2 ** 30:.1f} GiB); "
                          f"{advice}", where)


def check_run_size(plant: Plant, law: ControlLaw, scenario: Scenario, sensor: SensorModel | None = None) -> None:
    """:func:`check_table_size` for what :func:`simulate` would allocate (call it before any work)."""
    sensor = build_sensor(plant) if sensor is None else sensor
    n_rows = int(round(scenario.duration / scenario.period)) + 1
    n_steps = (n_rows - 1) * scenario.substeps
    logged = (plant.n_states + len(sensor.measurements) + 2 * len(plant.inputs) + len(law.diagnostics)
              + len(law.states) + len(sensor.states) + len(sensor.raw_names))
    check_table_size(8.0 * ((3 * n_steps + 1) * len(scenario.disturbances)
                            + n_rows * (law.ref_width(len(plant.outputs)) + logged)
                            + preview_ticks(law.preview, scenario.period) * 3 * len(scenario.references)),
                     f"{scenario.duration:g} s at a period of {scenario.period:g} s and {scenario.substeps} substeps")


def sampled_tables(scenario: Scenario, preview: float | None) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Disturbances at every RK4 stage and references at every tick, for the sampled loops.

    ``preview`` is the law's (:attr:`~smric_cli.controllers.base.ControlLaw.preview`).  Returns
    ``(wtab, rtab, n_rows, h)``; tables that would not fit in memory are refused first.
    """
    n_rows = int(round(scenario.duration / scenario.period)) + 1
    n_steps = (n_rows - 1) * scenario.substeps
    # the reference rows held: the table, and with a preview its second block and the n + s evaluated ticks
    ref_rows = n_rows if preview is None else 3 * n_rows + preview_ticks(preview, scenario.period)
    check_table_size(8.0 * ((3 * n_steps + 1) * len(scenario.disturbances)
                            + 3 * ref_rows * len(scenario.references)),
                     f"{scenario.duration:g} s at a period of {scenario.period:g} s and {scenario.substeps} substeps")
    h = scenario.period / scenario.substeps
    wtab = np.ascontiguousarray(table(scenario.disturbances, _stage_times(n_steps, h)))
    rtab = tick_references(scenario.references, n_rows, scenario.period, preview)
    return wtab, rtab, n_rows, h


def continuous_tables(scenario: Scenario, preview: float | None) -> tuple[np.ndarray, np.ndarray, int]:
    """Disturbances and references at every RK4 stage, for the continuous loops: ``(wtab, rtab, n_steps)``
    (``preview`` as for :func:`sampled_tables`)."""
    n_steps = int(round(scenario.duration / scenario.step))
    n_ref = 3 * len(scenario.references) * (1 if preview is None else 2)
    check_table_size(8.0 * (3 * n_steps + 1) * (len(scenario.disturbances) + n_ref),
                     f"{scenario.duration:g} s at a step of {scenario.step:g} s")
    stage_t = _stage_times(n_steps, scenario.step)
    wtab = np.ascontiguousarray(table(scenario.disturbances, stage_t))
    rtab = reference_table(scenario.references, stage_t, preview)
    return wtab, rtab, n_steps


def choose_loop(plant: Plant, law: ControlLaw, loop: str = "auto") -> str:
    """Which form of the one generated loop module runs: ``compiled`` (numba, the cores inlined) or
    ``python`` (the same source as plain Python, for cores numba cannot compile or ``SMRIC_NO_JIT=1``).

    ``auto`` takes ``compiled`` whenever every core is a numba function.
    """
    if loop not in LOOPS:
        raise ConfigError(f"unknown loop {loop!r}; known: {', '.join(LOOPS)}", "loop")
    can = loopgen.compiles(plant, law)
    if loop == "compiled" and not can:
        raise ConfigError(f"{plant.name}/{law.name}: numba is off or a core is plain Python", "loop")
    return "compiled" if (loop == "auto" and can) or loop == "compiled" else "python"


def simulate(plant: Plant, law: ControlLaw, scenario: Scenario, loop: str = "auto",
             sensor: SensorModel | None = None, progress: Callable[[int], None] | None = None,
             chunk: int = 0) -> SimResponse:
    """Run ``law`` on ``plant`` for ``scenario`` with a sampled (ZOH) controller.

    The plant takes ``scenario.substeps`` RK4 steps of ``period / substeps`` per controller tick;
    the controller's internal state advances by forward Euler over the period.  ``sensor`` (default:
    the plant's own, :func:`smric_cli.sensors.build_sensor`) turns the state into the law's
    measurement; its host-side states are logged after the law's.  Deterministic; the ``loop``
    implementations give the same numbers (see :func:`choose_loop`).

    ``progress(ticks)`` is called after each ``chunk`` of ticks (default: the whole run at once); the
    numbers do not depend on the chunking, and a KeyboardInterrupt between chunks stops the run.
    """
    scenario.check(plant)
    sensor = build_sensor(plant) if sensor is None else sensor
    if scenario.period <= 0:
        raise ConfigError("a logged simulation needs a controller period > 0 (0 is for benchmarks)",
                          "controller.period")
    nu, nx = len(plant.inputs), plant.n_states
    check_run_size(plant, law, scenario, sensor)
    wtab, rtab, n_rows, h = sampled_tables(scenario, law.preview)
    n_steps = (n_rows - 1) * scenario.substeps
    t = np.arange(n_rows) * scenario.period
    X = np.zeros((n_rows, nx))
    M = np.zeros((n_rows, len(sensor.measurements)))
    UC = np.zeros((n_rows, nu))
    U = np.zeros((n_rows, nu))
    D = np.full((n_rows, len(law.diagnostics)), np.nan)
    XC = np.zeros((n_rows, len(law.states) + len(sensor.states)))
    which = choose_loop(plant, law, loop)
    lo = np.array(plant.u_min, dtype=np.float64)
    hi = np.array(plant.u_max, dtype=np.float64)
    x0 = np.asarray(scenario.x0, dtype=np.float64)
    needs_dx = law.needs_ydot if sensor.kind == "ideal" else sensor.needs_dx
    run = loopgen.loops_for(plant, law, sensor, compiled=which == "compiled").sampled
    st = np.zeros(nx + nu + len(law.states) + len(sensor.states))
    st[:nx] = x0
    RB = np.zeros((sensor.delay + 1, len(sensor.raw_names)))
    p, ntab = plant.kernel_params(scenario.params), sensor.noise_table(n_rows)
    step = chunk if chunk > 0 else n_rows
    done = 0
    with np.errstate(all="ignore"):
        for k0 in range(0, n_rows, step):
            k1 = min(n_rows, k0 + step)
            done = run(k0, k1, st, RB, p, law.record, sensor.params, wtab, rtab, ntab, scenario.substeps, h,
                       needs_dx, lo, hi, X, M, UC, U, D, XC)
            if progress is not None:
                progress(k1 - k0)
            if done < k1:
                break
    ok = done == n_rows
    message = "" if ok else f"state or control went non-finite at t = {done * scenario.period:.6g} s; " \
                            f"{done} of {n_rows} rows kept"
    keep = slice(0, done)
    return SimResponse(plant=plant, law=law, scenario=scenario, sensor=sensor, t=t[keep], x=X[keep], m=M[keep],
                       xc=XC[keep], u_cmd=UC[keep], u=U[keep], diag=D[keep],
                       w=wtab[0:3 * n_steps + 1:3 * scenario.substeps][keep], ref=rtab[keep],
                       completed=ok, message=message, loop=which)


def simulate_continuous(plant: Plant, law: ControlLaw, scenario: Scenario, loop: str = "auto") -> np.ndarray:
    """Integrate plant and controller states together, control recomputed at every RK4 stage.

    Returns the final augmented state ``(x, xc)``.  This is the benchmark workload's form; it
    keeps no per-step log.
    """
    scenario.check(plant)
    if law.core.deriv is None:
        raise ConfigError(f"{law.name} has difference equations (a sampled law): it needs a controller period > 0",
                          "controller.period")
    h = scenario.step
    wtab, rtab, n_steps = continuous_tables(scenario, law.preview)
    z = np.zeros(plant.n_states + len(law.states))
    x0 = np.asarray(scenario.x0, dtype=np.float64)
    which = choose_loop(plant, law, loop)
    loopgen.loops_for(plant, law, compiled=which == "compiled").continuous(
        x0, plant.kernel_params(scenario.params), law.record, wtab, rtab, n_steps, h, law.needs_ydot, z)
    return z
