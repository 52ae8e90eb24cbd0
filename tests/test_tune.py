"""``smric tune``: the search space, the refusals, determinism, resume bit for bit, and the executors'
equality (serial = two local worker processes = a Dask LocalCluster with two worker processes)."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from smric_cli.cli.main import cli
from smric_cli.config import apply_overrides, load_config
from smric_cli.executor import Executor, ProcessExecutor, SerialExecutor, chunks
from smric_cli.tune.run import Interrupted, Tuner, load_state
from smric_cli.tune.space import Parameter, parse_space
from smric_cli.tune.toml import to_toml

#: A tuning run small enough for CI: the example, 5 s (judged from 4 s), 2 + 2 + 3 plants, 2 generations of 4.
SMALL = ["sim.duration=5.0", "tune.budget=8", "tune.popsize=4", "tune.restarts=0", "tune.validate_every=1",
         'tune.seeds.training="0:2"', 'tune.seeds.validation="100:102"', 'tune.seeds.test="200:203"']


def small_cfg() -> dict[str, Any]:
    cfg, _ = load_config("example")
    return apply_overrides(cfg, SMALL)


def tuner(out: Path, ex: Executor, n_tasks: int = 4, seed: int = 3) -> Tuner:
    from smric_cli.cli.tune import prepare

    cfg = small_cfg()
    settings, space = prepare(cfg, None, None)
    return Tuner(cfg=cfg, space=space, settings=settings, seed=seed, out=out, executor=ex, n_tasks=n_tasks)


def fingerprint(t: Tuner) -> list[tuple[Any, ...]]:
    """The history without the wall times: what must be equal bit for bit."""
    keys = [k for k in t.state.history[0] if k != "wall_s"]
    return [tuple(r[k] for k in keys) for r in t.state.history]


# ------------------------------------------------------------------------------ the space

def test_parameter_scales_round_trip_and_hit_the_bounds() -> None:
    lin = Parameter("a", -2.0, 6.0, False)
    log = Parameter("b", 0.01, 100.0, True)
    assert lin.decode(0.0) == -2.0 and lin.decode(1.0) == 6.0 and lin.decode(0.25) == 0.0
    assert log.decode(0.5) == pytest.approx(1.0, rel=1e-12)  # the geometric middle
    assert log.decode(0.0) == pytest.approx(0.01) and log.decode(1.0) == pytest.approx(100.0)
    for p in (lin, log):
        for z in (0.0, 0.3, 0.77, 1.0):
            assert p.encode(p.decode(z)) == pytest.approx(z, abs=1e-12)
    assert lin.decode(1.7) == 6.0 and log.encode(1e9) == 1.0  # clipped into the box


def test_space_keys_and_apply() -> None:
    s = parse_space({"c1": {"low": 1, "high": 2}, "options.phi": {"fixed": 0.1},
                     "sensor.tau_d": {"low": 0.01, "high": 0.1, "scale": "log"}}, "ric-ismc")
    assert s.names == ("c1", "sensor.tau_d")
    cfg = s.apply({"plant": {"name": "example"}}, {"c1": 1.5, "sensor.tau_d": 0.02})
    assert cfg["controllers"]["ric-ismc"]["gains"]["c1"] == 1.5
    assert cfg["controllers"]["ric-ismc"]["options"]["phi"] == 0.1
    assert cfg["sensor"]["tau_d"] == 0.02 and cfg["controller"]["name"] == "ric-ismc"


# ------------------------------------------------------------------------------ refusals

@pytest.mark.parametrize("sets, key", [
    (["tune.space.c1={low = 3.0, high = 1.0}"], "tune.space.c1"),
    (["tune.space.c1={low = 3.0, high = 3.0}"], "tune.space.c1"),
    (["tune.space.nosuch={low = 1.0, high = 2.0}"], "tune.space.nosuch"),
    (['tune.seeds.validation="5:120"'], "tune.seeds.validation"),
    (['tune.seeds.test="0:1"'], "tune.seeds.test"),
    (["tune.space.c1={low = -1.0, high = 2.0, scale = 'log'}"], "tune.space.c1"),
    (["tune.cma.nosuchoption=1"], "tune.cma.nosuchoption"),
    (["tune.duration=4.0"], "tune.duration"),   # not after the criterion's warm-up (onset 4 s)
    (["tune.duration=21.0"], "tune.duration"),  # longer than sim.duration (20 s)
    (["tune.duration=0.0"], "tune.duration"),
])
def test_bad_input_is_refused_before_any_work_naming_the_key(tmp_path: Path, sets: list[str], key: str) -> None:
    args = ["tune", "--config", "example", "--out", str(tmp_path / "r")] + [a for s in sets for a in ("--set", s)]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2, r.output
    line = r.output.strip().splitlines()[-1]
    assert line.startswith("smric: error:") and key in line, line
    assert not (tmp_path / "r").exists()  # nothing was started


def test_onset_beyond_the_horizon_is_refused(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["tune", "--config", "example", "--set", "sim.duration=2.0", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "tune.criterion.onset" in r.output


def test_zero_budget_is_refused(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["tune", "--config", "example", "--budget", "0", "--out", str(tmp_path / "r")])
    assert r.exit_code == 2 and "--budget" in r.output


def test_config_without_tune_table_is_refused(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["tune", "--config", "example-ref8", "--out", str(tmp_path / "r")])
    assert r.exit_code == 2 and "[tune]" in r.output


# ------------------------------------------------------------------------------ the run

def test_cli_run_writes_history_best_and_report_and_best_runs_unchanged(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["tune", "--config", "example", "--seed", "1", "--out", str(out), "--quiet"]
    for s in SMALL:
        args += ["--set", s]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    import pyarrow.parquet as pq

    hist = pq.read_table(out / "history.parquet").to_pylist()
    train = [h for h in hist if h["kind"] == "training"]
    assert len(train) == 8 and {h["generation"] for h in train} == {0, 1}
    assert all(1.0 <= h["p_c1"] <= 20.0 for h in train)  # inside the box
    assert {"objective", "pass", "margin_rms_y1", "fail_rms_y2", "wall_s", "restart"} <= set(hist[0])
    best = tomllib.loads((out / "best.toml").read_text())
    assert best["controller"]["name"] == "ric-ismc"
    text = (out / "report.md").read_text()
    assert "Clopper-Pearson" in text and (out / "convergence.png").stat().st_size > 1000
    # the chosen design runs unchanged through smric sim
    r = CliRunner().invoke(cli, ["sim", "--config", str(out / "best.toml"), "--set", "sim.duration=0.5",
                                 "--out", str(tmp_path / "sim")])
    assert r.exit_code == 0, r.output
    # the best design is the best validation point, and its gain is what the history says
    chosen = min((h for h in hist if h["kind"] == "validation"), key=lambda h: h["objective"])
    assert best["controllers"]["ric-ismc"]["gains"]["c1"] == chosen["p_c1"]
    # a second run into the same folder is refused (use --resume)
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2 and "--resume" in r.output


def test_deterministic_for_a_seed_and_different_for_another(tmp_path: Path) -> None:
    a = tuner(tmp_path / "a", SerialExecutor())
    a.start(False)
    a.run()
    b = tuner(tmp_path / "b", SerialExecutor(), n_tasks=1)  # another task split: the same bits
    b.start(False)
    b.run()
    assert fingerprint(a) == fingerprint(b)
    c = tuner(tmp_path / "c", SerialExecutor(), seed=4)
    c.start(False)
    c.run()
    assert fingerprint(a) != fingerprint(c)


def test_the_first_candidate_is_the_start_design_even_at_the_edge_of_the_box(tmp_path: Path) -> None:
    """pycma's ``inject`` takes a genotype: the start design, injected through the bound transform's
    inverse, is the first generation's first candidate (to 1e-12) even with a gain near a bound, and pycma
    does not warn about an orphaned injection (the phenotype injected as it was came back moved)."""
    import warnings

    import cma
    from smric_cli.cli.tune import prepare

    cfg = small_cfg()
    law = cfg["tune"].get("controller", cfg["controller"]["name"])
    cfg = apply_overrides(cfg, [f"controllers.{law}.gains.c1={20.0 ** 0.995}"])  # c1 in [1, 20], log: z = 0.995
    settings, space = prepare(cfg, None, None)
    t = Tuner(cfg=cfg, space=space, settings=settings, seed=3, out=tmp_path, executor=SerialExecutor(), n_tasks=1)
    start = space.read(cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("error", cma.evolution_strategy.InjectionWarning)
        t.start(False)
        t.run()
    first = t.state.history[0]
    for k, v in start.items():
        assert first[f"p_{k}"] == pytest.approx(v, rel=1e-12), k


def test_training_horizon_runs_the_training_plants_only_that_long(tmp_path: Path) -> None:
    """tune.duration: each training row is the candidate judged on the shorter horizon; validation, test
    and the chosen design keep the config's whole duration."""
    from smric_cli.studies.criterion import evaluate
    from smric_cli.tune.objective import score

    t = tuner(tmp_path / "h", SerialExecutor())
    t.settings = dataclasses.replace(t.settings, duration=4.5)
    t.start(False)
    t.run()
    first = t.state.history[0]
    assert first["kind"] == "training" and first["candidate"] == 0
    start = t.space.apply(t.cfg, t.space.decode(t.space.encode(t.space.read(t.cfg))))
    short = apply_overrides(start, ["sim.duration=4.5"])
    crit, w = t.settings.criterion, t.settings.weights
    j_short = score(evaluate(short, t.settings.seeds["training"], crit, "tune"), w, 0.0).objective
    j_full = score(evaluate(start, t.settings.seeds["training"], crit, "tune"), w, 0.0).objective
    assert first["objective"] == pytest.approx(j_short, rel=1e-12) and j_short != pytest.approx(j_full, rel=1e-6)
    assert t.best_config()["sim"]["duration"] == 5.0
    assert t.state.test["best"].evaluation.rms.shape[0] == len(t.settings.seeds["test"])


class _Interrupting(SerialExecutor):
    """Raises KeyboardInterrupt (as Ctrl-C does) before the ``after``-th task."""

    def __init__(self, after: int) -> None:
        self.after = after
        self.count = 0

    def imap(self, fn, tasks):  # type: ignore[no-untyped-def]
        for i, t in enumerate(tasks):
            if self.count == self.after:
                self.count += 1
                raise KeyboardInterrupt
            self.count += 1
            yield i, fn(t)


def test_ctrl_c_keeps_the_finished_candidates_and_resume_continues_bit_for_bit(tmp_path: Path) -> None:
    ref = tuner(tmp_path / "ref", SerialExecutor())
    ref.start(False)
    ref.run()
    out = tmp_path / "cut"
    t = tuner(out, _Interrupting(after=6))  # generation 0: 4 tasks + 1 validation; then 1 of generation 1
    t.start(False)
    with pytest.raises(Interrupted) as exc:
        t.run()
    assert exc.value.generation == 1 and exc.value.done == 1
    assert (out / "pending.pkl").is_file()
    r = tuner(out, SerialExecutor())
    r.start(resume=True)
    assert r.state.generation == 1
    r.run()
    assert fingerprint(r) == fingerprint(ref)
    assert r.state.best["z"] == ref.state.best["z"]
    assert not (out / "pending.pkl").exists()


def test_cli_ctrl_c_exits_130_and_resume_refuses_another_config(tmp_path: Path, monkeypatch) -> None:
    import smric_cli.tune.run as run

    calls = {"n": 0}
    real = run.run_task

    def interrupting(task):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(run, "run_task", interrupting)
    out = tmp_path / "r"
    args = ["tune", "--config", "example", "--out", str(out), "--quiet"] + [a for s in SMALL for a in ("--set", s)]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 130, r.output
    assert "--resume" in r.output and (out / "pending.pkl").is_file()
    monkeypatch.setattr(run, "run_task", real)
    r = CliRunner().invoke(cli, ["tune", "--config", "example", "--resume", str(out), "--quiet"]
                           + [a for s in SMALL for a in ("--set", s)] + ["--set", "tune.popsize=6"])
    assert r.exit_code == 2 and "--resume" in r.output  # another popsize: another run
    r = CliRunner().invoke(cli, ["tune", "--config", "example", "--resume", str(out), "--quiet"]
                           + [a for s in SMALL for a in ("--set", s)])
    assert r.exit_code == 0, r.output
    assert load_state(out, load_state(out, _fp(out)).fingerprint).done


def _fp(out: Path) -> str:
    import pickle

    with open(out / "state.pkl", "rb") as f:
        return pickle.load(f).fingerprint


def test_random_baseline_uses_the_same_budget_and_plants(tmp_path: Path) -> None:
    from smric_cli.cli.tune import prepare

    cfg = apply_overrides(small_cfg(), ['tune.optimizer="random"'])
    settings, space = prepare(cfg, None, None)
    t = Tuner(cfg=cfg, space=space, settings=settings, seed=3, out=tmp_path, executor=SerialExecutor(), n_tasks=4)
    t.start(False)
    t.run()
    train = [h for h in t.state.history if h["kind"] == "training"]
    assert len(train) == 8 and {h["plants"] for h in train} == {2}


# ------------------------------------------------------------------------------ executors

def test_chunks_cover_in_order() -> None:
    assert chunks(list(range(7)), 3) == [[0, 1, 2], [3, 4], [5, 6]]
    assert chunks([1], 4) == [[1]]


@pytest.mark.slow  # spawns worker processes that compile (or load) the example's loops in their own caches
def test_serial_equals_two_workers_equals_dask_local_cluster(tmp_path: Path) -> None:
    """The same tuning run, bit for bit, serially, on two local processes and on a Dask LocalCluster."""
    from distributed import Client, LocalCluster

    from smric_cli.executor import DaskExecutor

    serial = tuner(tmp_path / "serial", SerialExecutor())
    serial.start(False)
    serial.run()
    with ProcessExecutor(2) as ex:
        local = tuner(tmp_path / "local", ex)
        local.start(False)
        local.run()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        dask = tuner(tmp_path / "dask", DaskExecutor(client=client))
        dask.start(False)
        dask.run()
    assert fingerprint(serial) == fingerprint(local) == fingerprint(dask)
    for which in ("best", "start"):
        a, b, c = (t.state.test[which] for t in (serial, local, dask))
        assert a.objective == b.objective == c.objective
        assert np.array_equal(a.evaluation.rms, c.evaluation.rms, equal_nan=True)


def test_a_generation_as_lanes_of_one_batch_equals_one_evaluation_per_candidate() -> None:
    """evaluate_many (a task's candidates x plants in one batch per ballast sign) gives each candidate the
    bits evaluate gives it alone, on the CE 150 with its alternating ballast and a tuned sensor key."""
    from smric_cli.cli.tune import prepare
    from smric_cli.studies.criterion import evaluate, evaluate_many

    cfg = apply_overrides(load_config("ce150")[0], ["sim.duration=6.0"])
    settings, space = prepare(cfg, None, None)
    assert "sensor.tau_d" in space.names and settings.criterion.alternate
    rng = np.random.default_rng(5)
    cfgs = [space.apply(cfg, space.decode(rng.uniform(0.0, 1.0, space.dim))) for _ in range(3)]
    seeds = (10000, 10001, 10002, 10005, 10006)
    many = evaluate_many(cfgs, seeds, settings.criterion, "tune")
    for c, got in zip(cfgs, many):
        alone = evaluate(c, seeds, settings.criterion, "tune")
        assert got.seeds == alone.seeds
        for name in ("params", "finite", "stop", "sat", "rms", "tv"):
            assert np.array_equal(getattr(got, name), getattr(alone, name), equal_nan=True), name


# ------------------------------------------------------------------------------ TOML

def test_toml_writer_round_trips_the_shipped_configs() -> None:
    for name in ("ce150", "example", "ce150-printed"):
        cfg, _ = load_config(name)
        assert tomllib.loads(to_toml(cfg, "a header\nsecond line")) == cfg
    odd = {"a": {"b.c": 1.0, "x": [1, 2.5, {"t": "s"}], "nan": math.inf, "e": {}}}
    assert tomllib.loads(to_toml(odd)) == odd
