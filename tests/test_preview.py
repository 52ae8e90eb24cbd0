"""The reference preview: the table's second block is the reference ahead, and the CE 150 tail's
feed-forward is the only part of the law that reads it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as hs

from smric_cli.config import build_run
from smric_cli.controllers import ce150 as laws
from smric_cli.errors import ConfigError
from smric_cli.signals import SmoothSquare, reference_table, table, tick_references
from smric_cli.sim.engine import sampled_tables
from smric_cli.studies import ce150 as st
from smric_cli.studies import ce150_steps as sx
from smric_plants.ce150.dynamics import hover_inputs, rotor_inverse
from smric_plants.ce150.params import NOMINAL


def _py(fn):  # the Python body of a compiled core
    return getattr(fn, "py_func", fn)


SIGS = (SmoothSquare(low=1.4, high=1.7, period=20.0, rise=1.5, start=1.0, initial=math.pi / 2),
        SmoothSquare(low=-0.5, high=0.5, period=30.0, rise=1.5, start=1.0, initial=0.0))


def test_reference_table_second_block_is_the_reference_ahead() -> None:
    t = np.linspace(0.0, 40.0, 4001)
    now = reference_table(SIGS, t)
    np.testing.assert_array_equal(now, table(SIGS, t, orders=3))
    both = reference_table(SIGS, t, 0.15)
    assert both.shape == (t.size, 12)
    np.testing.assert_array_equal(both[:, :6], now)
    np.testing.assert_array_equal(both[:, 6:], table(SIGS, t + 0.15, orders=3))
    np.testing.assert_array_equal(reference_table(SIGS, t, 0.0)[:, 6:], now)  # a zero preview: the same values


def test_on_a_tick_grid_the_preview_is_whole_periods_of_one_evaluation() -> None:
    dt, n = 1e-3, 20001
    ticks = np.arange(n) * dt
    tab = tick_references(SIGS, n, dt, 0.1)
    np.testing.assert_array_equal(tab[:, :6], table(SIGS, ticks, orders=3))
    np.testing.assert_array_equal(tab[:, 6:], table(SIGS, np.arange(100, n + 100) * dt, orders=3))
    np.testing.assert_allclose(tab[:, 6:], table(SIGS, ticks + 0.1, orders=3), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(tick_references(SIGS, n, dt, 0.1004), tab)  # rounded to 100 ticks
    np.testing.assert_array_equal(tick_references(SIGS, n, dt, 0.0)[:, 6:], tab[:, :6])
    np.testing.assert_array_equal(tick_references(SIGS, n, dt), tab[:, :6])
    for bad in (-0.1, math.nan):
        with pytest.raises(ValueError, match="preview"):
            tick_references(SIGS, n, dt, bad)


def test_sampled_tables_carry_the_law_s_preview() -> None:
    cfg, _ = st.study_config("ce150", ["sim.duration=20.0", "controllers.smric.gains.preview=0.1"])
    run = build_run(cfg, "test")
    assert run.law.preview == 0.1 and run.law.ref_width(2) == 12
    _, rtab, n, _ = sampled_tables(run.scenario, run.law.preview)
    k = 100  # 0.1 s at 1 kHz: row i + k of the first block is row i of the second
    np.testing.assert_array_equal(rtab[: n - k, 6:], rtab[k:, :6])
    assert not np.allclose(rtab[:, 6:], rtab[:, :6])  # the transitions are inside 20 s


def _law(preview: float = 0.1, tcf: float = 0.05):
    cfg, _ = st.study_config("ce150", [f"controllers.smric.gains.preview={preview}",
                                       f"controllers.smric.gains.tc_tail_ff={tcf}"])
    return build_run(cfg, "test").law


@settings(max_examples=40, deadline=None)
@given(th=hs.floats(1.3, 1.8), psd=hs.floats(-1.2, 1.2), psdd=hs.floats(-2.5, 2.5),
       dm=hs.floats(-0.2, 0.2), dw=hs.floats(-0.2, 0.2))
def test_only_the_tail_feed_forward_reads_the_reference_ahead(th: float, psd: float, psdd: float,
                                                             dm: float, dw: float) -> None:
    """Changing the second block moves u2 by exactly the feed-forward command's change; u1, sigma and
    the feedback's share do not move.  The command is the lag inverse of the speed increment that adds
    ``I_psi sin(theta_r) psi_r'' + B_psi psi_r'`` of the reference ahead, on the virtual motor."""
    law = _law()
    g = law.record
    init, output = _py(laws.init_core), _py(laws.output_core)
    m = (math.pi / 2 + 0.01, 0.05, 0.02, -0.03)
    now = (math.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0)
    xc = list(init(m, now * 2, g))
    xc[11] += dm  # the virtual motor away from the hover: its states enter the command
    xc[12] += dw
    xc = tuple(xc)
    ahead = (th, 0.3, 0.0, psd, 0.0, psdd)
    u_a, d_a = output(0.0, m, now + ahead, xc, g)
    u_n, d_n = output(0.0, m, now + now, xc, g)
    assert u_a[0] == u_n[0] and d_a[:2] == d_n[:2]
    n = NOMINAL
    hold = n.K_r * hover_inputs(math.pi / 2, n)[0]
    w = rotor_inverse(hold + n.I_psi * math.sin(th) * psdd + n.B_psi * psd, n.a2, n.b2) - rotor_inverse(hold, n.a2, n.b2)
    r = g.t2d / g.tcf2
    want = 2 * xc[11] - xc[12] + r * r * (w - xc[12] - 2 * g.tcf2 * (xc[11] - xc[12]) / g.t2d)
    assert d_a[7] == pytest.approx(want, rel=1e-12, abs=1e-12)
    assert u_a[1] - d_a[7] == pytest.approx(u_n[1] - d_n[7], rel=1e-12, abs=1e-12)


def test_a_negative_or_an_absurd_preview_is_refused_naming_the_key() -> None:
    with pytest.raises(ConfigError, match="controllers.smric.gains.preview"):
        _law(preview=-0.1)
    cfg, _ = st.study_config("ce150", ["sim.duration=2.0", "controllers.smric.gains.preview=1e9"])
    with pytest.raises(ConfigError, match="controllers.smric.gains.preview.*GiB"):
        build_run(cfg, "test")
    cfg, _ = st.study_config("ce150", ["sim.duration=0.01"])  # a run shorter than the preview is fine
    assert build_run(cfg, "test").law.preview == 0.1


def test_the_preview_follows_a_slow_tail_that_the_law_without_it_loses() -> None:
    """docs/ce150-design.md §4: on a slow, weak tail (T2 + 30 %, b2 - 25 %) the 1.5 s azimuth moves need
    the command to start early; the same gains with a 0.15 s preview track the azimuth far closer."""
    rms = {}
    for pv in (0.0, 0.15):
        cfg, _ = st.study_config("ce150", ["sim.duration=22.0", f"controllers.smric.gains.preview={pv}",
                                           "controllers.smric.gains.tc_tail_ff=0.05"])
        resp = sx.trace(cfg, {"T2": 1.3 * NOMINAL.T2, "b2": 0.75 * NOMINAL.b2})
        keep = resp.t >= 5.0
        rms[pv] = float(np.sqrt(np.mean((resp.x[keep, 2] - resp.ref[keep, 1]) ** 2)))
    assert rms[0.15] < 0.7 * rms[0.0], rms
