"""The CE 150 azimuth limit (``smric study ce150 limit``): the adjoint gradient, the optimiser against simple
commands, the step, the preview, the obvious monotonicities, the transitions read from the config, the CLI.

Small windows and coarse steps where the property does not need the study's (seconds, not minutes).
"""

from __future__ import annotations

import copy
import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as hs

from smric_cli.cli.main import cli
from smric_cli.config import build_run
from smric_cli.errors import ConfigError
from smric_cli.studies import ce150 as st
from smric_cli.studies import ce150_limit as lm
from smric_cli.studies.criterion import plant_params

CFG = st.study_config("ce150")[0]
RUN = build_run(CFG, "test")
NAMES = tuple(RUN.plant.params)
NOMINAL = {k: float(v) for k, v in RUN.plant.params.items()}
#: A few of the bar's plants (20095: among the slowest tails of the validation plants).
PLANTS = [dict(zip(NAMES, map(float, row))) for row in plant_params(RUN, (20095, 20001, 3, 4, 5, 6), CFG)]


def _first(window: float = 2.5, preview: float = 0.0, step: float = 0.002) -> lm.Transition:
    return lm.transitions(CFG, preview=preview, window=window, step=step)[0][0]


def test_transitions_follow_the_config() -> None:
    """Starts, levels, windows, elevation and ballast from the shipped config's reference and disturbance."""
    trs, duration, onset = lm.transitions(CFG)
    assert (duration, onset) == (60.0, 5.0)
    assert [t.start for t in trs] == [16.0, 31.0, 46.0]
    assert [(t.a, t.b) for t in trs] == [(0.5, -0.5), (-0.5, 0.5), (0.5, -0.5)]
    assert [t.t1 for t in trs] == [20.0, 35.0, 50.0] and all(t.t0 == t.start for t in trs)
    assert [t.w_g for t in trs] == [0.0, 0.2, 0.2] and all(t.alternate for t in trs)
    assert all(t.sin_theta == pytest.approx(math.sin(math.radians(80))) for t in trs)
    assert all(t.rise == 1.5 for t in trs)
    # another reference: period 20, rise 1, start 2 (transitions at 2, 12, ..., 52); a window longer than
    # the gap ends at the next window's start (the preview before it)
    cfg = copy.deepcopy(CFG)
    cfg["reference"]["psi"] = {"type": "smooth_square", "low": -0.3, "high": 0.2, "period": 20.0, "rise": 1.0,
                               "start": 2.0, "initial": 0.0}
    trs, _, _ = lm.transitions(cfg, preview=0.5, window=12.0)
    assert [t.start for t in trs] == [12.0, 22.0, 32.0, 42.0, 52.0]
    assert [t.t0 for t in trs] == [11.5, 21.5, 31.5, 41.5, 51.5]
    assert [t.t1 for t in trs] == [21.5, 31.5, 41.5, 51.5, 60.0]
    assert (trs[0].a, trs[0].b, trs[1].a, trs[1].b) == (0.2, -0.3, -0.3, 0.2)
    cfg["reference"]["psi"] = 0.3
    with pytest.raises(ConfigError, match="reference.psi"):
        lm.transitions(cfg)
    short = copy.deepcopy(CFG)
    short["sim"]["duration"] = 5.0
    with pytest.raises(ConfigError, match="sim.duration"):
        lm.transitions(short)
    short["sim"]["duration"] = 40.0
    assert [t.start for t in lm.transitions(short)[0]] == [16.0, 31.0]


def test_ballast_is_reversed_on_odd_seeds() -> None:
    """After 30 s the odd plants run -20 %: their reaction torque, hence their hover, differs."""
    tr = lm.transitions(CFG, window=0.5, step=0.005)[0][1]
    up, down = lm.problem(NOMINAL, tr, 0.005, 1.0), lm.problem(NOMINAL, tr, 0.005, -1.0)
    assert up.args[9] > down.args[9] > 0  # tau_r
    even = lm.plant_bound((2, NOMINAL, (tr,), 0.005, 60.0, 5.0))
    odd = lm.plant_bound((3, NOMINAL, (tr,), 0.005, 60.0, 5.0))
    assert odd.E[0] == lm.transition_bound(down).E and even.E[0] == lm.transition_bound(up).E
    assert odd.E != even.E


@settings(max_examples=25)
@given(seed=hs.integers(0, 2 ** 32 - 1), which=hs.integers(0, len(PLANTS) - 1), preview=hs.sampled_from([0.0, 0.3]))
def test_adjoint_gradient_equals_central_differences(seed: int, which: int, preview: float) -> None:
    """dJ/du by the adjoint sweep against central differences, along random directions and per component,
    at random commands on random plants (the onset inside the window: the weights' zeros are exercised)."""
    rng = np.random.default_rng(seed)
    tr = replace(_first(window=0.6, preview=preview, step=0.005), onset=16.0 - preview / 2)
    pb = lm.problem(PLANTS[which], tr, 0.005, 1.0)
    u = rng.uniform(-1.0, 1.0, pb.n)
    J, g = lm.cost_grad(u, *pb.args)
    assert J == pytest.approx(pb.cost(u), rel=0, abs=0)
    eps = 1e-6
    for _ in range(3):
        d = rng.standard_normal(pb.n)
        fd = (pb.cost(u + eps * d) - pb.cost(u - eps * d)) / (2 * eps)
        assert float(g @ d) == pytest.approx(fd, rel=1e-5, abs=1e-12 * max(1.0, abs(fd)))
    for k in rng.choice(pb.n, 4, replace=False):
        d = np.zeros(pb.n)
        d[k] = eps
        fd = (pb.cost(u + d) - pb.cost(u - d)) / (2 * eps)
        assert g[k] == pytest.approx(fd, rel=1e-4, abs=1e-12)


@pytest.mark.parametrize("plant", [NOMINAL, PLANTS[0]], ids=["nominal", "20095"])
def test_optimum_is_not_above_the_simple_feasible_commands(plant: dict) -> None:
    """The estimate is a cost the optimiser reached with a feasible command, at most the hover's and the
    clipped bang-bang's (its starts), and no start's result is below it."""
    pb = lm.problem(plant, _first(), 0.002, 1.0)
    res = lm.transition_bound(pb)
    assert np.all(np.abs(res.command) <= 1.0) and pb.cost(res.command) == res.E
    hover = pb.cost(np.full(pb.n, pb.hover))
    bang = pb.cost(np.clip(pb.start("bang", -1.0), -1.0, 1.0))
    assert res.E_feasible == (hover, bang)
    assert 0.0 < res.E <= min(res.E_starts) and res.E < min(hover, bang)
    assert res.E < 0.05 * hover  # it moved: the hover start alone is the whole error of standing still


def test_halving_the_step_changes_E_by_less_than_a_per_cent() -> None:
    tr = _first(window=2.5)
    E = [lm.transition_bound(lm.problem(NOMINAL, tr, h, 1.0)).E for h in (0.002, 0.001)]
    assert abs(E[0] / E[1] - 1.0) < 0.01


def _rms_deg(plant: dict, preview: float, step: float = 0.005, window: float = 2.5) -> float:
    trs, duration, onset = lm.transitions(CFG, preview=preview, window=window, step=step)
    return math.degrees(lm.plant_bound((0, plant, trs, step, duration, onset)).rms)


def test_a_preview_of_half_a_second_leaves_almost_nothing_on_the_nominal_plant() -> None:
    """Without preview the nominal plant cannot follow (0.37 deg); with 0.5 s it nearly can.  The estimate
    with preview is ~1e-8 rad^2 s per transition (the optimiser crawls near a zero least cost), so the
    bound is checked at 2e-3 deg, not 1e-3."""
    none = _rms_deg(NOMINAL, 0.0)
    half = _rms_deg(NOMINAL, 0.5)
    assert 0.3 < none < 0.45
    assert 0.0 <= half < 2e-3 and half < none / 100


def test_a_slower_or_weaker_tail_does_not_lower_the_bound() -> None:
    tr = _first(window=2.5, step=0.005)
    E = lambda **kw: lm.transition_bound(lm.problem({**NOMINAL, **kw}, tr, 0.005, 1.0)).E  # noqa: E731
    by_T2 = [E(T2=T2) for T2 in (0.2, 0.25, 0.3, 0.35)]
    by_b2 = [E(b2=NOMINAL["b2"] * f) for f in (1.0, 0.85, 0.7)]
    assert all(a < b for a, b in zip(by_T2, by_T2[1:])), by_T2
    assert all(a < b for a, b in zip(by_b2, by_b2[1:])), by_b2


def test_the_limit_is_the_bars_and_the_rows_are_per_plant() -> None:
    cfg = copy.deepcopy(CFG)
    res = lm.limit(cfg, (20095, 20001), step=0.005, window=1.0)
    assert res.limit == st.bar_criterion(cfg).rms_max["psi"] == pytest.approx(math.radians(1.5))
    rows = res.rows()
    assert [r["seed"] for r in rows] == [20095, 20001] and rows[0]["T2"] == PLANTS[0]["T2"]
    assert rows[0]["rms_bound"] == pytest.approx(math.sqrt(sum(rows[0][f"E_{t}"] for t in (16, 31, 46)) / 55.0))
    cfg.setdefault("tune", {})["criterion"] = {"rms_max": {"theta": 0.05, "psi": float(res.rms.min()) / 2}}
    low = lm.limit(cfg, (20095, 20001), step=0.005, window=1.0)
    assert low.n_fail == 2 and np.array_equal(low.rms, res.rms)
    assert "| 2 | **2** |" in lm.limit_markdown(low)


@pytest.mark.parametrize("args, option", [(["--step", "0"], "--step"), (["--step", "-0.002"], "--step"),
                                          (["--step", "nan"], "--step"), (["--step", "1e-12"], "--step"),
                                          (["--window", "0"], "--window"),
                                          (["--window", "-1"], "--window"), (["--preview", "-0.1"], "--preview"),
                                          (["--preview", "14"], "--preview"), (["--per-plant", "x.txt"], "--per-plant"),
                                          (["--seeds", "3:1"], "--seeds")])
def test_cli_refuses_bad_input_in_one_line(args: list[str], option: str) -> None:
    r = CliRunner().invoke(cli, ["study", "ce150", "limit", "--seeds", "2", *args])
    assert r.exit_code == 2, r.output
    assert option in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1, r.output


def test_cli_table_rows_and_the_same_numbers_on_workers(tmp_path) -> None:
    base = ["study", "ce150", "limit", "--seeds", "20094:20096", "--step", "0.005", "--window", "1"]
    r = CliRunner().invoke(cli, [*base, "--per-plant", str(tmp_path / "a.csv"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    assert "| plants | bound ≥ 1.5° |" in r.output and "| 20095 |" in r.output
    w = CliRunner().invoke(cli, [*base, "--workers", "2", "--per-plant", str(tmp_path / "b.csv")])
    assert w.exit_code == 0, w.output
    table = lambda out: out[out.index("Azimuth bound"):out.rindex("|") + 1]  # noqa: E731
    assert table(w.output) == table(r.output)
    rows = list(csv.DictReader(open(tmp_path / "a.csv")))
    assert rows == list(csv.DictReader(open(tmp_path / "b.csv")))
    assert [r_["seed"] for r_ in rows] == ["20094", "20095"]
    assert {"T2", "b2", "I_psi", "E_16", "E_31", "E_46", "rms_bound", "fails"} <= set(rows[0])
    nums = json.loads((tmp_path / "o" / "limit.json").read_text())
    assert nums["plants"] == 2 and nums["transitions"] == [16.0, 31.0, 46.0]
    assert (tmp_path / "o" / "limit.md").read_text().startswith("Azimuth bound (no preview")
