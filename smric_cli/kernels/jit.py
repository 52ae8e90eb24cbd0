"""jit helpers shared by plants, sensors and control laws.

Plant, sensor and controller maths is written once as small scalar functions over tuples (the
*cores*), decorated with :func:`inline`.  With numba present they are compiled, and LLVM inlines them
into the generated loops of :mod:`smric_cli.loopgen` when it links them; without numba, or with ``SMRIC_NO_JIT=1``, the
same functions run as plain Python in the same loops.
"""

from __future__ import annotations

import os
import types
from typing import Any, Callable, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

try:  # numba is a dependency, but third-party code and debugging must not need it
    import numba

    HAVE_NUMBA = os.environ.get("SMRIC_NO_JIT", "") in ("", "0")
except ImportError:  # pragma: no cover - exercised only where numba is absent
    numba = None
    HAVE_NUMBA = False


def inline(fn: F) -> F:
    """Compile a scalar helper that kernels call (inlined by LLVM when a loop links it), or leave it as Python.

    A ``numba.njit`` (numpy's error model), not ``inline='always'``: numba's own inlining copies and re-types the body at
    every call site, which multiplied compile times; only the two hot loops of a loop module (``sampled``
    and the batch ``block``) take numba-inlined copies (``NAME_B``, :func:`smric_cli.loopgen.batch_source.inlined_source`),
    where LLVM would keep the calls and the lane loops would not vectorise.

    Not cached on disk (``cache=False``): numba's cache would key a core on its own file only and
    keep running it after an edit to a callee in another file.  A core called from Python is
    therefore compiled in this process from the current source; the loops that run the cores are
    cached, as generated modules keyed on everything they depend on (:mod:`smric_cli.kernels.closure`).
    """
    if not HAVE_NUMBA:
        return fn
    # numpy's error model, as the generated loops: a division by zero gives inf or NaN (the Python
    # path's guard gives NaN) with no check that raises, so LLVM can vectorise the batch's lane loops
    # once it has inlined the core.
    return numba.njit(error_model="numpy")(fn)  # type: ignore[no-any-return]


def is_compiled(fn: Any) -> bool:
    """True when ``fn`` is a numba dispatcher (so the fast loop can call it)."""
    return numba is not None and isinstance(fn, numba.core.registry.CPUDispatcher)


def as_python(fn: F) -> F:
    """``fn`` as plain Python, and every compiled core it calls (through its module's names) too.

    For a value computed once from Python, such as a plant's rest state at import: calling a
    compiled core there compiles it and everything it calls in this process (about 1 s for the
    CE 150's hover), which every ``smric run`` and ``smric emulate`` would pay at start.  The cores
    are IEEE-exact in both forms (numpy's error model, no fast math, libm for the rest), so the value
    is the same to the last bit (tested).
    """
    return _as_python(fn, {})


def _as_python(fn: Any, memo: dict[int, Any]) -> Any:
    if not is_compiled(fn):
        return fn
    hit = memo.get(id(fn))
    if hit is not None:
        return hit
    base = fn.py_func
    names = dict(base.__globals__)
    out = types.FunctionType(base.__code__, names, base.__name__, base.__defaults__, base.__closure__)
    memo[id(fn)] = out
    for name in base.__code__.co_names:
        if is_compiled(names.get(name)):
            names[name] = _as_python(names[name], memo)
    return out
