"""Vector sin/cos (libmvec) against libm; the plants' TrigSplit against their rhs; the batch's two maths."""

from __future__ import annotations

import dataclasses

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from smric_plants.example import PLANT
from smric_plants.example.dynamics import rhs_core
from smric_cli.controllers.example import ISMC, NDOB_ISMC, NDOBC, RIC_ISMC
from smric_cli.errors import ConfigError
from smric_cli.kernels import vecmath
from smric_cli.sensors import build_sensor
from smric_cli.sim.batch import perturb, simulate_batch
from smric_cli.sim.engine import Scenario, simulate
from smric_cli.signals import Constant, paper_w1, paper_w2

numba = pytest.importorskip("numba")
if not vecmath.HAVE_NUMBA:
    pytest.skip("numba is not in use (SMRIC_NO_JIT)", allow_module_level=True)


@numba.njit
def _apply(name_is_sin, src, dst, vector):  # type: ignore[no-untyped-def]
    if name_is_sin:
        vecmath.vsin(src, dst, vector)
    else:
        vecmath.vcos(src, dst, vector)


def _ulps(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Distance in units of the last place of ``want`` (exact zeros compare absolutely)."""
    return np.abs(got - want) / np.spacing(np.maximum(np.abs(want), np.finfo(float).tiny))


@pytest.mark.parametrize("name", ["sin", "cos"])
def test_vector_functions_within_4_ulp_of_libm(name: str) -> None:
    rng = np.random.default_rng(0)
    # small angles (plants), a few turns, large arguments (range reduction), every tail length
    src = np.concatenate([rng.uniform(-1, 1, 4001), rng.uniform(-50, 50, 4001), rng.uniform(-1e6, 1e6, 999),
                          [0.0, -0.0, 1e-300, math.pi, -math.pi / 2, 1e22]])
    want = np.sin(src) if name == "sin" else np.cos(src)
    dst = np.empty_like(src)
    _apply(name == "sin", src, dst, True)
    assert _ulps(dst, want).max() <= 4.0  # glibc's documented bound for libmvec
    assert np.copysign(1.0, dst[4001 * 2 + 999 + 1]) == (-1.0 if name == "sin" else 1.0)  # sin(-0) = -0
    _apply(name == "sin", src, dst, False)  # the scalar route is libm itself
    np.testing.assert_array_equal(dst, want)


def test_special_values_follow_libm() -> None:
    src = np.array([np.nan, np.inf, -np.inf] * 8)
    for is_sin in (True, False):
        dst = np.zeros_like(src)
        _apply(is_sin, src, dst, True)
        assert np.isnan(dst).all()


def test_disabled_by_environment_with_a_reason() -> None:
    code = "from smric_cli.kernels import vecmath as v; print(v.AVAILABLE, v.WIDTH, v.REASON)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"SMRIC_NO_VECMATH": "1", "PATH": ""}).stdout.split(maxsplit=2)
    assert out[:2] == ["False", "1"] and "SMRIC_NO_VECMATH" in out[2]


finite = st.floats(-20, 20, allow_nan=False)


@given(x=st.tuples(finite, finite, finite, finite), u=st.tuples(finite, finite), w=st.tuples(finite, finite),
       scale=st.lists(st.floats(0.5, 1.5), min_size=10, max_size=10))
def test_example_trig_split_is_its_rhs_bit_for_bit(x, u, w, scale) -> None:
    p = PLANT.kernel_params(PLANT.param_vector() * np.array(scale))
    split = PLANT.core.trig
    args = split.args(0.0, x, p)
    values = tuple(getattr(math, f)(a) for f, a in zip(split.funcs, args))
    assert split.given(0.0, x, u, w, p, values) == rhs_core(0.0, x, u, w, p)
    assert split.given.py_func(0.0, x, u, w, p, values) == rhs_core.py_func(0.0, x, u, w, p)


LAWS = [NDOBC.build({}, {})] + [spec.build({}, {"switching": sw}) for spec in (NDOB_ISMC, ISMC, RIC_ISMC)
                                 for sw in ("sgn", "sat", "tanh")] + [ISMC.build({}, {"surface": "nominal"})]


@given(m=st.tuples(*[finite] * 6), ref=st.tuples(*[finite] * 6), xc=st.tuples(*[finite] * 4),
       law=st.sampled_from(LAWS))
def test_example_law_output_splits_are_their_cores_bit_for_bit(m, ref, xc, law) -> None:
    core, g = law.core, law.record
    xc = xc[:len(law.states)]
    args = core.trig.args(0.0, m, ref, xc, g)
    values = tuple(getattr(math, f)(a) for f, a in zip(core.trig.funcs, args))
    want = core.output(0.0, m, ref, xc, g)
    got = core.trig.given(0.0, m, ref, xc, g, values)
    np.testing.assert_array_equal(np.array(got[0] + got[1]), np.array(want[0] + want[1]))  # NaN-aware


def test_trig_split_names_checked() -> None:
    from smric_cli.kernels import TrigSplit

    with pytest.raises(ValueError, match="'tan'"):
        TrigSplit(args=lambda t, x, p: (x[0],), funcs=("tan",), given=lambda *a: a)


def _scenario(duration: float) -> Scenario:
    return Scenario(duration, 1e-3, 10, [paper_w1(), paper_w2()], [Constant(0.0), Constant(0.0)],
                    np.array([0.5, -0.5, 0.0, 0.0]), PLANT.param_vector())


@pytest.mark.skipif(not vecmath.AVAILABLE, reason=f"libmvec not usable here: {vecmath.REASON}")
@pytest.mark.parametrize("law", [RIC_ISMC.build({}, {}), ISMC.build({}, {"surface": "nominal"}),
                                 NDOB_ISMC.build({}, {})], ids=["ric-ismc", "ismc-sgn", "ndob-ismc"])
def test_batch_vector_math_agrees_with_libm(law) -> None:
    # 8 s spans the disturbance onset at 4 s; 70 plants fill one block and part of a second.  NDOB-ISMC
    # is measured by encoders: the loop module tests/test_batch.py's variants compile (one compile)
    P = perturb(PLANT, 70, 0.3, seed=5)
    sensor = build_sensor(PLANT, {"kind": "encoders"}) if law.name == "ndob-ismc" else None
    a = simulate_batch(PLANT, law, _scenario(8.0), P, onset=4.0, residual_from=6.0, vector_math=True, sensor=sensor)
    b = simulate_batch(PLANT, law, _scenario(8.0), P, onset=4.0, residual_from=6.0, vector_math=False, sensor=sensor)
    assert a.vector_math and not b.vector_math
    np.testing.assert_array_equal(a.rows, b.rows)
    for name in ("iae", "ise", "emax", "eres", "efinal", "x_final", "xc_final"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-12, err_msg=name)


def test_vector_math_requested_where_impossible_is_one_clear_error() -> None:
    law = RIC_ISMC.build({}, {})
    P = PLANT.param_vector()[None, :]
    with pytest.raises(ConfigError, match="vector math is not available: the python loop"):
        simulate_batch(PLANT, law, _scenario(0.01), P, onset=0.0, method="python", vector_math=True)
    with pytest.raises(ConfigError, match="'auto', true or false"):
        simulate_batch(PLANT, law, _scenario(0.01), P, onset=0.0, vector_math="yes")
    res = simulate_batch(PLANT, law, _scenario(0.01), P, onset=0.0, method="python")  # auto: quietly libm
    assert not res.vector_math


@pytest.mark.skipif(not vecmath.AVAILABLE, reason=f"libmvec not usable here: {vecmath.REASON}")
def test_two_angles_sin_and_cos_through_the_batch() -> None:
    from trig_plant import PLANT as TRIG

    law = RIC_ISMC.build({}, {})
    P = perturb(TRIG, 20, 0.3, seed=2)
    sc = _scenario(5.0)
    exact = simulate_batch(TRIG, law, sc, P, onset=4.0, method="compiled", vector_math=False)
    vector = simulate_batch(TRIG, law, sc, P, onset=4.0, method="compiled", vector_math=True)
    nominal = simulate_batch(PLANT, law, sc, P, onset=4.0, vector_math=False)
    one = simulate(TRIG, law, dataclasses.replace(sc, params=P[3]))  # the sampled loop, with libm
    np.testing.assert_array_equal(exact.x_final[3], one.x[-1])
    for name in ("iae", "ise", "emax", "eres", "efinal", "x_final", "xc_final", "rows"):
        np.testing.assert_allclose(getattr(vector, name), getattr(exact, name), rtol=1e-9, atol=1e-12, err_msg=name)
    assert not np.array_equal(nominal.x_final, exact.x_final)  # the cosine term is really there
