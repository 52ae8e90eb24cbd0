"""``smric bench loop`` runs every part and reports the figures (a smoke test, not a timing test)."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from smric_cli.cli.benchloop import loop
from smric_cli.kernels import HAVE_NUMBA

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="the loop ticks the compiled module")


def test_bench_loop_json() -> None:
    res = CliRunner().invoke(loop, ["--rate", "500", "--duration", "0.2", "--no-rt", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    for part in ("bare", "cycle"):
        assert out[part]["ticks"] > 50 and out[part]["lateness_us"]["p99"] >= 0
    assert out["cycle"]["rows_lost"] == 0 and out["cycle"]["stop"] == "end"
    assert out["update"]["update_us"]["p50"] > 0
    assert "installed" in out["cyclictest"]


def test_bench_loop_bad_rate() -> None:
    res = CliRunner().invoke(loop, ["--rate", "0"])
    assert res.exit_code != 0
