"""Kernel signatures and the ``kernel`` decorator shared by plants and controllers.

Plant and controller maths is written once as small functions over 1-D float64 arrays with fixed
signatures.  With numba present they are compiled ahead of first use and cached on disk; the
simulation loop then calls them through first-class function pointers, which (unlike passing
dispatchers) keeps numba's on-disk cache valid across processes.  Without numba, or with
``SMRIC_NO_JIT=1``, the same functions run as plain Python on the slow path.
"""

from __future__ import annotations

import os
from typing import Any, Callable, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

try:  # numba is a dependency, but third-party code and debugging must not need it
    import numba
    from numba import types as _nt

    HAVE_NUMBA = os.environ.get("SMRIC_NO_JIT", "") in ("", "0")
except ImportError:  # pragma: no cover - exercised only where numba is absent
    numba = None
    HAVE_NUMBA = False

if numba is not None:
    _f = _nt.float64
    _a = _nt.float64[::1]
    #: rhs(t, x, u, w, p, dx): plant state derivative into ``dx``.
    RHS = _nt.void(_f, _a, _a, _a, _a, _a)
    #: measure(t, x, dx, p, m): what the controller sees (sensors, differentiators) into ``m``.
    MEASURE = _nt.void(_f, _a, _a, _a, _a)
    #: init(m, ref, g, xc): controller state at start.
    CTRL_INIT = _nt.void(_a, _a, _a, _a)
    #: output(t, m, ref, xc, g, u, diag): control and diagnostics.
    CTRL_OUTPUT = _nt.void(_f, _a, _a, _a, _a, _a, _a)
    #: deriv(t, m, ref, xc, g, dxc): controller state derivative.
    CTRL_DERIV = _nt.void(_f, _a, _a, _a, _a, _a)
else:  # pragma: no cover
    RHS = MEASURE = CTRL_INIT = CTRL_OUTPUT = CTRL_DERIV = None


def kernel(signature: Any) -> Callable[[F], F]:
    """Compile ``fn`` with numba for ``signature`` (cached), or leave it as Python.

    Parameters
    ----------
    signature
        One of the signatures of this module (``RHS``, ``MEASURE``, ...).
    """

    def wrap(fn: F) -> F:
        if not HAVE_NUMBA:
            return fn
        # Compiled lazily (on first call, or when a generic loop takes it as a function of this
        # signature): importing a plant then costs nothing for the kernels the run never uses.
        disp = numba.njit(cache=True)(fn)
        disp.smric_signature = signature
        return disp  # type: ignore[no-any-return]

    return wrap


def inline(fn: F) -> F:
    """Compile a scalar helper that kernels call (inlined by numba), or leave it as Python."""
    if not HAVE_NUMBA:
        return fn
    return numba.njit(cache=True, inline="always")(fn)  # type: ignore[no-any-return]


def is_compiled(fn: Any) -> bool:
    """True when ``fn`` is a numba dispatcher (so the fast loop can call it)."""
    return numba is not None and isinstance(fn, numba.core.registry.CPUDispatcher)
