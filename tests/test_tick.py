"""The one tick and the one stepper from Python equal the logged simulation, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from smric_cli.config import build_run, load_config
from smric_cli.controllers.tick import Controller
from smric_cli.kernels import HAVE_NUMBA
from smric_cli.sensors import build_sensor
from smric_cli.sim.engine import simulate, sampled_tables
from smric_cli.sim.stepper import PlantStepper

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="the Python-callable tick runs the compiled module")


def _closed_loop(run, sensor, n_ticks: int):  # type: ignore[no-untyped-def]
    """Controller.step and PlantStepper tick by tick, as the real-time loop with the sim transport does."""
    sc = run.scenario
    ctl = Controller(run.plant, run.law, sensor, sc.period, sc.substeps)
    plant = PlantStepper(run.plant, run.law, sc.params, sc.x0, sc.period, sc.substeps, sc.disturbances, sensor,
                         chunk=97)  # a chunk that does not divide the run: tables reloaded mid-way
    _, rtab, _, _ = sampled_tables(sc, None)
    U, XC, M = [], [], []
    for k in range(n_ticks):
        raw = plant.raw()
        u = ctl.step(k * ctl.nominal_dt, ctl.nominal_dt, raw, rtab[k])
        U.append(u.copy())
        XC.append(np.concatenate([ctl.xc, ctl.ss]))
        M.append(ctl.m.copy())
        plant.advance(u)
    return np.array(U), np.array(XC), np.array(M)


@pytest.mark.plumbing  # one generated source through two entry points: wiring, not the mathematics
@pytest.mark.parametrize("name", ["ric-ismc", "ndob-ismc", "ismc"])
def test_step_and_stepper_equal_simulate_bit_for_bit(name: str) -> None:
    cfg, origin = load_config("example")
    cfg["sim"]["duration"] = 6.0  # through the disturbance onset at 4 s
    run = build_run(cfg, origin, name)
    sensor = build_sensor(run.plant)
    resp = simulate(run.plant, run.law, run.scenario)
    U, XC, M = _closed_loop(run, sensor, len(resp.t))
    np.testing.assert_array_equal(U, resp.u)
    np.testing.assert_array_equal(XC, resp.xc)
    np.testing.assert_array_equal(M[:, :4], resp.m[:, :4])


@pytest.mark.plumbing  # one generated source through two entry points: wiring, not the mathematics
def test_encoder_sensor_with_noise_and_delay_equal_simulate_bit_for_bit() -> None:
    cfg, origin = load_config("example")
    cfg["sim"]["duration"] = 5.0
    run = build_run(cfg, origin, "ric-ismc")
    sensor = build_sensor(run.plant, {"kind": "encoders", "counts_per_rev": 2 ** 16, "noise": 1e-4, "delay": 2,
                                      "tau_d": 0.005, "seed": 3})
    resp = simulate(run.plant, run.law, run.scenario, sensor=sensor)
    assert resp.completed
    U, XC, M = _closed_loop(run, sensor, len(resp.t))
    np.testing.assert_array_equal(U, resp.u)
    np.testing.assert_array_equal(XC, resp.xc)
    np.testing.assert_array_equal(M, resp.m)
    assert resp.xc.shape[1] == len(run.law.states) + len(sensor.states)


def test_tustin_differentiator_tracks_a_ramp_and_quantises() -> None:
    """For a ramp of slope a, s/(tau s + 1) settles at a; positions are whole counts times q.

    The filter itself is compared with scipy's bilinear discretisation in tests/test_discretisation.py;
    here: on a quantised ramp its mean over the last second is the slope to within two counts per
    second (the staircase's own end effects), 1 % of the slope.
    """
    cfg, origin = load_config("example")
    run = build_run(cfg, origin, "ismc")
    sensor = build_sensor(run.plant, {"kind": "encoders", "counts_per_rev": 1024, "tau_d": 0.01})
    ctl = Controller(run.plant, run.law, sensor, 1e-3, 1)
    q = 2 * np.pi / 1024
    ref = np.zeros(6)
    a = 0.7
    v = []
    for k in range(1400):
        pos = a * k * 1e-3
        raw = np.array([np.floor(pos / q + 0.5), 0.0, 0.0, 0.0])
        ctl.step(k * 1e-3, 1e-3, raw, ref)
        assert ctl.m[0] == raw[0] * q
        v.append(ctl.m[4])
    assert abs(np.mean(v[-1000:]) - a) < 2 * q / 1.0


def test_step_returns_its_own_view_and_reset_starts_again() -> None:
    """step() hands back its preallocated output (no array per tick); reset() clears every state."""
    cfg, origin = load_config("example")
    run = build_run(cfg, origin, "ric-ismc")
    ctl = Controller(run.plant, run.law, build_sensor(run.plant), 1e-3, 10)
    raw, ref = np.zeros(6), np.zeros(6)
    u = ctl.step(0.0, 1e-3, raw, ref)
    assert u is ctl.u and np.all(np.isfinite(u))
    ctl.reset()
    assert ctl.k == 0 and not ctl.xc.any()


@pytest.mark.plumbing  # one generated source through two entry points: wiring, not the mathematics
def test_simulate_in_chunks_gives_the_bits_of_one_call() -> None:
    cfg, origin = load_config("example")
    cfg["sim"]["duration"] = 5.0
    run = build_run(cfg, origin, "ric-ismc")
    # the sensor structure of the test above (delay 2): the same compiled module, compiled once per run
    sensor = build_sensor(run.plant, {"kind": "encoders", "counts_per_rev": 2 ** 14, "delay": 2, "noise": 1e-4})
    whole = simulate(run.plant, run.law, run.scenario, sensor=sensor)
    seen: list[int] = []
    parts = simulate(run.plant, run.law, run.scenario, sensor=sensor, progress=seen.append, chunk=777)
    assert sum(seen) == len(whole.t) and len(seen) == -(-len(whole.t) // 777)
    for a, b in ((whole.x, parts.x), (whole.u, parts.u), (whole.xc, parts.xc), (whole.m, parts.m)):
        np.testing.assert_array_equal(a, b)
