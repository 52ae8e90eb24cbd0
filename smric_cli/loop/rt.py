"""Real-time settings for the loop: each applied when asked and permitted, each reported.

========================  ===============================================================
setting                   how
========================  ===============================================================
``priority``              ``os.sched_setscheduler(0, SCHED_FIFO, priority)`` (1..99)
``mlock``                 ``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)`` through libc
                          (ctypes): what is resident now and every page touched later stays
                          in RAM; the loop's pages are resident from its warm-up.  Without
                          ``MCL_ONFAULT`` the call would first read in and pin every mapped
                          page of every library (llvmlite alone maps 100 MB): seconds at the
                          start of every ``--rt`` process.  Kernels before 4.4 refuse the
                          flag (EINVAL): then ``MCL_CURRENT | MCL_FUTURE``
``cpus``                  ``os.sched_setaffinity(0, cpus)``
``timer_slack_ns``        ``prctl(PR_SET_TIMERSLACK, ns)`` through libc: how late the kernel
                          may fire our sleeps' timers (50 µs by default on Linux)
``spin``                  busy-wait tail before each deadline (:class:`MonotonicClock`)
``gc``                    ``"freeze"``: ``gc.collect(); gc.freeze()`` then GC off for the
                          run; ``"off"``: GC off only; ``"on"``: untouched
``switch_interval``       ``sys.setswitchinterval``: how long another Python thread (the log
                          writer) may hold the GIL before the loop thread gets it back;
                          Python's 5 ms default would show up as 5 ms of lateness
========================  ===============================================================

Every setting gives an :class:`RtRecord` ``{asked, took_effect, detail}`` for the run metadata.
One that is not permitted (no CAP_SYS_NICE, a low RLIMIT_MEMLOCK, a CPU not in the set, a
non-Linux system) falls back with *one* notice line and the run goes on at normal settings.
:meth:`RtSession.restore` undoes everything at the end of the run (the CLI process lives on
after a run in tests and benchmarks).

A priority of SCHED_FIFO keeps the loop from being preempted by ordinary processes; the
kernel's RT throttling (``sched_rt_runtime_us``, 95 % by default) still leaves the rest of
the machine some CPU if the loop spins.
"""

from __future__ import annotations

import ctypes
import errno
import gc
import os
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from smric_cli.errors import ConfigError
from smric_cli.validate import number, whole

MCL_CURRENT = 1
MCL_FUTURE = 2
MCL_ONFAULT = 4
PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30
GC_MODES = ("freeze", "off", "on")


@dataclass(frozen=True)
class RtSettings:
    """What the run asks for (None / False / 0: not asked).

    Attributes
    ----------
    priority
        SCHED_FIFO priority, 1..99.
    mlock
        Lock all current and future memory (no page faults in the loop).
    cpus
        CPU affinity set.
    timer_slack_ns
        Timer slack [ns], >= 1.
    spin
        Busy-wait tail before each deadline [s].
    gc
        ``"freeze"``, ``"off"`` or ``"on"``.
    """

    priority: int | None = None
    mlock: bool = False
    cpus: tuple[int, ...] | None = None
    timer_slack_ns: int | None = None
    spin: float = 0.0
    gc: str = "freeze"
    switch_interval: float | None = 1e-4

    def __post_init__(self) -> None:  # every number through the project's one checker
        if self.priority is not None:
            object.__setattr__(self, "priority", whole(self.priority, "rt.priority", lo=1, hi=99))  # SCHED_FIFO
        if not isinstance(self.mlock, bool):
            raise ConfigError(f"must be true or false, got {self.mlock!r}", "rt.mlock")
        if self.cpus is not None:
            if isinstance(self.cpus, (str, bytes)) or not isinstance(self.cpus, (list, tuple)) or not self.cpus:
                raise ConfigError(f"must be a non-empty list of CPU numbers >= 0, got {self.cpus!r}", "rt.cpus")
            object.__setattr__(self, "cpus", tuple(whole(c, f"rt.cpus[{i}]") for i, c in enumerate(self.cpus)))
        if self.timer_slack_ns is not None:
            object.__setattr__(self, "timer_slack_ns", whole(self.timer_slack_ns, "rt.timer_slack_ns", lo=1))
        object.__setattr__(self, "spin", number(self.spin, "rt.spin", nonneg=True, below_one=True))
        if self.switch_interval is not None:
            object.__setattr__(self, "switch_interval",
                               number(self.switch_interval, "rt.switch_interval", lo=1e-6, hi=1.0))
        if not isinstance(self.gc, str) or self.gc not in GC_MODES:
            raise ConfigError(f"must be one of {', '.join(GC_MODES)}, got {self.gc!r}", "rt.gc")

    @classmethod
    def from_mapping(cls, table: dict[str, Any]) -> RtSettings:
        """From a config's ``[rt]`` table (unknown keys are an error)."""
        known = {"priority", "mlock", "cpus", "timer_slack_ns", "spin", "gc", "switch_interval"}
        extra = set(table) - known
        if extra:
            raise ConfigError(f"unknown key(s) {', '.join(sorted(extra))}; known: {', '.join(sorted(known))}", "rt")
        return cls(**dict(table))


@dataclass
class RtRecord:
    """One setting's outcome, for the run metadata."""

    asked: Any
    took_effect: bool
    detail: str

    def as_dict(self) -> dict[str, Any]:
        return {"asked": self.asked, "took_effect": self.took_effect, "detail": self.detail}


def _libc() -> Any:
    return ctypes.CDLL(None, use_errno=True)


def _check(ret: int, what: str) -> None:
    if ret != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"{what}: {os.strerror(err)}")


@dataclass
class RtOps:
    """The system calls, as replaceable functions (tests inject failures here)."""

    get_scheduler: Callable[[], tuple[int, int]] = field(
        default=lambda: (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority))
    set_scheduler: Callable[[int, int], None] = field(
        default=lambda policy, prio: os.sched_setscheduler(0, policy, os.sched_param(prio)))
    mlockall: Callable[[int], None] = field(
        default=lambda flags: _check(_libc().mlockall(flags), "mlockall"))
    munlockall: Callable[[], None] = field(default=lambda: _check(_libc().munlockall(), "munlockall"))
    get_affinity: Callable[[], set[int]] = field(default=lambda: set(os.sched_getaffinity(0)))
    set_affinity: Callable[[Iterable[int]], None] = field(default=lambda cpus: os.sched_setaffinity(0, cpus))
    get_slack: Callable[[], int] = field(default=lambda: int(_libc().prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)))
    set_slack: Callable[[int], None] = field(
        default=lambda ns: _check(_libc().prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0),
                                  "prctl(PR_SET_TIMERSLACK)"))


def _notice(line: str) -> None:
    print(f"smric: notice: {line}", file=sys.stderr)


def _why(exc: BaseException) -> str:
    return exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc) or type(exc).__name__


class RtSession:
    """Apply :class:`RtSettings` for one run and undo them afterwards.

    Parameters
    ----------
    settings
        What to ask for.
    ops
        The system calls (default: the real ones).
    notice
        Where the one-line fallback notices go (default: stderr).

    Examples
    --------
    >>> with RtSession(RtSettings(gc="off")) as rt:   # doctest: +SKIP
    ...     run_loop()
    >>> rt.records["gc"].took_effect                  # doctest: +SKIP
    True
    """

    def __init__(self, settings: RtSettings, ops: RtOps | None = None,
                 notice: Callable[[str], None] = _notice, helper_threads: Iterable[int] = ()) -> None:
        self.settings = settings
        self.ops = ops or RtOps()
        self.notice = notice
        #: Native ids of threads the loop waits on for the GIL (the log writer): with a SCHED_FIFO
        #: loop they get SCHED_FIFO one step lower, else an ordinary process preempting one of them
        #: while it holds the GIL would stall the loop for a time slice (priority inversion).
        self.helper_threads = list(helper_threads)
        self.records: dict[str, RtRecord] = {}
        self._undo: list[Callable[[], None]] = []

    def apply(self) -> dict[str, RtRecord]:
        """Apply every asked setting; return the records (also kept in ``records``)."""
        s, ops = self.settings, self.ops
        self.records = {
            "priority": self._try("priority", s.priority, self._priority) if s.priority else
            RtRecord(None, False, "not asked (normal scheduling)"),
            "mlock": self._try("mlock", True, self._mlock) if s.mlock else RtRecord(False, False, "not asked"),
            "cpus": self._try("cpus", list(s.cpus), self._affinity) if s.cpus else
            RtRecord(None, False, f"not asked (cpus {sorted(ops.get_affinity()) if _has_affinity() else '?'})"),
            "timer_slack_ns": self._try("timer_slack_ns", s.timer_slack_ns, self._slack) if s.timer_slack_ns
            else RtRecord(None, False, "not asked"),
            "spin": RtRecord(s.spin, s.spin > 0, f"busy-wait the last {s.spin * 1e6:.0f} us before each deadline"
                             if s.spin > 0 else "not asked (sleep only)"),
            "gc": self._gc(s.gc),
            "switch_interval": self._switch(s.switch_interval),
        }
        return self.records

    def restore(self) -> None:
        """Undo what :meth:`apply` did, newest first; never raises."""
        while self._undo:
            undo = self._undo.pop()
            try:
                undo()
            except Exception as exc:  # noqa: BLE001 - restoring is best effort, the run is over
                self.notice(f"could not restore an RT setting: {_why(exc)}")

    def __enter__(self) -> RtSession:
        self.apply()
        return self

    def __exit__(self, *exc: object) -> None:
        self.restore()

    def as_metadata(self) -> dict[str, dict[str, Any]]:
        """The records as plain dicts, for the run log's metadata."""
        return {name: rec.as_dict() for name, rec in self.records.items()}

    # ------------------------------------------------------------------ each setting
    def _try(self, name: str, asked: Any, fn: Callable[[], str]) -> RtRecord:
        try:
            return RtRecord(asked, True, fn())
        except (OSError, ValueError, AttributeError, NotImplementedError) as exc:
            self.notice(f"rt.{name}={asked} not applied ({_why(exc)}); running without it")
            return RtRecord(asked, False, f"not permitted: {_why(exc)}")

    def _priority(self) -> str:
        ops, prio = self.ops, self.settings.priority
        assert prio is not None
        old = ops.get_scheduler()
        ops.set_scheduler(os.SCHED_FIFO, prio)
        self._undo.append(lambda: ops.set_scheduler(*old))
        helpers = self._raise(self.helper_threads)
        extra = f"; helper thread(s) {helpers} at {max(1, prio - 1)}" if helpers else ""
        return f"SCHED_FIFO priority {prio}{extra}"

    def _raise(self, tids: Iterable[int]) -> list[int]:
        prio = self.settings.priority
        assert prio is not None
        helpers = []
        for tid in tids:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(max(1, prio - 1)))
                helpers.append(tid)
            except OSError as exc:  # the thread may have ended; the loop's own priority stands
                self.notice(f"helper thread {tid} not raised to SCHED_FIFO ({_why(exc)})")
        return helpers

    def add_helpers(self, tids: Iterable[int]) -> None:
        """Threads started after :meth:`apply` (the log writers, made once the transport opened): one step below."""
        tids = [t for t in tids if t]
        self.helper_threads.extend(tids)
        rec = self.records.get("priority")
        if tids and rec is not None and rec.took_effect:
            raised = self._raise(tids)
            if raised:
                self.records["priority"] = RtRecord(rec.asked, True, f"{rec.detail}; helper thread(s) {raised} at "
                                                                      f"{max(1, (self.settings.priority or 2) - 1)}")

    def _replace(self, get: Callable[[], Any], put: Callable[[Any], Any], new: Any) -> Any:
        """``put(new)``, and put the old value (returned) back on :meth:`restore`."""
        old = get()
        put(new)
        self._undo.append(lambda: put(old))
        return old

    def _mlock(self) -> str:
        try:
            self.ops.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)
            how = "mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)"
        except OSError as exc:
            if exc.errno != errno.EINVAL:  # not permitted: the caller's one notice
                raise
            self.ops.mlockall(MCL_CURRENT | MCL_FUTURE)  # a kernel before 4.4
            how = "mlockall(MCL_CURRENT | MCL_FUTURE)"
        self._undo.append(self.ops.munlockall)
        return how

    def _affinity(self) -> str:
        cpus = self.settings.cpus
        assert cpus is not None
        self._replace(self.ops.get_affinity, self.ops.set_affinity, cpus)
        return f"pinned to CPU(s) {sorted(set(cpus))}"

    def _slack(self) -> str:
        ns = self.settings.timer_slack_ns
        assert ns is not None
        old = self._replace(self.ops.get_slack, self.ops.set_slack, ns)
        return f"timer slack {ns} ns (was {old} ns)"

    def _switch(self, interval: float | None) -> RtRecord:
        if interval is None:
            return RtRecord(None, False, f"not asked ({sys.getswitchinterval() * 1e3:g} ms)")
        old = self._replace(sys.getswitchinterval, sys.setswitchinterval, interval)
        return RtRecord(interval, True, f"GIL switch interval {interval * 1e6:g} us (was {old * 1e6:g} us)")

    def _gc(self, mode: str) -> RtRecord:
        if mode == "on":
            return RtRecord("on", False, "not asked (GC runs as usual)")
        was_enabled = gc.isenabled()
        detail = "GC off for the run"
        if mode == "freeze":
            gc.collect()
            gc.freeze()  # objects alive now are never scanned again: no long pause from them
            self._undo.append(gc.unfreeze)
            detail = "gc.collect(); gc.freeze(); GC off for the run"
        gc.disable()
        if was_enabled:
            self._undo.append(gc.enable)
        return RtRecord(mode, True, detail)


def _has_affinity() -> bool:
    return hasattr(os, "sched_getaffinity")
