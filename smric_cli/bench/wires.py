"""Pass counts of the wires' README commands, quiet and under load, and the slcan read cost.

``python -m smric_cli.bench.wires passcount --runs 20 --load 2`` runs each wire's command of
``docs/wires.md`` (``smric emulate`` in one process, ``smric run ... --duration 60`` against it)
``--runs`` times on the machine as it is ("quiet": run it when nothing else runs), then ``--runs``
times with ``--load`` busy processes beside it (``python -c "while True: pass"``, started and stopped
by this script, by pid), and prints, per wire and condition, how many runs exited 0 and the exit
codes of the others, with the host's load average.  A pass is exit 0: the run reached its
duration.  ``--wires`` picks the wires (serial, slcan, socketcand), ``--duration`` shortens the
runs, ``--conditions`` runs one half only (``quiet`` or ``load``), ``--host-args`` adds to every host command
(e.g. ``--rt``; it comes last, so it takes the rest of the line).

``python -m smric_cli.bench.wires slcan-read`` measures, in one run, the time python-can's slcan
bus and :class:`smric_drivers.can.slcan_bus.BufferedSlcanBus` take to take the same lines from a pty
(one SENSOR line and two acknowledgements per tick, as a 1 kHz run receives), and prints the ratio.
"""

from __future__ import annotations

import argparse
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable

#: Each wire: the emulator's arguments, and how its first line becomes the host's arguments.
EMULATE = {
    "serial": ["--transport", "serial"],
    "slcan": ["--transport", "can", "--can-mode", "slcan"],
    "socketcand": ["--transport", "can", "--can-mode", "socketcand"],
}


def _host_args(wire: str, first_line: str) -> list[str]:
    where = first_line.split(": ", 1)[1].split()[0]
    if wire == "serial":
        return ["--transport", "serial", "--port", where]
    if wire == "slcan":
        return ["--transport", "can", "--can-interface", "slcan", "--can-channel", where,
                "--set", "transport.bus_options.sleep_after_open=0"]
    host, port = where.rsplit(":", 1)
    return ["--transport", "can", "--can-interface", "socketcand", "--can-channel", "can0",
            "--set", f'transport.bus_options.host="{host}"', "--set", f"transport.bus_options.port={port}"]


def _start_emulator(wire: str) -> tuple[subprocess.Popen[str], list[str]]:
    proc = subprocess.Popen([sys.executable, "-m", "smric_cli", "emulate", "--config", "ce150", *EMULATE[wire]],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    q: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [q.put(ln) for ln in proc.stdout], daemon=True).start()  # type: ignore[union-attr]
    while True:
        line = q.get(timeout=300)
        if line.startswith(("serial", "can")):
            return proc, _host_args(wire, line)


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def passcount(wires: list[str], runs: int, load: int, duration: float, host_args: list[str],
              conditions: tuple[str, ...] = ("quiet", "load")) -> None:
    print(f"# {runs} runs per wire and condition, {duration:g} s each, load {load} busy processes; "
          f"{os.cpu_count()} CPUs; host args {' '.join(host_args) or '(none)'}", flush=True)
    for condition in [c if c == "quiet" else f"load {load}" for c in conditions]:
        hogs: list[subprocess.Popen[bytes]] = []
        if condition != "quiet":
            hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(load)]
        try:
            for wire in wires:
                emu, args = _start_emulator(wire)
                codes: list[int] = []
                loads: list[float] = []
                try:
                    with tempfile.TemporaryDirectory(prefix="smric-passcount-") as tmp:
                        for i in range(runs):
                            res = subprocess.run([sys.executable, "-m", "smric_cli", "run", "--config", "ce150",
                                                  "--duration", str(duration), "--no-status", *args, *host_args,
                                                  "--out", str(Path(tmp) / f"r{i}")],
                                                 capture_output=True, text=True, timeout=duration + 300)
                            codes.append(res.returncode)
                            loads.append(os.getloadavg()[0])
                            if res.returncode:
                                stop = [ln for ln in res.stderr.splitlines() if ln.startswith("stop:")]
                                print(f"  {wire} {condition} run {i}: {stop[-1] if stop else res.stderr[-300:]}",
                                      flush=True)
                finally:
                    _stop(emu)
                others = sorted(c for c in codes if c)
                print(f"{wire:11s} {condition:7s} passed {codes.count(0)}/{runs}  other exits {others or '-'}  "
                      f"load avg {min(loads):.1f}-{max(loads):.1f}", flush=True)
        finally:
            for h in hogs:
                h.kill()
                h.wait()


def slcan_read(ticks: int = 2000) -> None:
    """Time python-can's slcan reads against the buffered ones on the same bytes (same run, a ratio)."""
    import can

    from smric_drivers.can.slcan_bus import BufferedSlcanBus
    from smric_drivers.serial.device import open_pty

    tick = b"t1218" + b"0102030405060708".upper() + b"\rz\rz\r"  # a SENSOR line, two acknowledgements
    results = {}
    for name, cls in (("python-can slcanBus", can.interfaces.slcan.slcanBus), ("BufferedSlcanBus", BufferedSlcanBus)):
        master, slave, path = open_pty()
        try:
            bus = cls(channel=path, sleep_after_open=0, timeout=0)
            t_total, frames = 0.0, 0
            for _ in range(ticks):
                os.write(master, tick)
                t0 = time.perf_counter()
                while True:  # the transport's drain: until nothing is waiting
                    msg = bus.recv(timeout=0)
                    if msg is None and not bus.serialPortOrig.in_waiting:
                        break
                    frames += msg is not None
                t_total += time.perf_counter() - t0
            bus.shutdown()
        finally:
            os.close(master)
            os.close(slave)
        results[name] = t_total / ticks
        print(f"{name:22s} {t_total / ticks * 1e6:7.1f} us per tick ({frames} frames)", flush=True)
    a, b = results.values()
    print(f"ratio {a / b:.1f}x (same run, {ticks} ticks)")


def _at_least(low: float, kind: type = int) -> Callable[[str], Any]:
    """An argparse type: a number of ``kind`` >= ``low`` (else one line naming the rule)."""
    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            what = "whole number" if kind is int else "number"
            raise argparse.ArgumentTypeError(f"must be a {what} >= {low:g}, got {text!r}") from None
        if not v >= low:
            raise argparse.ArgumentTypeError(f"must be >= {low:g}, got {text}")
        return v
    return parse


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m smric_cli.bench.wires", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("passcount", help="README commands N times quiet and N times under load; pass counts")
    p.add_argument("--runs", type=_at_least(1), default=20)
    p.add_argument("--load", type=_at_least(0), default=2, help="busy processes for the loaded half")
    p.add_argument("--duration", type=_at_least(0.1, float), default=60.0)
    p.add_argument("--wires", nargs="+", default=["serial", "slcan"], choices=sorted(EMULATE))
    p.add_argument("--conditions", nargs="+", default=["quiet", "load"], choices=["quiet", "load"],
                   help="which halves to run (default both, quiet first)")
    p.add_argument("--host-args", nargs=argparse.REMAINDER, default=[])
    s = sub.add_parser("slcan-read", help="python-can's slcan read against the buffered one, same run")
    s.add_argument("--ticks", type=_at_least(1), default=2000)
    a = ap.parse_args(argv)
    import smric_cli  # noqa: F401 - a checkout maps its folders to the installed names

    if a.what == "passcount":
        passcount(a.wires, a.runs, a.load, a.duration, a.host_args, tuple(a.conditions))
    else:
        slcan_read(a.ticks)


if __name__ == "__main__":
    main()
