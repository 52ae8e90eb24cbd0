"""One process at a time compiles a function of a loop module; the others wait, then load what it wrote.

Several processes often need the same loops at once: the test workers, a ``smric run`` beside the
``smric emulate`` it talks to, batch workers sharing a cache.  Each would compile the same functions
(tens of seconds of CPU each) and race to write the same cache files.  So every numba function of a
generated module compiles under an exclusive ``flock`` on its own lock file (``<module>.<name>.lock``
beside the module in the cache); a process that waited finds numba's cache filled and loads from it
(numba checks its disk cache first on every compile).  The lock is per function, not per module: a
process that needs the per-tick entries (``step``, ``device``) does not wait for another's 40 s compile
of the same module's batch ``block``.

Nested compiles (an entry compiling the parts it calls, a second thread) take each lock once per
process: the kernel's lock belongs to the open file, and numba's own compiler lock orders the threads.
Locks are taken from caller to callee along the (acyclic) call graph, so two processes cannot wait on
each other.  A process that holds a lock for longer than :data:`PATIENCE` seconds (stopped, or on a
machine far slower than this one) is not waited for: the waiter compiles too, which costs time, never
correctness.
"""

from __future__ import annotations

import fcntl
import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, Callable

#: Seconds a process waits for another's compile of the same module before compiling itself.
PATIENCE = 600.0

_GUARD = threading.Lock()
_HELD: dict[str, tuple[int, int]] = {}  # lock path -> (file descriptor, depth) in this process


def _acquire(path: str) -> None:
    with _GUARD:
        fd, depth = _HELD.get(path, (-1, 0))
        if depth:
            _HELD[path] = (fd, depth + 1)
            return
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    deadline = time.monotonic() + PATIENCE
    pause = 0.01
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            if time.monotonic() > deadline:
                break  # compile anyway: the holder is stuck; the result is the same, only the time is lost
            time.sleep(pause)  # another process is compiling this module: its result will be in the cache
            pause = min(2 * pause, 0.25)
    with _GUARD:
        _HELD[path] = (fd, 1)


def _release(path: str) -> None:
    with _GUARD:
        fd, depth = _HELD[path]
        if depth > 1:
            _HELD[path] = (fd, depth - 1)
            return
        del _HELD[path]
    os.close(fd)  # closing the last descriptor of the open file releases the flock


def lock_file(module_file: str, name: str) -> str:
    """The compile lock of function ``name`` of the generated module ``module_file``: ``<module>.<name>.lock``
    beside it (the cache counts it with its module's entry)."""
    return f"{os.path.splitext(module_file)[0]}.{name}.lock"


@contextmanager
def holding(module_file: str, name: str) -> Iterator[None]:
    """Hold the compile lock of function ``name`` of ``module_file`` (waiting for another process's compile
    first), as its compile does."""
    lock = lock_file(module_file, name)
    _acquire(lock)
    try:
        yield
    finally:
        _release(lock)


def one_compile_at_a_time(decorator: Callable[[Callable[..., Any]], Any],
                          module_file: str) -> Callable[[Callable[..., Any]], Any]:
    """``decorator`` (a ``numba.njit(...)``) whose dispatchers each compile under their own lock beside
    ``module_file``."""

    def wrap(fn: Callable[..., Any]) -> Any:
        lock = lock_file(module_file, fn.__name__)
        dispatcher = decorator(fn)
        compile_ = dispatcher.compile

        def compile_locked(sig: Any) -> Any:
            # numba calls this only when no overload for ``sig`` is loaded in this process
            _acquire(lock)
            try:
                return compile_(sig)
            finally:
                _release(lock)

        dispatcher.compile = compile_locked  # numba's dispatch and typing both call the instance's compile
        return dispatcher

    return wrap
