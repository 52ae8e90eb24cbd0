"""One process at a time compiles a function of a loop module (smric_cli/loopgen/compilelock.py): its lock is
held while numba compiles, released after, taken once when compiles nest, a process that waited loads from the
cache, and another function of the same module compiles meanwhile."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest

from smric_cli.loopgen import compilelock


def _free(lock: Path) -> bool:
    """Whether another open file could take the lock now (flock conflicts between open files, also in one process)."""
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    finally:
        os.close(fd)


class _Fake:
    """A dispatcher's stand-in: its compile records whether the module's lock was held meanwhile."""

    def __init__(self, lock: Path, inner: "_Fake | None" = None) -> None:
        self.lock, self.inner, self.seen = lock, inner, []  # type: ignore[var-annotated]

    def compile(self, sig: Any) -> str:
        self.seen.append(_free(self.lock))
        if self.inner is not None:
            self.inner.compile(sig)  # an entry compiling a part of the same module
        self.seen.append(_free(self.lock))
        return f"compiled {sig}"


def test_the_lock_is_held_while_compiling_released_after_and_taken_once_when_nested(tmp_path: Path) -> None:
    module = tmp_path / "smric_loop_x.py"
    lock_part, lock_entry = tmp_path / "smric_loop_x.part.lock", tmp_path / "smric_loop_x.entry.lock"

    def part() -> None: ...

    def entry() -> None: ...
    p = compilelock.one_compile_at_a_time(lambda fn: _Fake(lock_part), str(module))(part)
    e = compilelock.one_compile_at_a_time(lambda fn: _Fake(lock_entry, p), str(module))(entry)
    assert e.compile("(float64,)") == "compiled (float64,)"
    assert e.seen == [False, False]  # the entry's lock held throughout its compile
    assert p.seen == [False, False]  # the part's own lock held while the entry compiles it: nested, no deadlock
    assert _free(lock_entry) and _free(lock_part)  # released
    p.compile("(int64,)")
    assert p.seen[-2:] == [False, False] and _free(lock_part)
    assert compilelock.lock_file(str(module), "entry") == str(lock_entry)


MODULE = textwrap.dedent('''
    import numba
    from smric_cli.loopgen.compilelock import one_compile_at_a_time
    _jit = one_compile_at_a_time(numba.njit(cache=True), __file__)

    @_jit
    def part(x):
        return x * 3.0 + 1.0

    @_jit
    def entry(x):
        return part(x) - part(-x)
''')

CALL = textwrap.dedent('''
    import sys
    sys.path.insert(0, sys.argv[1])
    import smric_loop_t as m
    print("calling", flush=True)
    assert m.entry(2.0) == 12.0
    print(sum(m.entry.stats.cache_hits.values()), sum(m.entry.stats.cache_misses.values()))
''')


def test_a_process_that_waited_loads_what_the_other_compiled(tmp_path: Path) -> None:
    """The test compiles the module while holding its lock; a process started meanwhile waits, then finds
    numba's cache filled: a cache hit, no compile of its own."""
    (tmp_path / "smric_loop_t.py").write_text(MODULE)
    sys.path.insert(0, str(tmp_path))
    try:
        with compilelock.holding(str(tmp_path / "smric_loop_t.py"), "entry"):  # as a compiling process holds it
            other = subprocess.Popen([sys.executable, "-c", CALL, str(tmp_path)], stdout=subprocess.PIPE, text=True,
                                     env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
            assert other.stdout is not None and other.stdout.readline() == "calling\n"
            import smric_loop_t as m  # noqa: PLC0415

            assert m.entry(2.0) == 12.0 and sum(m.entry.stats.cache_misses.values()) == 1  # this one compiled
        out, _ = other.communicate(timeout=120)
        assert other.returncode == 0 and out.split() == ["1", "0"], out  # the other loaded it: 1 hit, 0 misses
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("smric_loop_t", None)


PART_ONLY = textwrap.dedent('''
    import sys
    sys.path.insert(0, sys.argv[1])
    import smric_loop_u as m
    assert m.part(2.0) == 7.0
    print(sum(m.part.stats.cache_misses.values()))
''')


def test_another_function_of_the_module_compiles_while_one_is_held(tmp_path: Path) -> None:
    """The per-tick entries do not wait for another process's compile of the module's batch block: with
    ``entry``'s lock held (as a process compiling it holds it), another process compiles ``part`` and exits."""
    (tmp_path / "smric_loop_u.py").write_text(MODULE)
    with compilelock.holding(str(tmp_path / "smric_loop_u.py"), "entry"):
        other = subprocess.run([sys.executable, "-c", PART_ONLY, str(tmp_path)], capture_output=True, text=True,
                               timeout=120, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
        # it compiled ``part`` itself, unblocked
        assert other.returncode == 0 and other.stdout.split() == ["1"], other.stdout + other.stderr
