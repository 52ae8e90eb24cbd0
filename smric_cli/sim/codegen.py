"""Specialised closed loops for plants and controllers that provide scalar cores.

Why this exists: the generic loops of :mod:`smric_cli.sim.loops` call kernels through function
pointers over small arrays, which costs about 10x the C reference per RK4 step.  Kernels written
as scalar functions over tuples (``PlantCore``/``LawCore``), called *directly* from a loop that
numba can inline them into, run at C speed.  numba caches only module-level functions of real
files, and a function that receives other functions as arguments is not cacheable, so the loop
for one (plant, controller) pair is written out as a small Python module in smric's cache folder,
importing the cores by name; numba's disk cache then works as for any module.

The generated module holds three loops with exactly the operation order of the generic ones
(so results agree to the last bit, which the tests check, but see ``vector`` below):

* ``sampled``: the ZOH loop of :func:`smric_cli.sim.engine.simulate`, logging every tick;
* ``continuous``: control recomputed at every RK4 stage (:func:`simulate_continuous`);
* ``batch``: the sampled loop for many parameter rows in parallel, with online metrics
  (:func:`smric_cli.sim.batch.simulate_batch`), in blocks of ``LANES`` plants laid out side by
  side (``block``), so that the sines and cosines of plant and law, where their cores declare
  them (:class:`~smric_cli.kernels.TrigSplit`), are taken for a whole block in one vector call.  That is the
  one place where the bits may differ: ``vector=True`` uses libmvec (a few ulp from libm, see
  :mod:`~smric_cli.sim.vecmath`); ``vector=False`` gives the sampled loop's bits.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

from plants.base import Plant, PlantCore
from smric_cli.kernels import HAVE_NUMBA
from smric_cli.controllers.base import ControlLaw, LawCore
from smric_cli.sim import vecmath

VERSION = 7  # bump when the template changes
#: Plants per ``block`` of the batch loop, a multiple of every SIMD width of :mod:`~smric_cli.sim.vecmath`.
#: Measured on one core (numerical example, ric-ismc): 16 lanes 24, 64 lanes 31, 256 lanes 23 M
#: plant-steps/s; fewer lanes leave the per-tick work unamortised, more spill out of L1.
LANES = 64


@dataclass(frozen=True)
class Sizes:
    nx: int
    nu: int
    nw: int
    nm: int
    nr: int
    nxc: int
    nd: int
    ny: int


def _tup(fmt: str, n: int) -> str:
    """``(fmt(0), fmt(1), ...)`` as source, a valid tuple for any ``n``."""
    items = [fmt.format(i=i) for i in range(n)]
    return "(" + ", ".join(items) + ("," if n == 1 else "") + ")"


def _target(fn: Callable[..., Any]) -> tuple[str, str]:
    base = getattr(fn, "py_func", fn)
    return base.__module__, base.__qualname__


def _source_stamp(fns: list[Callable[..., Any]]) -> str:
    """Hash of the cores' module sources: numba does not invalidate a cache when a callee changes."""
    h = hashlib.sha256()
    for fn in fns:
        module = sys.modules[_target(fn)[0]]
        h.update(inspect.getsource(module).encode())
    return h.hexdigest()[:16]


def _block(plant: Plant, law: ControlLaw, s: Sizes, row_w: Callable[[str], str], ref_k: str, clip: str,
           fin: Callable[[str, int], str]) -> str:
    """Source of ``block``: ``LANES`` plants side by side, structure of arrays (a column per lane).

    Each lane runs exactly the sampled loop's operations in its order; only the place of the
    numbers in memory differs.  With a :class:`~smric_cli.kernels.TrigSplit` of the plant, every RK stage
    gathers the lanes' angles into a row and takes their sines/cosines in one vector call; with
    one of the law, every tick does the same for the law's output (``vector=True``:
    libmvec, a few ulp from libm; ``vector=False``: ``math.sin``/``math.cos``, the same bits as
    :func:`sampled`).  A lane that stops (non-finite control or state) is marked done and its state
    reset to ``x0``, so that it keeps the shared vector calls on their fast paths; it reports nothing more.
    """
    trig = plant.core.trig if plant.core is not None else None
    na = len(trig.funcs) if trig is not None else 0
    ltrig = law.core.trig if law.core is not None else None
    nla = len(ltrig.funcs) if ltrig is not None else 0
    lane = lambda arr, n: _tup(arr + "[{i}, l]", n)  # noqa: E731
    put = lambda arr, v, n, ind: "\n".join(  # noqa: E731
        f"{ind}{arr}[{i}, l] = {v}[{i}]" for i in range(n)) or f"{ind}pass"
    yidx = list(plant.output_index)

    def stage(t: str, src: str, w: str, out: str) -> str:
        """``out[:, l] = f(t, src[:, l], U[:, l], w, PL[l])`` for every lane."""
        ind = "            "
        if trig is None:
            return (f"{ind}for l in range(LANES):\n"
                    f"{ind}    d = RHS({t}, {lane(src, s.nx)}, {lane('U', s.nu)}, {w}, PL[l])\n"
                    + put(out, "d", s.nx, ind + "    "))
        lines = [f"{ind}for l in range(LANES):",
                 f"{ind}    a = TRIG_ARGS({t}, {lane(src, s.nx)}, PL[l])"]
        lines += [f"{ind}    A[{i}, l] = a[{i}]" for i in range(na)]
        lines += [f"{ind}v{fn}(A[{i}], S[{i}], vector)" for i, fn in enumerate(trig.funcs)]
        lines += [f"{ind}for l in range(LANES):",
                  f"{ind}    d = RHS_GIVEN({t}, {lane(src, s.nx)}, {lane('U', s.nu)}, {w}, PL[l], "
                  f"{lane('S', na)})",
                  put(out, "d", s.nx, ind + "    ")]
        return "\n".join(lines)

    def axpy(a: str, k: str) -> str:
        return (f"            for l in range(LANES):\n"
                f"                for i in range({s.nx}):\n"
                f"                    XS[i, l] = X[i, l] + {a} * {k}[i, l]")

    # Branch-free per lane (selects, no stores under a branch): a stopped lane (DONE < n_rows) keeps
    # its values, and outside a window a term adds +0.0 (exact: the sums are >= +0).
    metrics = "\n".join(f"""            e = abs(X[{yidx[i]}, l] - ref[{i}])
            MEFIN[{i}, l] = e if live else MEFIN[{i}, l]
            MIAE[{i}, l] += e * w_int if live else 0.0
            MISE[{i}, l] += e * e * w_int if live else 0.0
            MEMAX[{i}, l] = e if live and peak and e > MEMAX[{i}, l] else MEMAX[{i}, l]
            MERES[{i}, l] = e if live and resid and e > MERES[{i}, l] else MERES[{i}, l]""" for i in range(s.ny))
    if ltrig is None:
        law_args = "            pass"
        law_out = "C_OUT(t, m, ref, xc, g)"
    else:
        law_args = "\n".join(["            a = LAW_TRIG_ARGS(t, m, ref, xc, g)"]
                              + [f"            CA[{i}, l] = a[{i}]" for i in range(nla)]
                              + [f"        v{fn}(CA[{i}], CV[{i}], vector)" for i, fn in enumerate(ltrig.funcs)])
        law_out = f"C_OUT_GIVEN(t, m, ref, xc, g, {lane('CV', nla)})"
    return f"""@_jit
def block(b0, x0, P, g, wtab, rtab, substeps, h, period, needs_ydot, u_lo, u_hi, onset, resid_from, vector,
          IAE, ISE, EMAX, ERES, EFIN, ROWS, XF, XCF):
    # Plants b0 .. b0 + nb - 1 in lanes 0 .. nb - 1; spare lanes run a copy of plant b0, unreported.
    n_rows = rtab.shape[0]
    nb = min(LANES, P.shape[0] - b0)
    tc = h * substeps
    h2 = 0.5 * h
    h6 = h / 6.0
    PL = np.empty((LANES, P.shape[1]))  # private rows: no refcount traffic shared across threads
    X = np.empty(({s.nx}, LANES))
    XS = np.empty(({s.nx}, LANES))
    K1 = np.empty(({s.nx}, LANES))
    K2 = np.empty(({s.nx}, LANES))
    K3 = np.empty(({s.nx}, LANES))
    K4 = np.empty(({s.nx}, LANES))
    U = np.zeros(({s.nu}, LANES))
    XC = np.zeros(({s.nxc}, LANES))
    M = np.zeros(({s.nm}, LANES))
    A = np.zeros(({na}, LANES))  # the plant's angles and their sines/cosines
    S = np.zeros(({na}, LANES))
    CA = np.zeros(({nla}, LANES))  # the law's
    CV = np.zeros(({nla}, LANES))
    DONE = np.full(LANES, n_rows)
    for l in range(LANES):
        PL[l] = P[b0 + l] if l < nb else P[b0]
        for i in range({s.nx}):
            X[i, l] = x0[i]
    MIAE = np.zeros(({s.ny}, LANES))  # the metrics, per lane; written out at the end
    MISE = np.zeros(({s.ny}, LANES))
    MEMAX = np.zeros(({s.ny}, LANES))
    MERES = np.zeros(({s.ny}, LANES))
    MEFIN = np.full(({s.ny}, LANES), math.nan)
    running = LANES
    for k in range(n_rows):
        t = k * tc
        t_log = k * period
        j0 = k * substeps
        ref = {ref_k}
        w = {row_w('3 * j0')}
        last = k == n_rows - 1
        for l in range(LANES):  # pass 1: measurements, controller states (and the law's angles)
            if DONE[l] < n_rows:
                continue
            p = PL[l]
            x = {lane('X', s.nx)}
            dx = RHS(t, x, {lane('U', s.nu)}, w, p) if needs_ydot else {_tup("0.0", s.nx)}
            m = MEASURE(t, x, dx, p)
{put("M", "m", s.nm, "            ")}
            xc = C_INIT(m, ref, g) if k == 0 else {lane('XC', s.nxc)}
{put("XC", "xc", s.nxc, "            ")}
{law_args}
        for l in range(LANES):  # pass 2: the law
            if DONE[l] < n_rows:
                continue
            m = {lane('M', s.nm)}
            xc = {lane('XC', s.nxc)}
            ucmd, diag = {law_out}
            if not ({fin("ucmd", s.nu)}):
                DONE[l] = k
                running -= 1
                continue
            u = {clip}
{put("U", "u", s.nu, "            ")}
            if not last:
                dxc = C_DERIV(t, m, ref, xc, g)
                xc = {_tup("xc[{i}] + tc * dxc[{i}]", s.nxc)}
{put("XC", "xc", s.nxc, "            ")}
        w_int = period if t_log >= onset and not last else 0.0  # left Riemann sum: the last tick holds for no time
        peak = t_log >= onset
        resid = t_log >= resid_from
        for l in range(LANES):
            live = DONE[l] == n_rows
{metrics}
        if last or running == 0:
            break
        for s in range(substeps):
            j = j0 + s
            ts = j * h
{stage("ts", "X", row_w("3 * j"), "K1")}
{axpy("h2", "K1")}
{stage("ts + h2", "XS", row_w("3 * j + 1"), "K2")}
{axpy("h2", "K2")}
{stage("ts + h2", "XS", row_w("3 * j + 1"), "K3")}
{axpy("h", "K3")}
{stage("ts + h", "XS", row_w("3 * j + 2"), "K4")}
            for l in range(LANES):
                for i in range({s.nx}):
                    X[i, l] = X[i, l] + h6 * (K1[i, l] + 2.0 * K2[i, l] + 2.0 * K3[i, l] + K4[i, l])
        for l in range(LANES):
            if DONE[l] == n_rows:
                x = {lane('X', s.nx)}
                if {fin("x", s.nx)}:
                    continue
                DONE[l] = k + 1
                running -= 1
            for i in range({s.nx}):  # a stopped lane idles at x0
                X[i, l] = x0[i]
    for l in range(nb):
        b = b0 + l
        for i in range({s.ny}):
            IAE[b, i] = MIAE[i, l]
            ISE[b, i] = MISE[i, l]
            EMAX[b, i] = MEMAX[i, l]
            ERES[b, i] = MERES[i, l]
            EFIN[b, i] = MEFIN[i, l]
        ROWS[b] = DONE[l]
        ok = DONE[l] == n_rows  # a stopped plant has no final state (as the generic batch reports it)
        for i in range({s.nx}):
            XF[b, i] = X[i, l] if ok else math.nan
        for i in range({s.nxc}):
            XCF[b, i] = XC[i, l] if ok else math.nan"""


def render(plant: Plant, law: ControlLaw, sizes: Sizes) -> str:
    """Source of the specialised module for ``plant`` under ``law``."""
    pc, lc = plant.core, law.core
    assert pc is not None and lc is not None
    s = sizes
    imports = []
    for alias, fn in (("RHS", pc.rhs), ("MEASURE", pc.measure), ("C_INIT", lc.init),
                      ("C_OUT", lc.output), ("C_DERIV", lc.deriv)):
        module, name = _target(fn)
        imports.append(f"from {module} import {name} as {alias}")
    splits = [("TRIG_ARGS", "RHS_GIVEN", pc.trig), ("LAW_TRIG_ARGS", "C_OUT_GIVEN", lc.trig)]
    for args_alias, given_alias, split in splits:
        if split is not None:
            for alias, fn in ((args_alias, split.args), (given_alias, split.given)):
                module, name = _target(fn)
                imports.append(f"from {module} import {name} as {alias}")
    zx = _tup("0.0", s.nx)
    zu = _tup("0.0", s.nu)
    zxc = _tup("0.0", s.nxc)
    x0 = _tup("x0[{i}]", s.nx)
    row_w = lambda r: _tup("wtab[" + r + ", {i}]", s.nw)  # noqa: E731
    ref_k = _tup("rtab[k, {i}]", s.nr)
    clip = _tup("min(max(ucmd[{i}], u_lo[{i}]), u_hi[{i}])", s.nu)
    step_xc = _tup("xc[{i}] + tc * dxc[{i}]", s.nxc)
    fin = lambda v, n: " and ".join(f"math.isfinite({v}[{i}])" for i in range(n)) or "True"  # noqa: E731
    axpy = lambda a, k: _tup("x[{i}] + " + a + " * " + k + "[{i}]", s.nx)  # noqa: E731
    rk = _tup("x[{i}] + h6 * (k1[{i}] + 2.0 * k2[{i}] + 2.0 * k3[{i}] + k4[{i}])", s.nx)
    # continuous: z = (x, xc) handled as two tuples
    zaxpy = lambda a, k: (_tup("x[{i}] + " + a + " * " + k + "x[{i}]", s.nx),  # noqa: E731
                          _tup("xc[{i}] + " + a + " * " + k + "c[{i}]", s.nxc))
    zrk_x = _tup("x[{i}] + h6 * (k1x[{i}] + 2.0 * k2x[{i}] + 2.0 * k3x[{i}] + k4x[{i}])", s.nx)
    zrk_c = _tup("xc[{i}] + h6 * (k1c[{i}] + 2.0 * k2c[{i}] + 2.0 * k3c[{i}] + k4c[{i}])", s.nxc)
    ref_row = lambda r: _tup("rtab[" + r + ", {i}]", s.nr)  # noqa: E731
    yidx = list(plant.output_index)

    def substeps(indent: str) -> str:
        lines = [
            "for s in range(substeps):",
            "    j = j0 + s",
            "    ts = j * h",
            f"    k1 = RHS(ts, x, u, {row_w('3 * j')}, p)",
            f"    k2 = RHS(ts + h2, {axpy('h2', 'k1')}, u, {row_w('3 * j + 1')}, p)",
            f"    k3 = RHS(ts + h2, {axpy('h2', 'k2')}, u, {row_w('3 * j + 1')}, p)",
            f"    k4 = RHS(ts + h, {axpy('h', 'k3')}, u, {row_w('3 * j + 2')}, p)",
            f"    x = {rk}",
        ]
        return "\n".join(indent + ln for ln in lines)

    def ticks(before_check: str, after_check: str, after_clip: str) -> str:
        """The tick loop of ``sampled``; the hooks place its logging."""
        return f"""    done = n_rows
    for k in range(n_rows):
        t = k * tc
        j0 = k * substeps
        dx = RHS(t, x, u, {row_w('3 * j0')}, p) if needs_ydot else {zx}
        m = MEASURE(t, x, dx, p)
        ref = {ref_k}
        if k == 0:
            xc = C_INIT(m, ref, g)
        ucmd, diag = C_OUT(t, m, ref, xc, g)
{before_check}
        if not ({fin("ucmd", s.nu)}):
            done = k
            break
{after_check}
        u = {clip}
{after_clip}
        if k == n_rows - 1:
            break
        dxc = C_DERIV(t, m, ref, xc, g)
        xc = {step_xc}
{substeps("        ")}
        if not ({fin("x", s.nx)}):
            done = k + 1
            break"""

    start = f"""    tc = h * substeps
    h2 = 0.5 * h
    h6 = h / 6.0
    x = {x0}
    u = {zu}
    xc = {zxc}"""
    log_rows = "\n".join(f"""        for i in range({n}):
            {arr}[k, i] = {v}[i]""" for arr, v, n in (("X", "x", s.nx), ("M", "m", s.nm), ("XC", "xc", s.nxc),
                                                     ("UC", "ucmd", s.nu), ("D", "diag", s.nd)))
    log_u = f"""        for i in range({s.nu}):
            U[k, i] = u[i]"""

    def stage(name: str, t: str, xs: str, xcs: str, row: str) -> str:
        return "\n".join([
            f"        sx = {xs}",
            f"        sxc = {xcs}",
            f"        w = {row_w(row)}",
            f"        ref = {ref_row(row)}",
            f"        dx = RHS({t}, sx, u, w, p) if needs_ydot else {zx}",
            f"        m = MEASURE({t}, sx, dx, p)",
            f"        u, diag = C_OUT({t}, m, ref, sxc, g)",
            f"        {name}x = RHS({t}, sx, u, w, p)",
            f"        {name}c = C_DERIV({t}, m, ref, sxc, g)",
        ])

    k1x, k1c = zaxpy("h2", "k1")
    k2x, k2c = zaxpy("h2", "k2")
    k3x, k3c = zaxpy("h", "k3")
    block_src = _block(plant, law, s, row_w, ref_k, clip, fin)
    return f'''"""Generated by smric_cli.sim.codegen (version {VERSION}) for {plant.name} under {law.name}; do not edit."""
import math

import numpy as np
{"import numba" if HAVE_NUMBA else ""}

{chr(10).join(imports)}
from smric_cli.sim.vecmath import vsin, vcos

LANES = {LANES}
VECMATH_WIDTH = {vecmath.WIDTH}  # the compiled vsin/vcos differ with it: part of this file's name (cache key)

{"_jit = numba.njit(cache=True)" if HAVE_NUMBA else "_jit = lambda f: f"}
{"_pjit = numba.njit(cache=True, parallel=True)" if HAVE_NUMBA else "_pjit = lambda f: f"}
{"prange = numba.prange" if HAVE_NUMBA else "prange = range"}


@_jit
def sampled(x0, p, g, wtab, rtab, substeps, h, needs_ydot, u_lo, u_hi, X, M, UC, U, D, XC):
    n_rows = X.shape[0]
{start}
{ticks(log_rows, "", log_u)}
    return done


@_jit
def continuous(x0, p, g, wtab, rtab, n_steps, h, needs_ydot, z_out):
    x = {x0}
    u = {zu}
    dx = RHS(0.0, x, u, {row_w('0')}, p)
    m = MEASURE(0.0, x, dx, p)
    xc = C_INIT(m, {ref_row('0')}, g)
    h2 = 0.5 * h
    h6 = h / 6.0
    done = n_steps
    for j in range(n_steps):
        t = j * h
{stage("k1", "t", "x", "xc", "3 * j")}
{stage("k2", "t + h2", k1x, k1c, "3 * j + 1")}
{stage("k3", "t + h2", k2x, k2c, "3 * j + 1")}
{stage("k4", "t + h", k3x, k3c, "3 * j + 2")}
        x = {zrk_x}
        xc = {zrk_c}
        if not ({fin("x", s.nx)} and {fin("xc", s.nxc)}):
            done = j + 1
            break
    for i in range({s.nx}):
        z_out[i] = x[i]
    for i in range({s.nxc}):
        z_out[{s.nx} + i] = xc[i]
    return done


{block_src}


@_pjit
def batch(x0, P, g, wtab, rtab, substeps, h, period, needs_ydot, u_lo, u_hi, onset, resid_from, vector,
          IAE, ISE, EMAX, ERES, EFIN, ROWS, XF, XCF):
    for blk in prange((P.shape[0] + LANES - 1) // LANES):
        block(blk * LANES, x0, P, g, wtab, rtab, substeps, h, period, needs_ydot, u_lo, u_hi, onset,
              resid_from, vector, IAE, ISE, EMAX, ERES, EFIN, ROWS, XF, XCF)
'''


def cache_dir() -> Path:
    """Where generated modules live: ``$SMRIC_CACHE_DIR``, else ``~/.cache/smric/loops``."""
    root = os.environ.get("SMRIC_CACHE_DIR")
    path = Path(root) if root else Path.home() / ".cache" / "smric"
    path = path / "loops"
    try:
        path.mkdir(parents=True, exist_ok=True)
        return path
    except OSError:  # read-only home: fall back to the temp folder
        path = Path(tempfile.gettempdir()) / "smric-loops"
        path.mkdir(parents=True, exist_ok=True)
        return path


_LOADED: dict[str, ModuleType] = {}


def sizes_of(plant: Plant, law: ControlLaw) -> Sizes:
    return Sizes(nx=plant.n_states, nu=len(plant.inputs), nw=len(plant.disturbances),
                 nm=len(plant.measurements), nr=3 * len(plant.outputs), nxc=len(law.states),
                 nd=len(law.diagnostics), ny=len(plant.outputs))


def available(plant: Plant, law: ControlLaw) -> bool:
    """True when both sides provide scalar cores and numba is there to compile them."""
    return HAVE_NUMBA and isinstance(plant.core, PlantCore) and isinstance(law.core, LawCore)


def loops_for(plant: Plant, law: ControlLaw) -> ModuleType:
    """The generated module for ``plant`` under ``law`` (written once, then imported from cache)."""
    sizes = sizes_of(plant, law)
    assert plant.core is not None and law.core is not None
    cores = [plant.core.rhs, plant.core.measure, law.core.init, law.core.output, law.core.deriv, vecmath.vsin]
    for split in (plant.core.trig, law.core.trig):
        if split is not None:
            cores += [split.args, split.given]
    source = render(plant, law, sizes)
    key = hashlib.sha256(f"{VERSION}|{source}|{_source_stamp(cores)}".encode()).hexdigest()[:20]
    if key in _LOADED:
        return _LOADED[key]
    path = cache_dir() / f"smric_loop_{key}.py"
    if not path.is_file():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(source, encoding="utf-8")
        os.replace(tmp, path)  # atomic: concurrent processes never import half a file
    name = f"smric_loop_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    _LOADED[key] = module
    return module
