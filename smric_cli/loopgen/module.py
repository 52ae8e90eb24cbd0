"""The source of one generated loop module: its header and imports, then the templates in reading order.

Read top to bottom, a module is: the imports of the cores under fixed names (``RHS``, ``MEASURE``,
``C_INIT``, ``C_OUT``, ``C_DERIV``/``C_UPDATE``, ...), the per-tick path
(:mod:`~smric_cli.loopgen.tick_source`), the single-plant loops (:mod:`~smric_cli.loopgen.run_source`)
and the batch loops (:mod:`~smric_cli.loopgen.batch_source`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from smric_cli.kernels import vecmath
from smric_cli.loopgen.batch_source import batch_source
from smric_cli.loopgen.context import Gen, target, tup
from smric_cli.loopgen.run_source import continuous_source, python_entry_source, sampled_source
from smric_cli.loopgen.shapes import LANES
from smric_cli.loopgen.tick_source import tick_path_source

if TYPE_CHECKING:  # pragma: no cover
    from smric_plants.base import Plant
    from smric_cli.controllers.base import ControlLaw
    from smric_cli.sensors.model import SensorModel

VERSION = 11  # bump when the templates change in a way their output does not show


def _core_imports(g: Gen) -> list[str]:
    """The cores under the names the templates call them by; for plain Python, each wrapped so that a
    math domain or overflow error gives NaNs (the compiled loop's IEEE behaviour)."""
    pc, lc, s = g.plant.core, g.law.core, g.s
    named = [("RHS", pc.rhs), ("MEASURE", pc.measure), ("C_INIT", lc.init), ("C_OUT", lc.output)]
    named.append(("C_DERIV", lc.deriv) if lc.deriv is not None else ("C_UPDATE", lc.update))
    if pc.constrain is not None:
        named.append(("CONSTRAIN", pc.constrain))
    if pc.flags is not None:
        named.append(("FLAGS", pc.flags))
    for args_alias, given_alias, split in (("TRIG_ARGS", "RHS_GIVEN", pc.trig), ("LAW_TRIG_ARGS", "C_OUT_GIVEN", lc.trig)):
        if split is not None:
            named += [(args_alias, split.args), (given_alias, split.given)]
    nan = lambda n: tup("math.nan", n)  # noqa: E731 - what each core returns, as NaNs
    nans = {"RHS": nan(s.nx), "RHS_GIVEN": nan(s.nx), "CONSTRAIN": nan(s.nx), "MEASURE": nan(len(g.plant.measurements)),
            "C_INIT": nan(s.nxc), "C_DERIV": nan(s.nxc), "C_UPDATE": nan(s.nxc), "C_OUT": f"({nan(s.nu)}, {nan(s.nd)})",
            "C_OUT_GIVEN": f"({nan(s.nu)}, {nan(s.nd)})", "TRIG_ARGS": "None", "LAW_TRIG_ARGS": "None",
            "FLAGS": "0"}
    out = [] if g.compiled else ["from smric_cli.loopgen.pyguard import nan_on_math_error"]
    for alias, fn in named:
        module, name = target(fn)
        if g.compiled:
            out.append(f"from {module} import {name} as {alias}")
        else:
            out.append(f"from {module} import {name} as _{alias}")
            out.append(f"{alias} = nan_on_math_error(getattr(_{alias}, 'py_func', _{alias}), {nans[alias]})")
    ptype = g.plant.param_type
    if ptype is not None:
        out.append(f"from {ptype.__module__} import {ptype.__qualname__} as PARAMS")
    return out


def render(plant: "Plant", law: "ControlLaw", sensor: "SensorModel", compiled: bool = True) -> str:
    """Source of the loop module for ``plant`` under ``law`` measured by ``sensor``.

    ``compiled=False`` renders the same module for plain Python (cores that numba cannot compile, or
    ``SMRIC_NO_JIT=1``): every core is wrapped so that a math domain or overflow error gives NaNs,
    and the run stops at the same tick as a compiled one would.
    """
    assert plant.core is not None and law.core is not None
    g = Gen(plant, law, sensor, compiled)
    g.imports = _core_imports(g)
    body = "\n\n\n".join(part for part in (tick_path_source(g), sampled_source(g), python_entry_source(g),
                                           continuous_source(g), batch_source(g)) if part)
    # Every function of the module is its own cached numba function, the per-tick parts too (not
    # ``inline='always'``: numba copies and re-types an inlined body at every call site, which made each
    # entry compile the whole tick again); an entry compiled later, in any process, loads the parts from
    # the cache.  Only the two hot loops (``sampled``, the batch ``block``) call numba-inlined copies
    # (``NAME_B``, :func:`~smric_cli.loopgen.batch_source.inlined_source`): there LLVM would keep the calls
    # and the lane loops would not vectorise.
    # numpy's error model: a division by zero gives inf or NaN (the run or the lane then stops as
    # non-finite, as the Python loop's guard makes it) instead of a check and a raise on every
    # division, which would keep LLVM from vectorising the batch block's lane loops.
    # One process at a time compiles each function of the module (:mod:`~smric_cli.loopgen.compilelock`); the
    # others load its result.
    # The batch block releases the GIL: ``batch`` spreads the blocks over Python threads
    # (:mod:`~smric_cli.loopgen.threads`).
    jit = ("from smric_cli.loopgen.compilelock import one_compile_at_a_time\n"
           "_jit = one_compile_at_a_time(numba.njit(cache=True, error_model='numpy'), __file__)\n"
           "_bjit = one_compile_at_a_time(numba.njit(cache=True, nogil=True, error_model='numpy'), __file__)"
           if compiled else "_jit = lambda f: f\n_bjit = _jit")
    # The header names no law: two laws over the same cores (``ismc`` and ``ric-ismc``) are one module,
    # compiled once (the key is this text); the cores are the imports below.
    return f'''"""Generated by smric_cli.loopgen (version {VERSION}) for {plant.name}, the law cores imported
below, sensor {sensor.signature}; do not edit."""
import math

import numpy as np
{"import numba" if compiled else ""}

{chr(10).join(g.imports)}
from smric_cli.sensors.cores import count, decode, tustin_derivative
from smric_cli.kernels.vecmath import vsin, vcos
from smric_cli.loopgen.threads import over_blocks

LANES = {LANES}
VECMATH_WIDTH = {vecmath.WIDTH}  # the compiled vsin/vcos differ with it: part of this file's name (cache key)

{jit}


{body}
'''
