"""The benchmark workload reproduces the C reference; `smric bench sim` runs and prints JSON."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner

from smric_cli.bench import simbench
from smric_cli.cli.bench import bench
from smric_cli.sim.engine import simulate_continuous

README_RK4 = (0.28573681433546433, -1.0317363355662474, -1.2130987806917157, 2.05925917147158,
              5.578698866249824, -12.791270997378488)


def test_reference_workload_final_state_matches_readme() -> None:
    plant, law, scenario = simbench.workload()
    final = simulate_continuous(plant, law, scenario)
    np.testing.assert_allclose(final, README_RK4, rtol=0, atol=1e-6)
    assert simbench.REFERENCE_FINAL_RK4 == README_RK4


def test_reference_source_is_found() -> None:
    src = simbench.find_reference()
    assert src is not None and src.name == "reference_loop.c"


def test_bench_sim_cli_json_small(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # builds the reference into a fresh cache
    result = CliRunner().invoke(bench, ["sim", "--steps", "500", "--repeats", "1", "--batch", "5",
                                        "--batch-duration", "0.01", "--no-whole-sim", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["ours"]["n_steps"] == 500 and data["ours"]["per_step_us"] > 0
    assert data["batch"]["n_plants"] == 5 and data["batch"]["plant_steps_per_s"] > 0
    assert data["sines"]["libm_ns"] > 0 and data["sines"]["libmvec_ns"] > 0
    if data["batch"]["vector_math"]:  # the exact path is timed beside the vector one
        assert data["batch_libm"]["vector_math"] is False
    if "skipped" not in data["c"]:
        assert data["max_diff_vs_c"] <= 1e-6
        assert list((tmp_path / "smric" / "bench").glob("*/reference_loop"))


def test_bench_sim_cli_text_small() -> None:
    result = CliRunner().invoke(bench, ["sim", "--steps", "200", "--repeats", "1", "--batch", "0",
                                        "--no-whole-sim"])
    assert result.exit_code == 0, result.output
    assert "us/step" in result.output
