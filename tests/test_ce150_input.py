"""CE 150 bad input: one line, exit 2, nothing run; and the prefiltered-step scenario."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from smric_cli.cli.main import cli
from smric_cli.signals import parse_signal


@pytest.mark.parametrize("sets, where, words", [
    (["reference.theta=2.5"], "reference.theta", "outside the safe range"),
    (["reference.psi={type = 'sine', amplitude = 3.0, omega = 1.0}"], "reference.psi", "outside the safe range"),
    (["sensor.counts_per_rev=0"], "sensor.counts_per_rev", "resolution > 0"),
    (["monte_carlo.uncertainty=1.0", "monte_carlo.n=4"], "monte_carlo.uncertainty", "[0, 1)"),
    (["plant.params.nope=1"], "plant.params", "unknown parameter 'nope'"),
    (["controllers.smric.gains.T_theta=0"], "T_theta", "must be > 0"),
])
def test_bad_input_is_one_line(tmp_path: Path, sets: list[str], where: str, words: str) -> None:
    args = ["sim", "--config", "ce150", "--duration", "1", "--out", str(tmp_path), "--no-report"]
    for s in sets:
        args += ["--set", s]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2, res.output
    assert where in res.output and words in res.output and "Traceback" not in res.output
    assert res.output.strip().count("\n") == 0 and not list(tmp_path.glob("*.parquet"))


def test_check_config_with_a_non_positive_inertia_is_refused(tmp_path: Path) -> None:
    """The CE 150 laws take a_n from the nominal model (no gain reaches it); a check table's a must be > 0."""
    src = Path(__file__).resolve().parents[1] / "configs" / "check-ce150-paper.toml"
    bad = tmp_path / "bad.toml"
    bad.write_text(src.read_text().replace("a = [4.37e-3, 4.14e-3]", "a = [0.0, 4.14e-3]"))
    res = CliRunner().invoke(cli, ["check", str(bad)])
    assert res.exit_code == 2 and "eta1.a" in res.output and "Traceback" not in res.output, res.output


def test_smooth_step_is_a_prefiltered_step_with_exact_derivatives() -> None:
    s = parse_signal({"type": "smooth_step", "time": 1.0, "value": 2.0, "rise": 1.0, "initial": 1.0}, "r")
    t = np.linspace(0.0, 3.0, 3001)
    assert s(np.array([0.0, 1.0, 1.5, 2.0, 3.0])).tolist() == [1.0, 1.0, 1.5, 2.0, 2.0]
    h = 1e-6
    np.testing.assert_allclose((s(t + h) - s(t - h)) / (2 * h), s(t, 1), atol=1e-6)
    np.testing.assert_allclose((s(t + h, 1) - s(t - h, 1)) / (2 * h), s(t, 2), atol=1e-4)


def test_prefiltered_step_scenario_runs(tmp_path: Path) -> None:
    res = CliRunner().invoke(cli, ["sim", "--config", "ce150-steps", "--duration", "4", "--out", str(tmp_path),
                                   "--no-report"])
    assert res.exit_code == 0, res.output
