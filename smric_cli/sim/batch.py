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

With numba-compiled kernels the plants are spread over threads with ``prange``; the kernels are
passed as first-class functions (as in :mod:`smric_cli.sim.loops`), which keeps numba's on-disk
cache valid across processes.  Plain-Python kernels (third-party plants or controllers that numba
cannot compile) run on the same loop source as Python.  Every plant is independent, so results do
not depend on the chunking or on the thread count.

For the example plant under the ``ismc`` / ``ric-ismc`` laws a specialised structure-of-arrays
kernel (inner loop over plants, see :func:`soa_applies`) gives the same numbers to the last bit,
a few times faster; ``simulate_batch`` picks it automatically.
"""

from __future__ import annotations

import math
import types
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from plants.base import Plant
from plants.kernels import CTRL_DERIV, CTRL_INIT, CTRL_OUTPUT, HAVE_NUMBA, MEASURE, RHS, inline, is_compiled
from smric_cli.controllers.base import ControlLaw
from smric_cli.errors import ConfigError
from smric_cli.signals import table

if TYPE_CHECKING:  # pragma: no cover
    import pyarrow as pa

    from smric_cli.sim.engine import Scenario

if HAVE_NUMBA:
    import numba
    from numba import prange
    from numba import types as nt

    _a = nt.float64[::1]
    _m = nt.float64[:, ::1]
    _fn = nt.FunctionType
    _BATCH_SIG = nt.void(_fn(RHS), _fn(MEASURE), _fn(CTRL_INIT), _fn(CTRL_OUTPUT), _fn(CTRL_DERIV),
                         _a, _m, _a, nt.int64, nt.int64, nt.int64, _m, _m, nt.int64, nt.float64,
                         nt.float64, nt.boolean, _a, _a, nt.int64[::1], nt.float64, nt.float64,
                         _m, _m, _m, _m, _m, nt.int64[::1], _m, _m)
    _compile_batch = numba.njit(_BATCH_SIG, cache=True, parallel=True)
else:  # pragma: no cover - numba absent or SMRIC_NO_JIT=1
    prange = range

    def _compile_batch(f):  # type: ignore[no-untyped-def]
        return f


def _finite_py(v: np.ndarray) -> bool:
    for i in range(v.size):
        if not math.isfinite(v[i]):
            return False
    return True


_finite = inline(_finite_py)


def _one_plant_py(rhs, measure, c_init, c_out, c_deriv, x0, p, g, n_xc, n_diag, n_meas, wtab, rtab,
                  substeps, h, period, needs_ydot, u_lo, u_hi, out_idx, onset, resid_from,
                  iae, ise, emax, eres, efin, xf, xcf):  # type: ignore[no-untyped-def]
    """One plant's sampled loop (the body of ``loops._sampled``) with online metrics.

    Writes the metric rows ``iae .. efin`` (length ``ny``) and the final states ``xf``, ``xcf``;
    returns the number of ticks computed.
    """
    n_rows = rtab.shape[0]
    nx = x0.size
    nu = u_lo.size
    ny = out_idx.size
    tc = h * substeps  # the controller's clock, exactly as in loops._sampled
    # Private copies of everything the kernels read: views of shared arrays (rows of wtab, P) would
    # bump one shared NRT refcount per kernel call, which threads then fight over.
    x = x0.copy()
    p = p.copy()
    g = g.copy()
    nw = wtab.shape[1]
    w1 = np.zeros(nw)
    w2 = np.zeros(nw)
    w3 = np.zeros(nw)
    ref = np.zeros(rtab.shape[1])
    xc = np.zeros(n_xc)
    dxc = np.zeros(n_xc)
    m = np.zeros(n_meas)
    u = np.zeros(nu)
    ucmd = np.zeros(nu)
    diag = np.zeros(n_diag)
    dx = np.zeros(nx)
    k1 = np.zeros(nx)
    k2 = np.zeros(nx)
    k3 = np.zeros(nx)
    k4 = np.zeros(nx)
    xs = np.zeros(nx)
    for i in range(ny):
        iae[i] = 0.0
        ise[i] = 0.0
        emax[i] = 0.0
        eres[i] = 0.0
        efin[i] = math.nan
    h2 = 0.5 * h
    h6 = h / 6.0
    done = n_rows
    for k in range(n_rows):
        t = k * tc
        j0 = k * substeps
        for i in range(ref.size):
            ref[i] = rtab[k, i]
        if needs_ydot:
            for i in range(nw):
                w1[i] = wtab[3 * j0, i]
            rhs(t, x, u, w1, p, dx)
        measure(t, x, dx, p, m)
        if k == 0:
            c_init(m, ref, g, xc)
        c_out(t, m, ref, xc, g, ucmd, diag)
        if not _finite(ucmd):  # simulate() drops this row
            done = k
            break
        # Metrics of row k; t_log is the log's time column (arange * period).
        t_log = k * period
        for i in range(ny):
            e = abs(x[out_idx[i]] - ref[i])
            efin[i] = e
            if t_log >= onset:
                if k < n_rows - 1:
                    iae[i] += e * period
                    ise[i] += e * e * period
                if e > emax[i]:
                    emax[i] = e
            if t_log >= resid_from and e > eres[i]:
                eres[i] = e
        for i in range(nu):
            u[i] = min(max(ucmd[i], u_lo[i]), u_hi[i])
        if k == n_rows - 1:
            break
        c_deriv(t, m, ref, xc, g, dxc)
        for i in range(n_xc):
            xc[i] += tc * dxc[i]
        for s in range(substeps):
            j = j0 + s
            ts = j * h
            for i in range(nw):
                w1[i] = wtab[3 * j, i]
                w2[i] = wtab[3 * j + 1, i]
                w3[i] = wtab[3 * j + 2, i]
            rhs(ts, x, u, w1, p, k1)
            for i in range(nx):
                xs[i] = x[i] + h2 * k1[i]
            rhs(ts + h2, xs, u, w2, p, k2)
            for i in range(nx):
                xs[i] = x[i] + h2 * k2[i]
            rhs(ts + h2, xs, u, w2, p, k3)
            for i in range(nx):
                xs[i] = x[i] + h * k3[i]
            rhs(ts + h, xs, u, w3, p, k4)
            for i in range(nx):
                x[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if not _finite(x):
            done = k + 1
            break
    for i in range(nx):
        xf[i] = x[i]
    for i in range(n_xc):
        xcf[i] = xc[i]
    return done


_one_plant = inline(_one_plant_py)


def _batch(rhs, measure, c_init, c_out, c_deriv, x0, P, g, n_xc, n_diag, n_meas, wtab, rtab,
           substeps, h, period, needs_ydot, u_lo, u_hi, out_idx, onset, resid_from,
           IAE, ISE, EMAX, ERES, EFIN, ROWS, XF, XCF):  # type: ignore[no-untyped-def]
    """All plants of ``P`` (one row each); plants are independent, so ``prange`` is safe."""
    for b in prange(P.shape[0]):
        ROWS[b] = _one_plant(rhs, measure, c_init, c_out, c_deriv, x0, P[b], g, n_xc, n_diag, n_meas,
                             wtab, rtab, substeps, h, period, needs_ydot, u_lo, u_hi, out_idx, onset,
                             resid_from, IAE[b], ISE[b], EMAX[b], ERES[b], EFIN[b], XF[b], XCF[b])


#: The compiled batch loop (numba, parallel); it only accepts compiled kernels.
batch_loop = _compile_batch(_batch)
# The same loop in plain Python, for any callables: one environment in which prange is range and
# the helpers are the Python functions (the module's names are numba dispatchers).
_py_env = dict(globals(), prange=range, _finite=_finite_py)
_py_env["_one_plant"] = types.FunctionType(_one_plant_py.__code__, _py_env, "_one_plant")
batch_loop_py = types.FunctionType(_batch.__code__, _py_env, "_batch")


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
    rows
        Ticks computed per plant (``n_rows`` when the run completed).
    finite
        True where the run stayed finite to the end.
    x_final, xc_final
        Final plant and controller states (non-finite where the run diverged).
    states, controller_states
        Names of the ``x_final`` and ``xc_final`` columns.
    n_rows, onset, residual_from
        Ticks per complete run and the metric windows' starts [s].
    compiled
        Whether the numba path ran.
    method
        Which loop ran: ``"soa"``, ``"generic"`` (compiled) or ``"python"``.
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
    method: str = "generic"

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
        for metric in ("iae", "ise", "emax", "eres", "efinal"):
            values = getattr(self, metric)
            for i, out in enumerate(self.outputs):
                cols[f"{metric}_{out}"] = values[:, i]
        cols["finite"] = self.finite
        cols["rows"] = self.rows
        for i, name in enumerate(self.states):
            cols[f"{name}_final"] = self.x_final[:, i]
        for i, name in enumerate(self.controller_states):
            cols[f"{name}_final"] = self.xc_final[:, i]
        return pa.table(cols)


def perturb(plant: Plant, n: int, uncertainty: float, seed: int = 0, names: Sequence[str] | None = None,
            nominal_first: bool = True) -> np.ndarray:
    """``n`` parameter vectors, each parameter scaled by ``1 + U(-uncertainty, uncertainty)``.

    Parameters
    ----------
    plant
        Plant whose nominal :meth:`~plants.base.Plant.param_vector` is perturbed.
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
    nominal = plant.param_vector()
    rng = np.random.default_rng(seed)
    factors = 1.0 + rng.uniform(-uncertainty, uncertainty, size=(n, len(keys)))
    mask = np.array([k in chosen for k in keys])
    factors[:, ~mask] = 1.0
    if nominal_first:
        factors[0] = 1.0
    return np.ascontiguousarray(nominal * factors)


def _tables(plant: Plant, scenario: "Scenario") -> tuple[np.ndarray, np.ndarray, int, float]:
    """Disturbance stage table and reference tick table, built as :func:`simulate` builds them."""
    n_rows = int(round(scenario.duration / scenario.period)) + 1
    n_steps = (n_rows - 1) * scenario.substeps
    h = scenario.period / scenario.substeps
    t_steps = np.arange(n_steps + 1) * h
    stage_t = np.empty(3 * n_steps + 1)
    stage_t[0:3 * n_steps:3] = t_steps[:-1]
    stage_t[1:3 * n_steps:3] = t_steps[:-1] + 0.5 * h
    stage_t[2:3 * n_steps:3] = t_steps[:-1] + h
    stage_t[-1] = t_steps[-1]
    wtab = np.ascontiguousarray(table(scenario.disturbances, stage_t))
    t = np.arange(n_rows) * scenario.period
    rtab = np.ascontiguousarray(table(scenario.references, t, orders=3))
    return wtab, rtab, n_rows, h


def default_chunk(n_plants: int) -> int:
    """Plants per call: about 20 progress updates, in whole SoA blocks for every thread."""
    threads = numba.get_num_threads() if HAVE_NUMBA else 1
    unit = threads * _SOA_BLOCK  # a chunk that is not a multiple of this leaves threads idle
    return max(unit, -(-(-(-n_plants // 20)) // unit) * unit)


def soa_applies(plant: Plant, law: ControlLaw) -> bool:
    """Whether :data:`soa_loop` computes exactly this plant and law (example plant, I-SMC, sgn/sat)."""
    if soa_loop is None:
        return False
    from plants.example import dynamics
    from smric_cli.controllers import example

    return (plant.rhs is dynamics.rhs and plant.measure is dynamics.measure
            and plant.output_index == (0, 1) and len(plant.params) == 10
            and law.init is example._ismc_init and law.output is example._ismc_output
            and law.deriv is example._ismc_deriv and law.gain_vector[10] in (0.0, 1.0))


def simulate_batch(plant: Plant, law: ControlLaw, scenario: "Scenario", params: np.ndarray,
                   onset: float, residual_from: float = 8.0,
                   progress: Callable[[int], None] | None = None, chunk: int | None = None,
                   method: str = "auto") -> BatchResult:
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
        ``"generic"`` (kernels through function pointers), ``"soa"`` (the specialised
        structure-of-arrays kernel, see :func:`soa_applies`) or ``"auto"`` (``soa`` when it
        applies).  Both give the same numbers to the last bit.

    Returns
    -------
    BatchResult
        Per-plant metrics and final states.

    Raises
    ------
    ConfigError
        For an invalid scenario, a period of 0, a ``params`` array of the wrong shape, or
        ``method="soa"`` where it does not apply.
    """
    scenario.check(plant)
    if scenario.period <= 0:
        raise ConfigError("a batch simulation needs a controller period > 0", "controller.period")
    P = np.ascontiguousarray(params, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != len(plant.params) or P.shape[0] < 1:
        raise ConfigError(f"params must have shape (B >= 1, {len(plant.params)}), got {P.shape}",
                          "monte_carlo.params")
    if method not in ("auto", "generic", "soa"):
        raise ConfigError(f"unknown method {method!r}; known: auto, generic, soa", "monte_carlo.method")
    wtab, rtab, n_rows, h = _tables(plant, scenario)
    B, ny, nx, nxc = P.shape[0], len(plant.outputs), plant.n_states, len(law.states)
    res = {k: np.zeros((B, ny)) for k in ("iae", "ise", "emax", "eres", "efinal")}
    rows = np.zeros(B, dtype=np.int64)
    XF = np.zeros((B, nx))
    XCF = np.zeros((B, nxc))
    compiled = all(is_compiled(f) for f in (plant.rhs, plant.measure, law.init, law.output, law.deriv))
    soa = compiled and method != "generic" and soa_applies(plant, law)
    if method == "soa" and not soa:
        raise ConfigError("the SoA kernel covers only the compiled example plant under ismc/ric-ismc "
                          "with sgn or sat switching", "monte_carlo.method")
    x0 = np.ascontiguousarray(scenario.x0, dtype=np.float64)
    g = law.gain_vector
    lo = np.array(plant.u_min, dtype=np.float64)
    hi = np.array(plant.u_max, dtype=np.float64)
    out_idx = np.array(plant.output_index, dtype=np.int64)
    step = chunk if chunk and chunk > 0 else default_chunk(B)
    PT = np.ascontiguousarray(P.T) if soa else P  # SoA: parameters by row, plants along columns
    with np.errstate(all="ignore"):
        for a in range(0, B, step):
            s = slice(a, min(a + step, B))
            # Row slices of C arrays are C-contiguous views: the loops write the results in place.
            outs = (res["iae"][s], res["ise"][s], res["emax"][s], res["eres"][s], res["efinal"][s],
                    rows[s], XF[s], XCF[s])
            if soa:
                soa_loop(np.ascontiguousarray(PT[:, s]), x0, g, wtab, rtab, scenario.substeps, h,
                         float(scenario.period), law.needs_ydot, lo[0], lo[1], hi[0], hi[1],
                         float(onset), float(residual_from), *outs)
            else:
                loop = batch_loop if compiled else batch_loop_py
                loop(plant.rhs, plant.measure, law.init, law.output, law.deriv, x0, P[s], g, nxc,
                     len(law.diagnostics), len(plant.measurements), wtab, rtab, scenario.substeps, h,
                     float(scenario.period), law.needs_ydot, lo, hi, out_idx, float(onset),
                     float(residual_from), *outs)
            if progress is not None:
                progress(s.stop - s.start)
    return BatchResult(params=P, param_names=tuple(plant.params), outputs=tuple(plant.outputs),
                       rows=rows, x_final=XF, xc_final=XCF, states=tuple(plant.states),
                       controller_states=tuple(law.states), n_rows=n_rows, onset=float(onset),
                       residual_from=float(residual_from), compiled=compiled,
                       method="soa" if soa else ("generic" if compiled else "python"), **res)


# ----------------------------------------------------------------------------------------------
# Structure-of-arrays kernel for the example plant under the I-SMC laws.
#
# The generic loop calls the kernels through function pointers with array arguments, which
# costs far more than the maths (~0.5 us per plant-step).  This kernel writes the same maths out
# with the plants' states as arrays and the inner loop over plants, in the operation order of
# ``plants/example/dynamics.py`` and ``controllers/example.py`` (no fastmath), so its results are
# the generic path's to the last bit.  sin/cos have no vector variant without SVML: they are
# evaluated in separate scalar loops, so the arithmetic loops between them vectorise.
# ----------------------------------------------------------------------------------------------

_SOA_BLOCK = 128  # plants per thread task: the block's ~35 work arrays (35 KiB) stay in L1/L2


def _soa_block_py(P, x0, g, wtab, rtab, substeps, h, period, needs_ydot, lo0, lo1, hi0, hi1, onset,
                  resid_from, IAE, ISE, EMAX, ERES, EFIN, ROWS, XF, XCF):  # type: ignore[no-untyped-def]
    """One block of plants; ``P`` is ``(10, L)`` (parameters by row), results ``(L, .)``."""
    L = P.shape[1]
    n_rows = rtab.shape[0]
    tc = h * substeps
    h2 = 0.5 * h
    h6 = h / 6.0
    c1 = g[0]
    c2 = g[1]
    c3 = g[2]
    c4 = g[3]
    be1 = g[4]
    be2 = g[5]
    e11 = g[6]
    e12 = g[7]
    e21 = g[8]
    e22 = g[9]
    sat = g[10] == 1.0
    phi = g[11]
    nominal = g[12] != 0.0
    a1 = P[0].copy()
    a2 = P[1].copy()
    a3 = P[2].copy()
    a4 = P[3].copy()
    a5 = P[4].copy()
    a6 = P[5].copy()
    b1 = P[6].copy()
    b2 = P[7].copy()
    kw1 = P[8].copy()
    kw2 = P[9].copy()
    X1 = np.full(L, x0[0])
    X2 = np.full(L, x0[1])
    X3 = np.full(L, x0[2])
    X4 = np.full(L, x0[3])
    Z1 = np.zeros(L)  # controller states (integrals of e); _ismc_init sets them to 0
    Z2 = np.zeros(L)
    U1 = np.zeros(L)  # held (saturated) control
    U2 = np.zeros(L)
    UC1 = np.zeros(L)  # commanded control, for the rare non-finite check
    UC2 = np.zeros(L)
    S = np.zeros(L)
    C = np.zeros(L)
    XS1 = np.zeros(L)
    XS2 = np.zeros(L)
    XS3 = np.zeros(L)
    XS4 = np.zeros(L)
    A1 = np.zeros(L)  # RK4 sums k1 + 2 k2 + 2 k3 + k4, accumulated in that order
    A2 = np.zeros(L)
    A3 = np.zeros(L)
    A4 = np.zeros(L)
    ia1 = np.zeros(L)
    ia2 = np.zeros(L)
    is1 = np.zeros(L)
    is2 = np.zeros(L)
    em1 = np.zeros(L)
    em2 = np.zeros(L)
    er1 = np.zeros(L)
    er2 = np.zeros(L)
    ef1 = np.full(L, np.nan)
    ef2 = np.full(L, np.nan)
    alive = np.ones(L, dtype=np.bool_)
    for i in range(L):
        ROWS[i] = n_rows
    n_alive = L
    for k in range(n_rows):
        t = k * tc
        j0 = k * substeps
        r1 = rtab[k, 0]
        r2 = rtab[k, 1]
        rd1 = rtab[k, 2]
        rd2 = rtab[k, 3]
        rdd1 = rtab[k, 4]
        rdd2 = rtab[k, 5]
        w01 = wtab[3 * j0, 0]
        w02 = wtab[3 * j0, 1]
        t_log = k * period
        in_on = t_log >= onset
        in_on_int = in_on and k < n_rows - 1
        in_res = t_log >= resid_from
        last = k == n_rows - 1
        for i in range(L):
            S[i] = math.sin(X1[i])
            C[i] = math.cos(X1[i])
        # Controller, metrics, saturation and the controller-state step (vectorisable).
        bad = 0
        for i in range(L):
            x1 = X1[i]
            x2 = X2[i]
            x4 = X4[i]
            f1 = -x1 + x1 * x2 + X3[i]
            f2 = S[i] + x2 * x2 + x4
            # Selects rather than branches throughout, so that this loop vectorises.
            yd1 = -a1[i] * x1 + a2[i] * (x1 * x2) + a3[i] * X3[i] + kw1[i] * w01  # rhs, held u
            yd2 = a4[i] * S[i] + a5[i] * (x2 * x2) + a6[i] * x4 + kw2[i] * w02
            ed1 = (f1 - rd1) if nominal else (yd1 - rd1)
            ed2 = (f2 - rd2) if nominal else (yd2 - rd2)
            s1 = ed1 + c1 * (x1 - r1) + c2 * Z1[i]
            s2 = ed2 + c3 * (x2 - r2) + c4 * Z2[i]
            ueq1 = (1.0 - x2 - c1) * f1 - x1 * f2 - x4 - c2 * x1 + (rdd1 + c1 * rd1 + c2 * r1)
            ueq2 = -C[i] * f1 - (2.0 * x2 + c3) * f2 - c4 * x2 + (rdd2 + c3 * rd2 + c4 * r2)
            est1 = -(e11 * s1 + e12 * s2)
            est2 = -(e21 * s1 + e22 * s2)
            v1 = s1 / phi
            v2 = s2 / phi
            sw1 = (1.0 if v1 > 1.0 else (-1.0 if v1 < -1.0 else v1)) if sat else float((s1 > 0.0) - (s1 < 0.0))
            sw2 = (1.0 if v2 > 1.0 else (-1.0 if v2 < -1.0 else v2)) if sat else float((s2 > 0.0) - (s2 < 0.0))
            u1 = ueq1 - be1 * sw1 + est1
            u2 = ueq2 - be2 * sw2 + est2
            ok = math.isfinite(u1) & math.isfinite(u2)
            was = alive[i]
            bad += was & (not ok)
            live = was & ok
            e1 = abs(x1 - r1)
            e2 = abs(x2 - r2)
            ef1[i] = e1 if live else ef1[i]
            ef2[i] = e2 if live else ef2[i]
            li = live & in_on_int
            ia1[i] = (ia1[i] + e1 * period) if li else ia1[i]
            ia2[i] = (ia2[i] + e2 * period) if li else ia2[i]
            is1[i] = (is1[i] + e1 * e1 * period) if li else is1[i]
            is2[i] = (is2[i] + e2 * e2 * period) if li else is2[i]
            lo_ = live & in_on
            em1[i] = e1 if (lo_ and e1 > em1[i]) else em1[i]
            em2[i] = e2 if (lo_ and e2 > em2[i]) else em2[i]
            lr = live & in_res
            er1[i] = e1 if (lr and e1 > er1[i]) else er1[i]
            er2[i] = e2 if (lr and e2 > er2[i]) else er2[i]
            UC1[i] = u1
            UC2[i] = u2
            U1[i] = min(max(u1, lo0), hi0)
            U2[i] = min(max(u2, lo1), hi1)
        if bad:  # rare: freeze the plants whose control went non-finite (simulate drops row k)
            for i in range(L):
                if alive[i] and not (math.isfinite(UC1[i]) and math.isfinite(UC2[i])):
                    alive[i] = False
                    n_alive -= 1
                    ROWS[i] = k
                    XF[i, 0] = X1[i]
                    XF[i, 1] = X2[i]
                    XF[i, 2] = X3[i]
                    XF[i, 3] = X4[i]
                    XCF[i, 0] = Z1[i]
                    XCF[i, 1] = Z2[i]
        if last or n_alive == 0:
            break
        for i in range(L):  # _ismc_deriv, forward Euler over the period
            Z1[i] += tc * (X1[i] - r1)
            Z2[i] += tc * (X2[i] - r2)
        for s in range(substeps):
            j = j0 + s
            wa1 = wtab[3 * j, 0]
            wa2 = wtab[3 * j, 1]
            wb1 = wtab[3 * j + 1, 0]
            wb2 = wtab[3 * j + 1, 1]
            wc1 = wtab[3 * j + 2, 0]
            wc2 = wtab[3 * j + 2, 1]
            if s > 0:
                for i in range(L):
                    S[i] = math.sin(X1[i])
            for i in range(L):  # k1 at x (S = sin x1 already)
                x1 = X1[i]
                x2 = X2[i]
                q1 = -a1[i] * x1 + a2[i] * (x1 * x2) + a3[i] * X3[i] + kw1[i] * wa1
                q2 = a4[i] * S[i] + a5[i] * (x2 * x2) + a6[i] * X4[i] + kw2[i] * wa2
                q3 = X4[i] + b1[i] * U1[i]
                q4 = b2[i] * U2[i]
                A1[i] = q1
                A2[i] = q2
                A3[i] = q3
                A4[i] = q4
                XS1[i] = x1 + h2 * q1
                XS2[i] = x2 + h2 * q2
                XS3[i] = X3[i] + h2 * q3
                XS4[i] = X4[i] + h2 * q4
            for stage in range(3):  # k2, k3 at t + h/2, k4 at t + h
                wx1 = wc1 if stage == 2 else wb1
                wx2 = wc2 if stage == 2 else wb2
                hs = h if stage == 1 else h2  # step to the next stage's point
                for i in range(L):
                    S[i] = math.sin(XS1[i])
                if stage < 2:
                    for i in range(L):
                        y1 = XS1[i]
                        y2 = XS2[i]
                        q1 = -a1[i] * y1 + a2[i] * (y1 * y2) + a3[i] * XS3[i] + kw1[i] * wx1
                        q2 = a4[i] * S[i] + a5[i] * (y2 * y2) + a6[i] * XS4[i] + kw2[i] * wx2
                        q3 = XS4[i] + b1[i] * U1[i]
                        q4 = b2[i] * U2[i]
                        A1[i] = A1[i] + 2.0 * q1
                        A2[i] = A2[i] + 2.0 * q2
                        A3[i] = A3[i] + 2.0 * q3
                        A4[i] = A4[i] + 2.0 * q4
                        XS1[i] = X1[i] + hs * q1
                        XS2[i] = X2[i] + hs * q2
                        XS3[i] = X3[i] + hs * q3
                        XS4[i] = X4[i] + hs * q4
                else:
                    for i in range(L):
                        y1 = XS1[i]
                        y2 = XS2[i]
                        q1 = -a1[i] * y1 + a2[i] * (y1 * y2) + a3[i] * XS3[i] + kw1[i] * wx1
                        q2 = a4[i] * S[i] + a5[i] * (y2 * y2) + a6[i] * XS4[i] + kw2[i] * wx2
                        q3 = XS4[i] + b1[i] * U1[i]
                        q4 = b2[i] * U2[i]
                        X1[i] = X1[i] + h6 * (A1[i] + q1)
                        X2[i] = X2[i] + h6 * (A2[i] + q2)
                        X3[i] = X3[i] + h6 * (A3[i] + q3)
                        X4[i] = X4[i] + h6 * (A4[i] + q4)
        bad = 0
        for i in range(L):
            if alive[i] and not (math.isfinite(X1[i]) and math.isfinite(X2[i])
                                 and math.isfinite(X3[i]) and math.isfinite(X4[i])):
                bad += 1
        if bad:  # rare: freeze diverged plants (simulate keeps k + 1 rows)
            for i in range(L):
                if alive[i] and not (math.isfinite(X1[i]) and math.isfinite(X2[i])
                                     and math.isfinite(X3[i]) and math.isfinite(X4[i])):
                    alive[i] = False
                    n_alive -= 1
                    ROWS[i] = k + 1
                    XF[i, 0] = X1[i]
                    XF[i, 1] = X2[i]
                    XF[i, 2] = X3[i]
                    XF[i, 3] = X4[i]
                    XCF[i, 0] = Z1[i]
                    XCF[i, 1] = Z2[i]
            if n_alive == 0:
                break
    for i in range(L):
        if alive[i]:
            XF[i, 0] = X1[i]
            XF[i, 1] = X2[i]
            XF[i, 2] = X3[i]
            XF[i, 3] = X4[i]
            XCF[i, 0] = Z1[i]
            XCF[i, 1] = Z2[i]
        IAE[i, 0] = ia1[i]
        IAE[i, 1] = ia2[i]
        ISE[i, 0] = is1[i]
        ISE[i, 1] = is2[i]
        EMAX[i, 0] = em1[i]
        EMAX[i, 1] = em2[i]
        ERES[i, 0] = er1[i]
        ERES[i, 1] = er2[i]
        EFIN[i, 0] = ef1[i]
        EFIN[i, 1] = ef2[i]


_soa_block = inline(_soa_block_py)


def _soa(PT, x0, g, wtab, rtab, substeps, h, period, needs_ydot, lo0, lo1, hi0, hi1, onset, resid_from,
         IAE, ISE, EMAX, ERES, EFIN, ROWS, XF, XCF):  # type: ignore[no-untyped-def]
    """All plants (``PT`` is ``(10, B)``), in independent blocks of ``_SOA_BLOCK`` plants."""
    B = PT.shape[1]
    n_blocks = (B + _SOA_BLOCK - 1) // _SOA_BLOCK
    for blk in prange(n_blocks):
        a = blk * _SOA_BLOCK
        b = min(a + _SOA_BLOCK, B)
        _soa_block(PT[:, a:b], x0, g, wtab, rtab, substeps, h, period, needs_ydot, lo0, lo1, hi0, hi1,
                   onset, resid_from, IAE[a:b], ISE[a:b], EMAX[a:b], ERES[a:b], EFIN[a:b], ROWS[a:b],
                   XF[a:b], XCF[a:b])


if HAVE_NUMBA:
    _f8 = nt.float64
    _SOA_SIG = nt.void(_m, _a, _a, _m, _m, nt.int64, _f8, _f8, nt.boolean, _f8, _f8, _f8, _f8, _f8, _f8,
                       _m, _m, _m, _m, _m, nt.int64[::1], _m, _m)
    soa_loop = numba.njit(_SOA_SIG, cache=True, parallel=True)(_soa)
else:  # pragma: no cover
    soa_loop = None
