"""One real-time run assembled from a config: transport, controller tick, safety, scheduler, log.

:func:`prepare` checks everything that can be checked before the plant moves (the loop settings,
the transport name and settings, the log folder and its free space, the safety limits, the RT
settings) and builds the pieces; :meth:`RealtimeRun.execute` applies the RT settings, runs the
:class:`~smric_cli.loop.runner.Runner`, undoes the RT settings and finalises the log with the stop
reason, the loop statistics and the RT records in its metadata.

Config sections read here (beside those of ``smric sim``, ``[sensor]`` among them)::

    [loop]       rate [Hz] (or controller.period), speed (1, K or "max"), max_consecutive_overruns,
                 max_total_overruns, status_interval [s], flush_interval [s]
    [rt]         priority, mlock, cpus, timer_slack_ns, spin, gc     (smric_cli.loop.rt)
    [safety]     u_min, u_max, slew, envelope, margin, watchdog_periods   (smric_cli.loop.safety)
    [transport]  settings handed to the transport's configure()
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smric_drivers.base import RunContext, Transport, TransportError
from smric_cli import registry
from smric_cli.config import Run
from smric_cli.errors import ConfigError
from smric_cli.timing.clock import Clock, MonotonicClock
from smric_cli.loop.rt import RtSession, RtSettings
from smric_cli.loop.runner import LiveStatus, Runner, RunResult
from smric_cli.loop.safety import Safety, safety_config
from smric_cli.timing.scheduler import OverrunPolicy, Scheduler
from smric_cli.timing.stop import StopReason
from smric_cli.validate import number

#: Sections of a run config that ``smric sim`` does not read.
RUN_SECTIONS = ("loop", "rt", "safety", "transport")
#: Fastest rate a Python loop can keep at all [Hz]: a tick costs tens of microseconds.
MAX_RATE = 20_000.0
_LOOP_KEYS = {"rate", "speed", "max_consecutive_overruns", "max_total_overruns", "status_interval",
              "flush_interval"}


def parse_speed(value: Any, where: str = "--speed") -> float:
    """``1``, ``K`` (a positive number) or ``"max"`` (``inf``): plant seconds per wall second."""
    if isinstance(value, str):
        if value.strip().lower() == "max":
            return math.inf
        try:
            value = float(value)
        except ValueError:
            raise ConfigError(f"expected a positive number or 'max', got {value!r}", where) from None
    return number(value, where, positive=True)


def parse_rate(value: Any, where: str = "--rate") -> float:
    """A loop rate [Hz]: positive, finite, at most :data:`MAX_RATE`."""
    rate = number(value, where, positive=True)
    if rate > MAX_RATE:
        raise ConfigError(f"{rate:g} Hz is faster than this loop can keep (a Python tick costs tens of "
                          f"microseconds); at most {MAX_RATE:g} Hz", where)
    return rate


@dataclass(frozen=True)
class LoopSettings:
    """Resolved ``[loop]`` settings."""

    period: float
    duration: float
    speed: float
    policy: OverrunPolicy
    status_interval: float = 0.25
    flush_interval: float = 0.5

    @property
    def n_ticks(self) -> int:
        return int(round(self.duration / self.period)) + 1

    def as_dict(self) -> dict[str, Any]:
        return {"rate": 1.0 / self.period, "period": self.period, "duration": self.duration,
                "speed": "max" if math.isinf(self.speed) else self.speed, "ticks": self.n_ticks,
                "overrun_policy": {"skip": True, "max_consecutive": self.policy.max_consecutive,
                                   "max_total": self.policy.max_total},
                "status_interval": self.status_interval, "flush_interval": self.flush_interval}


def loop_settings(table: Mapping[str, Any], run: Run, *, rate: float | None = None,
                  duration: float | None = None, speed: Any = None, origin: str = "config") -> LoopSettings:
    """``[loop]`` resolved against the run (its period and duration) and the CLI options."""
    extra = set(table) - _LOOP_KEYS
    if extra:
        raise ConfigError(f"unknown key(s) {', '.join(sorted(extra))}; known: {', '.join(sorted(_LOOP_KEYS))}",
                          f"{origin}:loop")
    if rate is None and "rate" in table:
        rate = parse_rate(table["rate"], f"{origin}:loop.rate")
    elif rate is not None:
        rate = parse_rate(rate)
    period = 1.0 / rate if rate is not None else run.scenario.period
    if duration is not None:
        dur = number(duration, "--duration", positive=True)
    else:
        dur = run.scenario.duration
    spd = parse_speed(speed if speed is not None else table.get("speed", 1.0),
                      "--speed" if speed is not None else f"{origin}:loop.speed")
    pol = OverrunPolicy(
        int(number(table.get("max_consecutive_overruns", 10), f"{origin}:loop.max_consecutive_overruns",
                   nonneg=True, integer=True)),
        int(number(table.get("max_total_overruns", 0), f"{origin}:loop.max_total_overruns",
                   nonneg=True, integer=True)))
    status = number(table.get("status_interval", 0.25), f"{origin}:loop.status_interval", positive=True)
    flush = number(table.get("flush_interval", 0.5), f"{origin}:loop.flush_interval", positive=True)
    if flush > 1.0:
        raise ConfigError(f"must be at most 1 s (a crash may lose one interval of rows), got {flush}",
                          f"{origin}:loop.flush_interval")
    return LoopSettings(period=period, duration=dur, speed=spd, policy=pol, status_interval=status,
                        flush_interval=flush)


def split_run_sections(cfg: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(sim_config, run_sections)``: the sections :func:`smric_cli.config.build_run` reads, and ours."""
    sim_cfg = {k: v for k, v in cfg.items() if k not in RUN_SECTIONS}
    ours = {k: cfg[k] for k in RUN_SECTIONS if k in cfg}
    for k, v in ours.items():
        if not isinstance(v, Mapping):
            raise ConfigError("must be a table", k)
    return sim_cfg, ours


@dataclass
class RealtimeRun:
    """The pieces of one run, ready to :meth:`execute`.

    The log (``sink``) is created by :meth:`execute` just before the transport opens and discarded
    when it does not (a port or bus that cannot be opened, a device that fails the handshake): such
    a run leaves no log and no empty run folder behind.
    """

    run: Run
    loop: LoopSettings
    transport: Transport
    runner: Runner
    make_sink: Callable[[], Any]
    rt: RtSession
    log_path: Path
    meta: dict[str, Any]
    capacity: int = 4096
    made_folder: Path | None = None
    sink: Any = None
    frames: Any = None  # the raw CAN frames' log (smric_cli.logs.frames.FrameLog), on a CAN run
    live: Any = None    # the live view (smric_cli.loop.livestream.LiveStream), with --plot

    def _close_frames(self) -> dict[str, Any]:
        """Finalise the frames log (before the run log, whose metadata names it); its section there."""
        fl = self.frames
        if fl is None:
            return {}
        tr = self.transport
        section: dict[str, Any] = {"frames_log": fl.path.name, "frames": fl.rows,
                                   "bus_state": _bus_state_name(getattr(tr, "bus_state", 0)),
                                   "error_frames": tr.counters.get("error_frames", 0),
                                   "bus_off": tr.counters.get("bus_off", 0)}
        try:
            fl.close({"completed": True})
        except OSError as exc:  # the run log still says so; the frames journal stays for smric recover
            section["error"] = str(exc)
        return {"can_bus": section}

    def execute(self) -> tuple[RunResult, Path | None]:
        """Create the log, RT settings on, open the transport, run, RT off, log finalised: ``(result, log)``.

        The log is None when the transport did not open (the result says why; nothing ran).  A
        signal between the phases (after the open, while the log is made) stops the run at its first
        tick: the runner's handlers hold from the first line to the last.
        """
        old = self.runner.install_signals()
        try:
            return self._execute()
        finally:
            self.runner.restore_signals(old)

    def _execute(self) -> tuple[RunResult, Path | None]:
        # The log and the RT settings come first, then the open, then at once the first tick: a CAN
        # device streams from the handshake on, and made after the open the log's writer threads
        # (their stacks locked by mlockall) took seconds here, a backlog the first ticks then drained.
        self.sink, self.frames = self.make_sink()
        self.runner.attach_sink(self.sink, self.capacity)
        self.rt.helper_threads = [h for h in (getattr(w, "writer_thread_id", None)
                                              for w in (self.sink, self.frames) if w is not None) if h]
        if self.runner.stop_requested is None:  # a signal already: no RT settings to undo, straight to the stop
            self.rt.apply()
        try:
            failed = self.runner.start()
            if failed is not None:
                self._discard_logs()
                return failed, None
            result = self.runner.run()
        finally:
            self.rt.restore()
        live = {"live": self.live.close()} if self.live is not None else {}
        meta = {"rt": self.rt.as_metadata(), **result.as_metadata(),
                "completed": result.reason is StopReason.END,
                "message": "" if result.reason is StopReason.END else f"{result.reason.description}: {result.detail}",
                **self._close_frames(), **live}
        try:
            path = Path(self.sink.close(meta))
        except OSError as exc:  # the log could not be finalised: the run's own stop stays as it was
            if result.reason is StopReason.END:
                result.reason = StopReason.LOG
            result.detail = f"{result.detail}; {exc}" if result.detail else str(exc)
            path = Path(getattr(self.sink, "journal", self.log_path))
        return result, path

    def _discard_logs(self) -> None:
        """Nothing ran (the transport did not open): no log, no frames log, no empty run folder."""
        if self.live is not None:
            self.live.close()
        for w in (self.frames, self.sink):
            if w is None:
                continue
            try:
                final = Path(w.close({"completed": False, "message": "the transport did not open"}))
                final.unlink(missing_ok=True)
            except OSError:
                pass
            for p in (getattr(w, "journal", None), getattr(getattr(w, "writer", None), "journal", None)):
                if p is not None:
                    Path(p).unlink(missing_ok=True)
        self.sink = self.frames = None
        self._remove_empty_folder()

    def _remove_empty_folder(self) -> None:
        if self.made_folder is not None:
            try:
                self.made_folder.rmdir()  # only when empty
            except OSError:
                pass


def prepare(run: Run, sections: Mapping[str, Any], transport_name: str, *, out: Path,
            transport_settings: Mapping[str, Any] | None = None, rate: float | None = None,
            duration: float | None = None, speed: Any = None, clock: Clock | None = None,
            status: Callable[[LiveStatus], None] | None = None, handle_signals: bool = True,
            log_name: str | None = None, plot: str | None = None) -> RealtimeRun:
    """Check and build a run; nothing moves and nothing is written but the log folder's probe.

    ``plot``: a ``udp://`` loopback URL for the live view (:mod:`smric_cli.loop.livestream`).
    The transport's settings are, lowest first: what it takes from the run
    (:meth:`Transport.run_settings`), the config's ``[transport]``, then ``transport_settings``. (Wires: clock, scheduler and stop reasons move to smric_cli/timing (below loop and drivers, no cycle); the transport carries what it takes from the run (run_settings, simulated) instead of session special-casing sim; every run phase bounded and stoppable (open/handshake and close under a timer, signals raise out of blocking calls, a stuck tick pulled out after 1 s); a transport that cannot open exits 2 (stop: open) and a failed start leaves no log or empty folder; socketcand probed first (one line, not 24,000); overrun/watchdog stops say what the loop saw and what to change)

    Raises
    ------
    ConfigError, UnknownNameError, TransportError, LogWriteError
        Bad input, found before the run starts (one line each).
    """
    from smric_cli.controllers.tick import Controller
    from smric_cli.logs.journal import JournalWriter, check_writable, estimate_bytes
    from smric_cli.logs.schema import log_schema, metadata
    from smric_cli.signals import tick_references

    origin = str(run.config.get("origin", "config"))
    if plot is not None:
        from smric_cli.loop.livestream import parse_plot_url

        plot_at = parse_plot_url(plot)  # bad input: refused before anything is built
    plant, law, sc = run.plant, run.law, run.scenario
    ls = loop_settings(dict(sections.get("loop", {})), run, rate=rate, duration=duration, speed=speed, origin=origin)
    rt_settings = RtSettings.from_mapping(dict(sections.get("rt", {})))
    sensor = run.sensor  # built with the run (the config's [sensor], seeded as smric sim seeds it)
    cls = registry.load("transports", transport_name)
    if not (isinstance(cls, type) and issubclass(cls, Transport)):
        raise ConfigError(f"transport {transport_name!r} is not a smric_drivers.base.Transport", "--transport")
    lockstep = math.isinf(ls.speed)
    if lockstep and not cls.simulated:
        raise ConfigError(f"--speed max runs only on a simulated transport (sim); {transport_name!r} is a real "
                          f"plant, which runs in real time", "--speed")
    if not lockstep and ls.speed != 1.0 and not cls.simulated:
        raise ConfigError(f"--speed other than 1 runs only on a simulated transport (sim), not {transport_name!r}",
                          "--speed")
    ctl = Controller(plant, law, sensor, ls.period, sc.substeps)
    t_step = warm_up(ctl, len(sensor.raw_names), law.ref_width(len(plant.outputs)))
    period = ctl.nominal_dt  # exactly the simulation's period (bit-identical lockstep)
    n_ticks = ls.n_ticks
    clock = clock or MonotonicClock(spin=rt_settings.spin)
    ctx = RunContext(plant=plant, law=law, sensor=sensor, period=ls.period, substeps=sc.substeps, params=sc.params,
                     x0=sc.x0, disturbances=sc.disturbances, speed=ls.speed, clock=clock, n_ticks=n_ticks)
    # what the transport takes from the run, under the config's [transport] and the command line's
    settings: dict[str, Any] = {**cls.run_settings(ctx), **dict(sections.get("transport", {})),
                                **dict(transport_settings or {})}
    transport: Transport = cls()
    transport.configure(settings)
    try:
        if not lockstep:
            _check_rate(ls, t_step + getattr(transport, "cost_estimate", lambda: 0.0)(),
                        "--rate" if rate is not None else "--speed" if speed is not None else f"{origin}:loop",
                        rt_settings)
        if transport.input_names != tuple(plant.inputs):
            raise TransportError(f"transport {transport_name!r} carries inputs {transport.input_names}, "
                                 f"the plant has {plant.inputs}")
        if len(transport.raw_names) != len(sensor.raw_names):
            raise TransportError(f"transport {transport_name!r} gives raw readings {transport.raw_names}, "
                                 f"the sensor model expects {sensor.raw_names}")
        cfg = safety_config(dict(sections.get("safety", {})), inputs=plant.inputs, u_min=plant.u_min,
                            u_max=plant.u_max, outputs=plant.outputs, measurements=sensor.measurements,
                            params=plant.params, where=f"{origin}:safety")
        safety = Safety(cfg, sensor.measurements, period)
        # the simulation's reference table (same times, so lockstep runs match it bit for bit)
        refs = tick_references(sc.references, n_ticks, ls.period, law.preview)
        known_truth = cls.simulated
        log_plant = dataclasses.replace(plant, measurements=tuple(sensor.measurements))
        log_law = dataclasses.replace(law, states=tuple(ctl.states))
        schema = log_schema(log_plant, log_law, states=known_truth, disturbances=known_truth,
                            raw=transport.raw_names, counters=tuple(transport.counters), seq=True,
                            units={r: "count" for r in transport.raw_names if r.endswith("_counts")})
        made = None if Path(out).exists() else Path(out)
        out = check_writable(out, estimate_bytes(n_ticks, schema.width))
        name = log_name or f"{law.name}-{time.strftime('%Y%m%d-%H%M%S')}"
        path = out / f"{name}.parquet"
        run_config = {**run.config, **{k: v for k, v in sections.items()}}
        meta = metadata(plant, law, run_config, params=sc.params, period=period, kind="run",
                        transport={"name": transport_name, "settings": _plain(settings),
                                   "raw_names": list(transport.raw_names),
                                   "input_names": list(transport.input_names),
                                   "safe_output": transport.safe_output.tolist()},
                        report=run.report, completed=None,
                        loop=ls.as_dict(), safety=cfg.as_dict(), sensor=sensor.describe(),
                        rt={k: {"asked": v} for k, v in dataclasses.asdict(rt_settings).items()})
        capacity = max(4096, int(4 * ls.flush_interval / ls.period * (1.0 if lockstep else ls.speed)) + 1)
    except BaseException:
        transport.shutdown()
        raise
    sch = Scheduler(period, n_ticks=n_ticks, clock=clock, policy=ls.policy, speed=ls.speed,
                    idle_interval=ls.status_interval)
    live = None
    if plot is not None:
        from smric_cli.loop.livestream import LiveStream

        units = [c.unit if c.unit != "1" else "" for c in schema.columns]
        live = LiveStream(plot_at[0], plot_at[1], schema.names, units, period, plot_at[2])
    runner = Runner(transport, ctl, safety, sch, refs, None, schema, log_plant, status=status,
                    handle_signals=handle_signals, live=live)

    if hasattr(transport, "frame_log"):  # imported now: not in the gap between the open and the first tick
        from smric_cli.logs.frames import FrameLog, frames_path

    def make_sink() -> tuple[JournalWriter, Any]:
        """The run log and, on CAN, the raw frames' log beside it (smric_cli.logs.frames)."""
        sink = JournalWriter(path, schema, meta, capacity_rows=capacity, flush_interval=ls.flush_interval)
        frames = None
        if hasattr(transport, "frame_log"):
            try:
                frames = FrameLog(frames_path(path), {k: meta[k] for k in ("plant", "controller", "transport",
                                                                          "versions", "host")},
                                  capacity_rows=8 * capacity, flush_interval=ls.flush_interval)
            except BaseException:
                sink.close({"completed": False, "message": "the frames log could not be created"})
                raise
            transport.frame_log = frames  # type: ignore[attr-defined]
        return sink, frames

    return RealtimeRun(run=run, loop=ls, transport=transport, runner=runner, make_sink=make_sink,
                       rt=RtSession(rt_settings), log_path=path, meta=meta, capacity=capacity, made_folder=made, live=live)


def _bus_state_name(state: int) -> str:
    from smric_cli.logs.frames import BUS_STATES

    return BUS_STATES.get(int(state), str(state))


#: Per-tick cost of the runner itself (safety, row, hand-off) on top of the law and the transport [s].
RUNNER_OVERHEAD = 10e-6


def _check_rate(ls: LoopSettings, tick_cost: float, where: str, rt: RtSettings) -> None:
    """A rate whose tick (wake-up, law, transport, runner) takes more than 80 % of the wall period cannot be kept.

    The wake-up latency of ``time.sleep`` is the timer slack (50 us by default on Linux) plus about
    10 us of scheduling; a spin tail takes it down to a few microseconds.
    """
    wall = ls.period / ls.speed
    wake = 5e-6 if rt.spin > 0 else (rt.timer_slack_ns or 50_000) * 1e-9 + 10e-6
    need = tick_cost + RUNNER_OVERHEAD + wake
    if need > 0.8 * wall:
        raise ConfigError(f"{1.0 / wall:.0f} ticks per wall second is faster than this loop can keep here: a tick "
                          f"takes about {need * 1e6:.0f} us of the {wall * 1e6:.0f} us period; at most about "
                          f"{0.8 / need:.0f} ticks/s", where)


def warm_up(ctl: Any, n_raw: int, n_ref: int, ticks: int = 200) -> float:
    """Throw-away ticks, then reset: compiling must not happen in the first period.

    Returns the median wall time of one ``step`` [s] (after the first, which compiles).
    """
    raw, ref = np.zeros(n_raw), np.zeros(n_ref)
    ctl.step(0.0, ctl.nominal_dt, raw, ref)
    times = np.empty(ticks)
    for i in range(ticks):
        t0 = time.perf_counter()
        ctl.step((i + 1) * ctl.nominal_dt, ctl.nominal_dt, raw, ref)
        times[i] = time.perf_counter() - t0
    ctl.reset()
    return float(np.median(times))


#: Sim transport settings that are objects already recorded elsewhere in the metadata.
_RECORDED_ELSEWHERE = ("plant", "law", "params", "x0", "disturbances", "sensor", "clock")


def _plain(settings: Mapping[str, Any]) -> dict[str, Any]:
    """Transport settings as the metadata can hold them (plain values; objects recorded elsewhere left out)."""
    out: dict[str, Any] = {}
    for k, v in settings.items():
        if k in _RECORDED_ELSEWHERE:
            continue
        if isinstance(v, float) and math.isinf(v):
            out[k] = "max" if k == "speed" else str(v)
        elif isinstance(v, (str, int, float, bool)) or v is None:
            out[k] = v
        elif isinstance(v, Mapping):
            out[k] = _plain(v)
        elif isinstance(v, (list, tuple)) and all(isinstance(i, (str, int, float)) for i in v):
            out[k] = list(v)
        else:
            out[k] = type(v).__name__
    return out
