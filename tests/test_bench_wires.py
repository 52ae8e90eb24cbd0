"""The wires' pass-count bench (smric_cli/bench/wires.py): bad counts refused in one line, and one real
quiet run of the serial wire counted and printed as the README's table reads it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from smric_cli.bench import wires

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("args", "says"), [(["--runs", "0"], "--runs: must be >= 1, got 0"),
                                             (["--runs", "x"], "--runs: must be a whole number >= 1, got 'x'"),
                                             (["--duration", "0"], "--duration: must be >= 0.1, got 0"),
                                             (["--load", "-1"], "--load: must be >= 0, got -1"),
                                             (["--conditions", "busy"], "--conditions: invalid choice: 'busy'")])
def test_bad_counts_are_one_line_before_any_run(args: list[str], says: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as err:
        wires.main(["passcount", *args])
    assert err.value.code == 2
    assert says in capsys.readouterr().err


@pytest.mark.plumbing  # the bench runs and prints its row (any pass count): wiring
@pytest.mark.slow  # an emulator and a 1 s host run, two processes
def test_one_quiet_serial_run_is_counted() -> None:
    out = subprocess.run([sys.executable, "-m", "smric_cli.bench.wires", "passcount", "--runs", "1", "--duration", "1",
                          "--wires", "serial", "--conditions", "quiet"], capture_output=True, text=True, cwd=ROOT,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("# 1 runs per wire and condition, 1 s each")
    row = [ln for ln in lines if ln.startswith("serial")]
    assert len(row) == 1 and "quiet" in row[0] and "/1" in row[0] and "load" not in row[0].split("load avg")[0], lines
