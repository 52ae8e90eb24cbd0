"""The CE 150 laws (smric, ric-ismc, ndob-ismc): hover, signs, the printed design's failure, Q in closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smric_cli.config import build_run
from smric_cli.controllers import ce150 as laws
from smric_cli.studies import ce150 as st
from smric_cli.studies import ce150_steps as sx


def _py(fn):  # the Python body of a compiled core (no compile needed for one call)
    return getattr(fn, "py_func", fn)


def _hover_cfg(controller: str) -> dict:
    cfg, _ = st.study_config("ce150")
    cfg = st.with_gains(st.with_wind(st.without_ballast(cfg), 0.0), controller)
    cfg["reference"] = {"theta": math.pi / 2, "psi": 0.0}
    cfg["sim"]["duration"] = 5.0
    return cfg


@pytest.mark.parametrize("controller", ["smric", "ric-ismc", "ndob-ismc"])
def test_each_law_holds_hover(controller: str) -> None:
    resp = sx.trace(_hover_cfg(controller))
    assert resp.completed
    assert np.max(np.abs(np.degrees(resp.y[:, 0]) - 90.0)) < 0.5
    assert np.max(np.abs(np.degrees(resp.y[:, 1]))) < 0.5
    assert np.all(np.abs(resp.u[:, :2]) < 1.0)


def test_sigma_and_torque_signs() -> None:
    """Above the reference (e > 0): sigma > 0 and less main thrust than at hover; right of it: less tail."""
    run = build_run(_hover_cfg("smric"), "test")
    g = run.law.record
    init, output = _py(laws.init_core), _py(laws.output_core)
    ref = (math.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0) * 2  # now, and `preview` s ahead (the same: a hold)
    hover = (math.pi / 2, 0.0, 0.0, 0.0)
    xc = init(hover, ref, g)
    u0, d0 = output(0.0, hover, ref, xc, g)
    up, dup = output(0.0, (math.pi / 2 + 0.02, 0.0, 0.0, 0.0), ref, xc, g)
    right, dright = output(0.0, (math.pi / 2, 0.02, 0.0, 0.0), ref, xc, g)
    assert dup[0] > 0 and up[0] < u0[0]
    assert dright[1] > 0 and right[1] < u0[1]
    rising, drise = output(0.0, (math.pi / 2, 0.0, 0.1, 0.0), ref, xc, g)
    assert drise[0] > 0 and rising[0] < u0[0]


def test_printed_design_hits_a_stop_with_lags_and_not_without() -> None:
    cfg, _ = st.study_config("ce150-printed")
    cfg["sim"]["duration"] = 12.0
    with_lags = sx.trace(cfg)
    without = sx.trace(cfg, sx.NO_LAGS)
    hit = sx.first_stop(with_lags)
    assert hit is not None and hit < 6.0  # measured: 3.6 s
    assert sx.first_stop(without) is None
    keep = without.t >= 5.0
    assert np.degrees(np.sqrt(np.mean((without.y[keep, 0] - without.ref[keep, 0]) ** 2))) < 0.5


def test_q_filter_equivalence_in_closed_loop() -> None:
    """tau_dis_hat / d (command side) equals Q(jw) and the lead's phase peaks at 30 deg at 1/(T sqrt 3)."""
    cfg, _ = st.study_config("ce150-printed")
    pts = sx.q_sweep(cfg, freqs=(0.2309, 1.0))
    for p in pts:
        q = p.theory
        ratio = p.measured / q
        # tolerance (docs/ce150-design.md §6): the differentiator's lag w tau_d and the 1 ms hold, plus 3 %
        tol = 0.03 + p.w * 0.01 + p.w * 0.001
        assert abs(abs(ratio) - 1.0) < tol, (p.axis, p.w, abs(ratio))
        assert abs(math.degrees(np.angle(ratio))) < math.degrees(tol) + 1.0, (p.axis, p.w)
        assert abs(math.degrees(np.angle(p.lead)) - float(sx.lead_phase_deg(p.w, p.T))) < 0.5
    elev = [p for p in pts if p.axis == 0 and abs(p.w - 0.2309) < 1e-9][0]
    assert abs(math.degrees(np.angle(elev.lead)) - 30.0) < 0.5
    assert sx.lead_phase_deg(1 / (2.5 * math.sqrt(3)), 2.5) == pytest.approx(30.0)
