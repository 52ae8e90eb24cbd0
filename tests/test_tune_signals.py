"""``smric tune --workers N`` stopped by SIGTERM or SIGINT: no worker outlives it, the work done is kept (issue 14).

A real ``smric tune`` process with two local workers on the example config, in a session of its own
so every process it started (workers, multiprocessing's resource tracker) is found by its session id
in ``/proc``.  It is signalled once the first generation is saved (its ``state.pkl``), while the
workers evaluate the next; it must exit with 128 + the signal, leave no process of its session
running, and keep the run so that ``--resume`` continues it from where it stopped.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from waiting import until

ROOT = Path(__file__).resolve().parents[1]
#: Cold, each worker compiles the example's loops into its own cache folder: minutes on a loaded machine.
FIRST_GENERATION = 900.0


def _session(sid: int) -> list[tuple[int, str]]:
    """Live processes of session ``sid`` (pid, command line); zombies are dead, not survivors."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            rest = (d / "stat").read_text().rsplit(")", 1)[1].split()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if int(rest[3]) == sid and rest[0] != "Z":
            out.append((int(d.name), cmd))
    return out


def _state(out: Path) -> Any:
    try:
        with open(out / "state.pkl", "rb") as f:  # written under a temporary name and renamed: whole or absent
            return pickle.load(f)
    except (OSError, EOFError):
        return None


def _tune(args: list[str], log: Path) -> subprocess.Popen[str]:
    # output to a file: a pipe would be held open by any process that outlived the parent
    with open(log, "w") as fh:
        return subprocess.Popen([sys.executable, "-m", "smric_cli", "tune", *args], stdout=fh,
                                stderr=subprocess.STDOUT, text=True, cwd=ROOT, start_new_session=True,
                                # SIGINT as a terminal gives it (a background parent may have it ignored)
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _signal_after(proc: subprocess.Popen[str], out: Path, generation: int, sig: int, log: Path) -> tuple[int, str]:
    """Wait for ``generation`` saved with the workers alive, send ``sig``, wait for the exit; check that no
    process of the run is left; the exit code and the output."""
    def saved() -> Any:
        assert proc.poll() is None, log.read_text()
        st = _state(out)
        return st is not None and st.generation >= generation and not st.done

    try:
        until(saved, f"generation {generation} saved", timeout=FIRST_GENERATION)
        workers = until(lambda: [p for p in _session(proc.pid) if "spawn_main" in p[1]], "the workers")
        assert len(workers) >= 1, workers
        os.kill(proc.pid, sig)
        proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        _no_survivor(proc.pid)
    return proc.returncode, log.read_text()


def _no_survivor(sid: int) -> None:
    """No process of the session is left (the resource tracker ends when its pipe closes); survivors are
    killed, so a failure leaves nothing running on the machine."""
    try:
        until(lambda: not _session(sid), "no process of the run left", timeout=30)
    except AssertionError:
        left = _session(sid)
        for pid, _ in left:
            os.kill(pid, signal.SIGKILL)
        raise AssertionError(f"processes outlived smric tune: {left}") from None


@pytest.mark.slow  # two real tuning processes, each with two spawned workers
def test_sigterm_then_sigint_stop_the_workers_and_keep_the_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    flags = ["--config", "example", "--budget", "400", "--workers", "2", "--quiet"]
    proc = _tune([*flags, "--out", str(out)], tmp_path / "first.txt")
    code, err = _signal_after(proc, out, 1, signal.SIGTERM, tmp_path / "first.txt")
    assert code == 143, err
    assert "Traceback" not in err and "interrupted in generation" in err and f"--resume {out}" in err, err
    first = _state(out)
    assert first.generation >= 1 and first.evaluations >= 8 and len(first.history) >= 8

    # the run continues from what was kept: the same rows first, more generations after
    proc = _tune(["--resume", str(out), *flags], tmp_path / "resumed.txt")
    code, err = _signal_after(proc, out, first.generation + 1, signal.SIGINT, tmp_path / "resumed.txt")
    assert code == 130, err
    assert "Traceback" not in err and "interrupted in generation" in err, err
    again = _state(out)
    assert again.generation > first.generation and again.history[:len(first.history)] == first.history


def _held_task(folder: str) -> int:
    """A task that records its pid, waits (bounded) for a go that never comes, then marks itself finished."""
    import time

    d = Path(folder)
    (d / f"pid-{os.getpid()}").write_text("")
    deadline = time.monotonic() + 60.0
    while not (d / "go").exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    (d / f"finished-{os.getpid()}").write_text("")
    return os.getpid()


def _ask(ex: Any, folder: str, seen: list[BaseException]) -> None:
    try:
        ex.map(_held_task, [folder] * 2)
    except Exception as exc:  # what a caller still waiting gets once the workers are stopped
        seen.append(exc)


def test_leaving_the_executor_on_an_exception_stops_running_tasks(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """An interrupt inside ``with ProcessExecutor(...)`` stops the workers at once: the running tasks never
    finish (waiting for them, as a plain shutdown does, would let each run to its end), and the pool's
    manager thread is joined before the executor is left, however long it takes to wind down."""
    import concurrent.futures.process as cfp
    import time

    from smric_cli.executor import ProcessExecutor

    import threading

    wind_down = cfp._ExecutorManagerThread.join_executor_internals  # noqa: SLF001 - the stdlib's, slowed below

    def slow_wind_down(self: Any) -> None:  # a manager thread on a loaded machine: not done when the workers are
        time.sleep(1.0)
        wind_down(self)
    monkeypatch.setattr(cfp._ExecutorManagerThread, "join_executor_internals", slow_wind_down)  # noqa: SLF001

    seen: list[BaseException] = []
    with pytest.raises(KeyboardInterrupt):
        with ProcessExecutor(2) as ex:
            # the tasks are submitted as the results are asked for: a thread asks (and is left waiting)
            asker = threading.Thread(target=_ask, args=(ex, str(tmp_path), seen), daemon=True)
            asker.start()
            pids = until(lambda: len(list(tmp_path.glob("pid-*"))) == 2 and
                         [int(p.name[4:]) for p in tmp_path.glob("pid-*")], "both tasks running", timeout=300)
            raise KeyboardInterrupt  # as Ctrl-C (or SIGTERM, smric_cli.errors.Terminated) raises it here
    # checked as the executor is left: the pool's manager thread is joined by then, not left to race the
    # interpreter's exit hook on its wake-up pipe
    assert not [t for t in threading.enumerate() if type(t).__name__ == "_ExecutorManagerThread"]
    asker.join(60)
    assert not list(tmp_path.glob("finished-*"))
    assert [type(e).__name__ for e in seen] == ["BrokenProcessPool"]  # the running tasks were stopped
    assert all(not Path(f"/proc/{p}").exists() or "Z" in (Path(f"/proc/{p}") / "stat").read_text().rsplit(")", 1)[1][:3]
               for p in pids), pids
