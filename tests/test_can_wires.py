"""CAN over the emulated wires: python-can's slcan on a pty, socketcand on 127.0.0.1, virtual.

The host side is unmodified python-can (``can.Bus``) or :class:`CanTransport` on top of it;
the device side is ours.  No sleeps stand in for synchronisation: every wait polls a
condition with a generous deadline.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from smric_drivers.base import HandshakeError, Lifecycle, TransportConfigError
from smric_drivers.can import (
    DEFAULT_DBC,
    CanDatabaseError,
    CanFaultLimit,
    CanTransport,
    Ce150CanDevice,
    FaultConfig,
    FaultInjector,
    SlcanDevice,
    SocketcandServer,
    VirtualDevice,
    WireDevice,
)
from smric_cli.errors import ConfigError
from smric_cli.timing.clock import FakeClock
from waiting import serve_while, until

WAIT = 10.0                      # generous deadline for anything that should take milliseconds
_channels = itertools.count()



def _settings(wire: WireDevice, **extra: Any) -> dict[str, Any]:
    if isinstance(wire, SlcanDevice):
        base = {"interface": "slcan", "channel": wire.channel, "bitrate": 500000,
                "bus_options": {"sleep_after_open": 0}}
    elif isinstance(wire, SocketcandServer):
        base = {"interface": "socketcand", "channel": "can0",
                "bus_options": {"host": wire.address[0], "port": wire.address[1]}}
    else:
        base = {"interface": "virtual", "channel": wire.channel}
    return {**base, **extra}


class _Plant:
    """A device loop in a thread: applies the command, publishes counts from it."""

    def __init__(self, dev: Ce150CanDevice, period: float = 0.001) -> None:
        self.dev, self.period = dev, period
        self.applied: list[np.ndarray] = []
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        k = 0
        while not self._stop.is_set():
            u = self.dev.command()
            self.applied.append(u.copy())
            self.dev.publish(int(round(1000 * u[0])), k, 0x01)
            k += 1
            self._stop.wait(self.period)

    def __enter__(self) -> _Plant:
        self._th.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._th.join(5)


def _wire(kind: str, faults: FaultConfig | None = None, **kw: Any) -> WireDevice:
    if kind == "slcan":
        return SlcanDevice(faults=faults, **kw)
    if kind == "socketcand":
        return SocketcandServer(faults=faults, **kw)
    return VirtualDevice(faults=faults, channel=f"test-{next(_channels)}", **kw)


# ---------------------------------------------------------------------- plain python-can
def test_plain_python_can_slcan_on_the_pty_both_ways() -> None:
    with SlcanDevice() as dev:
        bus = can.Bus(interface="slcan", channel=dev.channel, sleep_after_open=0,
                      bitrate=250000, ignore_config=True)
        try:
            until(lambda: dev.is_open, "the host's O")
            assert dev.bitrate == 250000
            assert bus.get_version(2) == (10, 13)
            assert bus.get_serial_number(2) == "C150"
            bus.send(can.Message(arbitration_id=0x123, data=b"\x01\xab", is_extended_id=False))
            bus.send(can.Message(arbitration_id=0x1ABCDE0, data=b"", is_extended_id=True))
            got = [dev.recv(WAIT), dev.recv(WAIT)]
            assert [(m.arbitration_id, bytes(m.data), m.is_extended_id) for m in got] == [
                (0x123, b"\x01\xab", False), (0x1ABCDE0, b"", True)]
            dev.send(can.Message(arbitration_id=0x121, data=bytes(range(8)), is_extended_id=False))
            dev.send(can.Message(arbitration_id=0x1FFFFFFF, data=b"\xff", is_extended_id=True))
            rx = [until(lambda: bus.recv(0.05), "a frame"), until(lambda: bus.recv(0.05), "2nd")]
            assert [(m.arbitration_id, bytes(m.data)) for m in rx] == [
                (0x121, bytes(range(8))), (0x1FFFFFFF, b"\xff")]
        finally:
            bus.shutdown()
        until(lambda: not dev.is_open, "the host's C")


def test_slcan_answers_the_lawicel_command_set() -> None:
    with SlcanDevice() as dev:
        assert dev._command("S6") == b"\r" and dev.bitrate == 500000
        assert dev._command("t1232AB") == b"\a"          # not open yet
        assert dev._command("O") == b"\r"
        assert dev._command("S4") == b"\a"               # no bitrate change while open
        assert dev._command("t1232ABCD") == b"z\r"
        assert dev._command("T000001230") == b"Z\r"
        assert dev._command("t12") == b"\a" and dev._command("t1239") == b"\a"
        assert dev._command("t123201") == b"\a"          # 2 bytes announced, 1 given
        assert dev._command("d1230") == b"\a"            # CAN FD refused
        assert dev._command("F") == b"F00\r"
        assert dev._command("C") == b"\r" and not dev.is_open
        assert dev.counters["rx_malformed"] == 3


def test_plain_python_can_socketcand_both_ways_with_error_frames() -> None:
    with SocketcandServer() as dev:
        host, port = dev.address
        assert host == "127.0.0.1" and port > 0
        bus = can.Bus(interface="socketcand", channel="can0", host=host, port=port,
                      ignore_config=True)
        try:
            bus.send(can.Message(arbitration_id=0x120, data=b"\x00\x10\xff", is_extended_id=False))
            m = dev.recv(WAIT)
            assert (m.arbitration_id, bytes(m.data)) == (0x120, b"\x00\x10\xff")
            until(dev.host_attached.is_set, "raw mode")
            dev.send(can.Message(arbitration_id=0x121, data=b"\x01\x02", is_extended_id=False))
            dev.send(can.Message(arbitration_id=0x40, is_error_frame=True, is_extended_id=True))
            rx = [until(lambda: bus.recv(0.05), "a frame"), until(lambda: bus.recv(0.05), "2nd")]
            assert (rx[0].arbitration_id, bytes(rx[0].data), rx[0].is_extended_id) == (
                0x121, b"\x01\x02", False)
            assert rx[1].is_error_frame and rx[1].arbitration_id == 0x40
        finally:
            bus.shutdown()


def test_socketcand_wrong_channel_is_a_clear_config_error() -> None:
    with SocketcandServer(channel="can0") as dev:
        tr = CanTransport()
        tr.configure({"interface": "socketcand", "channel": "vcan9",
                      "bus_options": {"host": dev.address[0], "port": dev.address[1]}})
        with pytest.raises(TransportConfigError, match="could not open bus vcan9") as err:
            tr.activate()
        assert "\n" not in str(err.value)
        tr.shutdown()


def test_socketcand_serves_a_recorder_beside_the_run() -> None:
    """A second client (python-can's own, as ``can.logger`` opens it) sees the device's frames and the run's."""
    wire = SocketcandServer()
    dev = Ce150CanDevice(wire).start()
    host, port = wire.address
    rec = can.Bus(interface="socketcand", channel="can0", host=host, port=port, ignore_config=True)
    try:
        with _Plant(dev):
            tr = CanTransport()
            tr.configure(_settings(wire))
            tr.activate()
            until(lambda: wire.connected >= 2, "both clients")
            ids: set[int] = set()
            deadline = time.monotonic() + WAIT
            while not {0x120, 0x121} <= ids and time.monotonic() < deadline:
                tr.write(np.array([0.1, 0.0, 0.0]))
                tr.read()
                m = rec.recv(0.001)
                if m is not None:
                    ids.add(m.arbitration_id)
            assert {0x120, 0x121} <= ids, ids  # COMMAND from the run, SENSOR from the device
            assert tr.read().fresh or until(lambda: tr.read().fresh, "the run still gets samples")
            tr.shutdown()
    finally:
        rec.shutdown()
        dev.stop()


def test_each_host_that_starts_is_a_new_session_with_fresh_counters() -> None:
    """A second host's counters start at 0 again: the device takes its HEARTBEAT_HOST inactive as a new session."""
    wire = _wire("virtual")
    dev = Ce150CanDevice(wire).start()
    try:
        with _Plant(dev):
            for n in (1, 2):
                tr = CanTransport()
                tr.configure(_settings(wire))
                tr.activate()
                stale0 = dev.checker.counters["counter_stale"] + dev.checker.counters["counter_repeated"]
                until(lambda: dev.sessions == n, f"session {n}")
                for _ in range(20):
                    tr.write(np.array([0.3, 0.0, 0.0]))
                until(lambda: dev.command()[0] == pytest.approx(0.3, abs=1e-4), "the new host's command applied")
                stale = dev.checker.counters["counter_stale"] + dev.checker.counters["counter_repeated"]
                assert stale == stale0, "the new host's first frames were judged against the old host's counters"
                tr.shutdown()
    finally:
        dev.stop()


def test_socketcand_past_max_clients_is_refused_with_a_line() -> None:
    with SocketcandServer(max_clients=1) as wire:
        host, port = wire.address
        first = can.Bus(interface="socketcand", channel="can0", host=host, port=port, ignore_config=True)
        try:
            tr = CanTransport()
            tr.configure({**_settings(wire), "connect_timeout": 0.5})
            with pytest.raises(TransportConfigError, match="too many clients") as err:
                tr.activate()
            assert "\n" not in str(err.value)
            tr.shutdown()
            assert wire.refused >= 1
        finally:
            first.shutdown()


def test_socketcand_server_that_never_greets_is_a_bounded_error() -> None:
    """A server that accepts and then says nothing (one busy with another client): a timeout, not a hang."""
    import socket

    lsock = socket.socket()
    lsock.bind(("127.0.0.1", 0))
    lsock.listen(4)
    try:
        tr = CanTransport()
        tr.configure({"interface": "socketcand", "channel": "can0", "connect_timeout": 0.3,
                      "bus_options": {"host": "127.0.0.1", "port": lsock.getsockname()[1]}})
        with pytest.raises(TransportConfigError, match="did not answer within 0.3 s"):
            tr.activate()
        tr.shutdown()
    finally:
        lsock.close()


# ---------------------------------------------------------------------- CanTransport, each wire
@pytest.mark.parametrize("kind", ["virtual", "slcan", "socketcand"])
def test_transport_closed_loop_frames_both_ways(kind: str) -> None:
    wire = _wire(kind)
    dev = Ce150CanDevice(wire).start()
    try:
        with _Plant(dev) as plant:
            tr = CanTransport()
            tr.configure(_settings(wire))
            tr.activate()
            assert tr.device_watchdog_ms == 100
            u = np.array([0.25, -0.5, 1.0])
            fresh = []
            deadline = time.monotonic() + WAIT
            while len(fresh) < 50 and time.monotonic() < deadline:
                tr.write(u)
                s = tr.read()
                if s.fresh:
                    fresh.append((s.seq, s.raw.copy()))
                time.sleep(0.0005)
            assert len(fresh) == 50
            seqs = [q for q, _ in fresh]
            assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
            # the device applied our command, and reports it back in theta (1000 * u1)
            until(lambda: fresh[-1][1][0] == 250.0 or tr.read().raw[0] == 250.0, "u1 echoed")
            assert np.allclose(plant.applied[-1], u, atol=1e-4)
            assert tr.status == 0x01
            tr.deactivate()
            until(lambda: not dev.command().any(), "zero MU after the host's stop")
            tr.shutdown()
            tr.shutdown()                                  # twice is fine
            assert tr.state is Lifecycle.FINALIZED
        c = tr.counters
        bad = {k: c[k] for k in ("bad_checksum", "wrong_dlc", "counter_stale", "unknown_id",
                                 "tx_errors", "rx_errors")}
        assert not any(bad.values()), bad
        assert dev.checker.counters["accepted"] > 50
    finally:
        dev.stop()


def test_device_watchdog_zeroes_the_inputs() -> None:
    now = [0.0]
    wire = _wire("virtual")
    dev = Ce150CanDevice(wire, clock=lambda: now[0]).start()
    try:
        host = can.Bus(interface="virtual", channel=wire.channel, ignore_config=True)
        host.send(dev.codec.encode_command((0.5, 0.5, -0.5), 0))
        until(lambda: dev.command().any(), "command applied")
        now[0] = 0.099
        assert np.allclose(dev.command(), [0.5, 0.5, -0.5])
        now[0] = 0.2                                          # 100 ms without a command
        assert not dev.command().any() and dev.state == "watchdog_safe" and dev.timeouts == 1
        host.shutdown()
    finally:
        dev.stop()


# ---------------------------------------------------------------------- fault injection
#: Closers of what :func:`_faulty_session` opened, run by :func:`_no_leftover_threads` after each test.
_OPEN: list[Callable[[], None]] = []


def _faulty_session(faults: FaultConfig, n: int = 300, **settings: Any
                    ) -> tuple[CanTransport, Ce150CanDevice, list[can.Message], dict[str, int]]:
    """A virtual wire; the host connects with no faults, then ``faults`` go on (a fresh seeded injector)
    and the test thread publishes ``n`` samples at device times ``k`` ms (so the one DEVICE_STATUS and
    the heartbeats are at fixed points of the frame sequence), then releases what is delayed.

    Deterministic: one thread makes every fault draw, in frame order; a frame delayed by ``delay_s``
    goes out after the first sample published at least ``delay_s`` later (the wire's clock is the
    test's, :meth:`WireDevice.settle` after each sample), and the rest after all others.  Returns the
    transport, the device, every device frame a second listener on the bus received (what the host was
    sent, as it arrived), and the injector's counters.
    """
    clock = FakeClock()  # the wire's, moved by the test: a delayed frame is released only when the test says
    wire = VirtualDevice(channel=f"test-{next(_channels)}", clock=clock.monotonic)
    dev = Ce150CanDevice(wire, heartbeat_s=1e9, status_s=1e9).start()   # no timed frames while publishing
    tr = CanTransport()
    _OPEN.extend((dev.stop, tr.shutdown))  # closed after the test even when it fails half-way
    tr.configure(_settings(wire, limits=dict.fromkeys(
        ["bad_checksum", "counter_repeated", "counter_stale", "lost_frames", "error_frames",
         "bus_off", "wrong_dlc", "device_heartbeat_lost"]), **settings))
    # until the host is up, keep the device's heartbeat coming (now, whatever its schedule: then never again)
    serve_while(lambda: dev.heartbeat(now=np.inf), tr.activate, every=0.01)
    listener = can.Bus(interface="virtual", channel=wire.channel, ignore_config=True)
    until(lambda: tr.read() and tr.counters["rx_frames"] > 0, "the handshake's frames")
    while listener.recv(0.0) is not None:  # the handshake's frames: not part of the test
        pass
    while tr.read().fresh:
        pass
    before = dict(tr.counters)
    wire.faults = FaultInjector(faults)
    device_ids = {dev.codec.specs[m].frame_id for m in ("SENSOR", "HEARTBEAT_DEVICE", "DEVICE_STATUS")
                  if m in dev.codec.specs}
    for k in range(n):
        clock.now = k * 1e-3
        dev.publish(k, -k, 0x01, now=1e6 + k * 1e-3)
        wire.settle()  # what is due by now is out before the next sample: one arrival order
    clock.now = 1e3  # every delayed frame is due
    wire.settle()
    seen: list[can.Message] = []

    def drained() -> bool:
        m = listener.recv(0.0)
        while m is not None:
            if m.is_error_frame or m.arbitration_id in device_ids:
                seen.append(m)
            m = listener.recv(0.0)
        c = wire.faults.counters
        return len(seen) >= n + 1 - c["dropped"] + c["duplicated"] + c["error_frames"]  # + the DEVICE_STATUS
    until(drained, "the listener's frames") if n else None
    until(lambda: tr.read() is not None and tr.counters["rx_frames"] - before["rx_frames"] >= len(seen),
           "the host's frames")
    listener.shutdown()
    for key, v in list(tr.counters.items()):  # what the test's frames did
        tr.counters[key] = v - before.get(key, 0)
    return tr, dev, seen, dict(wire.faults.counters)


def _sensor_frames(dev: Ce150CanDevice, n: int) -> dict[bytes, int]:
    """The clean SENSOR frame of each sample, by its bytes."""
    return {bytes(dev.codec.encode_sensor(k, -k, 0x01, k).data): k for k in range(n)}


def _binomial(k: int, n: int, p: float, what: str) -> None:
    sd = (n * p * (1 - p)) ** 0.5
    assert abs(k - n * p) <= 5 * sd, f"{what}: {k} of {n} at p = {p}"


def _sensor_view(dev: Ce150CanDevice, seen: list[can.Message], n: int) -> tuple[list[int], int]:
    """Sample indices of the intact SENSOR frames in arrival order, and the count of damaged frames."""
    clean = _sensor_frames(dev, n)
    sid = dev.codec.specs["SENSOR"].frame_id
    ks, bad = [], 0
    for m in seen:
        if m.is_error_frame:
            continue
        if m.arbitration_id == sid and bytes(m.data) in clean:
            ks.append(clean[bytes(m.data)])
        elif m.arbitration_id == sid or not dev.codec.decode(m).accepted:
            bad += 1
    return ks, bad


N_FAULT = 400


def test_corrupted_frames_are_what_the_host_rejects() -> None:
    tr, dev, seen, inj = _faulty_session(FaultConfig(corrupt=0.1, seed=1), n=N_FAULT)
    ks, bad = _sensor_view(dev, seen, N_FAULT)
    _binomial(N_FAULT - len(ks), N_FAULT, 0.1, "corrupt")
    assert tr.counters["bad_checksum"] == bad == inj["corrupted"]
    dev.stop(), tr.shutdown()


def test_duplicated_frames_are_what_the_host_sees_repeated() -> None:
    tr, dev, seen, inj = _faulty_session(FaultConfig(duplicate=0.1, seed=2), n=N_FAULT)
    ks, _ = _sensor_view(dev, seen, N_FAULT)
    repeated = len(seen) - len({(m.arbitration_id, bytes(m.data)) for m in seen})
    _binomial(len(ks) - len(set(ks)), N_FAULT, 0.1, "duplicate")
    assert tr.counters["counter_repeated"] == repeated == inj["duplicated"]
    dev.stop(), tr.shutdown()


def test_dropped_frames_are_what_the_host_counts_lost() -> None:
    tr, dev, seen, inj = _faulty_session(FaultConfig(drop=0.1, seed=3), n=N_FAULT)
    ks, _ = _sensor_view(dev, seen, N_FAULT)
    missing = sorted(set(range(N_FAULT)) - set(ks))
    _binomial(len(missing), N_FAULT, 0.1, "drop")
    trailing = sum(1 for _ in itertools.takewhile(lambda k: k in missing, range(N_FAULT - 1, -1, -1)))
    assert tr.counters["lost_frames"] == len(missing) - trailing  # a gap shows at the next frame
    assert tr.counters["counter_skipped"] == len({k for k in missing if k - 1 not in missing}) - (trailing > 0)
    dev.stop(), tr.shutdown()


def test_error_frames_are_what_the_host_counts() -> None:
    tr, dev, seen, inj = _faulty_session(FaultConfig(error_frame=0.05, seed=4), n=N_FAULT)
    errors = sum(m.is_error_frame for m in seen)
    _binomial(errors, N_FAULT + 1, 0.05, "error_frame")  # the samples and the one DEVICE_STATUS
    assert tr.counters["error_frames"] == tr.counters["bus_off"] == errors == inj["error_frames"]
    dev.stop(), tr.shutdown()


def test_delayed_frames_arrive_late_and_the_host_sees_stale_counters() -> None:
    # 3.5 ms on the test's clock: a frame delayed at sample k goes out after sample k + 4
    tr, dev, seen, inj = _faulty_session(FaultConfig(delay=0.05, delay_s=0.0035, seed=5), n=N_FAULT)
    ks, _ = _sensor_view(dev, seen, N_FAULT)
    assert sorted(ks) == list(range(N_FAULT))  # every frame arrives, once
    late_ks, newest = [], -1
    for k in ks:
        if k < newest:
            late_ks.append(k)
        newest = max(newest, k)
    on_time = [k for k in ks if k not in late_ks]
    for k in late_ks:  # out after exactly the on-time samples published up to 3.5 ms after it
        before = [j for j in ks[:ks.index(k)] if j not in late_ks]
        assert before == [j for j in on_time if j <= k + 4], k
    late = len(late_ks)
    _binomial(late, N_FAULT, 0.05, "delay")
    assert late <= inj["delayed"]  # a delayed frame newer than every undelayed one arrives in order
    # each late frame left a gap (counted lost at the next frame) and then came in older (stale);
    # runs of consecutive late samples are one skip each
    runs = sum(1 for k in late_ks if k - 1 not in late_ks)
    assert tr.counters["counter_stale"] == late
    assert tr.counters["lost_frames"] == late
    assert tr.counters["counter_skipped"] == runs
    assert tr.counters["counter_resyncs"] == 0
    dev.stop(), tr.shutdown()


def test_a_frozen_sensor_repeats_its_frame() -> None:
    tr, dev, seen, inj = _faulty_session(FaultConfig(freeze_at=0.0, seed=6), n=100)
    ks, _ = _sensor_view(dev, seen, 100)
    assert ks == [0] * 100  # the first frame, held
    assert inj["frozen"] == 99 and tr.counters["counter_repeated"] == 99
    dev.stop(), tr.shutdown()


def test_fault_past_its_limit_stops_with_a_clear_reason() -> None:
    wire = _wire("virtual", FaultConfig(corrupt=1.0, seed=0))
    dev = Ce150CanDevice(wire)
    dev.start()
    tr = CanTransport()
    tr.configure(_settings(wire, limits={"bad_checksum": 3}, connect_timeout=0.3))
    # every heartbeat is corrupted too: the handshake itself fails, clearly
    dev.heartbeat_s = 0.0
    with pytest.raises(HandshakeError, match="no HEARTBEAT_DEVICE"):
        serve_while(dev.heartbeat, tr.activate, every=0.01)
    tr.shutdown()
    dev.stop()

    tr, dev, _, _ = _faulty_session(FaultConfig(), n=0)
    tr.limits["bad_checksum"] = 3
    data = bytearray(dev.codec.encode_sensor(0, 0, 0, 1).data)
    data[5] ^= 0x10
    for _ in range(4):
        dev.wire.send(can.Message(arbitration_id=0x121, data=bytes(data), is_extended_id=False))
    with pytest.raises(CanFaultLimit, match=r"bad_checksum = 4 passed its limit 3") as err:
        until(lambda: tr.read() and False, "the limit", timeout=WAIT)
    assert "SENSOR: checksum" in str(err.value)
    tr.shutdown()
    dev.stop()


@pytest.mark.parametrize("kind,mode", [("virtual", "silent"), ("socketcand", "close"),
                                       ("slcan", "close")])
def test_pulled_cable_is_a_lost_device_heartbeat(kind: str, mode: str) -> None:
    offset = [0.0]
    wire = _wire(kind, FaultConfig(disconnect_mode=mode))
    dev = Ce150CanDevice(wire).start()
    try:
        with _Plant(dev):
            tr = CanTransport(clock=lambda: time.monotonic() + offset[0])
            tr.configure(_settings(wire))
            tr.activate()
            until(lambda: tr.read().fresh, "a sample")
            wire.disconnect()
            offset[0] = 1.0                     # the host's clock: past device_timeout
            with pytest.raises(CanFaultLimit, match="device_heartbeat_lost|rx_errors") as err:
                until(lambda: tr.write(np.zeros(3)) or tr.read() and False, "the stop")
            assert "\n" not in str(err.value)
            tr.shutdown()
            assert tr.state is Lifecycle.FINALIZED
    finally:
        dev.stop()


# ---------------------------------------------------------------------- bad input
def test_missing_dbc_message_gives_the_clear_error(tmp_path: Path) -> None:
    text = DEFAULT_DBC.read_text()
    path = tmp_path / "no_counter.dbc"
    path.write_text(text.replace(' SG_ Cmd_Counter : 8|4@1+ (1,0) [0|15] "" CE150\n', ""))
    tr = CanTransport()
    with pytest.raises(CanDatabaseError) as err:
        tr.configure({"interface": "virtual", "channel": "x", "dbc": str(path)})
    assert str(err.value) == f"{path}: message 'COMMAND' lacks signal 'Cmd_Counter' (counter)"
    assert tr.state is Lifecycle.ERROR
    tr.shutdown()


def test_unknown_interface_and_unset_interface(monkeypatch: pytest.MonkeyPatch) -> None:
    tr = CanTransport()
    tr.configure({"interface": "nosuchbus", "channel": "x"})
    with pytest.raises(TransportConfigError, match="python-can does not know interface 'nosuchbus'"):
        tr.activate()
    tr.shutdown()
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    tr = CanTransport()
    tr.configure({})
    with pytest.raises(TransportConfigError, match="no CAN interface configured"):
        tr.activate()
    tr.shutdown()
    tr = CanTransport()
    tr.configure({"interface": "slcan", "channel": "/nonexistent/tty", "bus_options": {
        "sleep_after_open": 0}})
    with pytest.raises(TransportConfigError, match="cannot open interface 'slcan'") as err:
        tr.activate()
    assert "\n" not in str(err.value)
    tr.shutdown()


def test_python_can_environment_is_honoured_not_shadowed(monkeypatch: pytest.MonkeyPatch) -> None:
    wire = _wire("virtual")
    dev = Ce150CanDevice(wire).start()
    try:
        monkeypatch.setattr(can.util, "CONFIG_FILES", [])
        monkeypatch.setenv("CAN_INTERFACE", "virtual")
        monkeypatch.setenv("CAN_CHANNEL", wire.channel)
        monkeypatch.setenv("CAN_BITRATE", "250000")
        with _Plant(dev):
            tr = CanTransport()
            tr.configure({})                     # nothing set here: python-can decides
            tr.activate()
            assert tr.bus_config["interface"] == "virtual"
            assert tr.bus_config["channel"] == wire.channel
            assert tr.bus_config["bitrate"] == 250000
            tr.shutdown()
            tr = CanTransport()
            tr.configure({"bitrate": 500000})     # a key the user set wins, the rest stays
            tr.activate()
            assert (tr.bus_config["channel"], tr.bus_config["bitrate"]) == (wire.channel, 500000)
            tr.shutdown()
    finally:
        dev.stop()


def test_handshake_timeout_and_bad_settings() -> None:
    tr = CanTransport()
    tr.configure({"interface": "virtual", "channel": f"nobody-{next(_channels)}",
                  "connect_timeout": 0.2})
    with pytest.raises(HandshakeError, match="no HEARTBEAT_DEVICE .* within 0.2 s"):
        tr.activate()
    tr.shutdown()
    for bad, match in (({"limits": {"nope": 1}}, "limits.nope is not a counter"),
                       ({"heartbeat_s": 0}, "heartbeat_s must be a time > 0"),
                       ({"bitrate": "fast"}, "bitrate must be an integer"),
                       ({"can_interface": "x"}, "unknown setting")):
        with pytest.raises(TransportConfigError, match=match):
            CanTransport().configure(bad)
    with pytest.raises(ConfigError, match="faults.drop"):
        FaultConfig(drop=1.5)
    with pytest.raises(ConfigError, match="unknown fault option"):
        FaultConfig.from_mapping({"dorp": 0.1})


@pytest.fixture(autouse=True)
def _no_leftover_threads() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    while _OPEN:  # safe twice: a test that got to its own stop() has run these already
        _OPEN.pop()()
    left = [t for t in threading.enumerate() if t not in before and t.is_alive()
            and t.name.split("-")[0] in ("slcan", "socketcand", "virtual")]
    for t in left:
        t.join(2)
    assert not [t for t in left if t.is_alive()]
