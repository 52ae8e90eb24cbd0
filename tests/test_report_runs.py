"""``smric report`` of a real-time run: loop timing, the lateness histogram, how it stopped, the RT settings."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from smric_cli.cli.main import cli


def test_report_of_a_run_has_loop_timing_stop_reason_and_rt_settings(tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(cli, ["run", "--plant", "example", "--controller", "ric-ismc", "--duration", "1",
                              "--speed", "max", "--out", str(tmp_path / "run"), "--no-status"])
    assert res.exit_code == 0, res.output
    log = next((tmp_path / "run").glob("*.parquet"))
    res = runner.invoke(cli, ["report", str(log), "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    md = (tmp_path / "rep" / "report.md").read_text()
    for words in ("loop lateness_p99", "loop overruns", "| stop | end (exit 0)", "safe output written",
                  "| rt settings |", "gc: on"):
        assert words in md, words
    assert (tmp_path / "rep" / "lateness.png").stat().st_size > 1000
    # a simulation has no wall clock: no lateness plot, no run rows
    res = runner.invoke(cli, ["sim", "--duration", "1", "--out", str(tmp_path / "sim"), "--no-report"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(cli, ["report", str(tmp_path / "sim" / "ric-ismc.parquet"), "--out", str(tmp_path / "rs")])
    assert res.exit_code == 0 and not (tmp_path / "rs" / "lateness.png").exists()
    assert "| stop |" not in (tmp_path / "rs" / "report.md").read_text()


def test_report_tables_carry_units(tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(cli, ["sim", "--config", "ce150", "--duration", "6", "--out", str(tmp_path), "--no-report"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(cli, ["report", str(tmp_path / "smric.parquet"), "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    md = (tmp_path / "rep" / "report.md").read_text()
    for row in ("| theta IAE [rad*s] |", "| theta RMS [rad] |", "| u1 chattering [MU/s] |", "| theta rise_time [s] |"):
        assert row in md, row
