"""``smric sim`` as a new user meets it: logs that re-run, refusals before work, the limit flag."""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from smric_cli.cli.main import cli


def run(*args: str) -> tuple[int, str]:
    res = CliRunner().invoke(cli, list(args))
    return res.exit_code, res.output


def same_log(a: Path, b: Path) -> None:
    """Every column equal bit for bit (NaN where NaN: offline lateness), and the same stored config."""
    import json

    import numpy as np

    ta, tb = pq.read_table(a), pq.read_table(b)
    assert ta.column_names == tb.column_names and ta.num_rows == tb.num_rows
    for name in ta.column_names:
        x = ta.column(name).to_numpy(zero_copy_only=False)
        y = tb.column(name).to_numpy(zero_copy_only=False)
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name
    meta = [json.loads(t.schema.metadata[b"smric"]) for t in (ta, tb)]
    assert meta[0]["config"] == meta[1]["config"]


def rerun_from_its_log(tmp_path: Path, name: str, *args: str) -> Path:
    """``smric sim *args`` into ``a/``, then ``smric sim --from`` its log ``name`` into ``b/``: the same log.

    Returns the re-run's log.
    """
    code, out = run("sim", *args, "--out", str(tmp_path / "a"), "--no-report")
    assert code == 0, out
    code, out = run("sim", "--from", str(tmp_path / "a" / name), "--out", str(tmp_path / "b"), "--no-report")
    assert code == 0, out
    same_log(tmp_path / "a" / name, tmp_path / "b" / name)
    return tmp_path / "b" / name


def test_from_a_log_reruns_the_scenario_bit_for_bit(tmp_path: Path) -> None:
    rerun_from_its_log(tmp_path, "ric-ismc.parquet", "--controller", "ric-ismc", "--duration", "5", "--gain",
                       "beta1=3", "--seed", "4",
                       "--set", "sensor={kind = 'encoders', counts_per_rev = 65536, noise = 1e-4}")


def test_a_ce150_log_reruns_bit_for_bit_and_stores_its_controller(tmp_path: Path) -> None:
    """The CE 150 (a plant with output limits, whose check loops over the outputs) under the shipped law with
    its reference preview: the stored config names the law, not the last output checked, and re-runs."""
    import json

    log = rerun_from_its_log(tmp_path, "smric.parquet", "--config", "ce150", "--duration", "3", "--monte-carlo", "0")
    meta = json.loads(pq.read_table(log).schema.metadata[b"smric"])
    assert meta["config"]["controller"]["name"] == "smric"
    assert list(meta["config"]["controllers"]) == ["smric"]
    assert meta["config"]["controllers"]["smric"]["gains"]["preview"] == 0.1


def test_from_a_monte_carlo_summary_reruns_it_bit_for_bit(tmp_path: Path) -> None:
    log = rerun_from_its_log(tmp_path, "ric-ismc-mc.parquet", "--monte-carlo", "8", "--uncertainty", "0.2",
                             "--seed", "5", "--duration", "1")
    assert pq.read_table(log).num_rows == 8


def test_non_integer_seed_names_the_flag(tmp_path: Path) -> None:
    code, out = run("sim", "--seed", "1.5", "--out", str(tmp_path), "--no-report")
    assert code == 2 and "--seed" in out and "1.5" in out and "Traceback" not in out  # click's usage line


def test_top_level_seed_seeds_the_sensor_noise(tmp_path: Path) -> None:
    """The config's top-level seed reaches what has no seed of its own (here the encoders' noise)."""
    cols = []
    for seed in ("1", "2", "1"):
        code, out = run("sim", "--duration", "0.5", "--set", f"seed={seed}",
                        "--set", "sensor={kind = 'encoders', counts_per_rev = 65536, noise = 1e-3}",
                        "--out", str(tmp_path / seed), "--no-report")
        assert code == 0, out
        cols.append(pq.read_table(tmp_path / seed / "ric-ismc.parquet").column("m_x1"))
    assert not cols[0].equals(cols[1]) and cols[0].equals(cols[2])


def test_seed_flag_changes_the_monte_carlo_plants(tmp_path: Path) -> None:
    outs = []
    for seed in ("1", "2"):
        code, out = run("sim", "--monte-carlo", "4", "--duration", "0.2", "--seed", seed, "--out",
                        str(tmp_path / seed), "--no-report")
        assert code == 0, out
        outs.append(pq.read_table(tmp_path / seed / "ric-ismc-mc.parquet").column("a1"))
    assert not outs[0].equals(outs[1])


@pytest.mark.parametrize("args, flag, words", [
    (("--uncertainty", "0.2"), "--uncertainty", "add --monte-carlo"),
    (("--compare", "ismc,ismc"), "--compare", "given twice"),
    (("--compare", "ismc,,ric-ismc"), "--compare", "empty controller name"),
    (("--set", "controllers.ric_ismc.gains.c1=2"), "ric_ismc", "unknown controller"),
    (("--set", "seed=1.5"), "--set seed", "must be a whole number"),
    (("--set", "sim.duration=1e7", "--set", "controller.period=1e-4"), "sim.duration", "GiB"),
    (("--set", "controllers.ismc.options.phi=0", "--controller", "ismc"), "phi", "must be > 0"),
    (("--set", "sim.duration=[1,"), "--set sim.duration", "malformed TOML"),
    (("--set", "disturbance.w1={type = 'sine'"), "--set disturbance.w1", "malformed TOML"),
])
def test_bad_input_is_one_line_before_any_work(tmp_path: Path, args: tuple[str, ...], flag: str, words: str) -> None:
    code, out = run("sim", *args, "--out", str(tmp_path / "o"), "--no-report")
    assert code == 2, out
    assert flag in out and words in out and "Traceback" not in out
    assert out.strip().count("\n") == 0, out
    assert not list((tmp_path).rglob("*.parquet"))


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere: a read-only folder does not stop it")
def test_unwritable_out_is_refused_before_simulating(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    code, out = run("sim", "--out", str(ro / "x"), "--no-report")
    assert code == 2 and "--out" in out and "cannot" in out


def test_out_that_is_a_file_is_refused_before_simulating(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("")
    code, out = run("sim", "--out", str(f / "sub"))
    assert code == 2 and "Traceback" not in out and "log:" not in out, out


def test_saturated_ticks_carry_the_limit_bit(tmp_path: Path) -> None:
    code, out = run("sim", "--controller", "ismc", "--duration", "1", "--set", "plant.x0=[1.0, -1.0, 0.0, 0.0]",
                    "--out", str(tmp_path), "--no-report")
    assert code == 0, out
    # the example's actuator never saturates by default: with no limit no tick is flagged
    fault = pq.read_table(tmp_path / "ismc.parquet").column("fault").to_numpy()
    assert not (fault.astype(int) & 8).any()
    from smric_cli.sim.engine import simulate
    from smric_cli.config import build_run, load_config
    from smric_cli.logs.parquet import write_run
    import dataclasses

    cfg, origin = load_config("example")
    cfg["sim"]["duration"] = 1.0
    r = build_run(cfg, origin, "ismc")
    plant = dataclasses.replace(r.plant, u_min=(-0.5, -0.5), u_max=(0.5, 0.5))
    resp = simulate(plant, r.law, dataclasses.replace(r.scenario, x0=r.scenario.x0 + 1.0))
    path = write_run(resp, tmp_path / "sat.parquet", r.config)
    fault = pq.read_table(path).column("fault").to_numpy().astype(int)
    clipped = (resp.u != resp.u_cmd).any(axis=1)
    assert clipped.any() and ((fault & 8) != 0).tolist() == clipped.tolist()


_IMPORTS = """
import sys
from smric_cli.cli.main import cli
try:
    cli(sys.argv[1:], prog_name="smric")
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
print("imported:", ",".join(sorted(m for m in ("matplotlib", "pyarrow.compute", "pandas", "polars",
                                               "matplotlib.pyplot") if m in sys.modules)), file=sys.stderr)
"""


def test_sim_imports_only_what_its_run_uses(tmp_path: Path) -> None:
    """`smric sim --no-report` imports no matplotlib; neither run imports pyarrow.compute, pandas, polars
    or pyplot (the report draws on Figure, reads columns with numpy).  A fresh interpreter each."""
    import subprocess
    import sys

    for extra, wanted in ((["--no-report"], ""), ([], "matplotlib")):
        res = subprocess.run([sys.executable, "-c", _IMPORTS, "sim", "--duration", "0.5", "--out",
                              str(tmp_path / str(len(extra))), *extra], capture_output=True, text=True,
                             timeout=600, env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
        assert res.returncode == 0, res.stderr
        assert f"imported: {wanted}\n" in res.stderr, res.stderr
