"""RT settings: applied and restored when permitted, one notice line and a record when not."""

from __future__ import annotations

import errno
import gc
import os

import pytest

from smric_cli.errors import ConfigError
from smric_cli.loop.rt import RtOps, RtSession, RtSettings


def denied(*_: object) -> None:
    raise PermissionError(errno.EPERM, "Operation not permitted")


def fake_ops(fail: bool) -> tuple[RtOps, dict[str, object]]:
    state: dict[str, object] = {"sched": (0, 0), "locked": False, "cpus": {0, 1}, "slack": 50000}

    def setter(key: str):  # type: ignore[no-untyped-def]
        def f(*args: object) -> None:
            if fail:
                denied()
            state[key] = args if len(args) > 1 else args[0]
        return f

    ops = RtOps(get_scheduler=lambda: state["sched"],  # type: ignore[arg-type,return-value]
                set_scheduler=setter("sched"),
                mlockall=(denied if fail else lambda flags: state.__setitem__("locked", flags)),
                munlockall=lambda: state.__setitem__("locked", False),
                get_affinity=lambda: set(state["cpus"]),  # type: ignore[arg-type]
                set_affinity=lambda c: denied() if fail else state.__setitem__("cpus", set(c)),
                get_slack=lambda: state["slack"],  # type: ignore[arg-type,return-value]
                set_slack=setter("slack"))
    return ops, state


ASK = RtSettings(priority=80, mlock=True, cpus=(1,), timer_slack_ns=1000, spin=5e-5, gc="freeze")


def test_all_applied_and_restored() -> None:
    ops, state = fake_ops(fail=False)
    notices: list[str] = []
    import sys
    with RtSession(ASK, ops, notices.append) as rt:
        assert sys.getswitchinterval() == pytest.approx(1e-4)
        assert state["sched"] == (os.SCHED_FIFO, 80)
        assert state["locked"] == 1 | 2 | 4 and state["cpus"] == {1} and state["slack"] == 1000  # ONFAULT
        assert not gc.isenabled()
    assert all(r.took_effect for r in rt.records.values())
    assert notices == []
    assert state["sched"] == (0, 0) and state["locked"] is False and state["cpus"] == {0, 1}
    assert state["slack"] == 50000
    assert gc.isenabled()
    meta = rt.as_metadata()
    assert meta["priority"] == {"asked": 80, "took_effect": True, "detail": "SCHED_FIFO priority 80"}


def test_not_permitted_falls_back_with_one_line_each() -> None:
    ops, state = fake_ops(fail=True)
    notices: list[str] = []
    with RtSession(ASK, ops, notices.append) as rt:
        pass
    failed = [k for k, r in rt.records.items() if not r.took_effect]
    assert sorted(failed) == ["cpus", "mlock", "priority", "timer_slack_ns"]
    assert rt.records["switch_interval"].took_effect
    assert len(notices) == 4 and all("\n" not in n and "not applied" in n for n in notices)
    assert "Operation not permitted" in rt.records["priority"].detail
    assert rt.records["gc"].took_effect and rt.records["spin"].took_effect
    assert gc.isenabled()


def test_nothing_asked() -> None:
    import sys
    before = sys.getswitchinterval()
    with RtSession(RtSettings(gc="on", switch_interval=None), notice=lambda s: pytest.fail(s)) as rt:
        assert gc.isenabled() and sys.getswitchinterval() == before
    assert not any(r.took_effect for r in rt.records.values())


def test_real_calls_as_root_or_fallback() -> None:
    """The real system calls: applied (root here) or a fallback record, never an exception."""
    notices: list[str] = []
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    with RtSession(RtSettings(priority=1, mlock=True, cpus=(0,), timer_slack_ns=1000, gc="off"),
                   notice=notices.append) as rt:
        if rt.records["priority"].took_effect:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
        if rt.records["cpus"].took_effect:
            assert os.sched_getaffinity(0) == {0}
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before
    assert len(notices) == sum(not r.took_effect for k, r in rt.records.items()
                               if k in ("priority", "mlock", "cpus", "timer_slack_ns"))


def test_bad_cpu_is_a_fallback_not_a_crash() -> None:
    notices: list[str] = []
    with RtSession(RtSettings(cpus=(4095,), gc="on"), notice=notices.append) as rt:
        pass
    assert not rt.records["cpus"].took_effect and len(notices) == 1


@pytest.mark.parametrize("kw", [{"priority": 0}, {"priority": 100}, {"cpus": ()}, {"timer_slack_ns": 0},
                                {"spin": -1.0}, {"gc": "maybe"}, {"switch_interval": 0.0}])
def test_bad_settings(kw: dict[str, object]) -> None:
    with pytest.raises(ConfigError, match="rt\\."):
        RtSettings(**kw)  # type: ignore[arg-type]


def test_from_mapping() -> None:
    s = RtSettings.from_mapping({"priority": 50, "cpus": [1], "gc": "off"})
    assert s.cpus == (1,) and s.priority == 50
    with pytest.raises(ConfigError, match="unknown key"):
        RtSettings.from_mapping({"prio": 1})


def test_mlock_without_onfault_falls_back_to_current_and_future() -> None:
    """A kernel before 4.4 refuses MCL_ONFAULT with EINVAL: then MCL_CURRENT | MCL_FUTURE, said in the record."""
    ops, state = fake_ops(fail=False)
    calls: list[int] = []

    def old_kernel(flags: int) -> None:
        calls.append(flags)
        if flags & 4:
            raise OSError(errno.EINVAL, "Invalid argument")
        state["locked"] = flags
    ops.mlockall = old_kernel
    with RtSession(RtSettings(mlock=True), ops, lambda _: None) as rt:
        assert state["locked"] == 1 | 2
    assert calls == [7, 3] and state["locked"] is False
    assert rt.records["mlock"].took_effect and rt.records["mlock"].detail == "mlockall(MCL_CURRENT | MCL_FUTURE)"


def test_mlock_onfault_is_what_the_kernel_takes_here() -> None:
    """The real call with the real flags (a permission refusal is a notice, not a failure of the flag)."""
    notices: list[str] = []
    with RtSession(RtSettings(mlock=True), RtOps(), notices.append) as rt:
        pass
    rec = rt.records["mlock"]
    assert rec.took_effect or "not permitted" in " ".join(notices) or "ENOMEM" in " ".join(notices), (rec, notices)
    if rec.took_effect:
        assert rec.detail == "mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)"
