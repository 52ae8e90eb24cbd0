"""``smric recover``: journals left by SIGKILL, truncated journals, files that are not journals, the CLI."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from smric_cli.cli import main
from smric_cli.errors import LogFileError
from smric_cli.logs.journal import JournalWriter
from smric_cli.logs.recover import recover, recover_journal
from smric_cli.logs.schema import META_KEY, log_schema, units_of

TIMEOUT = 60.0

# A child process: a writer with a 1 s flush interval; it flushes after 1000 rows, says so, appends
# 500 more (which may or may not reach the journal before the kill), says so, and waits to be killed.
CHILD = textwrap.dedent("""
    import sys
    from types import SimpleNamespace
    from smric_cli.logs.journal import JournalWriter
    from smric_cli.logs.schema import log_schema
    plant = SimpleNamespace(name="fake", states=("x1",), inputs=("u1",), outputs=("y1",), disturbances=(),
                            measurements=("x1",), params={}, output_index=(0,), units={"x1": "rad", "u1": "V"})
    law = SimpleNamespace(name="law", gains={}, states=(), diagnostics=("sigma1",), estimates="")
    schema = log_schema(plant, law)
    w = JournalWriter(sys.argv[1], schema, {"format": 2, "kind": "run", "config": {"seed": 7}},
                      capacity_rows=4096, flush_interval=1.0)
    row = schema.row()
    for i in range(1500):
        row[:] = i
        row[schema.index("t")] = i * 1e-3
        w.append(row)
        if i == 999:
            print("flushed", w.flush(), flush=True)
    print("appended", w.rows, flush=True)
    sys.stdin.read()  # killed here
""")


def plant_law() -> tuple[Any, Any]:
    from types import SimpleNamespace

    plant = SimpleNamespace(name="fake", states=("x1",), inputs=("u1",), outputs=("y1",), disturbances=(),
                            measurements=("x1",), params={}, output_index=(0,), units={"x1": "rad", "u1": "V"})
    law = SimpleNamespace(name="law", gains={}, states=(), diagnostics=("sigma1",), estimates="")
    return plant, law


def journal_of_batches(tmp_path: Path, batches: int, rows_per: int) -> Path:
    """A journal as a crash leaves it: ``batches`` flushed batches, no end-of-stream marker."""
    schema = log_schema(*plant_law())
    w = JournalWriter(tmp_path / "run.parquet", schema, {"format": 2, "kind": "run"}, capacity_rows=4096)
    row = schema.row()
    for b in range(batches):
        for i in range(rows_per):
            row[:] = b * rows_per + i
            w.append(row)
        w.flush()
    data = w.journal.read_bytes()  # what is on disk now, before close() would finish the stream
    w.close()
    (tmp_path / "run.parquet").unlink()
    crashed = tmp_path / "crashed.arrows"
    crashed.write_bytes(data)
    return crashed


def test_sigkill_loses_nothing_up_to_the_last_flush(tmp_path: Path) -> None:
    target = tmp_path / "run.parquet"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(target)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True, cwd=Path(__file__).resolve().parents[1])
    try:
        assert child.stdout is not None
        flushed = child.stdout.readline().split()
        appended = child.stdout.readline().split()
        assert flushed == ["flushed", "1000"] and appended == ["appended", "1500"]
        child.send_signal(signal.SIGKILL)
        assert child.wait(TIMEOUT) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(TIMEOUT)
    journal = tmp_path / "run.arrows"
    assert journal.exists() and not target.exists()
    path, n = recover(journal)
    assert path == target and 1000 <= n <= 1500
    table = pq.read_table(path)
    assert np.array_equal(table.column("tick").to_numpy(), np.arange(n))  # a prefix, each row once
    assert units_of(table.schema)["x_x1"] == "rad"
    meta = json.loads(table.schema.metadata[META_KEY])
    assert meta["completed"] is False and meta["recovered"]["rows"] == n and meta["config"] == {"seed": 7}
    assert journal.exists()  # kept until the user has checked the log


def test_truncated_last_batch_is_dropped_and_reported(tmp_path: Path) -> None:
    crashed = journal_of_batches(tmp_path, batches=3, rows_per=200)
    whole = crashed.read_bytes()
    crashed.write_bytes(whole[:-40])  # cut inside the third batch's body
    rec = recover_journal(crashed, tmp_path / "out.parquet")
    assert rec.rows == 400 and rec.batches == 2 and "truncated" in rec.damage
    assert rec.t_last == 399.0
    table = pq.read_table(rec.path)
    assert table.num_rows == 400 and json.loads(table.schema.metadata[META_KEY])["recovered"]["damage"]


def test_journal_cut_on_a_batch_boundary_is_whole(tmp_path: Path) -> None:
    crashed = journal_of_batches(tmp_path, batches=2, rows_per=50)
    rec = recover_journal(crashed)
    assert rec.rows == 100 and rec.damage == "" and rec.path == tmp_path / "crashed.parquet"


def test_journal_of_a_run_that_died_before_its_first_flush(tmp_path: Path) -> None:
    crashed = journal_of_batches(tmp_path, batches=0, rows_per=0)
    path, n = recover(crashed)
    assert n == 0 and pq.read_table(path).num_rows == 0


@pytest.mark.parametrize("content, fragment", [
    (b"", "an empty file"),
    (b"t,y1\n0,1\n", "not an Arrow IPC stream"),
    (b"\xff\xff\xff\xff\x10\x00", "cut inside its schema"),
])
def test_files_that_are_not_journals(tmp_path: Path, content: bytes, fragment: str) -> None:
    bad = tmp_path / "bad.arrows"
    bad.write_bytes(content)
    with pytest.raises(LogFileError, match=fragment):
        recover(bad)
    assert not (tmp_path / "bad.parquet").exists()


def test_parquet_and_foreign_streams_are_not_journals(tmp_path: Path) -> None:
    import pyarrow as pa

    crashed = journal_of_batches(tmp_path, batches=1, rows_per=10)
    log, _ = recover(crashed)
    with pytest.raises(LogFileError, match="a Parquet file .a finished log."):
        recover(log)
    foreign = tmp_path / "foreign.arrows"
    with pa.OSFile(str(foreign), "wb") as f, pa.ipc.new_stream(f, pa.schema([("a", pa.int64())])) as w:
        w.write_batch(pa.RecordBatch.from_arrays([pa.array([1, 2])], names=["a"]))
    with pytest.raises(LogFileError, match="not a smric journal .no 'smric' metadata."):
        recover(foreign)
    with pytest.raises(LogFileError, match="no such file"):
        recover(tmp_path / "missing.arrows")
    with pytest.raises(LogFileError, match="exists already"):
        recover(crashed)  # crashed.parquet was written by the first recover


@pytest.fixture
def cli(monkeypatch: pytest.MonkeyPatch) -> Any:
    """The smric group with ``recover`` registered as the lead will register it."""
    monkeypatch.setitem(main.COMMANDS, "recover", "smric_cli.cli.recover:recover")
    monkeypatch.setitem(main.SUMMARIES, "recover", "Turn a crashed run's journal into a Parquet run log.")
    return main.cli


def test_cli_recovers_and_says_what(tmp_path: Path, cli: Any) -> None:
    crashed = journal_of_batches(tmp_path, batches=2, rows_per=100)
    crashed.write_bytes(crashed.read_bytes()[:-10])
    out = tmp_path / "o.parquet"
    res = CliRunner().invoke(cli, ["recover", str(crashed), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert f"recovered 100 rows in 1 complete batch up to t = 99 s -> {out}" in res.output
    assert "dropped the end of the journal: the last batch is truncated" in res.output
    assert pq.read_table(out).num_rows == 100


def test_cli_on_a_file_that_is_not_a_journal(tmp_path: Path, cli: Any) -> None:
    bad = tmp_path / "notes.txt"
    bad.write_text("hello")
    res = CliRunner().invoke(cli, ["recover", str(bad)])
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == [f"smric: error: {bad}: not a smric journal: not an Arrow IPC "
                                               "stream (wrong first bytes)"]
    assert "Traceback" not in res.output and not isinstance(res.exception, LogFileError)


def test_cli_help(cli: Any) -> None:
    res = CliRunner().invoke(cli, ["recover", "--help"])
    assert res.exit_code == 0 and "JOURNAL" in res.output and "--out" in res.output


def test_command_module_imports_no_arrow() -> None:
    """``smric recover --help`` stays fast: pyarrow is imported only when a journal is read."""
    code = "import sys, smric_cli.cli.recover; print('pyarrow' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=TIMEOUT)
    assert out.stdout.strip() == "False", out.stderr
