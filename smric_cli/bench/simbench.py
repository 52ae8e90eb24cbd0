"""``smric bench sim``: smric's simulation speed, as a ratio to compiled C measured in the same run.

Figures:

* ``ours``: the reference workload (example plant, ``ismc`` with the nominal surface, c1..c4 = 4,
  beta = 2, paper disturbances, RK4 dt 1e-4, control recomputed at every stage; see the header of
  ``smric_cli/bench/reference_loop.c``) through :func:`~smric_cli.sim.engine.simulate_continuous`.
  A warm-up call comes first, so numba's compile (or cache load) is excluded; the loop is timed on
  prebuilt tables (median of repeats) and the disturbance/reference table building is reported
  separately.
* ``c``: the same workload in C, ``smric_cli/bench/reference_loop.c`` (shipped in the package),
  built once with ``gcc -O2 -ffp-contract=off`` into a per-user cache keyed by the hash of the
  source, compiler and flags.  Its final state equals ours to the last bit (``bits_equal_c``).
* ``batch``: :func:`~smric_cli.sim.batch.simulate_batch` on plants perturbed by +-30 %, sampled
  ``ismc``-nominal controller at 1e-4 s, one RK4 substep; plant-steps per second and per core.
* ``whole_sim``: the default ``smric sim`` (with its report) as a subprocess of this very checkout
  (``python -m smric_cli`` with this interpreter, never another ``smric`` on the PATH), process
  start to report written; the second of two runs, so the first fills numba's cache; and one run
  with ``--no-report``.

The built reference lives in smric's compile cache (:mod:`smric_cli.cache`, kind ``c``): it is run
only if it, its recorded digest and its folder pass the cache's one rule (owner, permissions, content).
"""

from __future__ import annotations

import hashlib
import importlib.resources
import dataclasses
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from smric_cli import cache

#: Final state of the reference workload after 20 s (RK4, dt 1e-4): x1..x4, z1, z2, as the project brief's C
#: reference gives it (it expands u (22); its values are kept here, so nothing outside the package is needed).  smric computes u as the framework's (47) - b + (49),
#: another operation order: its final state (and the packaged C's, bit for bit) is within 1e-15 of these
#: (x4 one ulp off); tests/test_bench_reference.py asserts both.
REFERENCE_FINAL_RK4 = (0.28573681433546433, -1.0317363355662474, -1.2130987806917157, 2.05925917147158,
                       5.578698866249824, -12.791270997378488)
#: The reference's source, a file of this package.
REFERENCE_SOURCE = "reference_loop.c"
#: Compiler flags: no FMA contraction (aarch64 and -march=native would fuse otherwise, changing bits).
CFLAGS = ("-O2", "-ffp-contract=off")
DT = 1e-4
N_STEPS = 200_000


def workload(n_steps: int = N_STEPS, dt: float = DT) -> tuple[Any, Any, Any]:
    """Plant, law and continuous scenario of the reference workload."""
    from smric_plants.example import PLANT
    from smric_cli.controllers.example import ISMC
    from smric_cli.signals import Constant, paper_w1, paper_w2
    from smric_cli.sim.engine import Scenario

    law = ISMC.build({"c1": 4, "c2": 4, "c3": 4, "c4": 4, "beta1": 2, "beta2": 2}, {"surface": "nominal"})
    scenario = Scenario(n_steps * dt, 0.0, 1, [paper_w1(), paper_w2()], [Constant(0.0), Constant(0.0)],
                        np.array([0.5, -0.5, 0.0, 0.0]), PLANT.param_vector(), step=dt)
    return PLANT, law, scenario


def find_reference() -> Path:
    """Path of the packaged C reference (a regular file in any normal install)."""
    path = Path(str(importlib.resources.files(__package__) / REFERENCE_SOURCE))
    if not path.is_file():  # pragma: no cover - a broken install (package data not included)
        from smric_cli.errors import SmricError

        raise SmricError(f"{path}: the packaged C reference is missing (reinstall smric)")
    return path


def build_reference(source: Path, echo: Callable[[str], None] | None = None) -> Path | None:
    """Compile ``source`` once per (source, compiler, flags) hash into the compile cache (kind ``c``);
    ``None`` without a C compiler.

    Parameters
    ----------
    source
        A C file with the interface of ``reference_loop.c`` (``rk4|euler [n] [dt] [repeats]``).
    echo
        Unused (kept for callers); the cache says itself, once, when it cannot be used.

    Raises
    ------
    subprocess.CalledProcessError
        When the compiler fails.
    """
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None

    def compile_to(out: Path) -> None:
        subprocess.run([cc, *CFLAGS, "-o", str(out), str(source), "-lm"], check=True, capture_output=True, text=True)

    digest = hashlib.sha256(source.read_bytes() + "\0".join((cc, *CFLAGS)).encode()).hexdigest()[:16]
    return cache.binary(f"reference_loop-{digest}", compile_to)


def run_reference(exe: Path, mode: str = "rk4", n_steps: int = N_STEPS, dt: float = DT,
                  repeats: int = 10) -> dict[str, Any]:
    """Run the C reference and parse its JSON line."""
    out = subprocess.run([str(exe), mode, str(n_steps), repr(dt), str(repeats)], check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])  # type: ignore[no-any-return]


def _median_time(fn: Callable[[], Any], repeats: int) -> float:
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_ours(n_steps: int = N_STEPS, dt: float = DT, repeats: int = 5) -> dict[str, Any]:
    """Time the reference workload through smric: the generated continuous loop that
    ``simulate_continuous`` runs (tables excluded, reported separately), and end to end."""
    from smric_cli import loopgen
    from smric_cli.sim.engine import choose_loop, continuous_tables, simulate_continuous

    plant, law, scenario = workload(n_steps, dt)
    final = simulate_continuous(plant, law, scenario)  # warm-up: compile or load numba's cache
    which = choose_loop(plant, law)
    wtab, rtab, n = continuous_tables(scenario, law.preview)
    z = np.zeros(plant.n_states + len(law.states))
    x0 = np.asarray(scenario.x0, dtype=np.float64)
    params = plant.kernel_params(scenario.params)
    loop = loopgen.loops_for(plant, law, compiled=which == "compiled").continuous

    def run_loop() -> None:
        loop(x0, params, law.record, wtab, rtab, n, scenario.step, law.needs_ydot, z)

    loop_s = _median_time(run_loop, repeats)
    tables_s = _median_time(lambda: continuous_tables(scenario, law.preview), repeats)
    total_s = _median_time(lambda: simulate_continuous(plant, law, scenario), repeats)
    return {"method": "rk4", "loop": which, "n_steps": n, "dt": dt, "repeats": repeats, "loop_s": loop_s,
            "per_step_us": loop_s / n * 1e6, "tables_s": tables_s,
            "per_step_us_end_to_end": total_s / n * 1e6, "final": [float(v) for v in final],
            "final_loop": [float(v) for v in z]}


def time_tick(config: str = "example", controller: str = "ric-ismc", n: int = 20_000) -> dict[str, Any]:
    """Median and p99 of one ``Controller.step`` from Python (the real-time loop's update), in us.

    Measured on a closed loop with the ``PlantStepper`` (only ``step`` is timed), so the law sees
    realistic measurements; a warm-up of 1000 ticks first.
    """
    from smric_cli.config import build_run, load_config
    from smric_cli.controllers.tick import Controller
    from smric_cli.sim.engine import sampled_tables
    from smric_cli.sim.stepper import PlantStepper

    cfg, origin = load_config(config)
    cfg.setdefault("sim", {})["duration"] = (n + 1000) * cfg.get("controller", {}).get("period", 1e-3)
    run = build_run(cfg, origin, controller)
    sc = run.scenario
    ctl = Controller(run.plant, run.law, run.sensor, sc.period, sc.substeps)
    plant = PlantStepper(run.plant, run.law, sc.params, sc.x0, sc.period, sc.substeps, sc.disturbances, run.sensor)
    _, rtab, _, _ = sampled_tables(sc, run.law.preview)
    dt = ctl.nominal_dt
    times = np.empty(n)
    clock = time.perf_counter_ns
    for k in range(n + 1000):
        raw = plant.raw()
        t0 = clock()
        u = ctl.step(k * dt, dt, raw, rtab[k])
        t1 = clock()
        if k >= 1000:
            times[k - 1000] = (t1 - t0) * 1e-3
        plant.advance(u)
    return {"config": config, "controller": controller, "ticks": n, "median_us": float(np.median(times)),
            "p99_us": float(np.percentile(times, 99))}


def time_ce150(n_plants: int = 1000, duration: float = 60.0, single_duration: float = 60.0) -> dict[str, Any]:
    """CE 150 speed (``configs/ce150.toml``, I-SMRIC at 1 ms with encoders): one helicopter's simulated
    seconds per wall second, and a batch's helicopter-seconds per wall second per core."""
    import numba

    from smric_cli.config import build_run, load_config
    from smric_cli.sim.batch import perturb, simulate_batch
    from smric_cli.sim.engine import simulate

    cfg, origin = load_config("ce150")
    cfg["sim"]["duration"] = single_duration
    run = build_run(cfg, origin, "smric")
    simulate(run.plant, run.law, dataclasses.replace(run.scenario, duration=0.1), sensor=run.sensor)  # warm-up
    one_s = _median_time(lambda: simulate(run.plant, run.law, run.scenario, sensor=run.sensor), 3)
    loop_s = _time_sampled_loop(run, 3)
    mc = cfg["monte_carlo"]
    cfg["sim"]["duration"] = duration
    run = build_run(cfg, origin, "smric")
    P = perturb(run.plant, n_plants, mc["uncertainty"], mc["seed"], names=mc["params"], ranges=mc["ranges"])
    simulate_batch(run.plant, run.law, dataclasses.replace(run.scenario, duration=0.1), P[:64], onset=0.0,
                   sensor=run.sensor)  # warm-up
    t0 = time.perf_counter()
    simulate_batch(run.plant, run.law, run.scenario, P, onset=5.0, sensor=run.sensor)
    batch_s = time.perf_counter() - t0
    threads = numba.get_num_threads()
    return {"single_duration": single_duration, "single_wall_s": one_s,
            "single_realtime_factor": single_duration / one_s, "single_loop_s": loop_s,
            "single_loop_realtime_factor": single_duration / loop_s, "n_plants": n_plants, "duration": duration,
            "batch_wall_s": batch_s, "threads": threads,
            "heli_s_per_s_per_core": n_plants * duration / batch_s / threads}


def _time_sampled_loop(run: Any, repeats: int) -> float:
    """Median seconds of the generated ``sampled`` loop alone over ``run``'s scenario (its tables, log
    arrays and states prebuilt, as :func:`~smric_cli.sim.engine.simulate` makes them)."""
    from smric_cli import loopgen
    from smric_cli.sim.engine import choose_loop, sampled_tables

    plant, law, sensor, sc = run.plant, run.law, run.sensor, run.scenario
    wtab, rtab, n_rows, h = sampled_tables(sc, law.preview)
    nx, nu = plant.n_states, len(plant.inputs)
    logs = (np.zeros((n_rows, nx)), np.zeros((n_rows, len(sensor.measurements))), np.zeros((n_rows, nu)),
            np.zeros((n_rows, nu)), np.zeros((n_rows, len(law.diagnostics))),
            np.zeros((n_rows, len(law.states) + len(sensor.states))))
    lo, hi = np.array(plant.u_min, dtype=np.float64), np.array(plant.u_max, dtype=np.float64)
    loop = loopgen.loops_for(plant, law, sensor, compiled=choose_loop(plant, law) == "compiled").sampled
    p, ntab = plant.kernel_params(sc.params), sensor.noise_table(n_rows)
    needs_dx = law.needs_ydot if sensor.kind == "ideal" else sensor.needs_dx

    def once() -> None:
        st = np.zeros(nx + nu + len(law.states) + len(sensor.states))
        st[:nx] = sc.x0
        RB = np.zeros((sensor.delay + 1, len(sensor.raw_names)))
        loop(0, n_rows, st, RB, p, law.record, sensor.params, wtab, rtab, ntab, sc.substeps, h, needs_dx, lo, hi,
             *logs)

    once()
    return _median_time(once, repeats)


BATCH_WORKLOADS = ("monte-carlo", "reference")


def _batch_setup(kind: str, duration: float) -> tuple[Any, Any, Any]:
    """Plant, law and scenario of a batch workload.

    ``monte-carlo``: what ``smric sim --monte-carlo`` runs with the shipped ``configs/example.toml``
    (ric-ismc, 1 kHz controller, 10 RK4 substeps).  ``reference``: the reference workload's
    controller and plant with the controller sampled at every 1e-4 s RK4 step (the harder case:
    one controller evaluation per plant-step).
    """
    import dataclasses

    from smric_cli.config import build_run, load_config

    if kind == "monte-carlo":
        cfg, origin = load_config("example")
        run = build_run(cfg, origin)
        return run.plant, run.law, dataclasses.replace(run.scenario, duration=duration)
    plant, law, sc = workload()
    return plant, law, dataclasses.replace(sc, duration=duration, period=DT, substeps=1)


def time_batch(n_plants: int = 10_000, duration: float = 20.0, uncertainty: float = 0.3, seed: int = 0,
               threads: int | None = None, method: str = "auto", kind: str = "monte-carlo",
               vector_math: bool | str = "auto") -> dict[str, Any]:
    """Monte Carlo batch throughput (warm-up on a tiny batch first, so compile time is excluded)."""
    import dataclasses

    import numba

    from smric_cli.sim.batch import perturb, simulate_batch

    plant, law, scenario = _batch_setup(kind, duration)
    params = perturb(plant, n_plants, uncertainty, seed)
    before = numba.get_num_threads()
    try:
        if threads is not None:
            numba.set_num_threads(threads)
        warm = dataclasses.replace(scenario, duration=10 * scenario.period)
        simulate_batch(plant, law, warm, params[:2], onset=4.0, method=method, vector_math=vector_math)
        t0 = time.perf_counter()
        res = simulate_batch(plant, law, scenario, params, onset=4.0, method=method, vector_math=vector_math)
        elapsed = time.perf_counter() - t0
        used = numba.get_num_threads()
    finally:
        numba.set_num_threads(before)
    steps = n_plants * (res.n_rows - 1) * scenario.substeps  # RK4 plant-steps
    t1 = time.perf_counter()
    res.to_table()
    return {"workload": kind, "controller": law.name, "period": scenario.period, "substeps": scenario.substeps,
            "n_plants": n_plants, "duration": duration, "uncertainty": uncertainty, "threads": used,
            "method": res.method, "vector_math": res.vector_math, "elapsed_s": elapsed,
            "plant_steps_per_s": steps / elapsed,
            "plant_steps_per_s_per_core": steps / elapsed / used, "table_s": time.perf_counter() - t1,
            "finite_fraction": float(np.mean(res.finite))}


def time_sines(n: int = 4096, repeats: int = 200) -> dict[str, Any]:
    """ns per ``sin`` over an array of plant-sized angles: libm element by element, and libmvec."""
    import numba

    from smric_cli.kernels import vecmath

    @numba.njit
    def loop(src, dst, vector, reps):  # type: ignore[no-untyped-def]
        for _ in range(reps):
            vecmath.vsin(src, dst, vector)

    src = np.random.default_rng(0).uniform(-1.0, 1.0, n)
    dst = np.empty_like(src)
    out: dict[str, Any] = {"n": n, "repeats": repeats, "vector_width": vecmath.WIDTH,
                           "vector_available": vecmath.AVAILABLE, "vector_reason": vecmath.REASON}
    for key, vector in (("libm_ns", False), ("libmvec_ns", True)):
        loop(src, dst, vector, 1)
        t0 = time.perf_counter()
        loop(src, dst, vector, repeats)
        out[key] = (time.perf_counter() - t0) / (n * repeats) * 1e9
    return out


def smric_command() -> list[str]:
    """How to start the smric of this checkout: this interpreter, ``-m smric_cli`` (never whatever
    ``smric`` comes first on the PATH, which may be another installed copy)."""
    return [sys.executable, "-m", "smric_cli"]


def time_whole_sim(runs: int = 2) -> dict[str, Any]:
    """The default ``smric sim`` (with its report), process start to files written.

    ``runs`` runs with the report (the first fills numba's cache; the last is the figure), then
    one with ``--no-report``.  A failed run gives ``{"skipped": why}``.
    """
    times: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(runs + 1):
            extra = ["--no-report"] if i == runs else []
            t0 = time.perf_counter()
            proc = subprocess.run([*smric_command(), "sim", "--out", str(Path(tmp) / f"run{i}"), *extra],
                                  capture_output=True, text=True)
            times.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                return {"skipped": f"smric sim failed ({proc.returncode}): {proc.stderr.strip()[-300:]}"}
    return {"seconds": times[runs - 1], "first_seconds": times[0], "no_report_seconds": times[runs],
            "command": "smric sim (the default run, with its report)"}


#: RK4 plant-steps/s of each batch variant on the machine the README figures come from (2-core VM,
#: both threads unless "1 thread"), for the duration estimate only: (workload, variant) -> rate.
_EST_RATES = {("monte-carlo", "vector"): 80e6, ("monte-carlo", "1 thread"): 45e6, ("monte-carlo", "libm"): 22e6,
              ("reference", "vector"): 18e6, ("reference", "1 thread"): 9e6, ("reference", "libm"): 5e6}
_EST_WHOLE_SIM_S = 4.0            # one warm `smric sim` with its report
_EST_FIXED_S = 10.0               # the trajectory timings, sines, C build and warm-ups


def expected_seconds(n_steps: int = N_STEPS, repeats: int = 5, batch: int = 10_000, batch_duration: float = 20.0,
                     single_thread: bool = True, whole_sim: bool = True, threads: int = 2,
                     libm_batch: bool = True) -> float:
    """A rough duration of :func:`run` with these options (warm numba cache), so the user knows what
    they wait for; the batches dominate.  Not a measurement: the rates above are (one full run took
    15 min there, 13 of them in the batches)."""
    steps = batch * batch_duration / DT
    variants = ["vector"] + (["1 thread"] if single_thread and threads > 1 else []) + (["libm"] if libm_batch else [])
    batches = sum(steps / _EST_RATES[(kind, v)] for kind in BATCH_WORKLOADS for v in variants) if batch else 0.0
    ours = n_steps * 2e-7 * (3 * repeats + 2)
    return _EST_FIXED_S + ours + batches + (3 * _EST_WHOLE_SIM_S if whole_sim else 0.0)


#: ``--quick``: every figure, smaller: well under a minute once numba's cache is warm.
QUICK = {"repeats": 3, "batch": 1_000, "batch_duration": 2.0, "single_thread": False, "whole_sim": False,
         "libm_batch": False}


def run(n_steps: int = N_STEPS, repeats: int = 5, reference: Path | None = None, batch: int = 10_000,
        batch_duration: float = 20.0, single_thread: bool = True, whole_sim: bool = True,
        echo: Callable[[str], None] | None = None, libm_batch: bool = True, ce150: int = 0) -> dict[str, Any]:
    """All figures of ``smric bench sim`` as a dict (``echo`` gets progress notes).

    Parameters
    ----------
    reference
        Another C reference with the same interface (default: the packaged one).
    libm_batch
        Also time each batch with libm's sines (when it ran with libmvec's).
    ce150
        Helicopters in the CE 150 batch (0: no CE 150 figures).
    """
    import numba

    from smric_cli.bench.machine import describe

    say = echo or (lambda _msg: None)
    result: dict[str, Any] = {"threads": numba.get_num_threads(), "machine": describe(),
                              "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    say("timing the reference workload through smric ...")
    result["ours"] = ours = time_ours(n_steps, DT, repeats)
    src = Path(reference) if reference is not None else find_reference()
    result["c_source"] = str(src)
    exe = build_reference(src, echo=say)
    if exe is None:
        result["c"] = {"skipped": "no C compiler (gcc or cc) on the PATH"}
    else:
        say(f"running {exe} rk4 ...")
        result["c"] = c = run_reference(exe, "rk4", n_steps, DT)
        result["ratio_to_c"] = ours["per_step_us"] / c["per_step_us"]
        diff = np.array(ours["final"]) - np.array(c["final"])
        result["max_diff_vs_c"] = float(np.max(np.abs(diff)))
        result["bits_equal_c"] = bool(np.array_equal(np.array(ours["final"]), np.array(c["final"])))
    if n_steps == N_STEPS:
        result["max_diff_vs_published"] = float(np.max(np.abs(np.array(ours["final"]) - REFERENCE_FINAL_RK4)))
    say("timing Controller.step of the example's ric-ismc from Python ...")
    result["tick"] = time_tick(n=max(2000, 4000 * repeats))
    if ce150 > 0:
        say(f"CE 150: one helicopter over 60 s, and a batch of {ce150} over 60 s ...")
        result["ce150"] = time_ce150(ce150)
    say("timing sines (libm, libmvec) ...")
    result["sines"] = time_sines()
    if batch > 0:
        for kind in BATCH_WORKLOADS:
            key = "batch" if kind == "monte-carlo" else "batch_reference"
            say(f"batch ({kind}) of {batch} plants over {batch_duration:g} s "
                f"({batch * batch_duration / DT:.3g} plant-steps) ...")
            result[key] = time_batch(batch, batch_duration, kind=kind)
            if single_thread and result["threads"] > 1:
                say("... and with 1 thread")
                result[f"{key}_1_thread"] = time_batch(batch, batch_duration, threads=1, kind=kind)
            if libm_batch and result[key]["vector_math"]:
                say("... and with libm's sines (the scalar loops' bits)")
                result[f"{key}_libm"] = time_batch(batch, batch_duration, kind=kind, vector_math=False)
    if whole_sim:
        say("timing the default smric sim (two runs with the report, one without) ...")
        result["whole_sim"] = time_whole_sim()
    return result


def _batches(r: dict[str, Any]) -> list[dict[str, Any]]:
    """The batch figures of a result, in the order they are printed."""
    keys = ("batch", "batch_1_thread", "batch_libm", "batch_reference", "batch_reference_1_thread",
            "batch_reference_libm")
    return [r[k] for k in keys if k in r]


def format_lines(r: dict[str, Any]) -> list[str]:
    """The human-readable summary, one figure per line."""
    ours = r["ours"]
    lines = [f"ours  RK4: {ours['per_step_us']:.4g} us/step ({ours['loop']} loop, median of {ours['repeats']}; "
             f"tables {ours['tables_s'] * 1e3:.3g} ms extra, end to end {ours['per_step_us_end_to_end']:.4g} us/step)"]
    c = r.get("c", {})
    if "skipped" in c:
        lines.append(f"C     RK4: skipped ({c['skipped']})")
    else:
        lines.append(f"C     RK4: {c['per_step_us']:.4g} us/step ({' '.join(CFLAGS)}, median of {c['repeats']}; "
                     f"{Path(r.get('c_source', REFERENCE_SOURCE)).name})")
        lines.append(f"ratio to C: {r['ratio_to_c']:.3g}x")
        lines.append("final state vs C: " + ("identical to the last bit" if r["bits_equal_c"] else
                                             f"DIFFERENT, max |diff| = {r['max_diff_vs_c']:.3g}"))
    if "max_diff_vs_published" in r:
        lines.append(f"final state vs the brief's reference values (simbench.REFERENCE_FINAL_RK4, from a C code that "
                     f"expands u (22), another operation order): max |diff| = {r['max_diff_vs_published']:.3g}")
    if "sines" in r:
        sn = r["sines"]
        vec = (f"libmvec {sn['libmvec_ns']:.3g} ns ({sn['vector_width']} lanes)" if sn["vector_available"]
               else f"libmvec unavailable ({sn['vector_reason']})")
        lines.append(f"sines: libm {sn['libm_ns']:.3g} ns, {vec} per sin over {sn['n']} angles")
    c_us = c.get("per_step_us")  # the same run's C step: a yardstick that drifts with the machine
    for b in _batches(r):
        lines.append(f"batch {b['workload']} ({b['controller']}, controller every {b['period']:g} s, "
                     f"{b['substeps']} RK4 substeps; {b['n_plants']} plants, {b['duration']:g} s, "
                     f"{b['threads']} thread(s), {b['method']}, {'libmvec' if b['vector_math'] else 'libm'} "
                     f"sines): {b['plant_steps_per_s'] / 1e6:.3g} M "
                     f"RK4 plant-steps/s, {b['plant_steps_per_s_per_core'] / 1e6:.3g} M/s per core"
                     + (f"; a plant-step on one core takes {1e6 / b['plant_steps_per_s_per_core'] / c_us:.3g}x "
                        "a C trajectory step" if c_us else ""))
    if "tick" in r:
        tk = r["tick"]
        lines.append(f"Controller.step from Python ({tk['controller']} on {tk['config']}, the real-time update): "
                     f"median {tk['median_us']:.3g} us, p99 {tk['p99_us']:.3g} us over {tk['ticks']} ticks")
    if "ce150" in r:
        h = r["ce150"]
        lines.append(f"CE 150 (smric, 1 ms, encoders): one helicopter {h['single_realtime_factor']:.4g}x real time "
                     f"end to end (the loop alone {h.get('single_loop_realtime_factor', float('nan')):.4g}x); "
                     f"batch of {h['n_plants']} x {h['duration']:g} s: {h['heli_s_per_s_per_core']:.4g} "
                     f"helicopter-s per wall s per core ({h['threads']} threads)")
    w = r.get("whole_sim")
    if w is not None:
        lines.append(f"whole smric sim: skipped ({w['skipped']})" if "skipped" in w
                     else f"whole smric sim (default run, with its report): {w['seconds']:.3g} s warm "
                          f"(first run {w['first_seconds']:.3g} s; without the report {w['no_report_seconds']:.3g} s)")
    return lines


def format_markdown(r: dict[str, Any], command: str) -> list[str]:
    """The figures as the rows of the README's performance table (figure | measured), headed by the
    command and the machine they come from, so that the README's numbers are this output pasted."""
    from smric_cli.bench.machine import one_line

    ours, c = r["ours"], r.get("c", {})
    lines = [f"Generated by `{command}` on {one_line(r['machine'])}, {r['date']}, numba threads {r['threads']}.",
             "", "| figure | measured |", "|---|---|"]
    if "skipped" in c:
        lines.append(f"| the benchmark workload, one trajectory (RK4, 1e-4 s) | {ours['per_step_us']:.3g} us/step; "
                     f"C skipped ({c['skipped']}) |")
    else:
        bits = "bit for bit equal" if r["bits_equal_c"] else f"max diff {r['max_diff_vs_c']:.3g}"
        lines.append(f"| the benchmark workload, one trajectory (the example under `ismc`, RK4, `u` at every stage, "
                     f"{ours['n_steps']:,} steps of 1e-4 s) | {ours['per_step_us']:.3g} us/step against the C "
                     f"reference's {c['per_step_us']:.3g} us/step in the same run: **{r['ratio_to_c']:.2f}x C**; "
                     f"final state {bits} |")
    if "tick" in r:
        tk = r["tick"]
        lines.append(f"| `Controller.step` from Python ({tk['controller']} on {tk['config']}: sensor host side, law, "
                     f"saturation, state update) | median **{tk['median_us']:.2g} us**, p99 {tk['p99_us']:.2g} us |")
    c_us = c.get("per_step_us")
    for b in _batches(r):
        rel = f"; a plant-step {1e6 / b['plant_steps_per_s_per_core'] / c_us:.2f}x a C step" if c_us else ""
        lines.append(f"| Monte Carlo `{b['workload']}` ({b['controller']}, {b['n_plants']} plants x "
                     f"{b['duration']:g} s, {b['threads']} thread(s), {'libmvec' if b['vector_math'] else 'libm'} "
                     f"sines) | {b['plant_steps_per_s_per_core'] / 1e6:.3g} M RK4 plant-steps/s per core{rel} |")
    if "ce150" in r:
        h = r["ce150"]
        lines.append(f"| CE 150, one helicopter (`configs/ce150.toml`: I-SMRIC, 1 ms, encoders, 2 RK4 substeps; "
                     f"`simulate` end to end, {h['single_duration']:g} s) | **{h['single_realtime_factor']:.0f}x** "
                     f"real time (the generated loop alone, tables prebuilt: "
                     f"{h.get('single_loop_realtime_factor', float('nan')):.0f}x) |")
        lines.append(f"| CE 150, batch of {h['n_plants']} perturbed helicopters x {h['duration']:g} s, "
                     f"{h['threads']} thread(s) | **{h['heli_s_per_s_per_core']:.0f}** helicopter-s per wall s "
                     f"per core |")
    if "sines" in r:
        sn = r["sines"]
        vec = f"libmvec {sn['libmvec_ns']:.2g} ns ({sn['vector_width']} lanes)" if sn["vector_available"] else "no libmvec"
        lines.append(f"| one `sin` over {sn['n']} angles | libm {sn['libm_ns']:.2g} ns, {vec} |")
    w = r.get("whole_sim")
    if w is not None and "skipped" not in w:
        lines.append(f"| the default `smric sim` with its report, warm | {w['seconds']:.3g} s (without the report "
                     f"{w['no_report_seconds']:.3g} s) |")
    return lines
