"""``simulate_batch``: many perturbed plants under one controller, with metrics computed online.

Each plant runs exactly the sampled (ZOH) loop of :func:`smric_cli.sim.engine.simulate` (same RK4
substeps, same forward-Euler controller states, same operation order), but instead of logging
every tick the loop accumulates, per output ``e = y - r``:

* ``iae``, ``ise``: ``sum |e_k| T`` and ``sum e_k^2 T`` over ticks ``t_k >= onset`` except the
  last (left Riemann sum: each sample is held for one controller period ``T``);
* ``emax``: ``max |e_k|`` over ``t_k >= onset``; ``eres``: the same over ``t_k >= residual_from``;
* ``efinal``: ``|e|`` at the last tick computed;

plus the number of ticks computed (``rows``; fewer than ``n_rows`` when the run went non-finite,
counted as :func:`simulate` counts its kept rows) and the final plant and controller states.

The batch is the ``batch`` function of the generated loop module (:mod:`smric_cli.loopgen`):
blocks of plants side by side, spread over threads (:mod:`smric_cli.loopgen.threads`; the compiled
block releases the GIL); plain-Python cores run the same source as Python.  Every plant is independent, so results do not depend on the
chunking or on the thread count.  It gives the sampled loop's numbers to the last bit, except that
by default (``vector_math="auto"``) a plant or a law that declares its sines and cosines
(:class:`~smric_cli.kernels.TrigSplit`) has them from libmvec, a few ulp from libm's
(:mod:`smric_cli.kernels.vecmath`); ``vector_math=False`` keeps libm's, and the bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from smric_plants.base import Plant
from smric_cli.kernels import HAVE_NUMBA
from smric_cli.controllers.base import ControlLaw
from smric_cli.errors import ConfigError
from smric_cli.validate import number
from smric_cli.sensors import SensorModel, build_sensor
from smric_cli import loopgen

if TYPE_CHECKING:  # pragma: no cover
    import pyarrow as pa

    from smric_cli.sim.engine import Scenario

if HAVE_NUMBA:
    import numba


@dataclass
class BatchResult:
    """Per-plant outcome of :func:`simulate_batch` (row ``b`` is plant ``params[b]``).

    Attributes
    ----------
    params
        ``(B, n_params)`` parameters simulated; ``param_names`` their names.
    outputs
        Output names (columns of the ``(B, ny)`` metric arrays).
    iae, ise
        Integrals of ``|e|`` and ``e^2`` over ``t >= onset`` (left Riemann sums over ticks).
    emax, eres
        ``max |e|`` over ``t >= onset`` and over ``t >= residual_from``.
    efinal
        ``|e|`` at the last tick computed.
    rms
        ``sqrt(ise / (t_end - onset))``: the RMS error over the window [output units].
    sat_frac
        Per input, the fraction of ticks from ``onset`` whose command was clipped by the limits.
    tv_rate
        Per input, the total variation of the applied input from ``onset``, per second (chattering).
    sat_any
        The fraction of ticks from ``onset`` where any input's command was clipped.
    flag_ticks
        Integration substeps, from ``t = 0``, that ended with the plant's ``flags`` core non-zero
        (CE 150: on a stop); every state the integration reaches is judged, not only the ticks.
    inputs
        Input names (columns of ``sat_frac`` and ``tv_rate``).
    rows
        Ticks computed per plant (``n_rows`` when the run completed).
    finite
        True where the run stayed finite to the end.
    x_final, xc_final
        Final plant and controller states (NaN where the run stopped early).
    states, controller_states
        Names of the ``x_final`` and ``xc_final`` columns.
    n_rows, onset, residual_from
        Ticks per complete run and the metric windows' starts [s].
    compiled
        Whether the numba path ran.
    method
        Which form of the loop ran: ``"compiled"`` or ``"python"``.
    vector_math
        Whether the declared sines and cosines came from libmvec (else from libm).
    """

    params: np.ndarray
    param_names: tuple[str, ...]
    outputs: tuple[str, ...]
    iae: np.ndarray
    ise: np.ndarray
    emax: np.ndarray
    eres: np.ndarray
    efinal: np.ndarray
    rows: np.ndarray
    x_final: np.ndarray
    xc_final: np.ndarray
    states: tuple[str, ...]
    controller_states: tuple[str, ...]
    n_rows: int
    onset: float
    residual_from: float
    compiled: bool = True
    method: str = "compiled"
    vector_math: bool = False
    inputs: tuple[str, ...] = ()
    sat_frac: np.ndarray | None = None
    tv_rate: np.ndarray | None = None
    flag_ticks: np.ndarray | None = None
    window: float = 0.0
    sat_any: np.ndarray | None = None

    @property
    def rms(self) -> np.ndarray:
        return np.sqrt(self.ise / self.window) if self.window > 0 else np.full_like(self.ise, np.nan)

    @property
    def finite(self) -> np.ndarray:
        return self.rows == self.n_rows

    def __len__(self) -> int:
        return int(self.params.shape[0])

    def to_table(self) -> "pa.Table":
        """One row per plant: index, parameters, per-output metrics, finiteness and final state."""
        import pyarrow as pa  # only needed here; keeps ``import smric_cli.sim.batch`` light

        cols: dict[str, np.ndarray] = {"run": np.arange(len(self), dtype=np.int64)}
        for j, name in enumerate(self.param_names):
            cols[name] = self.params[:, j]
        for metric in ("iae", "ise", "rms", "emax", "eres", "efinal"):
            values = getattr(self, metric)
            for i, out in enumerate(self.outputs):
                cols[f"{metric}_{out}"] = values[:, i]
        for metric, values in (("sat", self.sat_frac), ("tv", self.tv_rate)):
            if values is not None:
                for i, name in enumerate(self.inputs):
                    cols[f"{metric}_{name}"] = values[:, i]
        if self.sat_any is not None:
            cols["sat_any"] = self.sat_any
        if self.flag_ticks is not None:
            cols["flag_ticks"] = self.flag_ticks
        cols["finite"] = self.finite
        cols["rows"] = self.rows
        for i, name in enumerate(self.states):
            cols[f"{name}_final"] = self.x_final[:, i]
        for i, name in enumerate(self.controller_states):
            cols[f"{name}_final"] = self.xc_final[:, i]
        return pa.table(cols)


def perturb(plant: Plant, n: int, uncertainty: float, seed: int = 0, names: Sequence[str] | None = None,
            nominal_first: bool = True, ranges: "dict[str, Sequence[float]] | None" = None) -> np.ndarray:
    """``n`` parameter vectors, each parameter scaled by ``1 + U(-uncertainty, uncertainty)``.

    Parameters
    ----------
    plant
        Plant whose nominal :meth:`~smric_plants.base.Plant.param_vector` is perturbed.
    n
        Number of rows.
    uncertainty
        Relative half-width, e.g. ``0.3`` for +-30 %.
    seed
        Seed of :func:`numpy.random.default_rng` (same seed, same rows).
    names
        Parameters to perturb (default all); the others stay nominal.
    nominal_first
        Row 0 is the nominal plant (the others are drawn as if it were not).
    ranges
        ``name -> (lo, hi)``: these parameters are drawn from ``U(lo, hi)`` instead of scaled (for
        terms that are zero nominally, such as Coulomb friction); drawn after the factors, in the
        order given, from the same generator.

    Returns
    -------
    numpy.ndarray
        ``(n, n_params)`` float64.

    Raises
    ------
    ConfigError
        For ``n < 1``, a negative or non-finite ``uncertainty`` or an unknown name.
    """
    if n < 1:
        raise ConfigError(f"needs at least one plant, got {n}", "monte_carlo.n")
    if not math.isfinite(uncertainty) or uncertainty < 0:
        raise ConfigError(f"must be a finite number >= 0, got {uncertainty}", "monte_carlo.uncertainty")
    keys = list(plant.params)
    chosen = keys if names is None else list(names)
    unknown = [k for k in chosen if k not in plant.params]
    if unknown:
        raise ConfigError(f"unknown parameter(s) {', '.join(unknown)}; known: {', '.join(keys)}",
                          "monte_carlo.params")
    ranges = dict(ranges or {})
    for key, span in ranges.items():
        where = f"monte_carlo.ranges.{key}"
        if key not in plant.params:
            raise ConfigError(f"unknown parameter; known: {', '.join(keys)}", where)
        if not isinstance(span, (list, tuple)) or len(span) != 2:
            raise ConfigError(f"expected [lo, hi], got {span!r}", where)
        lo, hi = (number(v, where) for v in span)
        if lo > hi:
            raise ConfigError(f"lo must not exceed hi, got [{lo}, {hi}]", where)
    nominal = plant.param_vector()
    rng = np.random.default_rng(seed)
    factors = 1.0 + rng.uniform(-uncertainty, uncertainty, size=(n, len(keys)))
    mask = np.array([k in chosen and k not in ranges for k in keys])
    factors[:, ~mask] = 1.0
    if nominal_first:
        factors[0] = 1.0
    out = nominal * factors
    for key, span in ranges.items():
        drawn = rng.uniform(float(span[0]), float(span[1]), size=n)
        out[1 if nominal_first else 0:, keys.index(key)] = drawn[1 if nominal_first else 0:]
    return np.ascontiguousarray(out)


def default_chunk(n_plants: int) -> int:
    """Plants per call: about 20 progress updates, whole blocks of plants for every thread."""
    unit = (numba.get_num_threads() if HAVE_NUMBA else 1) * loopgen.LANES
    per_update = math.ceil(n_plants / 20)
    return max(unit, math.ceil(per_update / unit) * unit)


def simulate_batch(plant: Plant, law: ControlLaw, scenario: "Scenario", params: np.ndarray,
                   onset: float, residual_from: float = 8.0,
                   progress: Callable[[int], None] | None = None, chunk: int | None = None,
                   method: str = "auto", vector_math: bool | str = "auto",
                   sensor: "SensorModel | None" = None,
                   variants: "Sequence[tuple[ControlLaw, SensorModel]] | None" = None,
                   variant_of: np.ndarray | None = None) -> BatchResult:
    """Run ``law`` on every plant ``params[b]`` with a sampled controller, metrics online.

    Parameters
    ----------
    plant, law
        Plant model and built control law (compiled kernels take the parallel numba path).
    scenario
        Duration, period, substeps, signals and ``x0``; ``scenario.params`` is ignored.
    params
        ``(B, n_params)`` parameter vectors, e.g. from :func:`perturb`.
    onset
        Start of the IAE / ISE / ``emax`` window [s] (typically the disturbance onset).
    residual_from
        Start of the residual-error window ``eres`` [s].
    progress
        Called after every chunk with the number of plants it finished (``bar.update``).
    chunk
        Plants per call of the loop (default :func:`default_chunk`); results do not depend on it.
    method
        ``"compiled"``, ``"python"`` or ``"auto"`` (see :func:`smric_cli.sim.engine.choose_loop`); both
        give the same numbers to the last bit (with ``vector_math=False``).
    vector_math
        ``"auto"`` (default): on the compiled loop, take the sines and cosines that plant and
        law declare (:class:`~smric_cli.kernels.TrigSplit`) from libmvec when :data:`~smric_cli.kernels.vecmath.AVAILABLE`;
        ``False``: libm's, the scalar loops' bits; ``True``: libmvec, or a ``ConfigError`` saying why not.
    sensor
        The measurement model (default: the plant's own); every plant sees the same noise sequence
        (common random numbers, which makes controllers comparable plant by plant).
    variants, variant_of
        Per-plant designs: plant ``b`` runs under ``variants[variant_of[b]]`` (a law and a sensor), so
        that several designs on several plants are the lanes of one batch (``smric tune``'s
        candidates x plants).  Each law must be ``law``'s kind with the same record layout, each
        sensor ``sensor``'s structure and noise; only their numbers differ.  Every plant gives the
        bits it gives alone under its design.  Default: every plant under ``(law, sensor)``.

    Returns
    -------
    BatchResult
        Per-plant metrics and final states.

    Raises
    ------
    ConfigError
        For an invalid scenario, a period of 0, a ``params`` array of the wrong shape, or
        a ``method`` the plant and law do not support.
    """
    scenario.check(plant)
    if scenario.period <= 0:
        raise ConfigError("a batch simulation needs a controller period > 0", "controller.period")
    P = np.ascontiguousarray(params, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != len(plant.params) or P.shape[0] < 1:
        raise ConfigError(f"params must have shape (B >= 1, {len(plant.params)}), got {P.shape}",
                          "monte_carlo.params")
    from smric_cli.sim.engine import choose_loop, sampled_tables  # engine imports batch's siblings

    wtab, rtab, n_rows, h = sampled_tables(scenario, law.preview)
    B, ny, nx, nxc = P.shape[0], len(plant.outputs), plant.n_states, len(law.states)
    res = {k: np.zeros((B, ny)) for k in ("iae", "ise", "emax", "eres", "efinal")}
    rows = np.zeros(B, dtype=np.int64)
    XF = np.zeros((B, nx))
    XCF = np.zeros((B, nxc))
    nu = len(plant.inputs)
    SAT = np.zeros((B, nu + 1))  # the last column: ticks with any input clipped
    TV = np.zeros((B, nu))
    FLG = np.zeros(B)

    which = choose_loop(plant, law, method)
    sensor = build_sensor(plant) if sensor is None else sensor
    run = loopgen.loops_for(plant, law, sensor, compiled=which == "compiled").batch
    needs_dx = law.needs_ydot if sensor.kind == "ideal" else sensor.needs_dx
    ntab = sensor.noise_table(n_rows)
    GF, SPV, VI = _variant_rows(law, sensor, variants, variant_of, B)
    vector = _use_vector_math(plant, law, which, vector_math)
    x0 = np.ascontiguousarray(scenario.x0, dtype=np.float64)
    lo = np.array(plant.u_min, dtype=np.float64)
    hi = np.array(plant.u_max, dtype=np.float64)
    step = chunk if chunk and chunk > 0 else default_chunk(B)
    t_ticks = np.arange(n_rows) * float(scenario.period)
    n_win = int(np.count_nonzero(t_ticks >= onset))  # the ticks the window counts
    window = float(max(0, np.count_nonzero(t_ticks[:-1] >= onset)) * scenario.period)  # what IAE/ISE integrate
    with np.errstate(all="ignore"):
        for a in range(0, B, step):
            s = slice(a, min(a + step, B))
            # Row slices of C arrays are C-contiguous views: the loops write the results in place.
            outs = (res["iae"][s], res["ise"][s], res["emax"][s], res["eres"][s], res["efinal"][s],
                    rows[s], XF[s], XCF[s], SAT[s], TV[s], FLG[s])
            run(x0, P[s], GF, SPV, VI[s], wtab, rtab, ntab, scenario.substeps, h, float(scenario.period),
                needs_dx, lo, hi, float(onset), float(residual_from), vector, *outs)
            if progress is not None:
                progress(s.stop - s.start)
    return BatchResult(params=P, param_names=tuple(plant.params), outputs=tuple(plant.outputs),
                       rows=rows, x_final=XF, xc_final=XCF, states=tuple(plant.states),
                       controller_states=tuple(law.states), n_rows=n_rows, onset=float(onset),
                       residual_from=float(residual_from), compiled=which == "compiled",
                       method=which, vector_math=vector, inputs=tuple(plant.inputs),
                       sat_frac=SAT[:, :nu] / max(1, n_win), sat_any=SAT[:, nu] / max(1, n_win), tv_rate=TV / window if window > 0 else TV * np.nan,
                       flag_ticks=FLG, window=window, **res)


def record_kinds(record: object) -> str:
    """The kind of each scalar of a law record, ``b`` (bool), ``i`` (integer) or ``f``: what must agree
    between the variants of one batch (the generated loop casts each field back to its kind)."""
    import numbers

    return "".join("b" if isinstance(v, (bool, np.bool_)) else "i" if isinstance(v, numbers.Integral) else "f"
                   for v in loopgen.flatten(record))


def _variant_rows(law: ControlLaw, sensor: SensorModel, variants: "Sequence[tuple[ControlLaw, SensorModel]] | None",
                  variant_of: np.ndarray | None, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The per-variant law records and sensor parameters as float rows, and each plant's row."""
    if variants is None:
        variants = [(law, sensor)]
        VI = np.zeros(n, dtype=np.int64)
    else:
        VI = np.ascontiguousarray(np.zeros(n) if variant_of is None else variant_of, dtype=np.int64)
        if VI.shape != (n,) or (n and (VI.min() < 0 or VI.max() >= len(variants))):
            raise ConfigError(f"variant_of must give each of the {n} plants a variant in 0..{len(variants) - 1}",
                              "variant_of")
    ref = record_kinds(law.record)
    for vl, vs in variants:
        if vl.name != law.name or type(vl.record) is not type(law.record) or record_kinds(vl.record) != ref:
            raise ConfigError(f"a batch variant must be a {law.name!r} law with the same record layout, "
                              f"got {vl.name!r}", "controller")
        if vl.preview != law.preview:  # the reference table is the batch's: one preview for every lane
            raise ConfigError(f"a batch variant must have the batch's reference preview ({law.preview}), got "
                              f"{vl.preview}", f"controllers.{law.name}.gains.preview")
        if (vs.signature, vs.noise, vs.seed, vs.kind) != (sensor.signature, sensor.noise, sensor.seed, sensor.kind):
            raise ConfigError("a batch variant's sensor must have the batch's structure and noise "
                              f"({sensor.signature}, noise {sensor.noise}), got ({vs.signature}, noise {vs.noise})",
                              "sensor")
    GF = np.array([loopgen.as_row(vl.record) for vl, _ in variants], dtype=np.float64)
    SPV = np.array([loopgen.as_row(vs.params) for _, vs in variants], dtype=np.float64)
    return GF, SPV, VI


def check_vector_math(value: object) -> bool | str:
    """``value`` if it is a valid ``vector_math`` setting (``"auto"``, True, False), else a ConfigError."""
    if not (isinstance(value, bool) or value == "auto"):
        raise ConfigError(f"must be 'auto', true or false, got {value!r}", "monte_carlo.vector_math")
    return value  # type: ignore[return-value]


def _use_vector_math(plant: Plant, law: ControlLaw, which: str, wanted: bool | str) -> bool:
    """Whether the batch takes the sines and cosines of plant and law from libmvec (see ``simulate_batch``)."""
    from smric_cli.kernels import vecmath

    if check_vector_math(wanted) is False:
        return False
    if which != "compiled":
        why = f"the {which} loop has no vector path"
    elif plant.core.trig is None and law.core.trig is None:
        why = f"neither plant {plant.name!r} nor law {law.name!r} declares a TrigSplit"
    else:
        why = "" if vecmath.AVAILABLE else vecmath.REASON
    if why and wanted is True:
        raise ConfigError(f"vector math is not available: {why}", "monte_carlo.vector_math")
    return not why
