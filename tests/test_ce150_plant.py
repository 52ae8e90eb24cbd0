"""CE 150 plant: hover equilibrium, actuator filters, stability, stops, energy, numba, wind sensitivity."""

from __future__ import annotations

import inspect
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from smric_plants.ce150 import (NOMINAL, PARAM_NAMES, PLANT, STOP_AZIMUTH, STOP_ELEVATION, X0, Params, constrain_core,
                          hover_inputs, hover_state, measure_core, reaction_torque, rhs_core, stop_flags)
from smric_plants.ce150 import dynamics
from smric_cli.kernels import HAVE_NUMBA

if HAVE_NUMBA:
    import numba

    njit = numba.njit(cache=True)
else:  # the cores are plain Python; so is the test's integrator
    def njit(fn):  # type: ignore[no-untyped-def]
        return fn

DEG = math.pi / 180.0
ZERO_W = (0.0, 0.0, 0.0)


# ------------------------------------------------------------------ the test's RK4 integrator

@njit
def _axpy(x, a, k):  # type: ignore[no-untyped-def]
    return (x[0] + a * k[0], x[1] + a * k[1], x[2] + a * k[2], x[3] + a * k[3], x[4] + a * k[4],
            x[5] + a * k[5], x[6] + a * k[6], x[7] + a * k[7], x[8] + a * k[8])


@njit
def _rk4(x0, u, amp, p, h, n, stops):  # type: ignore[no-untyped-def]
    """Fixed-step RK4 under elevation torque ``amp sin t``; the stops after every step if ``stops``."""
    out = np.empty((n + 1, 9))
    x = (x0[0], x0[1], x0[2], x0[3], x0[4], x0[5], x0[6], x0[7], x0[8])
    for i in range(9):
        out[0, i] = x[i]
    for j in range(n):
        t = j * h
        k1 = rhs_core(t, x, u, (amp * math.sin(t), 0.0, 0.0), p)
        wm = (amp * math.sin(t + 0.5 * h), 0.0, 0.0)
        k2 = rhs_core(t + 0.5 * h, _axpy(x, 0.5 * h, k1), u, wm, p)
        k3 = rhs_core(t + 0.5 * h, _axpy(x, 0.5 * h, k2), u, wm, p)
        k4 = rhs_core(t + h, _axpy(x, h, k3), u, (amp * math.sin(t + h), 0.0, 0.0), p)
        x = (x[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
             x[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
             x[2] + h / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
             x[3] + h / 6.0 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
             x[4] + h / 6.0 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
             x[5] + h / 6.0 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
             x[6] + h / 6.0 * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
             x[7] + h / 6.0 * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
             x[8] + h / 6.0 * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8]))
        if stops:
            x = constrain_core(x, p)
        for i in range(9):
            out[j + 1, i] = x[i]
    return out


def simulate(x0, u, *, amp: float = 0.0, p: Params = NOMINAL, h: float = 1e-3, t_end: float = 5.0,
             stops: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Trajectory ``(t, X)`` of the test's RK4 from ``x0`` under constant ``u``."""
    n = int(round(t_end / h))
    xs = _rk4(np.asarray(x0, dtype=np.float64), tuple(float(v) for v in u), float(amp), p, float(h), n, stops)
    return np.arange(n + 1) * h, xs


def jacobian(x0: tuple[float, ...], u: tuple[float, ...], p: Params = NOMINAL,
             eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference ``A = df/dx`` and the elevation-torque column ``B_w = df/dw_theta``."""
    a = np.empty((9, 9))
    for i in range(9):
        xp, xm = list(x0), list(x0)
        xp[i] += eps
        xm[i] -= eps
        a[:, i] = (np.array(rhs_core(0.0, tuple(xp), u, ZERO_W, p))
                   - np.array(rhs_core(0.0, tuple(xm), u, ZERO_W, p))) / (2 * eps)
    bw = (np.array(rhs_core(0.0, x0, u, (1e-6, 0.0, 0.0), p))
          - np.array(rhs_core(0.0, x0, u, (-1e-6, 0.0, 0.0), p))) / 2e-6
    return a, bw


def hover_u(theta: float, p: Params = NOMINAL) -> tuple[float, float, float]:
    u1, u2 = hover_inputs(theta, p)
    return (u1, u2, 0.0)


# ----------------------------------------------------------------------- parameters by name

def test_defaults_are_the_spec_table() -> None:
    spec = dict(a1=0.105, b1=0.00936, a2=0.033, b2=0.0294, T1=0.3, T2=0.25, a_theta=4.37e-3, B_theta=1.84e-3,
                tau_g=0.0383, K_G=0.015, I_psi=4.14e-3, B_psi=8.69e-3, K_r=1.62e-3, T0r=2.7, Tpr=0.75,
                C_theta=0.0, C_psi=0.0)
    for name, value in spec.items():
        assert getattr(NOMINAL, name) == value, name
    assert NOMINAL.theta_min == 45 * DEG and NOMINAL.theta_max == 135 * DEG and NOMINAL.psi_max == 130 * DEG
    assert tuple(PLANT.params) == PARAM_NAMES == Params._fields
    assert np.array_equal(PLANT.param_vector(), np.array(NOMINAL))
    assert PLANT.param_type is Params and PLANT.kernel_params(PLANT.param_vector()) == NOMINAL


def test_cores_read_parameters_by_name_only() -> None:
    src = Path(inspect.getsourcefile(dynamics) or "").read_text()
    assert not re.search(r"\bp\s*\[", src), "a core indexes the parameters"
    used = set(re.findall(r"\bp\.(\w+)", src))
    assert used <= set(PARAM_NAMES) and used == set(PARAM_NAMES)  # every parameter is used, by name


# ----------------------------------------------------------------------------- equilibrium

def test_hover_at_90_deg_needs_056_main_and_003_tail() -> None:
    u1, u2 = hover_inputs(90 * DEG, NOMINAL)
    assert u1 == pytest.approx(0.56, abs=0.005)
    assert u2 == pytest.approx(0.03, abs=0.002)
    dx = rhs_core(0.0, X0, (u1, u2, 0.0), ZERO_W, NOMINAL)
    assert max(abs(v) for v in dx) < 1e-12
    assert X0 == hover_state(90 * DEG, NOMINAL) == tuple(PLANT.x0)
    assert PLANT.safe_output == (0.0, 0.0, 0.0) and PLANT.u_min == (-1.0,) * 3 and PLANT.u_max == (1.0,) * 3


@settings(deadline=None)
@given(theta_deg=st.floats(46.0, 134.0), scale=st.floats(0.7, 1.3))
def test_hover_inputs_are_an_equilibrium_at_any_elevation(theta_deg: float, scale: float) -> None:
    p = NOMINAL._replace(a1=NOMINAL.a1 * scale, tau_g=NOMINAL.tau_g / scale, K_r=NOMINAL.K_r * scale)
    x = hover_state(theta_deg * DEG, p)
    dx = rhs_core(0.0, x, hover_u(theta_deg * DEG, p), ZERO_W, p)
    assert max(abs(v) for v in dx) < 1e-11


def test_rhs_is_the_printed_model_term_by_term() -> None:
    """(63)-(70) with SPEC §4's reading, written out independently, at a state where every term acts."""
    p = NOMINAL._replace(C_theta=0.002, C_psi=0.001, v_coulomb=0.0)
    th, th_d, ps, ps_d = 1.1, 0.4, 0.2, -0.7
    z1, om1, z2, om2, zr = 0.5, 0.45, 0.2, 0.1, 0.3
    u1, u2, u3 = 0.6, 0.15, -0.5
    w = (1e-3, -4e-4, 0.05)
    tau1 = p.a1 * om1 * abs(om1) + p.b1 * om1
    tau2 = p.a2 * om2 * abs(om2) + p.b2 * om2
    tau_r = p.K_r * (p.T0r / p.Tpr * u1 + (1 - p.T0r / p.Tpr) * zr)
    acc_th = (tau1 + p.a_theta * ps_d ** 2 * math.sin(th) * math.cos(th) - p.B_theta * th_d - p.C_theta
              - p.tau_g * (1 + p.k_ballast * u3 + w[2]) * math.sin(th) - p.K_G * ps_d * om1 * math.cos(th)
              + w[0]) / p.a_theta
    acc_ps = (tau2 - p.B_psi * ps_d + p.C_psi - tau_r + w[1]) / (p.I_psi * math.sin(th))
    want = (th_d, acc_th, ps_d, acc_ps, (u1 - z1) / p.T1, (z1 - om1) / p.T1, (u2 - z2) / p.T2, (z2 - om2) / p.T2,
            (u1 - zr) / p.Tpr)
    got = rhs_core(0.0, (th, th_d, ps, ps_d, z1, om1, z2, om2, zr), (u1, u2, u3), w, p)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)


def test_inputs_saturate_inside_the_rhs() -> None:
    x = X0
    for hi, lo in (((2.0, 0.1, 0.0), (1.0, 0.1, 0.0)), ((0.5, -3.0, 0.0), (0.5, -1.0, 0.0)),
                   ((0.5, 0.0, 5.0), (0.5, 0.0, 1.0))):
        assert rhs_core(0.0, x, hi, ZERO_W, NOMINAL) == rhs_core(0.0, x, lo, ZERO_W, NOMINAL)


def test_ballast_and_gravity_disturbance_scale_the_gravity_torque() -> None:
    u = hover_u(90 * DEG)
    by_servo = rhs_core(0.0, X0, (u[0], u[1], 1.0), ZERO_W, NOMINAL)
    by_step = rhs_core(0.0, X0, u, (0.0, 0.0, 0.2), NOMINAL)
    assert by_servo == pytest.approx(by_step, abs=1e-15)
    assert by_step[1] == pytest.approx(-0.2 * NOMINAL.tau_g / NOMINAL.a_theta, rel=1e-12)  # +20 % gravity
    w = rhs_core(0.0, X0, u, (1e-3, -2e-3, 0.0), NOMINAL)
    assert w[1] == pytest.approx(1e-3 / NOMINAL.a_theta) and w[3] == pytest.approx(-2e-3 / NOMINAL.I_psi)


# --------------------------------------------------------------------- actuator filters

def _from_rest_at_90() -> tuple[float, ...]:
    return (90 * DEG, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("step", [1.0, 0.4, -0.7])
def test_reaction_torque_step_matches_scipy_lead_lag(step: float) -> None:
    p = NOMINAL
    t, xs = simulate(_from_rest_at_90(), (step, 0.0, 0.0), t_end=6.0)
    tau_r = np.array([reaction_torque(z, step, p) for z in xs[:, 8]])
    lead_lag = scipy.signal.lti([p.K_r * p.T0r, p.K_r], [p.Tpr, 1.0])
    _, ref = scipy.signal.step(lead_lag, T=t)
    np.testing.assert_allclose(tau_r, step * ref, rtol=0, atol=1e-10)
    assert tau_r[0] == pytest.approx(step * p.K_r * p.T0r / p.Tpr)  # the direct feedthrough
    assert tau_r[-1] == pytest.approx(step * p.K_r, rel=1e-3)  # DC gain K_r


@pytest.mark.parametrize("u", [(1.0, 0.0, 0.0), (0.3, -0.8, 0.0)])
def test_motor_lags_step_like_second_order_lag(u: tuple[float, float, float]) -> None:
    t, xs = simulate(_from_rest_at_90(), u, t_end=3.0)
    for col, tc, ui in ((5, NOMINAL.T1, u[0]), (7, NOMINAL.T2, u[1])):
        _, ref = scipy.signal.step(scipy.signal.lti([1.0], [tc * tc, 2 * tc, 1.0]), T=t)
        np.testing.assert_allclose(xs[:, col], ui * ref, rtol=0, atol=1e-10)


# ------------------------------------------------------------------------------ stability

def _elevation_eigs(theta0: float) -> np.ndarray:
    """Eigenvalues of ``a s^2 + B s + tau_g cos theta0`` (the elevation at a constant thrust)."""
    return np.roots([NOMINAL.a_theta, NOMINAL.B_theta, NOMINAL.tau_g * math.cos(theta0)])


@pytest.mark.parametrize("theta_deg", [50.0, 65.0, 80.0, 89.0])
def test_open_loop_is_stable_below_90_deg(theta_deg: float) -> None:
    x0 = hover_state(theta_deg * DEG, NOMINAL)
    eig = np.linalg.eigvals(jacobian(x0, hover_u(theta_deg * DEG))[0])
    zero = np.abs(eig) < 1e-7
    assert zero.sum() == 1  # the azimuth position: no stiffness, only damping
    assert np.all(eig[~zero].real < -1e-4)
    for lam in _elevation_eigs(theta_deg * DEG):
        assert np.min(np.abs(eig - lam)) < 1e-6


@pytest.mark.parametrize("theta_deg", [91.0, 100.0, 115.0, 134.0])
def test_open_loop_is_unstable_above_90_deg(theta_deg: float) -> None:
    x0 = hover_state(theta_deg * DEG, NOMINAL)
    eig = np.linalg.eigvals(jacobian(x0, hover_u(theta_deg * DEG))[0])
    unstable = eig[eig.real > 1e-6]
    assert len(unstable) == 1
    growth = max(_elevation_eigs(theta_deg * DEG).real)
    assert unstable[0].real == pytest.approx(growth, rel=1e-5)


# ---------------------------------------------------------------------------------- stops

STOP_CASES = {
    # name: start state changes, input, axis column, stop value, status bit
    "elevation top": ({0: 120 * DEG, 1: 1.0}, hover_u(90 * DEG), 0, 135 * DEG, STOP_ELEVATION),
    "elevation bottom": ({0: 60 * DEG, 1: -1.0, 4: 0.0, 5: 0.0, 6: 0.0, 7: 0.0, 8: 0.0}, (0.0, 0.0, 0.0), 0,
                         45 * DEG, STOP_ELEVATION),
    "azimuth +": ({2: 100 * DEG, 3: 1.0}, (hover_u(90 * DEG)[0], 0.5, 0.0), 2, 130 * DEG, STOP_AZIMUTH),
    "azimuth -": ({2: -100 * DEG, 3: -1.0}, (hover_u(90 * DEG)[0], -0.5, 0.0), 2, -130 * DEG, STOP_AZIMUTH),
}


@pytest.mark.parametrize("case", list(STOP_CASES))
def test_an_impact_stops_the_axis_on_its_stop(case: str) -> None:
    changes, u, col, stop, bit = STOP_CASES[case]
    x0 = list(X0)
    for i, v in changes.items():
        x0[i] = v
    t, xs = simulate(x0, u, t_end=4.0)
    hit = np.flatnonzero(xs[:, col] == stop)
    assert hit.size, f"{case}: never reached the stop"
    after = xs[hit[0]:]
    assert np.all(after[:, col] == stop)  # stays on the stop: no run-on, no bounce
    assert np.all(after[:, col + 1] == 0.0)  # velocity toward the stop zeroed
    inside = xs[: hit[0]]
    assert np.all(np.abs(inside[:, col] - math.pi / 2 * (col == 0)) < abs(stop - math.pi / 2 * (col == 0)))
    assert stop_flags(tuple(after[-1]), NOMINAL) & bit
    assert not stop_flags(tuple(xs[0]), NOMINAL)


def test_constrain_keeps_velocity_away_from_the_stop_and_leaves_the_inside_alone() -> None:
    p = NOMINAL
    on_top = (140 * DEG, -0.3, 0.0, 0.0, 0.5, 0.5, 0.0, 0.0, 0.5)
    assert constrain_core(on_top, p)[:2] == (135 * DEG, -0.3)
    below = (30 * DEG, 0.2, -2.5, -0.4, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert constrain_core(below, p)[:4] == (45 * DEG, 0.2, -130 * DEG, 0.0)
    inside = (100 * DEG, 2.0, 1.0, -3.0, 0.1, 0.2, 0.3, 0.4, 0.5)
    assert constrain_core(inside, p) == inside
    assert stop_flags(constrain_core(below, p), p) == STOP_ELEVATION | STOP_AZIMUTH


# --------------------------------------------------------------------------------- energy

def test_elevation_pendulum_conserves_energy_without_inputs_and_friction() -> None:
    p = NOMINAL._replace(B_theta=0.0, B_psi=0.0)
    x0 = (80 * DEG, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    _, xs = simulate(x0, (0.0, 0.0, 0.0), p=p, t_end=20.0, stops=False)
    energy = 0.5 * p.a_theta * xs[:, 1] ** 2 - p.tau_g * np.cos(xs[:, 0])
    assert xs[:, 0].min() < -60 * DEG  # swings through the hanging vertical
    assert np.max(np.abs(energy - energy[0])) < 1e-9 * p.tau_g
    assert np.all(xs[:, 2:] == 0.0)  # nothing drives the azimuth or the motors
    damped = simulate(x0, (0.0, 0.0, 0.0), t_end=20.0, stops=False)[1]
    e_damped = 0.5 * p.a_theta * damped[:, 1] ** 2 - p.tau_g * np.cos(damped[:, 0])
    assert np.all(np.diff(e_damped) <= 1e-15)  # viscous friction only takes energy out


# ---------------------------------------------------------------------------------- numba

_PY_VALUES = r"""
import json, math
from smric_plants.ce150 import NOMINAL, X0
from smric_plants.ce150.dynamics import rhs_core, constrain_core, hover_inputs, stop_flags
from smric_cli.kernels import HAVE_NUMBA, is_compiled
assert not HAVE_NUMBA and not is_compiled(rhs_core)
p = NOMINAL._replace(C_theta=0.002, C_psi=0.001)
x = (1.9, 0.3, -0.4, 0.2, 0.1, 0.3, -0.2, 0.05, 0.4)
print(json.dumps([rhs_core(0.1, x, (0.7, -0.2, 0.3), (1e-3, -5e-4, 0.1), p),
                  rhs_core(0.0, X0, (1.5, 0.03, 0.0), (0.0, 0.0, 0.0), p),
                  constrain_core((2.5, 1.0, -2.4, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0), p),
                  hover_inputs(1.2, p), [stop_flags(X0, p), stop_flags((0.7, 0, 2.3, 0, 0, 0, 0, 0, 0), p)]]))
"""


@njit
def _call_cores(p):  # type: ignore[no-untyped-def]
    x = (1.9, 0.3, -0.4, 0.2, 0.1, 0.3, -0.2, 0.05, 0.4)
    return (rhs_core(0.1, x, (0.7, -0.2, 0.3), (1e-3, -5e-4, 0.1), p),
            rhs_core(0.0, (1.5707963267948966, 0.0, 0.0, 0.0, 0.5610262241707222, 0.5610262241707222,
                           0.02990956702608408, 0.02990956702608408, 0.5610262241707222),
                     (1.5, 0.03, 0.0), (0.0, 0.0, 0.0), p),
            constrain_core((2.5, 1.0, -2.4, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0), p),
            hover_inputs(1.2, p),
            (stop_flags((1.5707963267948966, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), p),
             stop_flags((0.7, 0.0, 2.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), p)))


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba disabled")
def test_cores_compile_under_numba_and_match_plain_python() -> None:
    assert X0[4] == 0.5610262241707222 and X0[6] == 0.02990956702608408
    env = dict(os.environ, SMRIC_NO_JIT="1")
    out = subprocess.run([sys.executable, "-c", _PY_VALUES], env=env, capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parents[1])
    python = json.loads(out.stdout)
    compiled = _call_cores(NOMINAL._replace(C_theta=0.002, C_psi=0.001))
    for got, want in zip(compiled, python):
        np.testing.assert_allclose(np.array(got, dtype=float), np.array(want, dtype=float), rtol=1e-13, atol=0)


def test_plant_record_cores_and_trig_split() -> None:
    p = NOMINAL._replace(C_theta=0.002)
    x = (1.9, 0.3, -0.4, 0.2, 0.1, 0.3, -0.2, 0.05, 0.4)
    u, w = (0.7, -0.2, 0.3), (1e-3, -5e-4, 0.1)
    core, split = PLANT.core, PLANT.core.trig
    dx = core.rhs(0.1, x, u, w, p)
    assert core.rhs is rhs_core and core.constrain is constrain_core and core.measure is measure_core
    args = split.args(0.1, x, p)
    given = split.given(0.1, x, u, w, p, tuple(getattr(math, f)(a) for f, a in zip(split.funcs, args)))
    assert given == dx  # bit for bit, as the vectorised batch needs
    assert core.measure(0.1, x, dx, p) == (x[0], x[2], dx[0], dx[2]) and PLANT.output_index == (0, 2)
    assert PLANT.measurements == ("theta", "psi", "theta_dot", "psi_dot")
    assert [PLANT.states[i] for i in PLANT.sensed] == ["theta", "psi"]
    assert PLANT.sensor["kind"] == "encoders" and PLANT.sensor["counts_per_rev"] == 4096


# ------------------------------------------------------------------------ wind sensitivity

def open_loop_gain_deg_per_mNm(theta_deg: float, amp: float = 1e-5, periods: int = 2) -> tuple[float, float]:
    """Elevation amplitude per mNm of ``amp sin t`` about hover: (RK4 fit, linearised ``|G(j1)|``).

    At 90 deg the elevation has no gravity stiffness, and its first nonlinear term,
    ``tau_g (1 - cos d)``, always pushes up (the thrust stays at ``tau_g``, gravity falls), where
    the open loop is unstable: it drifts up and runs away.  So the RK4 run is small-signal and short
    (``periods`` periods), starts on the linear periodic solution, and the fit takes out a
    quadratic drift.
    """
    p = NOMINAL
    theta0 = theta_deg * DEG
    x_eq = hover_state(theta0, p)
    a, bw = jacobian(x_eq, hover_u(theta0))
    g = np.linalg.solve(1j * np.eye(9) - a, bw)  # response to exp(jt); amp sin t is Im(amp g exp(jt))
    x0 = np.array(x_eq) + amp * g.imag  # the linear periodic solution at t = 0: no transient
    t_end = periods * 2 * math.pi
    t, xs = simulate(x0, hover_u(theta0), amp=amp, t_end=t_end, stops=False)
    basis = np.column_stack([np.ones_like(t), t, t * t, np.sin(t), np.cos(t)])
    coef = np.linalg.lstsq(basis, xs[:, 0] - theta0, rcond=None)[0]
    simulated = math.hypot(coef[3], coef[4]) / DEG / (amp * 1e3)
    return simulated, abs(g[0]) / DEG / 1e3


@pytest.mark.parametrize("theta_deg", [80.0, 90.0])
def test_open_loop_elevation_per_mNm_at_1_rad_s_around_hover(theta_deg: float) -> None:
    simulated, linear = open_loop_gain_deg_per_mNm(theta_deg)
    stiffness = NOMINAL.tau_g * math.cos(theta_deg * DEG)
    analytic = 1.0 / abs(stiffness - NOMINAL.a_theta + 1j * NOMINAL.B_theta) / DEG / 1e3
    print(f"\nopen loop at {theta_deg:g} deg, 1 rad/s: RK4 {simulated:.3f}, linearised {linear:.3f}, "
          f"analytic {analytic:.3f}, 1/a_theta {1 / NOMINAL.a_theta / DEG / 1e3:.3f} deg/mNm")
    assert linear == pytest.approx(analytic, rel=1e-6)
    assert simulated == pytest.approx(linear, rel=0.01)
    if theta_deg == 90.0:
        # SPEC's "about 13" is 1/a_theta; the viscous damping B_theta takes 8 % off: 12.08.
        assert 12.0 < simulated < 12.2


def test_open_loop_hover_runs_into_the_top_stop_under_a_2_mNm_gust() -> None:
    """From rest at 90 deg, ``A sin t`` gives a net impulse and the unstable side takes it away."""
    t, xs = simulate(X0, hover_u(90 * DEG), amp=2e-3, t_end=10.0)
    on_top = np.flatnonzero(xs[:, 0] == NOMINAL.theta_max)
    assert on_top.size and 1.5 < t[on_top[0]] < 3.5


@pytest.mark.parametrize("omega", [0.7, -0.7, -0.05, 1.0, -1.0])
def test_rotor_characteristic_is_odd_and_quadratic(omega: float) -> None:
    """``a omega |omega| + b omega``: a reversed rotor pushes the other way (an ``omega^2`` would not)."""
    a, b = NOMINAL.a1, NOMINAL.b1
    tau = dynamics.rotor_torque(omega, a, b)
    assert tau == pytest.approx(a * omega * abs(omega) + b * omega, rel=1e-15)
    assert dynamics.rotor_torque(-omega, a, b) == pytest.approx(-tau, rel=1e-15)
    assert dynamics.rotor_inverse(tau, a, b) == pytest.approx(omega, rel=1e-9)


@pytest.mark.skipif(not HAVE_NUMBA, reason="the compiled hover is the reference")
def test_rest_state_is_the_compiled_hover_to_the_bit_and_importing_the_plant_compiles_nothing() -> None:
    """X0 is evaluated as Python at import (``as_python``): the same bits as the compiled hover, and a
    process that imports the plant compiles nothing for it (it cost every CE 150 process about 1 s)."""
    assert X0 == tuple(float(v) for v in dynamics.hover_state(math.pi / 2, NOMINAL))
    code = ("import smric_plants.ce150 as c; d = c.dynamics; "
            "print(sum(len(f.signatures) for f in (d.hover_state, d.hover_inputs, d.rotor_inverse)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == "0", out.stdout + out.stderr
