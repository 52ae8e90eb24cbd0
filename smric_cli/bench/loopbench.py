"""The measurements behind ``smric bench loop`` (the command is :mod:`smric_cli.cli.benchloop`).

Kept apart from the command so that ``smric bench loop --help`` imports neither numpy nor the drivers.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
import tempfile

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import click
import numpy as np

from smric_drivers.base import Sample, Transport

RT_BENCH = {"priority": 80, "mlock": True, "timer_slack_ns": 1000, "spin": 5e-5, "gc": "freeze"}
#: Alternating (without, with) runs of ``--plot``.
PLOT_PAIRS = 3


def _summary(lat: np.ndarray, comp: np.ndarray, overruns: int, skipped: int, ticks: int) -> dict[str, Any]:
    def p(a: np.ndarray, q: float) -> float:
        return float(np.percentile(a, q) * 1e6) if a.size else math.nan

    return {"ticks": ticks, "overruns": overruns, "skipped": skipped,
            "lateness_us": {"p50": p(lat, 50), "p99": p(lat, 99), "max": float(lat.max() * 1e6) if lat.size else math.nan},
            "compute_us": {"p50": p(comp, 50), "p99": p(comp, 99), "max": float(comp.max() * 1e6) if comp.size else math.nan}}


def bare_loop(rate: float, duration: float, spin: float) -> dict[str, Any]:
    """The scheduler with an empty tick on the real clock."""
    from smric_cli.timing.clock import MonotonicClock
    from smric_cli.timing.scheduler import OverrunPolicy, Scheduler

    n = int(round(duration * rate)) + 1
    sch = Scheduler(1.0 / rate, n_ticks=n, clock=MonotonicClock(spin=spin), policy=OverrunPolicy(0, 0))
    sch.run(lambda k, t, dt: None)
    k = sch.kept()
    return _summary(sch.lateness[:k], sch.compute[:k], sch.overruns, sch.skipped, sch.rows)


class ReplayTransport(Transport):
    """Recorded raw readings, one per read; writes go nowhere (the ``update`` part)."""

    name = "replay"

    def _configure(self, settings: Mapping[str, Any]) -> None:
        self._raws = np.asarray(settings["raws"], dtype=np.float64)
        self.raw_names = tuple(settings["raw_names"])
        self.input_names = tuple(settings["input_names"])
        self._k = 0

    def _activate(self) -> None:
        self._k = 0

    def _read(self, sample: Sample) -> None:
        sample.raw[:] = self._raws[self._k % len(self._raws)]
        sample.seq = self._k
        sample.fresh = True
        self._k += 1

    def _write(self, u: np.ndarray) -> None:
        pass


def _example_run(duration: float, rate: float) -> tuple[Any, dict[str, Any]]:
    from smric_cli.config import build_run, load_config
    from smric_cli.loop.session import split_run_sections

    cfg, origin = load_config("example")
    cfg["sim"]["duration"] = duration
    cfg["controller"]["period"] = 1.0 / rate
    sim_cfg, sections = split_run_sections(cfg)
    return build_run(sim_cfg, origin, "ric-ismc"), sections


def full_cycle(rate: float, duration: float, rt: Mapping[str, Any], transport: str, port_args: dict[str, Any],
               run: Any = None, sections: dict[str, Any] | None = None, plot: str | None = None) -> dict[str, Any]:
    """``smric run`` itself, logging to a temporary folder."""
    from smric_drivers.base import TransportError
    from smric_cli.loop.session import prepare

    if run is None:
        run, sections = _example_run(duration, rate)
    sections = {**(sections or {}), "rt": dict(rt)}
    with tempfile.TemporaryDirectory(prefix="smric-bench-loop-") as tmp:
        rr = prepare(run, sections, transport, out=Path(tmp), transport_settings=port_args, rate=rate,
                     duration=duration, speed=1.0, log_name="bench", plot=plot)
        result, path = rr.execute()
        sch = rr.runner.scheduler
        k = sch.kept()
        import pyarrow.parquet as pq

        if path is None:  # the transport did not open
            raise TransportError(f"bench loop: {result.reason.label}: {result.detail}")
        rows_in_log = pq.read_metadata(path).num_rows
    out = _summary(sch.lateness[:k], sch.compute[:k], sch.overruns, sch.skipped, sch.rows)
    out.update(stop=result.reason.label, rows_logged=int(rows_in_log), rows_lost=int(result.rows - rows_in_log),
               transport=transport, rt={n: r.took_effect for n, r in rr.rt.records.items()})
    rtt = getattr(rr.transport, "round_trip", None)
    if rtt is not None:  # the wires: command written -> the first sample echoing it read (smric_drivers.base.RoundTrip)
        out["round_trip_us"] = rtt.stats_us()
    if rr.live is not None:
        out["live"] = dict(rr.live.close())
    return out


def _cycle_with_plot(rate: float, duration: float, rt: Mapping[str, Any]) -> dict[str, Any]:
    """The sim full cycle with ``--plot`` to a receiving socket of this process (read after the run)."""
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        sock.bind(("127.0.0.1", 0))
        out = full_cycle(rate, duration, rt, "sim", {}, plot=f"udp://127.0.0.1:{sock.getsockname()[1]}")
        sock.setblocking(False)
        n = 0
        while True:
            try:
                sock.recv(65536)
            except BlockingIOError:
                break
            n += 1
        out["datagrams_received"] = n
    finally:
        sock.close()
    return out


def update_only(ticks: int) -> dict[str, Any]:
    """The per-tick update of the example's ric-ismc on recorded readings, in lockstep."""
    from smric_cli.controllers.tick import Controller
    from smric_cli.timing.clock import MonotonicClock
    from smric_cli.loop.runner import Runner
    from smric_cli.loop.safety import Safety, safety_config
    from smric_cli.timing.scheduler import OverrunPolicy, Scheduler
    from smric_cli.loop.session import warm_up
    from smric_cli.logs.journal import JournalWriter
    from smric_cli.logs.schema import log_schema
    from smric_cli.sensors import build_sensor
    from smric_cli.sim.engine import simulate
    from smric_cli.signals import tick_references

    run, _ = _example_run(min(20.0, ticks * 1e-3), 1000.0)
    plant, law, sc = run.plant, run.law, run.scenario
    sensor = build_sensor(plant)
    resp = simulate(plant, law, sc, sensor=sensor)
    raws = resp.m[:, :len(sensor.raw_names)]  # the ideal sensor's raw readings are its measurement
    tr = ReplayTransport()
    tr.configure({"raws": raws, "raw_names": sensor.raw_names, "input_names": plant.inputs})
    ctl = Controller(plant, law, sensor, sc.period, sc.substeps)
    warm_up(ctl, len(sensor.raw_names), law.ref_width(len(plant.outputs)))
    cfg = safety_config({}, inputs=plant.inputs, u_min=plant.u_min, u_max=plant.u_max, outputs=plant.outputs,
                        measurements=sensor.measurements, params=plant.params)
    refs = tick_references(sc.references, ticks, sc.period, law.preview)
    schema = log_schema(plant, law, states=False, disturbances=False, raw=tr.raw_names,
                        counters=tuple(tr.counters), seq=True)
    sch = Scheduler(sc.period, n_ticks=ticks, clock=MonotonicClock(), policy=OverrunPolicy(0, 0), speed=math.inf)
    with tempfile.TemporaryDirectory(prefix="smric-bench-update-") as tmp:
        sink = JournalWriter(Path(tmp) / "u.parquet", schema, {"kind": "bench"}, capacity_rows=1 << 16)
        runner = Runner(tr, ctl, Safety(cfg, sensor.measurements, sc.period), sch, refs, sink, schema, plant,
                        sink_capacity=1 << 16, handle_signals=False)
        res = runner.run()
        sink.close()
    comp = sch.compute[:sch.kept()]
    return {"ticks": sch.rows, "stop": res.reason.label,
            "update_us": {"p50": float(np.percentile(comp, 50) * 1e6), "p99": float(np.percentile(comp, 99) * 1e6),
                          "max": float(comp.max() * 1e6)}}


def cyclictest(rate: float, duration: float, priority: int) -> dict[str, Any]:
    """cyclictest at the same interval, where installed."""
    exe = shutil.which("cyclictest")
    if exe is None:
        return {"installed": False, "note": "cyclictest not installed (apt-get install rt-tests)"}
    interval_us = max(1, int(round(1e6 / rate)))
    loops = int(round(duration * rate))
    cmd = [exe, "-q", "-m", "-t1", f"-p{priority}", f"-i{interval_us}", f"-l{loops}", "-h1000"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=duration + 30)
    if proc.returncode != 0:
        return {"installed": True, "error": (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["failed"]}
    hist: dict[int, int] = {}
    for line in proc.stdout.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)", line)
        if m:
            hist[int(m.group(1))] = int(m.group(2))
    mx = re.search(r"# Max Latencies:\s+(\d+)", proc.stdout)
    total = sum(hist.values())

    def pct(q: float) -> float:
        acc = 0
        for us in sorted(hist):
            acc += hist[us]
            if acc >= q / 100 * total:
                return float(us)
        return math.nan

    return {"installed": True, "ticks": total, "lateness_us": {"p50": pct(50), "p99": pct(99),
                                                               "max": float(mx.group(1)) if mx else math.nan}}


def _line(name: str, r: Mapping[str, Any]) -> str:
    if "lateness_us" in r:
        lat, txt = r["lateness_us"], f"{name:<10} lateness p50 {r['lateness_us']['p50']:8.1f} us  p99 "
        txt += f"{lat['p99']:8.1f} us  max {lat['max']:9.1f} us"
        if "overruns" in r:
            txt += f"  overruns {r['overruns']}"
        if "compute_us" in r:
            txt += f"  compute p50 {r['compute_us']['p50']:.1f} us p99 {r['compute_us']['p99']:.1f} us"
        if "rows_lost" in r:
            txt += f"  rows lost {r['rows_lost']}"
        return txt
    if "update_us" in r:
        u = r["update_us"]
        return f"{name:<10} per-tick update p50 {u['p50']:.1f} us  p99 {u['p99']:.1f} us  max {u['max']:.1f} us"
    return f"{name:<10} {r.get('note') or r.get('error')}"


def measure(rate: float, duration: float, transport: str, use_rt: bool, with_plot: bool,
            say: Callable[[str], None]) -> dict[str, Any]:
    """Every part of the benchmark in one process; ``say`` reports progress."""
    from smric_cli.loop.rt import RtSession, RtSettings

    rt = dict(RT_BENCH) if use_rt else {"gc": "freeze"}
    parts = (3 if transport == "sim" else 4) + 2 * PLOT_PAIRS * with_plot
    say(f"smric bench loop: {rate:g} Hz, {duration:g} s per part, about {parts * duration + 10:.0f} s in all")
    result: dict[str, Any] = {"rate": rate, "duration": duration, "machine": _machine()}
    say("compiling and warming up the tick ...")
    update_only(1000)
    with RtSession(RtSettings.from_mapping(rt)) as session:
        result["rt"] = session.as_metadata()
        result["update"] = update_only(min(int(duration * rate), 20_000))
        say("bare deadline loop ...")
        result["bare"] = bare_loop(rate, duration, float(rt.get("spin", 0.0)))
    say("full cycle (sim) ...")
    result["cycle"] = full_cycle(rate, duration, rt, "sim", {})
    if with_plot:
        say(f"full cycle (sim) without and with the live view (--plot), {PLOT_PAIRS} pairs ...")
        pairs = []
        for _ in range(PLOT_PAIRS):
            off = full_cycle(rate, duration, rt, "sim", {})
            result["cycle_plot"] = on = _cycle_with_plot(rate, duration, rt)
            pairs.append([off["lateness_us"]["p99"], on["lateness_us"]["p99"]])
        result["plot_pairs"] = pairs
        off99, on99 = float(np.median([a for a, _ in pairs])), float(np.median([b for _, b in pairs]))
        result["cycle_plot_vs_cycle_p99"] = on99 / off99 if off99 > 0 else math.nan
    if transport != "sim":  # the wire beside the sim transport and the bare loop, in the same run
        say(f"full cycle ({transport}, the CE 150 behind smric emulate) ...")
        result[f"cycle_{transport}"] = wire = _cycle_over_emulator(rate, duration, rt, transport)
        sim99 = result["cycle"]["lateness_us"]["p99"]
        result[f"cycle_{transport}_vs_sim_p99"] = wire["lateness_us"]["p99"] / sim99 if sim99 > 0 else math.nan
    say("cyclictest ...")
    result["cyclictest"] = cyclictest(rate, duration, int(rt.get("priority", 80) or 80))
    bare99, cyc99 = result["bare"]["lateness_us"]["p99"], result["cycle"]["lateness_us"]["p99"]
    result["cycle_vs_bare_p99"] = cyc99 / bare99 if bare99 > 0 else math.nan
    return result


def render(result: Mapping[str, Any], transport: str, with_plot: bool) -> list[str]:
    """The text lines ``smric bench loop`` prints for ``result``."""
    out: list[str] = []
    out.append(f"machine: {result['machine']}")
    for name in ("bare", "cycle", "cycle_plot", f"cycle_{transport}", "update", "cyclictest"):
        if name in result:
            out.append(_line(name, result[name]))
    out.append(f"cycle p99 / bare p99: {result['cycle_vs_bare_p99']:.2f}")
    if with_plot:
        lv = result["cycle_plot"].get("live", {})
        pairs = ", ".join(f"{a:.1f}/{b:.1f}" for a, b in result["plot_pairs"])
        out.append(f"live view: cycle p99 without/with --plot, alternating pairs [us]: {pairs}; median with / "
                   f"median without: {result['cycle_plot_vs_cycle_p99']:.2f}; "
                   f"{lv.get('sent')} datagrams sent, {result['cycle_plot'].get('datagrams_received')} received, "
                   f"{lv.get('dropped')} dropped")
    if f"cycle_{transport}" in result:
        r = result[f"cycle_{transport}"]
        rt_us = r.get("round_trip_us", {})
        out.append(f"{transport}: p99 lateness / the sim transport's: {result[f'cycle_{transport}_vs_sim_p99']:.2f}; "
                   f"round trip (command written -> the first sample echoing it read) p50 {rt_us.get('p50', math.nan):.0f} us, "
                   f"p99 {rt_us.get('p99', math.nan):.0f} us, max {rt_us.get('max', math.nan):.0f} us "
                   f"over {rt_us.get('count', 0)} commands; rows lost {r.get('rows_lost')}")
    took = [k for k, v in result["rt"].items() if v["took_effect"]]
    out.append(f"rt: {', '.join(took) or 'none took effect'}")


    return out


def _cycle_over_emulator(rate: float, duration: float, rt: Mapping[str, Any], transport: str) -> dict[str, Any]:
    """The CE 150 over ``smric emulate`` in a subprocess (its own CPU time, like a real device)."""
    from smric_cli.config import build_run, load_config
    from smric_cli.loop.session import split_run_sections

    args = [sys.executable, "-c", "from smric_cli.cli.emulate import emulate; emulate()", "--plant", "ce150",
            "--transport", transport, "--rate", str(rate), *(["--rt"] if rt.get("priority") else [])]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline().strip()
        if not first:
            err = (proc.stderr.read() if proc.stderr else "").strip().splitlines()
            raise click.ClickException(f"smric emulate did not start: {err[-1] if err else 'no output'}")
        where = first.split(": ", 1)[1].split()[0]
        port_args = {"port": where} if transport == "serial" else {"interface": "slcan", "channel": where}
        cfg, origin = load_config("ce150")
        sim_cfg, sections = split_run_sections(cfg)
        run = build_run(sim_cfg, origin, None)
        if transport == "serial":
            port_args["period"] = 1.0 / rate
        return full_cycle(rate, duration, rt, transport, port_args, run, sections)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def _machine() -> str:
    from smric_cli.bench.machine import one_line

    return one_line()
