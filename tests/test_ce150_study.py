"""The CE 150 study through the product (CI-sized): the bar, the wind table, configs, the Fig. 5/6 verdicts."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

from smric_cli.cli.study import study
from smric_cli.studies import ce150 as st

SEEDS = tuple(range(10))


def test_plants_are_one_per_seed_and_train_test_disjoint() -> None:
    cfg, _ = st.study_config("ce150")
    from smric_cli.config import build_run

    run = build_run(cfg, "test")
    a = st.plant_params(run, range(5), cfg)
    b = st.plant_params(run, range(3), cfg)
    assert np.array_equal(a[:3], b)  # a prefix of the seeds is a prefix of the plants
    assert not set(st.TEST_SEEDS) & set(st.TRAIN_SEEDS)


def test_shipped_design_passes_the_bar_on_ten_test_plants() -> None:
    cfg, _ = st.study_config("ce150")
    res = st.bar(cfg, SEEDS)
    # measured: 9 of seeds 0..9 pass (one fails the azimuth RMS); no stop, no saturation > 10 %
    assert res.n_pass == 9
    assert not res.stop.any()
    assert res.failures["rms_psi"].sum() == 1
    assert res.failures["saturated"].sum() == 0


def test_config_written_as_toml_reads_back() -> None:
    cfg, _ = st.study_config("ce150")
    assert tomllib.loads(st.to_toml(cfg, "header")) == cfg


def test_cli_bar_and_wind_small(tmp_path) -> None:
    r = CliRunner().invoke(study, ["ce150", "bar", "--seeds", "3", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    assert "| ce150 | 3 |" in r.output and (tmp_path / "bar.json").is_file()
    r = CliRunner().invoke(study, ["ce150", "wind", "--seeds", "3", "--amplitudes", "0,11"])
    assert r.exit_code == 0, r.output
    assert "Largest swept A still passing 85%" in r.output
    r = CliRunner().invoke(study, ["ce150", "wind", "--amplitudes", "x"])
    assert r.exit_code != 0 and "mNm" in str(r.exception)  # a ConfigError: one line through smric's group


def test_wind_far_beyond_holds_nothing() -> None:
    cfg, _ = st.study_config("ce150")
    w = st.wind(cfg, SEEDS[:4], (0.002, 0.011))
    # measured: at 11 mNm (30 % of the gravity torque) no plant passes
    assert w.results[1].n_pass == 0
    # measured: 3 of these 4 plants pass at 2 mNm, below 85 %, so no swept A qualifies
    assert w.results[0].n_pass == 3
    assert w.largest_passing is None


@pytest.mark.slow  # three laws, each compiled once for the logged engine (~20 s each here)
def test_fig5_6_verdicts_on_six_test_plants() -> None:
    """The paper's claims as measured (docs/ce150-design.md §6) on test plants 0..5, uncertainty alone.

    The same directions as on all 100 test plants except settling: on these six, I-SMRIC settles
    later than RIC-ISMC in elevation and a hair earlier in azimuth; on 100 it is the reverse.
    """
    groups = st.compare(st.comparison_configs(), range(6), ("uncertainty",), with_pass=False)
    got = {(v.metric, v.axis, v.theirs): v.holds for v in st.verdicts(groups)}
    ric, ndob = "RIC-ISMC", "NDOB-ISMC (β)"
    # overshoot: holds against both competitors on both axes
    assert all(got[("overshoot", a, c)] for a in (0, 1) for c in (ric, ndob))
    # rise: does not hold against RIC-ISMC (either axis), nor in azimuth against NDOB-ISMC
    assert not got[("rise", 0, ric)] and not got[("rise", 1, ric)] and not got[("rise", 1, ndob)]
    assert got[("rise", 0, ndob)]
    # settling: holds against NDOB-ISMC on both axes here
    assert got[("settling", 0, ndob)] and got[("settling", 1, ndob)]
    # steady-state error at 0.7 beta: does not hold on either axis
    assert not got[("sse", 0, ndob)] and not got[("sse", 1, ndob)]
