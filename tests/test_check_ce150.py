"""``smric check`` on the CE 150 run configs: the lag-aware and the printed design in Theorem 1's terms."""

from __future__ import annotations

from click.testing import CliRunner

from smric_cli.cli.main import cli


def check(*args: str) -> tuple[int, str]:
    res = CliRunner().invoke(cli, ["check", *args])
    return res.exit_code, res.output


def test_lag_aware_and_printed_designs_are_checked_from_their_gains() -> None:
    code, out = check("ce150", "--rho", "0")
    assert code == 0 and "gains of smric from configs/ce150.toml" in out and "result: all conditions hold" in out
    assert "phi_theta" in out  # the boundary layer named, with the note that Theorem 1 is about sgn
    # the paper's reaching rate beta = 10 asks eta2 >= 10 sqrt(2) = 14.1: the printed eta2 = 6 fails (45)
    code, out = check("ce150-printed", "--rho", "0", "--beta", "10")
    assert code == 1 and "FAILED" in out and "(45)" in out, out


def test_ndob_law_is_refused_with_a_reason() -> None:
    code, out = check("ce150", "--rho", "0", "--controller", "ndob-ismc")
    assert code == 2 and "nonlinear disturbance observer" in out and "Traceback" not in out
