"""``smric bench sim``: smric's simulation speed, as a ratio to compiled C measured in the same run.

Figures (see ``shared/bench/README.md`` for the workload):

* ``ours``: the reference workload (example plant, ``ismc`` with the nominal surface, c1..c4 = 4,
  beta = 2, paper disturbances, RK4 dt 1e-4, control recomputed at every stage) through
  :func:`~smric_cli.sim.engine.simulate_continuous`.  A warm-up call comes first, so numba's
  compile (or cache load) is excluded; the loop is timed on prebuilt tables (median of repeats)
  and the disturbance/reference table building is reported separately.
* ``c``: ``reference_loop rk4`` built once with ``gcc -O2`` into a cache keyed by its source hash.
* ``batch``: :func:`~smric_cli.sim.batch.simulate_batch` on plants perturbed by +-30 %, sampled
  ``ismc``-nominal controller at 1e-4 s, one RK4 substep; plant-steps per second and per core.
* ``whole_sim``: ``smric sim --plant example --controller ric-ismc`` as a subprocess, process start
  to log written (second of two runs, so the first fills numba's cache).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

#: Final state of the reference workload after 20 s (RK4), from ``shared/bench/README.md``.
REFERENCE_FINAL_RK4 = (0.28573681433546433, -1.0317363355662474, -1.2130987806917157, 2.05925917147158,
                       5.578698866249824, -12.791270997378488)
REFERENCE_NAME = Path("shared") / "bench" / "reference_loop.c"
DT = 1e-4
N_STEPS = 200_000


def workload(n_steps: int = N_STEPS, dt: float = DT) -> tuple[Any, Any, Any]:
    """Plant, law and continuous scenario of the reference workload."""
    from plants.example import PLANT
    from smric_cli.controllers.example import ISMC
    from smric_cli.signals import Constant, paper_w1, paper_w2
    from smric_cli.sim.engine import Scenario

    law = ISMC.build({"c1": 4, "c2": 4, "c3": 4, "c4": 4, "beta1": 2, "beta2": 2}, {"surface": "nominal"})
    scenario = Scenario(n_steps * dt, 0.0, 1, [paper_w1(), paper_w2()], [Constant(0.0), Constant(0.0)],
                        np.array([0.5, -0.5, 0.0, 0.0]), PLANT.param_vector(), step=dt)
    return PLANT, law, scenario


def find_reference(starts: Iterable[Path] | None = None) -> Path | None:
    """``shared/bench/reference_loop.c`` in the nearest ancestor of the cwd or of this package."""
    if starts is None:
        starts = (Path.cwd(), Path(__file__).resolve().parent)
    for start in starts:
        for d in (start, *start.parents):
            candidate = d / REFERENCE_NAME
            if candidate.is_file():
                return candidate
    return None


def cache_dir() -> Path:
    """Where built references live (``$XDG_CACHE_HOME/smric/bench``, default ``~/.cache``)."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "smric" / "bench"


def build_reference(source: Path, cache: Path | None = None) -> Path | None:
    """Compile ``source`` with ``gcc -O2`` once per source hash; ``None`` without a C compiler.

    Raises
    ------
    subprocess.CalledProcessError
        When the compiler fails.
    """
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    digest = hashlib.sha256(source.read_bytes()).hexdigest()[:16]
    out_dir = (cache or cache_dir()) / digest
    exe = out_dir / "reference_loop"
    if not exe.exists():
        out_dir.mkdir(parents=True, exist_ok=True)
        tmp = out_dir / f"reference_loop.{os.getpid()}.tmp"  # atomic: concurrent runs never see half a file
        subprocess.run([cc, "-O2", "-o", str(tmp), str(source), "-lm"], check=True, capture_output=True)
        os.replace(tmp, exe)
    return exe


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
    """Time the reference workload through smric: the loop ``simulate_continuous`` runs (tables
    excluded, reported separately), end to end, and the generic function-pointer loop for scale."""
    from smric_cli.sim import codegen, loops
    from smric_cli.sim.engine import choose_loop, continuous_tables, simulate_continuous

    plant, law, scenario = workload(n_steps, dt)
    final = simulate_continuous(plant, law, scenario)  # warm-up: compile or load numba's cache
    which = choose_loop(plant, law)
    wtab, rtab, n = continuous_tables(scenario)
    z = np.zeros(plant.n_states + len(law.states))
    zg = np.zeros_like(z)
    x0 = np.asarray(scenario.x0, dtype=np.float64)
    g = law.gain_vector
    kernels = (plant.rhs, plant.measure, law.init, law.output, law.deriv)
    generic = loops.continuous_loop if which != "python" else loops.continuous_loop_py

    def run_generic() -> None:
        generic(*kernels, x0, scenario.params, g, len(law.states), len(law.diagnostics), wtab, rtab, n,
                scenario.step, len(plant.measurements), len(plant.inputs), law.needs_ydot, zg)

    if which == "specialised":
        fast = codegen.loops_for(plant, law).continuous

        def run_loop() -> None:
            fast(x0, scenario.params, g, wtab, rtab, n, scenario.step, law.needs_ydot, z)
    else:
        run_loop = run_generic
    loop_s = _median_time(run_loop, repeats)
    generic_s = _median_time(run_generic, repeats) if which == "specialised" else loop_s
    if which != "specialised":
        z = zg
    tables_s = _median_time(lambda: continuous_tables(scenario), repeats)
    total_s = _median_time(lambda: simulate_continuous(plant, law, scenario), repeats)
    return {"method": "rk4", "loop": which, "n_steps": n, "dt": dt, "repeats": repeats, "loop_s": loop_s,
            "per_step_us": loop_s / n * 1e6, "generic_per_step_us": generic_s / n * 1e6, "tables_s": tables_s,
            "per_step_us_end_to_end": total_s / n * 1e6, "final": [float(v) for v in final],
            "final_loop": [float(v) for v in z]}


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

    from smric_cli.sim import vecmath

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


def time_whole_sim() -> dict[str, Any]:
    """``smric sim`` start to log written (second of two subprocess runs), or why it was skipped."""
    import importlib.util

    if importlib.util.find_spec("smric_cli.cli.sim") is None:
        return {"skipped": "smric sim is not available yet"}
    exe = shutil.which("smric")
    cmd = [exe] if exe else [sys.executable, "-m", "smric_cli.cli.main"]
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(2):
            out = Path(tmp) / f"run{i}"
            t0 = time.perf_counter()
            proc = subprocess.run([*cmd, "sim", "--plant", "example", "--controller", "ric-ismc", "--out",
                                   str(out), "--no-report"], capture_output=True, text=True)
            times.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                return {"skipped": f"smric sim failed ({proc.returncode}): {proc.stderr.strip()[-300:]}"}
    return {"seconds": times[1], "first_seconds": times[0]}


def run(n_steps: int = N_STEPS, repeats: int = 5, reference: Path | None = None, batch: int = 10_000,
        batch_duration: float = 20.0, single_thread: bool = True, whole_sim: bool = True,
        echo: Callable[[str], None] | None = None) -> dict[str, Any]:
    """All figures of ``smric bench sim`` as a dict (``echo`` gets progress notes)."""
    import numba

    say = echo or (lambda _msg: None)
    result: dict[str, Any] = {"threads": numba.get_num_threads()}
    say("timing the reference workload through smric ...")
    result["ours"] = ours = time_ours(n_steps, DT, repeats)
    src = reference if reference is not None else find_reference()
    if src is None:
        result["c"] = {"skipped": "shared/bench/reference_loop.c not found (use --reference)"}
    else:
        exe = build_reference(Path(src))
        if exe is None:
            result["c"] = {"skipped": "no C compiler"}
        else:
            say(f"running {exe} rk4 ...")
            result["c"] = c = run_reference(exe, "rk4", n_steps, DT)
            result["ratio_to_c"] = ours["per_step_us"] / c["per_step_us"]
            result["max_diff_vs_c"] = float(np.max(np.abs(np.array(ours["final"]) - np.array(c["final"]))))
    if n_steps == N_STEPS:
        result["max_diff_vs_readme"] = float(np.max(np.abs(np.array(ours["final"]) - REFERENCE_FINAL_RK4)))
    say("timing sines (libm, libmvec) ...")
    result["sines"] = time_sines()
    if batch > 0:
        for kind in BATCH_WORKLOADS:
            key = "batch" if kind == "monte-carlo" else "batch_reference"
            say(f"batch ({kind}) of {batch} plants over {batch_duration} s ...")
            result[key] = time_batch(batch, batch_duration, kind=kind)
            if single_thread and result["threads"] > 1:
                say("... and with 1 thread")
                result[f"{key}_1_thread"] = time_batch(batch, batch_duration, threads=1, kind=kind)
            if result[key]["vector_math"]:
                say("... and with libm's sines (the scalar loops' bits)")
                result[f"{key}_libm"] = time_batch(batch, batch_duration, kind=kind, vector_math=False)
    if whole_sim:
        say("timing smric sim (two runs) ...")
        result["whole_sim"] = time_whole_sim()
    return result


def format_lines(r: dict[str, Any]) -> list[str]:
    """The human-readable summary, one figure per line."""
    ours = r["ours"]
    lines = [f"ours  RK4: {ours['per_step_us']:.4g} us/step ({ours['loop']} loop, median of {ours['repeats']}; "
             f"tables {ours['tables_s'] * 1e3:.3g} ms extra, end to end {ours['per_step_us_end_to_end']:.4g} us/step)",
             f"ours  RK4 generic function-pointer loop: {ours['generic_per_step_us']:.4g} us/step "
             "(third-party kernels without scalar cores)"]
    c = r.get("c", {})
    if "skipped" in c:
        lines.append(f"C     RK4: skipped ({c['skipped']})")
    else:
        lines.append(f"C     RK4: {c['per_step_us']:.4g} us/step (gcc -O2, median of {c['repeats']})")
        lines.append(f"ratio to C: {r['ratio_to_c']:.3g}x")
        lines.append(f"final state vs C: max |diff| = {r['max_diff_vs_c']:.3g} "
                     f"({'OK' if r['max_diff_vs_c'] <= 1e-6 else 'MISMATCH'}, tolerance 1e-6)")
    if "max_diff_vs_readme" in r:
        lines.append(f"final state vs README: max |diff| = {r['max_diff_vs_readme']:.3g}")
    if "sines" in r:
        sn = r["sines"]
        vec = (f"libmvec {sn['libmvec_ns']:.3g} ns ({sn['vector_width']} lanes)" if sn["vector_available"]
               else f"libmvec unavailable ({sn['vector_reason']})")
        lines.append(f"sines: libm {sn['libm_ns']:.3g} ns, {vec} per sin over {sn['n']} angles")
    c_us = c.get("per_step_us")  # the same run's C step: a yardstick that drifts with the machine
    for key in ("batch", "batch_1_thread", "batch_libm", "batch_reference", "batch_reference_1_thread",
                "batch_reference_libm"):
        if key in r:
            b = r[key]
            lines.append(f"batch {b['workload']} ({b['controller']}, controller every {b['period']:g} s, "
                         f"{b['substeps']} RK4 substeps; {b['n_plants']} plants, {b['duration']:g} s, "
                         f"{b['threads']} thread(s), {b['method']}, {'libmvec' if b['vector_math'] else 'libm'} "
                         f"sines): {b['plant_steps_per_s'] / 1e6:.3g} M "
                         f"RK4 plant-steps/s, {b['plant_steps_per_s_per_core'] / 1e6:.3g} M/s per core"
                         + (f"; a plant-step on one core takes {1e6 / b['plant_steps_per_s_per_core'] / c_us:.3g}x "
                            "a C trajectory step" if c_us else ""))
    w = r.get("whole_sim")
    if w is not None:
        lines.append(f"whole smric sim: skipped ({w['skipped']})" if "skipped" in w
                     else f"whole smric sim: {w['seconds']:.3g} s (first run {w['first_seconds']:.3g} s)")
    return lines
