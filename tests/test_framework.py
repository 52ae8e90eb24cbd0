"""The generic SMRIC framework: Remark 1 reduction to the example's laws, and the RIC design of (76)-(77)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from arrays import law_output, rhs
from smric_cli.controllers import filters
from smric_cli.controllers.example import ISMC, RIC_ISMC
from smric_cli.controllers.framework import (SMRIC, SlidingSurface, control_law, example_output_smric,
                                             remark1_substitution)

fl = st.floats(-3.0, 3.0)
gain = st.floats(0.0, 30.0)


def _kernel_u(law, m, ref, xc):  # type: ignore[no-untyped-def]
    u = np.zeros(2)
    diag = np.zeros(len(law.diagnostics))
    law_output(law, 0.0, m, ref, xc, u, diag)
    return u


@settings(deadline=None)
@given(m=st.lists(fl, min_size=6, max_size=6), ref=st.lists(fl, min_size=6, max_size=6),
       xc=st.lists(fl, min_size=2, max_size=2), c=st.lists(st.floats(0.1, 20.0), min_size=4, max_size=4),
       beta=st.lists(st.floats(0.0, 10.0), min_size=2, max_size=2), eta=st.lists(gain, min_size=4, max_size=4),
       switching=st.sampled_from(["sgn", "sat", "tanh"]), phi=st.floats(0.01, 1.0))
def test_remark1_reduction_is_ric_ismc_and_ismc(m, ref, xc, c, beta, eta, switching, phi):  # type: ignore[no-untyped-def]
    """Framework (q = y, a_n = I, tau_nom = -b, eta1 = eta, eta2 = beta, k = 0) == ric-ismc; eta = 0 == ismc."""
    m, ref, xc = (np.array(v) for v in (m, ref, xc))
    gains = dict(c1=c[0], c2=c[1], c3=c[2], c4=c[3], beta1=beta[0], beta2=beta[1])
    opts = {"switching": switching, "phi": phi}
    ric = RIC_ISMC.build({**gains, "eta11": eta[0], "eta12": eta[1], "eta21": eta[2], "eta22": eta[3]}, opts)
    fw = example_output_smric(*c, *beta, eta=np.array(eta).reshape(2, 2), switching=switching, phi=phi)
    u_k = _kernel_u(ric, m, ref, xc)
    u_f = fw.control(m, ref, xc)
    np.testing.assert_allclose(u_f, u_k, rtol=1e-12, atol=1e-12 * (1 + np.abs(u_k).max()))
    ismc = ISMC.build(gains, opts)
    u_k0 = _kernel_u(ismc, m, ref, xc)
    u_f0 = example_output_smric(*c, *beta, eta=None, switching=switching, phi=phi).control(m, ref, xc)
    np.testing.assert_allclose(u_f0, u_k0, rtol=1e-12, atol=1e-12 * (1 + np.abs(u_k0).max()))


@given(x=st.lists(fl, min_size=4, max_size=4), u=st.lists(fl, min_size=2, max_size=2),
       w=st.lists(fl, min_size=2, max_size=2))
def test_remark1_literal_substitution_reproduces_plant_1(x, u, w):  # type: ignore[no-untyped-def]
    """a_n = I4, q' = x, tau_dis = -f - p w, tau = g u in a_n q'' + tau_dis = tau gives plant (1)'s x'."""
    x, u, w = np.array(x), np.array(u), np.array(w)
    a_n, q_dot, tau_dis, tau = remark1_substitution(x, u, w)
    np.testing.assert_array_equal(q_dot, x)
    qdd = np.linalg.solve(a_n, tau - tau_dis)
    dx = np.zeros(4)
    rhs(0.0, x, u, w, np.ones(10), dx)
    np.testing.assert_allclose(qdd, dx, rtol=1e-14, atol=1e-14)


@settings(deadline=None)
@given(n=st.integers(1, 4), data=st.data())
def test_equivalent_control_cancels_nominal_sigma_dot(n, data):  # type: ignore[no-untyped-def]
    """With eta1 = eta2 = 0 and tau_dis = 0, the framework's tau gives sigma' = 0 through (35) (generic J's)."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    a = rng.normal(size=(n, n))
    a_n = a @ a.T + n * np.eye(n)
    surf = SlidingSurface(J_s=rng.normal(size=(n, n)), J_e=rng.normal(size=(n, n)),
                          J_edot=rng.normal(size=(n, n)) + 3 * np.eye(n))
    jy = rng.normal(size=(n, n)) + 3 * np.eye(n)
    e, ed, yrdd, s = (rng.normal(size=n) for _ in range(4))
    sig = surf.sigma(s, e, ed)
    tau = control_law(sig, e, ed, yrdd, np.zeros(n), a_n=a_n, surface=surf, eta2=0.0, J_y_q=jy)
    qdd = np.linalg.solve(a_n, tau)
    sdot = surf.J_s @ e + surf.J_e @ ed + surf.J_edot @ (jy @ qdd - yrdd)  # (34)
    assert np.abs(sdot).max() <= 1e-9 * (1 + np.abs(tau).max())


def test_smric_class_matches_pure_function_and_filter_state() -> None:
    """update() = control_law() with eta1*sigma from the filter; a dynamic eta1 has memory."""
    surf = SlidingSurface.integral([5, 7], [4, 6])
    eta1 = filters.ric_lead_eta1([4.37e-3, 4.14e-3], [2.5, 1.5])
    ctl = SMRIC([4.37e-3, 4.14e-3], surf, eta1, 6.0)
    e, ed, s = np.array([0.1, -0.2]), np.array([0.3, 0.0]), np.zeros(2)
    tau1 = ctl.update(0.0, e, ed, s, np.zeros(2), 1e-3)
    tau2 = ctl.update(1e-3, e, ed, s, np.zeros(2), 1e-3)
    assert not np.allclose(tau1, tau2)  # the integrator in K(s)/s accumulates
    ref = filters.ric_lead_eta1([4.37e-3, 4.14e-3], [2.5, 1.5])
    sig = surf.sigma(s, e, ed)
    ref.step(sig, 1e-3)
    expect = control_law(sig, e, ed, np.zeros(2), ref.step(sig, 1e-3), a_n=np.diag([4.37e-3, 4.14e-3]),
                         surface=surf, eta2=6.0)
    np.testing.assert_allclose(tau2, expect, rtol=1e-13)
    ctl.reset()
    np.testing.assert_allclose(ctl.update(0.0, e, ed, s, np.zeros(2), 1e-3), tau1, rtol=1e-13)


def _q_spec(T: float) -> tuple[list[float], list[float]]:
    """(77) as corrected in SPEC 4: Q = (3Ts + 1)/(3(Ts)^3 + 3(Ts)^2 + 3Ts + 1)."""
    return [3 * T, 1.0], [3 * T**3, 3 * T**2, 3 * T, 1.0]


W = np.logspace(-4, 4, 801)


@pytest.mark.parametrize("a,T", [(4.37e-3, 2.5), (4.14e-3, 1.5), (1.0, 0.1), (0.02, 7.0)])
def test_ric_lead_gives_third_order_q(a: float, T: float) -> None:
    """K_L = a/(3T^2), T_L = 3T, kappa = 1/3: K/(a s^2 + K) and the framework's eta1/(s + eta1) equal (77)."""
    (kn, kd), = filters.ric_lead([a], [T])
    closed = (kn, np.polyadd(np.polymul([a, 0.0, 0.0], kd), kn))  # K/(a s^2 + K)
    eta1 = filters.ric_lead_eta1([a], [T])
    from_eta1 = filters.estimate_transfer(*eta1.tfs[0])  # eta1/(s + eta1), eta1 = K/(a s)
    _, q = signal.freqresp(_q_spec(T), W)
    for tf in (closed, from_eta1):
        _, h = signal.freqresp(tf, W)
        np.testing.assert_allclose(h, q, rtol=1e-9)


def test_printed_ric_gain_does_not_give_77() -> None:
    """The printed K_L = a/(3T)^2 is off by a factor 3 and does NOT reproduce Q."""
    a, T = 4.37e-3, 2.5
    kl = a / (3 * T) ** 2
    kn, kd = [kl * 3 * T, kl], [T, 1.0]
    _, h = signal.freqresp((kn, np.polyadd(np.polymul([a, 0, 0], kd), kn)), W)
    _, q = signal.freqresp(_q_spec(T), W)
    assert np.max(np.abs(h - q) / np.abs(q)) > 0.1


@pytest.mark.parametrize("T", [2.5, 1.5, 0.3])
def test_lead_max_phase_30_degrees_at_1_over_T_sqrt3(T: float) -> None:
    (kn, kd), = filters.ric_lead([1.0], [T])
    w = np.logspace(-3, 3, 20001) / T
    _, h = signal.freqresp((kn, kd), w)
    phase = np.degrees(np.angle(h))
    i = int(np.argmax(phase))
    assert phase[i] == pytest.approx(30.0, abs=1e-6)
    assert w[i] == pytest.approx(1 / (T * math.sqrt(3)), rel=1e-3)
    _, h0 = signal.freqresp((kn, kd), [1 / (T * math.sqrt(3))])
    assert np.degrees(np.angle(h0[0])) == pytest.approx(30.0, abs=1e-9)


def test_first_order_q_variant() -> None:
    """Static eta1 = 1/T_Q gives the first-order Q filter 1/(T_Q s + 1)."""
    g = filters.first_order_q([0.2, 0.5])
    for i, tq in enumerate((0.2, 0.5)):
        q = filters.estimate_transfer([g.matrix[i, i]], [1.0])
        _, h = signal.freqresp(q, W)
        _, ref = signal.freqresp(([1.0], [tq, 1.0]), W)
        np.testing.assert_allclose(h, ref, rtol=1e-12)


def test_discretised_filter_tracks_continuous_response() -> None:
    """The LTIFilter's sampled output follows scipy's continuous response of K(s)/(a s) to a sine."""
    eta1 = filters.ric_lead_eta1([4.37e-3], [2.5])
    dt = 1e-3
    t = np.arange(0, 20, dt)
    u = np.sin(2.0 * t)
    y = np.array([eta1.step(np.array([v]), dt)[0] for v in u])
    _, yc, _ = signal.lsim(eta1.tfs[0], u, t)
    assert np.max(np.abs(y - yc)) <= 1e-3 * np.max(np.abs(yc))
