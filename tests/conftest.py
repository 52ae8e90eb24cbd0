"""Shared test settings: hypothesis profiles, the rerun policy and what the summary shows.

- Hypothesis: ``ci`` (the default) is derandomised, the same examples every run; ``thorough``
  (``HYPOTHESIS_PROFILE=thorough python -m pytest ...``) draws 25 times as many, randomised, for a
  developer hunting counterexamples; ``dev`` is hypothesis' own default count, randomised; ``mutation``
  is ``ci`` without shrinking (``tests/mutation/run.py``).
- Reruns (pytest-rerunfailures): only tests that run two processes against a wall clock may carry
  ``@pytest.mark.flaky`` (:data:`RERUN_ALLOWED`); a flaky mark anywhere else is a collection error.
  Every rerun is listed at the end of the run, with its count (``reruns: N``), so CI shows it.
- The slow-command notice is off (``SMRIC_NOTICE_AFTER=inf``): output never depends on the load.
- Parallel: one pytest-xdist worker per core (``pyproject.toml``), a file's tests on one worker except
  the files in :data:`SPREAD`.
- ``@pytest.mark.plumbing`` marks tests of the wiring (one generated source through two entry points,
  a definition restated): kept, run, and counted apart from the tests of the mathematics.
"""

from __future__ import annotations

import os
from collections import Counter
from typing import Any

import pytest
from hypothesis import HealthCheck, Phase, settings

import smric_cli  # noqa: F401  (first: a checkout's drivers/, plants/, configs/ under their installed names)

# CI: derandomised (same examples every run), no deadline (examples may simulate).
settings.register_profile("ci", derandomize=True, deadline=None, max_examples=60,
                          suppress_health_check=[HealthCheck.too_slow], print_blob=True)
settings.register_profile("thorough", deadline=None, max_examples=1500,
                          suppress_health_check=[HealthCheck.too_slow], print_blob=True)
settings.register_profile("dev", deadline=None, max_examples=100)
# the mutation runner's: the CI examples, no shrinking (a mutant only needs to fail, not a minimal example)
settings.register_profile("mutation", settings.get_profile("ci"),
                          phases=[Phase.explicit, Phase.reuse, Phase.generate])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# A command's "still working" notice (smric_cli.cli.options.slow_notice) comes after a wall-clock delay:
# off in tests, so what a command prints does not depend on the machine's load (tests that check the
# notice set the delay themselves; subprocesses inherit this).
os.environ.setdefault("SMRIC_NOTICE_AFTER", "inf")

#: The tests that may be rerun (node id prefixes): they run two processes (or a process and the kernel's pty
#: and TCP stacks) in real time against a wall clock on a shared machine.
RERUN_ALLOWED = (
    "tests/test_e2e_wires.py::",                                      # emulator process + smric run process
    "tests/test_run_cli.py::test_signal_stops_a_real_process_safely",  # a real smric run, signalled
    "tests/test_export.py::test_a_real_can_run_keeps_its_frames",      # emulator process + smric run process
)


#: Files whose tests the parallel run (pytest-xdist, ``--dist loadgroup``) spreads over its workers one by one:
#: independent tests that each start their own processes and mostly wait on them.  Every other file stays
#: on one worker, so its module fixtures are made once and the loops it compiles are compiled once.
SPREAD = ("tests/test_e2e_wires.py::",)
#: Files that need the same slow compile share a worker: on two workers the second waited on the first
#: one's compile lock for most of it (the CE 150 batch block, about 40 s; the example's NDOB-ISMC batch
#: under encoders, about 15 s).
SHARED = {"tests/test_tune.py": "ce150-batch", "tests/test_ce150_study.py": "ce150-batch",
          "tests/test_batch.py": "example-ndob-batch", "tests/test_vecmath.py": "example-ndob-batch"}



def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    bad = [it.nodeid for it in items if it.get_closest_marker("flaky") is not None
           and not it.nodeid.startswith(RERUN_ALLOWED)]
    if bad:
        raise pytest.UsageError("reruns are allowed only for two-process wall-clock tests (tests/conftest.py "
                                "RERUN_ALLOWED); remove @pytest.mark.flaky from: " + ", ".join(bad))
    for it in items:
        if not it.nodeid.startswith(SPREAD):
            path = it.nodeid.split("::")[0]
            it.add_marker(pytest.mark.xdist_group(SHARED.get(path, path)))


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    reruns = Counter(r.nodeid for r in terminalreporter.stats.get("rerun", []))
    terminalreporter.write_sep("-", f"reruns: {sum(reruns.values())}")
    for nodeid, n in sorted(reruns.items()):
        terminalreporter.write_line(f"RERUN {n}x {nodeid}")
    plumbing = [r for r in terminalreporter.stats.get("passed", []) if "plumbing" in r.keywords]
    if plumbing:
        terminalreporter.write_line(f"plumbing tests (wiring, not counted as tests of the mathematics): "
                                    f"{len(plumbing)} passed")
