"""simulate_batch: equivalence to simulate, determinism, compiled == Python, perturb."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from smric_plants.example import PLANT
from smric_cli import loopgen
from smric_cli.errors import ConfigError
from smric_cli.controllers.example import ISMC, NDOB_ISMC, RIC_ISMC
from smric_cli.signals import Constant, Sine, paper_w1, paper_w2
from smric_cli.sim.batch import perturb, simulate_batch
from smric_cli.sim.engine import Scenario, simulate

ISMC_NOMINAL = ISMC.build({"c1": 4, "c2": 4, "c3": 4, "c4": 4}, {"surface": "nominal"})
COMPILED = loopgen.compiles(PLANT, ISMC_NOMINAL)


def needs(method: str) -> None:
    """Skip a test of a compiled loop where nothing is compiled (``SMRIC_NO_JIT=1``)."""
    if method == "compiled" and not COMPILED:
        pytest.skip(f"the {method} loop needs compiled kernels (SMRIC_NO_JIT or no numba)")


RIC_MEASURED = RIC_ISMC.build({}, {"switching": "sat", "phi": 0.05})


def scenario(duration: float = 1.0, period: float = 1e-3, substeps: int = 2) -> Scenario:
    # disturbances start at t = 4 in the paper; shift the onset so a short run sees them
    return Scenario(duration, period, substeps, [paper_w1(), paper_w2()],
                    [Sine(0.2, 2.0), Constant(0.1)], np.array([0.5, -0.5, 0.0, 0.0]), PLANT.param_vector())


def metrics_from_log(resp, onset: float, residual_from: float) -> dict[str, np.ndarray]:
    e = np.abs(resp.y - resp.ref[:, :2])
    on = resp.t >= onset
    integ = on.copy()
    integ[-1] = False  # left Riemann sum: the last tick holds for no period
    T = resp.scenario.period
    return {"iae": (e[integ] * T).sum(0), "ise": (e[integ] ** 2 * T).sum(0), "emax": e[on].max(0),
            "eres": e[resp.t >= residual_from].max(0), "efinal": e[-1]}


@pytest.mark.plumbing  # one generated source through two entry points: wiring, not the mathematics
@pytest.mark.parametrize("law", [ISMC_NOMINAL, RIC_MEASURED], ids=["ismc-nominal", "ric-ismc-measured"])
@pytest.mark.parametrize("method", ["python", "auto"])
def test_single_nominal_plant_matches_simulate(law, method) -> None:
    needs(method)
    full = method == "auto"  # the Python loop is slow: a shorter run
    sc = scenario(duration=2.0 if full else 0.3)
    onset, rf = (0.3, 1.0) if full else (0.1, 0.2)
    resp = simulate(PLANT, law, sc)
    res = simulate_batch(PLANT, law, sc, PLANT.param_vector()[None, :], onset=onset, residual_from=rf,
                         method=method)
    ref = metrics_from_log(resp, onset, rf)
    for name, value in ref.items():
        np.testing.assert_allclose(getattr(res, name)[0], value, rtol=0, atol=1e-9, err_msg=name)
    if not res.vector_math:  # the same loop and the same libm: the same bits
        np.testing.assert_array_equal(res.x_final[0], resp.x[-1])
    np.testing.assert_allclose(res.x_final[0], resp.x[-1], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(res.xc_final[0], resp.xc[-1], rtol=1e-12, atol=1e-14)
    assert res.finite[0] and res.rows[0] == len(resp.t)


@pytest.mark.plumbing  # one generated source through two entry points: wiring, not the mathematics
def test_compiled_batch_equals_python_batch_bitwise_on_perturbed_plants() -> None:
    needs("compiled")
    P = perturb(PLANT, 37, 0.3, seed=3)  # not a multiple of the thread count
    sc = scenario(duration=0.1)
    for law in (ISMC_NOMINAL, RIC_MEASURED):
        a = simulate_batch(PLANT, law, sc, P, onset=0.05, method="python")
        b = simulate_batch(PLANT, law, sc, P, onset=0.05, method="compiled", vector_math=False)
        assert a.method == "python" and b.method == "compiled" and not b.vector_math
        for name in ("iae", "ise", "emax", "eres", "efinal", "x_final", "xc_final", "rows"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.plumbing  # one generated source through two entry points: wiring, not the mathematics
@pytest.mark.parametrize("method", ["compiled"])
def test_independent_of_chunking_and_threads(method) -> None:
    needs(method)
    numba = pytest.importorskip("numba")
    P = perturb(PLANT, 20, 0.3, seed=1)
    sc = scenario(duration=0.3)
    base = simulate_batch(PLANT, ISMC_NOMINAL, sc, P, onset=0.0, method=method)
    seen: list[int] = []
    chunked = simulate_batch(PLANT, ISMC_NOMINAL, sc, P, onset=0.0, chunk=3, progress=seen.append,
                             method=method)
    assert seen == [3] * 6 + [2]
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        single = simulate_batch(PLANT, ISMC_NOMINAL, sc, P, onset=0.0, method=method)
    finally:
        numba.set_num_threads(before)
    for other in (chunked, single):
        for name in ("iae", "ise", "emax", "eres", "efinal", "x_final", "xc_final", "rows"):
            np.testing.assert_array_equal(getattr(base, name), getattr(other, name), err_msg=name)


def test_divergence_is_reported_like_simulate() -> None:
    # a huge input gain makes the sampled sliding-mode loop blow up within the run
    params = PLANT.param_vector({"b1": 1e6, "b2": 1e6})
    sc = scenario(duration=0.5)
    resp = simulate(PLANT, ISMC_NOMINAL, dataclasses.replace(sc, params=params))
    assert not resp.completed
    P = np.vstack([PLANT.param_vector(), params])
    for method in ("python", "compiled") if COMPILED else ("python",):
        res = simulate_batch(PLANT, ISMC_NOMINAL, sc, P, onset=0.0, residual_from=0.0, method=method)
        assert res.finite.tolist() == [True, False]
        assert res.rows[1] == len(resp.t)
        ref = metrics_from_log(resp, 0.0, 0.0)
        # the last kept tick of a stopped run is not the scenario's last, so it is integrated too
        last = np.abs(resp.y[-1] - resp.ref[-1, :2]) * sc.period
        np.testing.assert_allclose(res.iae[1], ref["iae"] + last, rtol=1e-12)
        np.testing.assert_array_equal(res.emax[1], ref["emax"])
        np.testing.assert_array_equal(res.efinal[1], ref["efinal"])


def test_plain_python_plant_that_diverges_stops_like_a_compiled_one() -> None:
    # math.sin(inf) raises in Python where compiled code returns NaN: the Python path must stop, not crash
    sc = dataclasses.replace(scenario(duration=0.5), params=PLANT.param_vector({"b1": 1e6, "b2": 1e6}))
    slow = simulate(PLANT, ISMC_NOMINAL, sc, loop="python")
    assert slow.loop == "python" and not slow.completed and "non-finite" in slow.message
    if COMPILED:
        fast = simulate(PLANT, ISMC_NOMINAL, sc)
        assert len(slow.t) == len(fast.t)
    res = simulate_batch(PLANT, ISMC_NOMINAL, sc, sc.params[None, :], onset=0.0, method="python")
    assert res.method == "python" and res.rows[0] == len(slow.t) and np.isnan(res.x_final[0]).all()


def test_python_guard_turns_math_errors_into_nan() -> None:
    from smric_cli.loopgen.pyguard import nan_on_math_error

    import math

    guarded = nan_on_math_error(lambda x: (math.sin(x), 1.0), (math.nan, math.nan))
    assert guarded(0.0) == (0.0, 1.0)
    assert all(math.isnan(v) for v in guarded(math.inf))
    with pytest.raises(ValueError, match="not arithmetic"):
        nan_on_math_error(lambda: (_ for _ in ()).throw(ValueError("not arithmetic")), (math.nan,))()


def test_perturb_seeded_and_bounded() -> None:
    a = perturb(PLANT, 500, 0.3, seed=7)
    b = perturb(PLANT, 500, 0.3, seed=7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, perturb(PLANT, 500, 0.3, seed=8))
    nominal = PLANT.param_vector()
    np.testing.assert_array_equal(a[0], nominal)
    ratio = a[1:] / nominal
    assert ratio.min() >= 0.7 and ratio.max() <= 1.3 and ratio.std() > 0.1
    only = perturb(PLANT, 50, 0.3, seed=7, names=["a1", "b2"], nominal_first=False)
    changed = np.any(only != nominal, axis=0)
    assert [n for n, c in zip(PLANT.params, changed) if c] == ["a1", "b2"]
    with pytest.raises(ConfigError, match="nope"):
        perturb(PLANT, 5, 0.3, names=["nope"])


def test_to_table_has_one_row_per_plant() -> None:
    P = perturb(PLANT, 4, 0.3, seed=0)
    res = simulate_batch(PLANT, ISMC_NOMINAL, scenario(duration=0.05), P, onset=0.0)
    tab = res.to_table()
    assert tab.num_rows == 4
    for col in ("run", "a1", "kw2", "iae_y1", "ise_y2", "emax_y1", "eres_y2", "efinal_y1", "finite",
                "x1_final", "int_e2_final"):
        assert col in tab.column_names
    np.testing.assert_array_equal(tab.column("a1").to_numpy(), P[:, 0])


def test_stopped_plants_have_no_final_state_on_any_path() -> None:
    P = np.vstack([PLANT.param_vector(), PLANT.param_vector({"b1": 1e6, "b2": 1e6})])
    sc = scenario(duration=0.1)
    for method in ("python", "compiled") if COMPILED else ("python",):
        res = simulate_batch(PLANT, RIC_MEASURED, sc, P, onset=0.1, method=method)
        assert res.finite.tolist() == [True, False], method
        assert np.isfinite(res.x_final[0]).all() and np.isnan(res.x_final[1]).all(), method
        assert np.isnan(res.xc_final[1]).all(), method


@pytest.mark.parametrize("method", ["python", "compiled"])
def test_variants_give_each_plant_the_bits_of_its_own_batch(method) -> None:
    """Designs x plants as the lanes of one batch (tune's generation): plant b under variants[variant_of[b]]
    gives exactly what a batch of that design alone gives, with every gain and option per lane."""
    needs(method)
    from smric_cli.sensors import build_sensor

    P = perturb(PLANT, 5, 0.3, seed=4)
    sc = scenario(duration=0.2 if method == "python" else 0.5)
    # NDOB-ISMC, encoders: the module tests/test_vecmath.py's ndob-ismc case compiles too (one compile)
    laws = [NDOB_ISMC.build({"c11": c}, {"switching": sw, "phi": 0.05})
            for c, sw in ((2.0, "sat"), (5.0, "sgn"), (3.0, "tanh"))]
    sensors = [build_sensor(PLANT, {"kind": "encoders", "counts_per_rev": cpr, "tau_d": td})
               for cpr, td in ((4096, 0.01), (1024, 0.004), (2048, 0.02))]
    order = np.array([2, 0, 1, 1, 0, 2, 0, 1, 2, 2, 1, 0, 0, 1, 2])  # interleaved: lanes of one block differ
    rows = np.array([b % 5 for b in range(15)])
    res = simulate_batch(PLANT, laws[0], sc, P[rows], onset=0.1, sensor=sensors[0], method=method,
                         vector_math=False, variants=list(zip(laws, sensors)), variant_of=order)
    for v, (law, sensor) in enumerate(zip(laws, sensors)):
        alone = simulate_batch(PLANT, law, sc, P, onset=0.1, sensor=sensor, method=method, vector_math=False)
        for b in np.flatnonzero(order == v):
            for name in ("iae", "ise", "emax", "eres", "efinal", "x_final", "xc_final", "rows", "sat_any", "tv_rate"):
                np.testing.assert_array_equal(getattr(res, name)[b], getattr(alone, name)[rows[b]], err_msg=name)
    with pytest.raises(ConfigError, match="same record layout"):
        simulate_batch(PLANT, laws[0], sc, P, onset=0.1, variants=[(laws[0], sensors[0]), (ISMC_NOMINAL, sensors[0])],
                       variant_of=np.zeros(5, dtype=int), sensor=sensors[0])
    with pytest.raises(ConfigError, match="structure and noise"):
        simulate_batch(PLANT, laws[0], sc, P, onset=0.1, sensor=sensors[0],
                       variants=[(laws[0], build_sensor(PLANT, {"kind": "encoders", "noise": 1e-3}))],
                       variant_of=np.zeros(5, dtype=int))


def test_blocks_over_threads_give_the_bits_of_one_thread() -> None:
    """Three blocks (150 plants, 64 lanes each) over two threads equal the same batch on one thread, bit for
    bit; ``over_blocks`` runs every block once, on up to numba's thread setting, and passes an error on."""
    numba = pytest.importorskip("numba")
    import threading

    from smric_cli.loopgen import threads

    needs("compiled")
    P = perturb(PLANT, 150, 0.3, seed=8)
    sc = scenario(duration=0.2)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = simulate_batch(PLANT, ISMC_NOMINAL, sc, P, onset=0.0)
        ran: list[tuple[int, str]] = []
        threads.over_blocks(5, lambda b: ran.append((b, threading.current_thread().name)))
        numba.set_num_threads(1)
        one = simulate_batch(PLANT, ISMC_NOMINAL, sc, P, onset=0.0)
        alone: list[tuple[int, str]] = []
        threads.over_blocks(3, lambda b: alone.append((b, threading.current_thread().name)))
    finally:
        numba.set_num_threads(before)
    for name in ("iae", "ise", "emax", "eres", "efinal", "x_final", "xc_final", "rows", "sat_any", "tv_rate"):
        np.testing.assert_array_equal(getattr(two, name), getattr(one, name), err_msg=name)
    assert sorted(b for b, _ in ran) == [0, 1, 2, 3, 4]
    if numba.config.NUMBA_NUM_THREADS >= 2:
        assert all(n.startswith("smric-batch") for _, n in ran)
    assert alone == [(0, "MainThread"), (1, "MainThread"), (2, "MainThread")]  # one thread: in the caller, in order

    def boom(b: int) -> None:
        if b == 2:
            raise ValueError("block 2")
    with pytest.raises(ValueError, match="block 2"):
        threads.over_blocks(4, boom)


def test_python_blocks_run_in_the_callers_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    """The Python loops hold the GIL and numpy's error state is per thread: their blocks are not spread,
    whatever the thread setting (a pool would fail this test)."""
    import threading

    from smric_cli.loopgen import threads

    names: list[str] = []
    threads.over_blocks(3, lambda b: names.append(threading.current_thread().name), spread=False)
    assert names == [threading.current_thread().name] * 3

    def no_pool(*_: object, **__: object) -> None:
        raise AssertionError("a Python batch spread its blocks over threads")
    monkeypatch.setattr(threads, "threads", lambda: 4)
    monkeypatch.setattr(threads, "ThreadPoolExecutor", no_pool)
    res = simulate_batch(PLANT, ISMC_NOMINAL, scenario(duration=0.02), perturb(PLANT, 130, 0.3, seed=2), onset=0.0,
                         method="python")  # three blocks
    assert res.method == "python" and res.finite.all()
