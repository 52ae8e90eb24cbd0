"""Equivalent controls of the numerical example, checked against the plant, not against the formulas.

For each law, ``sigma`` is written from its *definition* (20)/(17) with the output derivative taken
from the plant's own ``rhs`` (never the hand-typed ``f1, f2``), and ``sigma'`` is a central
difference of ``sigma`` along the closed-loop vector field (plant ``rhs`` and controller ``deriv``
kernels, control frozen at the point).  Because ``sigma`` does not depend on ``u`` directly, that
difference is the exact time derivative up to ``O(h^2)``.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from arrays import law_deriv, law_output, rhs
from smric_cli.controllers.example import ISMC, NDOB_ISMC, NDOBC, RIC_ISMC

P = np.ones(10)  # nominal parameters
H = 1e-4  # central-difference step [s]

state = st.floats(-2.0, 2.0)
gain = st.floats(0.1, 20.0)
refc = st.floats(-2.0, 2.0)


def _ydot(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Output derivative from the plant (u does not enter y' in plant (1))."""
    dx = np.zeros(4)
    rhs(0.0, x, np.zeros(2), w, P, dx)
    return dx[0:2]


def _ref(t: float, r: np.ndarray) -> np.ndarray:
    """A quadratic reference r(t) = r0 + r1 t + r2 t^2 / 2: (r, r', r'') flattened as the kernels take it."""
    r0, r1, r2 = r[0:2], r[2:4], r[4:6]
    return np.concatenate([r0 + r1 * t + 0.5 * r2 * t * t, r1 + r2 * t, r2])


def _flow_derivative(phi, x, xc, t, u, w, law, r):  # type: ignore[no-untyped-def]
    """d/dt phi(x, xc, t) along x' = rhs(x, u, w), xc' = deriv(x, xc, ref): central difference."""
    dx = np.zeros(4)
    rhs(t, x, u, w, P, dx)
    m = np.concatenate([x, dx[0:2]])
    dxc = np.zeros(xc.size)
    law_deriv(law, t, m, _ref(t, r), xc, dxc)
    plus = phi(x + H * dx, xc + H * dxc, t + H)
    minus = phi(x - H * dx, xc - H * dxc, t - H)
    return (plus - minus) / (2 * H)


def _output(law, t, x, xc, r, w=np.zeros(2)):  # type: ignore[no-untyped-def]
    m = np.concatenate([x, _ydot(x, w)])
    u = np.zeros(2)
    diag = np.zeros(len(law.diagnostics))
    law_output(law, t, m, _ref(t, r), xc, u, diag)
    return u, diag


def _ismc_sigma(c, w):  # type: ignore[no-untyped-def]
    """sigma of (20) from its definition, with the measured (here: the plant's) e'."""
    def sigma(x, xc, t, r):  # type: ignore[no-untyped-def]
        ref = _ref(t, r)
        e = x[0:2] - ref[0:2]
        ed = _ydot(x, w) - ref[2:4]
        return ed + np.array([c[0], c[2]]) * e + np.array([c[1], c[3]]) * xc[0:2]
    return sigma


@settings(deadline=None)
@given(x=st.lists(state, min_size=4, max_size=4), s=st.lists(state, min_size=2, max_size=2),
       r=st.lists(refc, min_size=6, max_size=6), c=st.lists(gain, min_size=4, max_size=4),
       t=st.floats(0.0, 10.0), ric=st.booleans())
def test_ismc_equivalent_control_keeps_sigma_constant(x, s, r, c, t, ric):  # type: ignore[no-untyped-def]
    """ismc and ric-ismc (eta = 0, beta = 0) give u = u_eq, and u_eq makes sigma' = 0 (w = 0)."""
    gains = dict(c1=c[0], c2=c[1], c3=c[2], c4=c[3], beta1=0.0, beta2=0.0)
    if ric:
        law = RIC_ISMC.build({**gains, "eta11": 0.0, "eta12": 0.0, "eta21": 0.0, "eta22": 0.0})
    else:
        law = ISMC.build(gains)
    x, xc, r = np.array(x), np.array(s), np.array(r)
    w = np.zeros(2)
    u, diag = _output(law, t, x, xc, r)
    sig = _ismc_sigma(c, w)
    np.testing.assert_allclose(diag[0:2], sig(x, xc, t, r), rtol=1e-12, atol=1e-12)
    sdot = _flow_derivative(lambda a, b, tt: sig(a, b, tt, r), x, xc, t, u, w, law, r)
    scale = 1.0 + np.abs(u).max() + np.abs(x).max() ** 3
    assert np.all(np.abs(sdot) <= 1e-6 * scale), sdot


@settings(deadline=None)
@given(x=st.lists(state, min_size=4, max_size=4), s=st.lists(state, min_size=2, max_size=2),
       c=st.lists(st.floats(0.5, 20.0), min_size=4, max_size=4))
def test_printed_row2_of_22_does_not_keep_sigma_constant(x, s, c):  # type: ignore[no-untyped-def]
    """The printed (22) row 2, -(c3 + cos x1) f1 - 2 x2 f2 - c4 x2, leaves sigma2' = c3 (f2 - f1) != 0."""
    law = ISMC.build(dict(c1=c[0], c2=c[1], c3=c[2], c4=c[3], beta1=0.0, beta2=0.0))
    x, xc, r = np.array(x), np.array(s), np.zeros(6)
    w = np.zeros(2)
    f1, f2 = _ydot(x, w)
    if abs(f2 - f1) < 0.05:  # the two rows coincide where f1 = f2
        return
    u, _ = _output(law, 0.0, x, xc, r)
    printed = u.copy()
    # derived minus printed row 2 is -c3 f2 + c3 f1, so printed = derived + c3 (f2 - f1)
    printed[1] = u[1] + c[2] * (f2 - f1)
    sig = _ismc_sigma(c, w)
    sdot = _flow_derivative(lambda a, b, tt: sig(a, b, tt, r), x, xc, 0.0, printed, w, law, r)
    assert abs(sdot[0]) <= 1e-6 * (1 + np.abs(u).max() + np.abs(x).max() ** 3)
    assert abs(sdot[1]) > 0.5 * abs(c[2] * (f2 - f1)), sdot


def _ndob_sigma(c, l):  # type: ignore[no-untyped-def]
    """sigma of (17): nominal e' (from the plant with w = 0) + c e + c' int e + w_hat, w_hat = z + l x."""
    def sigma(x, xc, t, r):  # type: ignore[no-untyped-def]
        ref = _ref(t, r)
        e = x[0:2] - ref[0:2]
        ed = _ydot(x, np.zeros(2)) - ref[2:4]
        w_hat = xc[0:2] + l * x[0:2]
        return ed + np.array([c[0], c[2]]) * e + np.array([c[1], c[3]]) * xc[2:4] + w_hat
    return sigma


@settings(deadline=None)
@given(x=st.lists(state, min_size=4, max_size=4), s=st.lists(state, min_size=2, max_size=2),
       r=st.lists(refc, min_size=6, max_size=6), c=st.lists(gain, min_size=4, max_size=4),
       l=st.floats(1.0, 100.0), w=st.lists(st.floats(-3.0, 3.0), min_size=2, max_size=2),
       matched=st.booleans())
def test_ndob_ismc_keeps_sigma_constant(x, s, r, c, l, w, matched):  # type: ignore[no-untyped-def]
    """ndob-ismc with beta = 0: sigma' = 0 when w_hat = w (w = 0 = w_hat, or a constant w matched by w_hat).

    The matched case exercises Gamma(x) of (16): with the true disturbance w present and estimated
    exactly, the Gamma w_hat term must cancel its effect on sigma'.
    """
    law = NDOB_ISMC.build(dict(c11=c[0], c10=c[1], c21=c[2], c20=c[3], l=l, beta1=0.0, beta2=0.0))
    x, r = np.array(x), np.array(r)
    wv = np.array(w) if matched else np.zeros(2)
    xc = np.concatenate([wv - l * x[0:2], np.array(s)])  # z = w_hat - l x
    t = 0.3
    u, diag = _output(law, t, x, xc, r, wv)
    np.testing.assert_allclose(diag[2:4], wv, atol=1e-9)
    sig = _ndob_sigma(c, l)
    np.testing.assert_allclose(diag[0:2], sig(x, xc, t, r), rtol=1e-12, atol=1e-9)
    sdot = _flow_derivative(lambda a, b, tt: sig(a, b, tt, r), x, xc, t, u, wv, law, r)
    scale = 1.0 + np.abs(u).max() + np.abs(x).max() ** 3 + l * l * 1e-4
    assert np.all(np.abs(sdot) <= 1e-5 * scale), sdot


@settings(deadline=None)
@given(x=st.lists(state, min_size=4, max_size=4), r=st.lists(refc, min_size=6, max_size=6),
       c=st.lists(gain, min_size=4, max_size=4), l=st.floats(1.0, 100.0),
       w=st.lists(st.floats(-3.0, 3.0), min_size=2, max_size=2), matched=st.booleans())
def test_ndobc_error_dynamics(x, r, c, l, w, matched):  # type: ignore[no-untyped-def]
    """ndobc: e'' + c11 e' + c10 e = 0 (and the y2 analogue) on the plant with w_hat = w (0 or constant)."""
    law = NDOBC.build(dict(c11=c[0], c10=c[1], c21=c[2], c20=c[3], l=l))
    x, r = np.array(x), np.array(r)
    wv = np.array(w) if matched else np.zeros(2)
    xc = np.concatenate([wv - l * x[0:2], np.zeros(2)])
    t = 0.7
    u, _ = _output(law, t, x, xc, r, wv)
    ref = _ref(t, r)
    e = x[0:2] - ref[0:2]
    ed = _ydot(x, wv) - ref[2:4]  # the TRUE error derivative (disturbance included)
    edd = _flow_derivative(lambda a, b, tt: _ydot(a, wv) - _ref(tt, r)[2:4], x, xc, t, u, wv, law, r)
    resid = edd + np.array([c[0], c[2]]) * ed + np.array([c[1], c[3]]) * e
    scale = 1.0 + np.abs(u).max() + np.abs(x).max() ** 3
    assert np.all(np.abs(resid) <= 1e-6 * scale), resid
