"""The CE 150 study through the product (CI-sized): the exact criterion, the bar, per-plant rows, the
wind table, the Fig. 5/6 verdicts."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from smric_cli.cli.main import cli
from smric_cli.config import build_run
from smric_cli.errors import ConfigError
from smric_cli.sim.batch import simulate_batch
from smric_cli.studies import ce150 as st
from smric_cli.studies import ce150_steps as sx
from smric_cli.studies.criterion import Criterion, Evaluation, evaluate_many, plant_params, rate_interval

SEEDS = tuple(range(10))


def test_plants_are_one_per_seed_any_range() -> None:
    cfg, _ = st.study_config("ce150")
    run = build_run(cfg, "test")
    a = plant_params(run, range(5), cfg)
    b = plant_params(run, range(3), cfg)
    assert np.array_equal(a[:3], b)  # a prefix of the seeds is a prefix of the plants
    c = plant_params(run, (40000, 2), cfg)
    assert np.array_equal(c[1], a[2]) and not np.array_equal(c[0], a[0])
    assert st.parse_seeds("40000:40003,7:9") == (40000, 40001, 40002, 7, 8)
    assert st.parse_seeds("3") == (0, 1, 2)
    for bad in ("5:5", "x", "9:3", "0:4,2:3"):
        with pytest.raises(ConfigError):
            st.parse_seeds(bad)


def _ev(stop=0.0, sat=0.0, rms=(0.01, 0.01), finite=True) -> Evaluation:
    crit = Criterion(onset=5.0, sat_max=0.1, rms_max={"theta": 0.05, "psi": 0.02})
    return Evaluation(seeds=(0,), criterion=crit, outputs=("theta", "psi"), inputs=("u1", "u2", "u3"),
                      params=np.zeros((1, 1)), param_names=("a",), finite=np.array([finite]),
                      stop=np.array([stop]), sat=np.array([sat]), rms=np.array([rms]), tv=np.zeros((1, 3)))


def test_criterion_edges_and_margins() -> None:
    """Each criterion at its edge: a stop of one substep fails, 10 % saturation passes, RMS at the limit fails."""
    assert _ev().n_pass == 1
    assert _ev(stop=1.0).n_pass == 0 and _ev(stop=1.0).failures["stop"][0]
    assert _ev(sat=0.1).n_pass == 1 and _ev(sat=0.1001).n_pass == 0
    assert _ev(rms=(0.05, 0.01)).n_pass == 0 and _ev(rms=(0.0499, 0.01)).n_pass == 1
    assert _ev(rms=(0.01, 0.02)).failures["rms_psi"][0] and not _ev(rms=(0.01, 0.02)).failures["rms_theta"][0]
    assert _ev(finite=False, rms=(math.nan, math.nan)).n_pass == 0
    m = _ev(sat=0.05, rms=(0.04, 0.01)).margins()
    assert m["saturated"][0] == pytest.approx(0.5) and m["rms_theta"][0] == pytest.approx(0.2)
    assert m["rms_psi"][0] == pytest.approx(0.5)
    # the penalty grows as a margin shrinks, and is small for a comfortable pass
    pens = [_ev(rms=(r, 0.001)).penalty(0.05)[0] for r in (0.001, 0.03, 0.05, 0.08)]
    assert pens[0] < 1e-6 and pens[0] < pens[1] < pens[2] < pens[3]
    assert _ev(stop=3.0).penalty()[0] > 1.0 + _ev().penalty()[0]


def test_rate_interval_is_clopper_pearson() -> None:
    lo, hi = rate_interval(95, 100)
    assert lo == pytest.approx(0.8872, abs=1e-4) and hi == pytest.approx(0.9836, abs=1e-4)
    assert rate_interval(0, 10)[0] == 0.0 and rate_interval(10, 10)[1] == 1.0


def test_stop_is_judged_on_every_substep_from_t0_and_either_input_saturation() -> None:
    """A plant pushed into the stop during the first second (before the 5 s onset) counts; a touch
    between ticks counts (substeps); the saturation share is of ticks where u1 OR u2 is clipped."""
    cfg, _ = st.study_config("ce150-printed")
    cfg = st.with_wind(cfg, 0.0)
    cfg.setdefault("sim", {})["duration"] = 6.0
    run = build_run(cfg, "test")
    P = plant_params(run, (0, 1), cfg)
    res = simulate_batch(run.plant, run.law, run.scenario, P, onset=5.0, residual_from=5.0, sensor=run.sensor)
    resp = sx.trace(cfg, vector=P[0])
    first = sx.first_stop(resp)
    assert first is not None and first < 5.0  # the printed design hits a stop before the onset
    assert res.flag_ticks[0] > 0
    # the joint share: at least the larger single share, at most their sum, and what the trace says
    keep = resp.t >= 5.0
    joint = float(np.mean(np.any(np.abs(resp.u_cmd[keep][:, :2]) > 1.0, axis=1)))
    assert res.sat_any[0] == pytest.approx(joint, abs=1.5 / keep.sum())
    assert res.sat_frac[0].max() <= res.sat_any[0] <= res.sat_frac[0].sum()
    # a run stopped at 4 s never sees the onset's window, yet its stop contact counts
    short = replace(run.scenario, duration=4.0)
    r4 = simulate_batch(run.plant, run.law, short, P[:1], onset=5.0, residual_from=5.0, sensor=run.sensor)
    assert r4.flag_ticks[0] > 0


def test_rms_is_on_the_true_angles() -> None:
    cfg, _ = st.study_config("ce150")
    cfg.setdefault("sim", {})["duration"] = 8.0
    ev = st.bar(cfg, (3,))
    resp = sx.trace(cfg, vector=ev.params[0])
    keep = resp.t[:-1] >= st.ONSET  # the batch's left Riemann sum over ticks
    true = resp.x[:-1][keep][:, [0, 2]] - resp.ref[:-1][keep][:, :2]
    assert np.allclose(ev.rms[0], np.sqrt(np.mean(true ** 2, axis=0)), rtol=1e-6)


def test_a_preview_design_in_the_batch_matches_its_single_run_and_splits_from_others() -> None:
    """A law with a reference preview gets the batch's table with the reference ahead (its RMS equals the
    logged single run's); designs of different previews run as separate batches, each with its own bits."""
    base, _ = st.study_config("ce150", ["sim.duration=20.0", "controllers.smric.gains.tc_tail_ff=0.05"])
    pv = st.with_gains(base, "smric", {"preview": 0.15})
    ev = st.bar(pv, (3,))
    resp = sx.trace(pv, vector=ev.params[0])
    keep = resp.t[:-1] >= st.ONSET
    true = resp.x[:-1][keep][:, [0, 2]] - resp.ref[:-1][keep][:, :2]
    assert np.allclose(ev.rms[0], np.sqrt(np.mean(true ** 2, axis=0)), rtol=1e-6)
    cfgs = [pv, base, st.with_gains(base, "smric", {"preview": 0.1})]
    many = evaluate_many(cfgs, (10000, 10001), st.bar_criterion(base))
    for c, e in zip(cfgs, many):
        alone = st.bar(c, (10000, 10001))
        assert np.array_equal(e.rms, alone.rms) and np.array_equal(e.sat, alone.sat)
    assert not np.array_equal(many[0].rms, many[1].rms)
    run0, run1 = build_run(cfgs[0], "test"), build_run(cfgs[1], "test")
    with pytest.raises(ConfigError, match="preview"):
        simulate_batch(run0.plant, run0.law, run0.scenario, np.tile(ev.params, (2, 1)), onset=5.0,
                       sensor=run0.sensor, variants=[(run0.law, run0.sensor), (run1.law, run1.sensor)],
                       variant_of=np.array([0, 1]))


def test_shipped_design_on_ten_plants_and_per_plant_rows(tmp_path) -> None:
    cfg, _ = st.study_config("ce150")
    res = st.bar(cfg, SEEDS)
    # measured (ballast both signs, the exact criterion): see docs/ce150-design.md
    assert res.n_pass == 9
    assert not (res.stop > 0).any()
    out = tmp_path / "pp.csv"
    r = CliRunner().invoke(cli, ["study", "ce150", "bar", "--seeds", "0:10", "--per-plant", str(out)])
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader(out.open()))
    assert [int(x["seed"]) for x in rows] == list(SEEDS)
    assert sum(x["pass"] == "true" for x in rows) == res.n_pass
    for x in rows:  # the verdict is recomputable from the row
        ok = (float(x["stop"]) == 0 and float(x["saturated"]) <= 0.1 and float(x["rms_theta"]) < math.radians(3)
              and float(x["rms_psi"]) < math.radians(1.5) and float(x["finite"]) == 1)
        assert ok == (x["pass"] == "true")
        assert {"a1", "T2", "rms_psi_margin", "saturated_fails", "tv_u2"} <= set(x)


def test_cli_bar_seed_ranges_and_wind_small(tmp_path) -> None:
    r = CliRunner().invoke(cli, ["study", "ce150", "bar", "--seeds", "40000:40003", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    assert "| ce150 | 3 |" in r.output and (tmp_path / "bar.json").is_file()
    assert "bar, 3 plants" in r.output  # the progress bar's label (stderr)
    r = CliRunner().invoke(cli, ["study", "ce150", "wind", "--seeds", "3", "--amplitudes", "0,11"])
    assert r.exit_code == 0, r.output
    assert "Largest swept A still passing 85%" in r.output
    r = CliRunner().invoke(cli, ["study", "ce150", "wind", "--amplitudes", "x"])
    assert r.exit_code == 2 and "--amplitudes" in r.output
    r = CliRunner().invoke(cli, ["study", "ce150", "bar", "--seeds", "4:2"])
    assert r.exit_code == 2 and "--seeds" in r.output
    r = CliRunner().invoke(cli, ["study", "ce150", "bar", "--seeds", "2", "--per-plant", str(tmp_path / "x.txt")])
    assert r.exit_code == 2 and "--per-plant" in r.output


def test_cli_bar_says_when_it_compiles(monkeypatch) -> None:
    from smric_cli import loopgen

    asked = []
    monkeypatch.setattr(loopgen, "needs_compile", lambda *a, **k: asked.append(k.get("entry")) or True)
    r = CliRunner().invoke(cli, ["study", "ce150", "bar", "--seeds", "40000:40002"])
    assert r.exit_code == 0, r.output
    assert "compiling the loops of ce150 under smric" in r.output and asked == ["batch"]


def test_wind_far_beyond_holds_nothing() -> None:
    cfg, _ = st.study_config("ce150")
    w = st.wind(cfg, SEEDS[:4], (0.002, 0.011))
    assert w.results[1].n_pass == 0  # 11 mNm is 30 % of the gravity torque
    assert w.largest_passing in (None, 0.002)


@pytest.mark.slow  # three laws, each compiled once for the logged engine (~20 s each here)
def test_fig5_6_verdicts_on_six_test_plants() -> None:
    """The step metrics and claims machinery on six plants, uncertainty alone (directions as measured)."""
    groups = sx.compare(sx.comparison_configs(), range(6), ("uncertainty",), with_pass=False)
    got = {(v.metric, v.axis, v.theirs): v.holds for v in sx.verdicts(groups)}
    ric, ndob = "RIC-ISMC", "NDOB-ISMC (β)"
    assert len(got) == 14
    # overshoot: holds against both competitors on both axes
    assert all(got[("overshoot", a, c)] for a in (0, 1) for c in (ric, ndob))
    # steady-state error at 0.7 beta: does not hold on either axis
    assert not got[("sse", 0, ndob)] and not got[("sse", 1, ndob)]


def test_claim_verdicts_need_every_seed_and_an_interval_clear_of_zero() -> None:
    rng = np.random.default_rng(0)
    ours = rng.normal(0.0, 1.0, 200)
    m, lo, hi = sx.paired_interval(ours - 1.0, ours)  # a constant -1 difference
    assert m == pytest.approx(-1.0) and lo == pytest.approx(-1.0) and hi == pytest.approx(-1.0)
    m, lo, hi = sx.paired_interval(ours, np.zeros(200))
    assert lo < 0 < hi  # no difference: the interval straddles zero
    assert sx.paired_interval(np.array([np.nan, 1.0]), np.array([0.0, 0.5]))[0] == pytest.approx(0.5)
    mk = lambda per: sx.Claim("bar", "rise", 0, "I-SMRIC", "RIC-ISMC", per)  # noqa: E731
    assert mk([(-1, -2, -0.5), (-1, -1.5, -0.1)]).verdict == "holds"
    assert mk([(1, 0.5, 2), (1, 0.1, 1.5)]).verdict == "does not hold"
    assert mk([(-1, -2, -0.5), (-1, -1.5, 0.1)]).verdict == "undecided"   # one seed's interval reaches zero
    assert mk([(-1, -2, -0.5), (1, 0.5, 2)]).verdict == "undecided"      # the seeds disagree


@pytest.mark.slow  # traces of three laws on two plants
def test_cli_claims_small(tmp_path) -> None:
    r = CliRunner().invoke(cli, ["study", "ce150", "claims", "--smric", "ce150-tuned-smric", "--ric-ismc",
                                 "ce150-ric-ismc", "--ndob-ismc", "ce150-ndob-ismc", "--seeds", "2",
                                 "--conditions", "nominal,uncertainty", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    assert r.output.count("| nominal |") == 14 and r.output.count("| uncertainty |") == 14
    assert (tmp_path / "ce150-compare.png").stat().st_size > 1000
    # the step tables on two worker processes: the same numbers (the nominal plant: four tables, one task each)
    r2 = CliRunner().invoke(cli, ["study", "ce150", "claims", "--smric", "ce150-tuned-smric", "--ric-ismc",
                                  "ce150-ric-ismc", "--ndob-ismc", "ce150-ndob-ismc", "--seeds", "2",
                                  "--conditions", "nominal", "--workers", "2", "--out", str(tmp_path / "w")])
    assert r2.exit_code == 0, r2.output
    serial = [c for c in json.loads((tmp_path / "claims.json").read_text()) if c["condition"] == "nominal"]
    assert json.loads((tmp_path / "w" / "claims.json").read_text()) == serial and len(serial) == 14
    r = CliRunner().invoke(cli, ["study", "ce150", "claims", "--smric", "a", "--smric", "b", "--ric-ismc", "c",
                                 "--ndob-ismc", "d"])
    assert r.exit_code == 2 and "--smric" in r.output


def test_the_hand_design_baseline_is_the_shipped_scenario_with_its_own_gains() -> None:
    """docs/ce150-hand-design.toml (the baseline row of docs/ce150-design.md §4) runs as it is and differs from
    configs/ce150.toml only in the I-SMRIC gains, the differentiators' tau_d, the description and the preview its
    search space holds (none: the tuning runs that started from it had no preview)."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    hand, _ = st.study_config(str(root / "docs" / "ce150-hand-design.toml"))
    shipped, _ = st.study_config("ce150")
    build_run(hand, "docs/ce150-hand-design.toml")
    assert hand["controllers"]["smric"]["gains"]["lam_theta"] == 3.0  # the hand gains of §3
    assert hand["sensor"]["tau_d"] == 0.0197
    assert hand["tune"]["space"].pop("preview") == {"fixed": 0.0}
    assert shipped["tune"]["space"].pop("preview") == {"fixed": 0.1}
    differs = {k for k in set(hand) | set(shipped) if hand.get(k) != shipped.get(k)}
    assert differs == {"controllers", "sensor", "description"}, differs
    assert {k for k in hand["controllers"] if hand["controllers"][k] != shipped["controllers"][k]} == {"smric"}
    assert hand["controllers"]["smric"]["options"] == shipped["controllers"]["smric"]["options"]
    assert {k for k in hand["sensor"] if hand["sensor"][k] != shipped["sensor"][k]} == {"tau_d"}
