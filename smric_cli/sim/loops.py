"""The closed-loop kernels: one source, compiled by numba or run as Python.

``sampled_loop``: the controller runs at its period with forward-Euler internal states and its
output held (ZOH) while the plant advances ``substeps`` RK4 steps - what a digital controller on
hardware does.  ``continuous_loop``: the controller state is integrated with the plant and the
control recomputed at every RK4 stage (the benchmark workload, and an "ideal" reference).

Both take the plant and controller kernels as first-class function arguments with the fixed
signatures of :mod:`smric_cli.kernels`; all arrays are allocated once, before the loop.
Disturbances and references are precomputed tables (they depend on time only).  Row ``3 j + s``
of a stage table holds step ``j``'s RK4 stage time ``s``: ``t_j``, ``t_j + h/2``, ``t_j + h``.

Return value: the number of rows completed; fewer than asked means the state or the control went
non-finite at the next row (the rows before are valid and get logged).
"""

from __future__ import annotations

import math
import types
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from smric_cli.kernels import CTRL_DERIV, CTRL_INIT, CTRL_OUTPUT, HAVE_NUMBA, MEASURE, RHS, inline

if HAVE_NUMBA:
    import numba
    from numba import types as nt

    _a = nt.float64[::1]
    _m = nt.float64[:, ::1]
    _fn = nt.FunctionType
    _SAMPLED_SIG = nt.int64(_fn(RHS), _fn(MEASURE), _fn(CTRL_INIT), _fn(CTRL_OUTPUT), _fn(CTRL_DERIV),
                            _a, _a, _a, nt.int64, nt.int64, _m, _m, nt.int64, nt.float64, nt.boolean,
                            _a, _a, _m, _m, _m, _m, _m, _m)
    _CONT_SIG = nt.int64(_fn(RHS), _fn(MEASURE), _fn(CTRL_INIT), _fn(CTRL_OUTPUT), _fn(CTRL_DERIV),
                         _a, _a, _a, nt.int64, nt.int64, _m, _m, nt.int64, nt.float64, nt.int64,
                         nt.int64, nt.boolean, _a)


def _finite_py(v: np.ndarray) -> bool:
    for i in range(v.size):
        if not math.isfinite(v[i]):
            return False
    return True


_finite = inline(_finite_py)


def _sampled(rhs, measure, c_init, c_out, c_deriv, x0, p, g, n_xc, n_diag, wtab, rtab,
             substeps, h, needs_ydot, u_lo, u_hi, X, M, UC, U, D, XC):  # type: ignore[no-untyped-def]
    n_rows = X.shape[0]
    nx = x0.size
    nu = u_lo.size
    tc = h * substeps
    x = x0.copy()
    xc = np.zeros(n_xc)
    dxc = np.zeros(n_xc)
    m = np.zeros(M.shape[1])
    u = np.zeros(nu)
    ucmd = np.zeros(nu)
    diag = np.zeros(n_diag)
    dx = np.zeros(nx)
    k1 = np.zeros(nx)
    k2 = np.zeros(nx)
    k3 = np.zeros(nx)
    k4 = np.zeros(nx)
    xs = np.zeros(nx)
    h2 = 0.5 * h
    h6 = h / 6.0
    for k in range(n_rows):
        t = k * tc
        j0 = k * substeps
        if needs_ydot:  # derivative with the held control: the ideal differentiator
            rhs(t, x, u, wtab[3 * j0], p, dx)
        measure(t, x, dx, p, m)
        ref = rtab[k]
        if k == 0:
            c_init(m, ref, g, xc)
        c_out(t, m, ref, xc, g, ucmd, diag)
        X[k, :] = x
        M[k, :] = m
        XC[k, :] = xc
        UC[k, :] = ucmd
        D[k, :] = diag
        if not _finite(ucmd):
            return k
        for i in range(nu):
            u[i] = min(max(ucmd[i], u_lo[i]), u_hi[i])
        U[k, :] = u
        if k == n_rows - 1:
            break
        c_deriv(t, m, ref, xc, g, dxc)
        for i in range(n_xc):
            xc[i] += tc * dxc[i]
        for s in range(substeps):
            j = j0 + s
            ts = j * h
            rhs(ts, x, u, wtab[3 * j], p, k1)
            for i in range(nx):
                xs[i] = x[i] + h2 * k1[i]
            rhs(ts + h2, xs, u, wtab[3 * j + 1], p, k2)
            for i in range(nx):
                xs[i] = x[i] + h2 * k2[i]
            rhs(ts + h2, xs, u, wtab[3 * j + 1], p, k3)
            for i in range(nx):
                xs[i] = x[i] + h * k3[i]
            rhs(ts + h, xs, u, wtab[3 * j + 2], p, k4)
            for i in range(nx):
                x[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if not _finite(x):
            return k + 1
    return n_rows


def _cont_stage_py(rhs, measure, c_out, c_deriv, t, z, nx, n_xc, u, w, ref, p, g, needs_ydot,
                x, xc, dx, m, diag, dz):  # type: ignore[no-untyped-def]
    for i in range(nx):
        x[i] = z[i]
    for i in range(n_xc):
        xc[i] = z[nx + i]
    if needs_ydot:
        rhs(t, x, u, w, p, dx)
    measure(t, x, dx, p, m)
    c_out(t, m, ref, xc, g, u, diag)
    rhs(t, x, u, w, p, dx)
    c_deriv(t, m, ref, xc, g, dz[nx:])
    for i in range(nx):
        dz[i] = dx[i]


_cont_stage = inline(_cont_stage_py)


def _continuous(rhs, measure, c_init, c_out, c_deriv, x0, p, g, n_xc, n_diag, wtab, rtab,
                n_steps, h, n_meas, n_u, needs_ydot, z_out):  # type: ignore[no-untyped-def]
    """Integrate plant and controller state together; ``z_out`` gets ``(x, xc)`` at the end."""
    nx = x0.size
    nz = nx + n_xc
    z = np.zeros(nz)
    zs = np.zeros(nz)
    k1 = np.zeros(nz)
    k2 = np.zeros(nz)
    k3 = np.zeros(nz)
    k4 = np.zeros(nz)
    x = np.zeros(nx)
    xc = np.zeros(n_xc)
    dx = np.zeros(nx)
    m = np.zeros(n_meas)
    u = np.zeros(n_u)
    diag = np.zeros(n_diag)
    for i in range(nx):
        z[i] = x0[i]
    rhs(0.0, x0, u, wtab[0], p, dx)
    measure(0.0, x0, dx, p, m)
    c_init(m, rtab[0], g, xc)
    for i in range(n_xc):
        z[nx + i] = xc[i]
    h2 = 0.5 * h
    h6 = h / 6.0
    for j in range(n_steps):
        t = j * h
        _cont_stage(rhs, measure, c_out, c_deriv, t, z, nx, n_xc, u, wtab[3 * j], rtab[3 * j],
                    p, g, needs_ydot, x, xc, dx, m, diag, k1)
        for i in range(nz):
            zs[i] = z[i] + h2 * k1[i]
        _cont_stage(rhs, measure, c_out, c_deriv, t + h2, zs, nx, n_xc, u, wtab[3 * j + 1],
                    rtab[3 * j + 1], p, g, needs_ydot, x, xc, dx, m, diag, k2)
        for i in range(nz):
            zs[i] = z[i] + h2 * k2[i]
        _cont_stage(rhs, measure, c_out, c_deriv, t + h2, zs, nx, n_xc, u, wtab[3 * j + 1],
                    rtab[3 * j + 1], p, g, needs_ydot, x, xc, dx, m, diag, k3)
        for i in range(nz):
            zs[i] = z[i] + h * k3[i]
        _cont_stage(rhs, measure, c_out, c_deriv, t + h, zs, nx, n_xc, u, wtab[3 * j + 2],
                    rtab[3 * j + 2], p, g, needs_ydot, x, xc, dx, m, diag, k4)
        for i in range(nz):
            z[i] = z[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if not _finite(z):
            for i in range(nz):
                z_out[i] = z[i]
            return j + 1
    for i in range(nz):
        z_out[i] = z[i]
    return n_steps


def _python_variant(fn: types.FunctionType) -> types.FunctionType:
    """The same loop with pure-Python helpers, for plants and controllers that numba cannot compile."""
    env = dict(fn.__globals__, _finite=_finite_py, _cont_stage=_cont_stage_py)
    return types.FunctionType(fn.__code__, env, fn.__name__)


def __getattr__(name: str) -> object:
    """``sampled_loop`` and ``continuous_loop``: the compiled loops, built on first use.

    Only kernels without scalar cores take these loops, so most runs never pay for loading them.
    """
    sources = {"sampled_loop": (_sampled, "_SAMPLED_SIG"), "continuous_loop": (_continuous, "_CONT_SIG")}
    if name not in sources:
        raise AttributeError(name)
    fn, sig = sources[name]
    compiled = numba.njit(globals()[sig], cache=True)(fn) if HAVE_NUMBA else _python_variant(fn)
    globals()[name] = compiled
    return compiled


#: The same loops in Python, for any callables.
sampled_loop_py = _python_variant(_sampled)
continuous_loop_py = _python_variant(_continuous)


if TYPE_CHECKING:  # pragma: no cover
    from plants.base import Plant
    from smric_cli.controllers.base import ControlLaw


def _nan_on_math_error(kernel: Callable[..., None], n_out: int) -> Callable[..., None]:
    """``kernel`` whose outputs (its last ``n_out`` arguments) become NaN where Python's math raises.

    Compiled kernels return NaN or inf where ``math.sin(inf)`` or ``math.exp(1e3)`` raise in
    Python; with this guard a diverging plain-Python plant stops at the same tick, through the
    loops' finite checks, instead of ending the run with a traceback.
    """
    def guarded(*args: Any) -> None:
        try:
            kernel(*args)
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            if isinstance(exc, ValueError) and "math domain error" not in str(exc):
                raise  # a bug in the kernel, not arithmetic
            for out in args[-n_out:]:
                out[...] = math.nan

    return guarded


def kernels_for(plant: "Plant", law: "ControlLaw", which: str) -> tuple[Callable[..., None], ...]:
    """``(rhs, measure, init, output, deriv)`` for the ``generic`` loop, or for the ``python`` one each
    guarded by :func:`_nan_on_math_error`."""
    if which == "generic":
        return (plant.rhs, plant.measure, law.init, law.output, law.deriv)
    return (_nan_on_math_error(plant.rhs, 1), _nan_on_math_error(plant.measure, 1),
            _nan_on_math_error(law.init, 1), _nan_on_math_error(law.output, 2), _nan_on_math_error(law.deriv, 1))
