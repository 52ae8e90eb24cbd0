"""End to end over the wires: a real ``smric emulate`` process, a real ``smric run``, the CE 150 scenario.

Each test starts the emulator as a subprocess (``python -m smric_cli emulate --config ce150 ...``),
waits (with a timeout, on its output) for the line naming the pty or the host:port, and runs the
host against it: ``smric run`` as a subprocess for the closed-loop, pulled-cable and fault tests,
through click's CliRunner for the bad-input tests.

**Tolerance of the closed-loop comparison** (:data:`RMS_REL`, :data:`RMS_ABS`, :data:`MAX_REL`,
:data:`MAX_ABS`, :data:`MEAN_U_ABS`).  The wire run and ``smric sim`` differ in three ways:

1. one sample of transport delay: the emulator samples the plant, then advances it with the input
   it holds, so the host's answer to sample ``k`` acts from tick ``k + 1`` -- the same as the
   simulation's ZOH, plus the transit time of the frames (well under a period on a pty or loopback);
2. real-time jitter: a late host tick or a late emulator tick (on a loaded 2-core runner, overruns of
   a few ms; both loops skip missed ticks, so plant and host clocks drift apart by the skipped ticks);
3. the start: the plant is held at ``x0`` until the first command, which is the host's safe output
   during the ticks before its first sample (a few ms of zero input).

Measured on this machine (AMD EPYC, 2 cores, load about 2 from other jobs; 8 s, warm-up 1 s):
``smric sim`` RMS theta 0.0225 rad, psi 0.0065 rad, max|e| 0.0417 / 0.0211 rad, mean u1 0.554, u2 0.044;
``smric sim --set sensor.delay=1`` (one extra sample of delay, the worst the wire adds) changes them by
less than 0.001 rad (max|e| theta 0.0422); a serial run against the Python device gave RMS 0.0224 /
0.0066, max 0.0411 / 0.0231, mean u 0.5545 / 0.0442.  Runs with overruns differ more in psi (the
azimuth loop is the slower, more lightly damped one: a run with 65 overruns gave RMS psi 0.0101).
So the bounds are: RMS within 30 % + 3 mrad, max|e| within 40 % + 10 mrad, mean u within 0.04 MU --
several times what delay and jitter were measured to add, and far below what a broken wire gives
(a plant that falls to its stop has RMS theta > 0.5 rad; a sign or scale error in the counts or
the inputs diverges within a second).

The host's sensor watchdog is set to 50 periods (``safety.watchdog_periods=50``, 50 ms) for these
runs: the test is about the closed loop over the wire, and an ordinary (not SCHED_FIFO) process on a
loaded CI runner can be preempted for a CFS time slice of 10-20 ms; the default 10 periods is the
right value on a real rig with ``--rt``.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from smric_cli.kernels import HAVE_NUMBA
from waiting import signal_after, stop_process

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="smric run ticks the compiled module")

ROOT = Path(__file__).resolve().parents[1]
DURATION = 8.0
WARM_UP = 1.0
RMS_REL, RMS_ABS = 0.30, 3e-3
MAX_REL, MAX_ABS = 0.40, 10e-3
MEAN_U_ABS = 0.04
#: Host sensor watchdog for these runs (see the module docstring) [periods of 1 ms].
WATCHDOG_PERIODS = 50
START_TIMEOUT = 120.0  # the first emulator on a cold cache compiles the plant module
HOST_SETS = ("--rt", "--set", f"safety.watchdog_periods={WATCHDOG_PERIODS}", "--set", "monte_carlo.n=0")

#: Two real-time processes (emulator and host) on a 2-core machine that may be running other jobs: a
#: stall of either (tens of ms when the machine is loaded) can legitimately change a run or trip a
#: watchdog.  Such a test is tried up to three times; a real defect fails all three.
REALTIME = pytest.mark.flaky(reruns=2)


# ---------------------------------------------------------------------- processes
@dataclass
class Emulator:
    """A running ``smric emulate`` and the host arguments that reach it."""

    proc: subprocess.Popen[str]
    host_args: list[str]
    lines: list[str]

    def stop(self) -> None:
        stop_process(self.proc)


def _reader(stream: object, q: queue.Queue[str | None]) -> None:
    for line in stream:  # type: ignore[attr-defined]
        q.put(line)
    q.put(None)


def start_emulator(wire: str, *args: str) -> Emulator:
    """``smric emulate`` for ``wire`` (serial-python, serial-c, slcan, socketcand); waits for its address line."""
    extra = {"serial-python": ["--transport", "serial"], "serial-c": ["--transport", "serial", "--device", "c"],
             "slcan": ["--transport", "can", "--can-mode", "slcan"],
             "socketcand": ["--transport", "can", "--can-mode", "socketcand"]}[wire]
    proc = subprocess.Popen([sys.executable, "-m", "smric_cli", "emulate", "--config", "ce150", "--rt", *extra, *args],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT)
    q: queue.Queue[str | None] = queue.Queue()
    threading.Thread(target=_reader, args=(proc.stdout, q), daemon=True).start()
    try:
        first = q.get(timeout=START_TIMEOUT)
    except queue.Empty:
        proc.kill()
        raise AssertionError(f"smric emulate printed nothing within {START_TIMEOUT:g} s") from None
    if first is None:
        proc.wait()
        raise AssertionError(f"smric emulate exited with {proc.returncode} before printing its address")
    where = first.split(": ", 1)[1].split()[0]
    if wire.startswith("serial"):
        host = ["--transport", "serial", "--port", where]
    elif wire == "slcan":
        # as the emulator's printed command (and docs/wires.md): no 2 s python-can wait for a real adapter to boot
        host = ["--transport", "can", "--can-interface", "slcan", "--can-channel", where,
                "--set", "transport.bus_options.sleep_after_open=0"]
    else:
        h, port = where.rsplit(":", 1)
        host = ["--transport", "can", "--can-interface", "socketcand", "--can-channel", "can0",
                "--set", f'transport.bus_options.host="{h}"', "--set", f"transport.bus_options.port={port}"]
    return Emulator(proc, host, [first])


@pytest.fixture()
def emulators() -> Iterator[list[Emulator]]:
    """Emulators a test started; all stopped (by pid) at the end."""
    started: list[Emulator] = []
    yield started
    for e in started:
        e.stop()


def run_host(emu: Emulator, out: Path, duration: float, *args: str) -> subprocess.CompletedProcess[str]:
    """``smric run --config ce150`` against ``emu`` (a subprocess), to its end."""
    cmd = [sys.executable, "-m", "smric_cli", "run", "--config", "ce150", "--duration", str(duration),
           "--no-status", "--out", str(out), *emu.host_args, *HOST_SETS, *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=duration + 120)


def start_host(emu: Emulator, out: Path, duration: float, *args: str) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "smric_cli", "run", "--config", "ce150", "--duration", str(duration),
           "--no-status", "--out", str(out), *emu.host_args, *HOST_SETS, *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


# ---------------------------------------------------------------------- logs
def table(path: Path) -> dict[str, np.ndarray]:
    tab = pq.read_table(path)
    return {c: tab.column(c).to_numpy(zero_copy_only=False) for c in tab.column_names}


def meta(path: Path) -> dict[str, object]:
    from smric_cli.logs.schema import META_KEY, loads

    return loads(pq.read_schema(path).metadata[META_KEY])


def metrics(path: Path) -> dict[str, float]:
    """RMS and max |e| per output after the warm-up, mean u per input."""
    t = table(path)
    keep = t["t"] >= WARM_UP
    out: dict[str, float] = {}
    for y in ("theta", "psi"):
        e = (t[f"y_{y}"] - t[f"ref_{y}"])[keep]
        assert np.isfinite(e).all(), f"{path}: non-finite y_{y} after the warm-up"
        out[f"rms_{y}"] = float(np.sqrt(np.mean(e ** 2)))
        out[f"max_{y}"] = float(np.max(np.abs(e)))
    for u in ("u1", "u2", "u3"):
        out[f"mean_{u}"] = float(np.mean(t[f"u_{u}"][keep]))
    return out


@pytest.fixture(scope="module")
def sim_metrics(tmp_path_factory: pytest.TempPathFactory) -> dict[str, float]:
    """``smric sim`` of the same scenario and duration (Monte Carlo off), a subprocess as the runs are."""
    out = tmp_path_factory.mktemp("sim")
    res = subprocess.run([sys.executable, "-m", "smric_cli", "sim", "--config", "ce150", "--duration", str(DURATION),
                          "--set", "monte_carlo.n=0", "--no-report", "--out", str(out)],
                         capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stderr
    return metrics(out / "smric.parquet")


def assert_safe_end(t: dict[str, np.ndarray], stop: dict[str, object]) -> None:
    """The stop row holds the safe output, or the log says why it could not be written.

    A dead port refuses the host's last write: then ``u_*`` keeps the last command that reached the
    wire, ``count_safe_write_errors`` counts the refusal and ``safe_output_written`` is False; the
    device's own watchdog (100 ms) zeroes the plant's inputs, as the firmware contract says.
    """
    last_u = [t[f"u_{u}"][-1] for u in ("u1", "u2", "u3")]
    if stop["safe_output_written"]:
        assert last_u == [0.0, 0.0, 0.0], last_u
    else:
        assert stop["reason"] == "transport" and t["count_safe_write_errors"][-1] > 0, (stop, last_u)


def assert_close(run: dict[str, float], sim: dict[str, float]) -> None:
    for y in ("theta", "psi"):
        assert abs(run[f"rms_{y}"] - sim[f"rms_{y}"]) <= RMS_REL * sim[f"rms_{y}"] + RMS_ABS, (y, run, sim)
        assert abs(run[f"max_{y}"] - sim[f"max_{y}"]) <= MAX_REL * sim[f"max_{y}"] + MAX_ABS, (y, run, sim)
    for u in ("u1", "u2", "u3"):
        assert abs(run[f"mean_{u}"] - sim[f"mean_{u}"]) <= MEAN_U_ABS, (u, run, sim)


WIRES = ["serial-python", "serial-c", "slcan", "socketcand"]


# ---------------------------------------------------------------------- 1. closed loop = smric sim
@REALTIME
@pytest.mark.parametrize("wire", WIRES)
def test_closed_loop_over_the_wire_matches_smric_sim(wire: str, tmp_path: Path, emulators: list[Emulator],
                                                      sim_metrics: dict[str, float]) -> None:
    emu = start_emulator(wire)
    emulators.append(emu)
    res = run_host(emu, tmp_path, DURATION)
    assert res.returncode == 0, res.stderr
    assert "stop: end (exit 0)" in res.stderr
    log = tmp_path / "smric.parquet"
    m = meta(log)
    assert m["stop"]["reason"] == "end" and m["completed"] is True  # type: ignore[index]
    got = metrics(log)
    assert_close(got, sim_metrics)
    t = table(log)
    assert t["t"].size >= 0.9 * DURATION * 1000  # a few skipped ticks at most
    wire_errors = [c for c in t if c.startswith("count_") and any(
        k in c for k in ("crc", "cobs", "bad_length", "checksum", "wrong_dlc", "stale"))]
    assert wire_errors and all(t[c][-1] == 0 for c in wire_errors), {c: t[c][-1] for c in wire_errors}


# ---------------------------------------------------------------------- 2. pulled cable
def _wait_for_rows(proc: subprocess.Popen[str], journal: Path, rows_bytes: int = 200_000) -> None:
    """Until the run's journal holds some rows (the loop is running), or the run ended."""
    deadline = time.monotonic() + START_TIMEOUT
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and journal.stat().st_size > rows_bytes:
            return
        time.sleep(0.02)
    raise AssertionError(f"the run wrote no rows (exit {proc.poll()})")


@REALTIME
@pytest.mark.parametrize("wire", ["serial-python", "slcan"])
def test_pulled_cable_ends_in_the_safe_output_within_the_watchdog(
        wire: str, tmp_path: Path, emulators: list[Emulator]) -> None:
    """SIGKILL the emulator mid-run.

    The host stops at the first of: the port failing (serial: EIO on the pty, exit 7; CAN slcan: the
    read errors or the device heartbeat lost, exit 7) and the sensor watchdog (no fresh sample for 50
    periods = 50 ms, exit 4).  In log time, the stop row comes at most the watchdog time (plus one
    period) after the last fresh sample.
    """
    emu = start_emulator(wire)
    emulators.append(emu)
    proc = start_host(emu, tmp_path, 60.0)
    try:
        _wait_for_rows(proc, tmp_path / "smric.arrows")
        emu.proc.kill()  # the cable is pulled: no goodbye on the wire
        emu.proc.wait(10)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode in (4, 7), err
    stop_lines = [ln for ln in err.splitlines() if ln.startswith("stop: ")]
    assert len(stop_lines) == 1 and ("watchdog" in stop_lines[0] or "transport" in stop_lines[0]), err
    assert "Traceback" not in err
    log = tmp_path / "smric.parquet"
    t = table(log)  # complete and readable: finalised Parquet, no journal left
    assert not (tmp_path / "smric.arrows").exists()
    m = meta(log)
    stop = m["stop"]  # type: ignore[index]
    assert stop["reason"] in ("watchdog", "transport") and stop["exit_code"] == proc.returncode
    assert_safe_end(t, stop)
    seq = t["seq"]
    last_fresh = int(np.flatnonzero(np.diff(seq) != 0)[-1]) + 1
    assert t["t"][-1] - t["t"][last_fresh] <= (WATCHDOG_PERIODS + 2) * 1e-3, (t["t"][-1], t["t"][last_fresh])
    assert t["t"][-1] < 60.0


# ---------------------------------------------------------------------- 3. injected faults
FAULTS = [
    # wire, emulator flags, host settings (a limit), counter that shows it, exit, stop-line text
    ("serial-python", ["--drop", "0.05"], ["--set", "transport.max_wire_errors=20"], "count_skipped_seq", 7,
     "max_wire_errors=20"),
    ("serial-python", ["--corrupt", "0.05"], ["--set", "transport.max_wire_errors=5"], "count_crc_errors", 7,
     "max_wire_errors=5"),
    ("serial-c", ["--delay", "0.05"], ["--set", "transport.max_wire_errors=5"], "count_stale_seq", 7,
     "max_wire_errors=5"),
    # the device closes its port 2 s into the run (fault times are plant times, from the first command)
    ("serial-python", ["--disconnect-at", "2"], [], "count_samples", 7, "device gone"),
    ("slcan", ["--corrupt", "0.05"], [], "count_bad_checksum", 7, "bad_checksum"),
    ("slcan", ["--freeze-at", "2"], ["--set", "transport.limits.counter_repeated=20"], "count_counter_repeated",
     7, "counter_repeated"),
    ("socketcand", ["--duplicate", "0.05"], ["--set", "transport.limits.counter_repeated=10"],
     "count_counter_repeated", 7, "counter_repeated"),
    # the injected error frame is a bus-off (class 0x40): the default limit (0) stops the run at the first
    ("socketcand", ["--error-frame", "0.05"], [], "count_error_frames", 7, "bus_off"),
]


@REALTIME
@pytest.mark.parametrize(("wire", "flags", "limit", "counter", "code", "text"), FAULTS,
                         ids=[f"{f[0]}{f[1][0]}" for f in FAULTS])
def test_injected_fault_is_counted_and_past_its_limit_stops_safely(
        wire: str, flags: list[str], limit: list[str], counter: str, code: int, text: str, tmp_path: Path,
        emulators: list[Emulator]) -> None:
    emu = start_emulator(wire, "--fault-seed", "1", *flags)
    emulators.append(emu)
    res = run_host(emu, tmp_path, 20.0, *limit)
    assert res.returncode == code, res.stderr
    stop = [ln for ln in res.stderr.splitlines() if ln.startswith("stop: ")]
    assert len(stop) == 1 and text in stop[0], res.stderr
    assert "Traceback" not in res.stderr
    log = tmp_path / "smric.parquet"
    t = table(log)
    m = meta(log)
    assert m["stop"]["exit_code"] == code  # type: ignore[index]
    assert_safe_end(t, m["stop"])  # type: ignore[arg-type]
    assert t[counter][-1] > 0 and m["counters"][counter.removeprefix("count_")] > 0  # type: ignore[index]
    assert t["t"][-1] < 20.0


# ---------------------------------------------------------------------- 5. bad input through smric run
@pytest.fixture()
def cli():  # type: ignore[no-untyped-def]
    from click.testing import CliRunner

    from smric_cli.cli import main

    def invoke(*args: str):  # type: ignore[no-untyped-def]
        return CliRunner().invoke(main.cli, ["run", "--config", "ce150", "--duration", "2", "--no-status",
                                             *args])
    return invoke


def _one_line(res, code: int | None = None) -> str:  # type: ignore[no-untyped-def]
    """The error or stop line; asserts a non-zero exit and no traceback."""
    assert res.exit_code != 0, res.output
    if code is not None:
        assert res.exit_code == code, (res.exit_code, res.stderr)
    assert "Traceback" not in res.stderr, res.stderr
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    errs = [ln for ln in res.stderr.splitlines() if ln.startswith(("smric: error:", "stop: "))]
    assert len(errs) == 1, res.stderr
    return errs[0]


def test_serial_port_that_does_not_exist(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    res = cli("--transport", "serial", "--port", "/dev/ttyNOPE9", "--out", str(tmp_path / "run"))
    line = _one_line(res, 2)  # bad input: nothing reached a plant
    assert "/dev/ttyNOPE9" in line and "cannot open" in line
    assert not (tmp_path / "run").exists()  # no empty run folder


def test_plain_file_as_the_serial_port(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "notaport"
    f.write_text("hello")
    line = _one_line(cli("--transport", "serial", "--port", str(f), "--out", str(tmp_path / "run")), 2)
    assert str(f) in line and "cannot open" in line
    assert not (tmp_path / "run").exists()


def test_dead_pty_as_the_serial_port(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # The pty of an emulator that has exited.  Not one this test closes: the kernel hands a freed pty
    # number to the next process that opens one (an emulator on the other test worker took it once, and
    # the run then read a live stranger's pty).  A number above every one in use is gone for the run's
    # whole duration.
    in_use = [int(p.name) for p in Path("/dev/pts").iterdir() if p.name.isdigit()]
    path = f"/dev/pts/{max(in_use, default=0) + 4096}"
    assert not os.path.exists(path)
    line = _one_line(cli("--transport", "serial", "--port", path, "--out", str(tmp_path / "run")), 2)
    assert path in line and "cannot open" in line
    assert not (tmp_path / "run").exists()


def test_serial_port_that_is_busy(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    import serial

    from smric_drivers.serial.device import open_pty

    master, slave, path = open_pty()
    holder = serial.Serial(path, exclusive=True)  # another program has it
    try:
        line = _one_line(cli("--transport", "serial", "--port", path, "--out", str(tmp_path)), 2)
    finally:
        holder.close()
        os.close(master)
        os.close(slave)
    assert path in line and "another program holds it" in line


def test_can_interface_python_can_does_not_know(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    line = _one_line(cli("--transport", "can", "--can-interface", "carrier-pigeon", "--can-channel", "x",
                         "--out", str(tmp_path)), 2)
    assert "'carrier-pigeon'" in line and "known:" in line


def test_can_interface_that_cannot_open(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    line = _one_line(cli("--transport", "can", "--can-interface", "slcan", "--can-channel", "/dev/ttyNOPE9",
                         "--out", str(tmp_path / "run")), 2)
    assert "cannot open" in line and "/dev/ttyNOPE9" in line
    assert not (tmp_path / "run").exists()


def test_socketcand_with_no_server_is_one_line(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # a port nobody listens on
    res = cli("--transport", "can", "--can-interface", "socketcand", "--can-channel", "can0",
              "--set", 'transport.bus_options.host="127.0.0.1"', "--set", f"transport.bus_options.port={port}",
              "--out", str(tmp_path / "run"))
    line = _one_line(res, 2)
    assert f"no socketcand server at 127.0.0.1:{port}" in line
    assert "Failed to connect" not in res.stderr and len(res.stderr.splitlines()) <= 3, res.stderr


def test_dbc_missing_a_required_signal(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from smric_drivers.can.codec import DEFAULT_DBC

    text = Path(DEFAULT_DBC).read_text()
    assert " SG_ Sensor_Theta " in text
    bad = tmp_path / "bad.dbc"
    bad.write_text("\n".join(ln for ln in text.splitlines() if " SG_ Sensor_Theta " not in ln) + "\n")
    line = _one_line(cli("--transport", "can", "--can-interface", "virtual", "--can-channel", "x",
                         "--set", f'transport.dbc="{bad}"', "--out", str(tmp_path / "o")))
    assert "bad.dbc" in line and "Sensor_Theta" in line


def test_emulator_that_never_answers_the_handshake(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from smric_drivers.serial.device import open_pty

    master, slave, path = open_pty()  # a port nobody serves
    try:
        res = cli("--transport", "serial", "--port", path, "--set", "transport.handshake_timeout=0.3",
                  "--out", str(tmp_path))
    finally:
        os.close(master)
        os.close(slave)
    line = _one_line(res, 7)
    assert "no HELLO_ACK within 0.3 s" in line and "nothing ran, no log" in line
    assert not (tmp_path / "smric.parquet").exists()  # nothing ran: no 0-row log


def test_emulator_answering_another_protocol_version(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from smric_drivers.serial.device import DeviceProtocol, open_pty

    master, slave, path = open_pty()
    dev = DeviceProtocol(version=2)  # a device of protocol v2
    stop = threading.Event()

    def serve() -> None:
        import select

        while not stop.is_set():
            if select.select([master], [], [], 0.05)[0]:
                try:
                    data = os.read(master, 4096)
                except OSError:
                    continue
                reply = dev.receive(data, 0)
                if reply:
                    os.write(master, reply)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        res = cli("--transport", "serial", "--port", path, "--out", str(tmp_path))
    finally:
        stop.set()
        th.join(5)
        os.close(master)
        os.close(slave)
    line = _one_line(res, 7)
    assert "protocol version 2" in line and "host speaks 1" in line
    assert not (tmp_path / "smric.parquet").exists()


def test_can_device_that_never_sends_its_heartbeat(cli, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from smric_drivers.can.slcan_device import SlcanDevice

    with SlcanDevice() as dev:  # an adapter on the bus, but no CE 150 behind it
        res = cli("--transport", "can", "--can-interface", "slcan", "--can-channel", dev.channel,
                  "--set", "transport.connect_timeout=0.3", "--out", str(tmp_path))
    line = _one_line(res, 7)
    assert "no HEARTBEAT_DEVICE" in line and "0.3 s" in line


# ---------------------------------------------------------------------- never hang, always stoppable
def _signal_while_opening(tmp_path: Path, host_args: list[str], sig: int) -> tuple[int, float, str]:
    """A real ``smric run`` blocked in the transport's open: the signal ends it; ``(exit, seconds, stderr)``."""
    proc = subprocess.Popen([sys.executable, "-m", "smric_cli", "run", "--config", "ce150", "--duration", "5",
                             "--no-status", *host_args, "--out", str(tmp_path / "run")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    took, err = signal_after(proc, "run: ", sig)  # "run: ..." is printed just before the transport opens
    return proc.returncode, took, err


@REALTIME
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_socketcand_server_that_never_greets_stops_on_a_signal(tmp_path: Path, sig: int, code: int) -> None:
    """A socketcand server busy with another client accepts and says nothing: the open blocks, a signal ends it."""
    import socket

    lsock = socket.socket()
    lsock.bind(("127.0.0.1", 0))
    lsock.listen(4)
    try:
        rc, took, err = _signal_while_opening(tmp_path, [
            "--transport", "can", "--can-interface", "socketcand", "--can-channel", "can0",
            "--set", 'transport.bus_options.host="127.0.0.1"',
            "--set", f"transport.bus_options.port={lsock.getsockname()[1]}",
            "--set", "transport.connect_timeout=120"], sig)
    finally:
        lsock.close()
    assert rc == code and took < 2.0, (rc, took, err)
    assert ("while opening the transport" in err or "before the transport opened" in err) and "nothing ran" in err
    assert "Traceback" not in err
    assert not (tmp_path / "run").exists()


@REALTIME
def test_serial_device_that_never_answers_stops_on_a_signal(tmp_path: Path) -> None:
    from smric_drivers.serial.device import open_pty

    master, slave, path = open_pty()
    try:
        rc, took, err = _signal_while_opening(tmp_path, ["--transport", "serial", "--port", path,
                                                         "--set", "transport.handshake_timeout=60"], signal.SIGINT)
    finally:
        os.close(master)
        os.close(slave)
    assert rc == 130 and took < 2.0, (rc, took, err)
    assert ("while opening the transport" in err or "before the transport opened" in err) and "nothing ran" in err
    assert "Traceback" not in err


# ---------------------------------------------------------------------- bad input around the emulator
def _emulate(*args: str):  # type: ignore[no-untyped-def]
    from click.testing import CliRunner

    from smric_cli.cli import main

    return CliRunner().invoke(main.cli, ["emulate", "--config", "ce150", "--transport", "can",
                                         "--can-mode", "socketcand", *args])


@pytest.mark.parametrize(("args", "msg"), [
    (["--tcp-port", "99999"], "--tcp-port: a TCP port is 0-65535"),
    (["--tcp-port", "-1"], "--tcp-port: a TCP port is 0-65535"),
    (["--host", "no-such-host.invalid"], "--host: 'no-such-host.invalid' is not an IP address"),
    (["--host", "10.1.2.3"], "--host: 10.1.2.3 is not an IPv4 loopback address"),
    (["--host", "0.0.0.0"], "--host: 0.0.0.0 is not an IPv4 loopback address"),
])
def test_emulate_socketcand_bad_address_is_one_line(args: list[str], msg: str) -> None:
    res = _emulate(*args)
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and msg in lines[0], res.stderr


def test_emulate_socketcand_port_in_use_is_one_line() -> None:
    import socket

    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    try:
        res = _emulate("--tcp-port", str(busy.getsockname()[1]))
    finally:
        busy.close()
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    errs = [ln for ln in res.stderr.splitlines() if ln.startswith("smric: error:")]
    assert len(errs) == 1 and "--tcp-port: cannot listen on 127.0.0.1:" in errs[0] and "in use" in errs[0], res.stderr


def test_emulate_address_flags_only_for_socketcand() -> None:
    from click.testing import CliRunner

    from smric_cli.cli import main

    res = CliRunner().invoke(main.cli, ["emulate", "--config", "ce150", "--transport", "serial", "--tcp-port", "5"])
    assert res.exit_code == 2 and "--tcp-port: only the socketcand server listens" in res.stderr, res.output


# ---------------------------------------------------------------------- every fact the device states is checked
@REALTIME
@pytest.mark.parametrize("wire", ["serial-python", "socketcand"])
def test_a_second_run_against_the_same_emulator_starts_where_sim_starts(
        wire: str, tmp_path: Path, emulators: list[Emulator]) -> None:
    """Each session (HELLO; a CAN host starting) puts the held plant back at x0: both runs track alike."""
    emu = start_emulator(wire)
    emulators.append(emu)
    got = []
    for i in range(2):
        res = run_host(emu, tmp_path / f"run{i}", 3.0)
        assert res.returncode == 0, res.stderr
        t = table(tmp_path / f"run{i}" / "smric.parquet")
        first = np.flatnonzero(np.isfinite(t["y_theta"]))[0]
        got.append((t["y_theta"][first], t["y_psi"][first], metrics(tmp_path / f"run{i}" / "smric.parquet")))
    (th0, ps0, m0), (th1, ps1, m1) = got
    assert th1 == th0 and ps1 == ps0  # the second run's first sample is x0 again (counts, exactly)
    for y in ("theta", "psi"):
        assert abs(m1[f"rms_{y}"] - m0[f"rms_{y}"]) <= RMS_REL * m0[f"rms_{y}"] + RMS_ABS, (y, m0, m1)


@REALTIME
def test_a_recorder_beside_the_run_on_socketcand(tmp_path: Path, emulators: list[Emulator]) -> None:
    """python-can's own can.logger on the emulator's socketcand while smric run drives it."""
    emu = start_emulator("socketcand")
    emulators.append(emu)
    port = emu.host_args[-1].split("=")[1]
    log = tmp_path / "rec.asc"
    rec = subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "socketcand", "-c", "can0",
                            "--bus-kwargs", "host=127.0.0.1", f"port={port}", "-f", str(log)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        res = run_host(emu, tmp_path / "run", 2.0)
    finally:
        stop_process(rec)
    assert res.returncode == 0, res.stderr
    text = log.read_text()
    assert " 120 " in text and " 121 " in text, text[:2000]  # the run's COMMANDs and the device's SENSORs


@pytest.mark.parametrize(("wire", "says"), [
    ("serial-python", "device reports 1000 counts/rev, settings say 4096"),
    ("socketcand", "reports 1000 counts/rev (Hbd_CountsPerRev), settings say 4096"),
])
def test_encoder_resolution_the_device_reports_is_checked(tmp_path: Path, emulators: list[Emulator], wire: str,
                                                          says: str) -> None:
    """A device of 1000 counts/rev (the emulator's own config) against the shipped config (4096), nothing set
    on the host: refused at the handshake with one line naming both and the setting, exit 7, no run."""
    emu = start_emulator(wire, "--set", "sensor.counts_per_rev=1000")
    emulators.append(emu)
    res = run_host(emu, tmp_path / "run", 2.0)
    assert res.returncode == 7, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if "counts/rev" in ln]
    assert len(lines) == 1 and says in lines[0] and "(the config's sensor.counts_per_rev" in lines[0], res.stderr
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "run").exists()
