"""Device end of an emulated CAN wire: the part every emulator shares.

A :class:`WireDevice` is plant-agnostic: frames from the host go to a callback (or a queue,
:meth:`WireDevice.recv`), frames given to :meth:`WireDevice.send` go to the host, both
through one :class:`~smric_drivers.can.faults.FaultInjector`.  A subclass supplies the endpoint:
:class:`~smric_drivers.can.slcan_device.SlcanDevice` (a Lawicel adapter on a pty),
:class:`~smric_drivers.can.socketcand_server.SocketcandServer` (loopback TCP) and
:class:`~smric_drivers.can.virtual_device.VirtualDevice` (python-can's in-process ``virtual`` bus).

Threads: one I/O thread serves the endpoint (``_serve_once``), one more holds delayed frames
until they are due.  :meth:`send` writes from the caller's thread (the plant's) under a lock,
so a sample leaves as soon as it is made.  Nothing here blocks on a host that stopped
reading: frames the endpoint cannot take are dropped and counted (``tx_overflow``).
"""

from __future__ import annotations

import abc
import heapq
import itertools
import queue
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import ClassVar

import can

from smric_drivers.can.faults import FaultConfig, FaultInjector

__all__ = ["FrameCallback", "WireDevice"]

#: Called from the I/O thread with each frame the host sent (after fault injection).
FrameCallback = Callable[[can.Message], None]


class WireDevice(abc.ABC):
    """Base of the CAN wire emulators (device side).

    Parameters
    ----------
    on_frame
        Called with each frame from the host; None: frames queue up for :meth:`recv`.
    faults
        What to inject (a config or a ready injector); None: nothing.
    clock
        Monotonic clock [s]; fault times count from :meth:`start`.

    Attributes
    ----------
    counters : dict of str to int
        ``tx_frames`` (written to the endpoint), ``rx_frames`` (from the host), ``tx_no_host``
        (dropped: no host attached), ``tx_overflow`` (dropped: endpoint full),
        ``tx_unsupported`` (the interface cannot carry it), ``rx_malformed``, ``io_errors``,
        ``disconnects``; the injector's own are in ``faults.counters``.
    host_attached : threading.Event
        Set while a host has the bus open (slcan ``O``, socketcand in raw mode, virtual: always).
    """

    kind: ClassVar[str] = "wire"

    def __init__(self, on_frame: FrameCallback | None = None,
                 faults: FaultConfig | FaultInjector | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.on_frame = on_frame
        self._rx: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self.faults = faults if isinstance(faults, FaultInjector) else FaultInjector(faults)
        self._clock = clock
        self.counters: dict[str, int] = dict.fromkeys(
            ["tx_frames", "rx_frames", "tx_no_host", "tx_overflow", "tx_unsupported",
             "rx_malformed", "io_errors", "disconnects"], 0)
        self.host_attached = threading.Event()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._cut = False
        self._t0 = 0.0
        #: Seconds after :meth:`start` the fault times count from (the emulator sets the first command's).
        self.fault_epoch = 0.0
        self._threads: list[threading.Thread] = []
        self._heap: list[tuple[float, int, str, can.Message]] = []
        self._heap_cond = threading.Condition()
        self._tie = itertools.count()
        self._releasing = 0  # frames popped from the heap and not yet written (for :meth:`settle`)
        self.started = False

    # ------------------------------------------------------------------ endpoint hooks
    @abc.abstractmethod
    def _open(self) -> None:
        """Create the endpoint (pty, listening socket, bus)."""

    @abc.abstractmethod
    def _serve_once(self, timeout: float) -> None:
        """Wait up to ``timeout`` for host input and handle it (calls :meth:`_deliver`)."""

    @abc.abstractmethod
    def _transmit(self, msg: can.Message) -> bool:
        """Write one frame to the host; False if the endpoint could not take it."""

    @abc.abstractmethod
    def _close_link(self) -> None:
        """Cut the host off (``disconnect_mode = "close"``): close the pty / TCP connection."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release the endpoint entirely."""

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> WireDevice:
        """Open the endpoint and start serving; returns ``self``."""
        if self.started:
            return self
        self._open()
        self._t0 = self._clock()
        self.started = True
        for target, name in ((self._io_loop, "io"), (self._delay_loop, "delay")):
            th = threading.Thread(target=target, name=f"{self.kind}-{name}", daemon=True)
            th.start()
            self._threads.append(th)
        return self

    def thread_ids(self) -> list[int]:
        """Native ids of the I/O and delay threads (the emulator raises them with its own RT priority)."""
        return [th.native_id for th in self._threads if th.native_id is not None]

    def stop(self) -> None:
        """Stop serving and release the endpoint; safe to call twice."""
        if not self.started or self._stop.is_set():
            return
        self._stop.set()
        with self._heap_cond:
            self._heap_cond.notify_all()
        for th in self._threads:
            th.join(timeout=2.0)
        with self._lock:
            self._close()
        self.host_attached.clear()

    def __enter__(self) -> WireDevice:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def elapsed(self) -> float:
        """Seconds since :meth:`start`."""
        return self._clock() - self._t0

    @property
    def cut(self) -> bool:
        """True once the wire has been disconnected (by :meth:`disconnect` or ``disconnect_at``)."""
        if not self._cut and self.faults.disconnected(self.elapsed() - self.fault_epoch):
            self.disconnect()
        return self._cut

    def disconnect(self) -> None:
        """Pull the cable now (``faults.disconnect_mode`` says how)."""
        if self._cut:
            return
        self._cut = True
        self.counters["disconnects"] += 1
        if self.faults.config.disconnect_mode == "close":
            with self._lock:
                self._close_link()
            self.host_attached.clear()

    # ------------------------------------------------------------------ frames
    def send(self, msg: can.Message) -> None:
        """Send one frame to the host, through fault injection; never blocks, never raises."""
        if self.cut:
            return
        for delay, frame in self.faults.to_host(msg, self.elapsed() - self.fault_epoch):
            if delay > 0.0:
                self._push(delay, "tx", frame)
            else:
                self._tx(frame)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Next frame from the host (only without ``on_frame``); None after ``timeout`` s."""
        try:
            return self._rx.get(timeout=timeout)
        except queue.Empty:
            return None

    def _tx(self, frame: can.Message) -> None:
        if not self.host_attached.is_set():
            self.counters["tx_no_host"] += 1
            return
        with self._lock:
            ok = self._transmit(frame)
        self.counters["tx_frames" if ok else "tx_overflow"] += 1

    def _deliver(self, msg: can.Message) -> None:
        """Hand a frame the endpoint received to the device (I/O thread)."""
        if self.cut:
            return
        self.counters["rx_frames"] += 1
        for delay, frame in self.faults.from_host(msg):
            if delay > 0.0:
                self._push(delay, "rx", frame)
            else:
                self._hand_over(frame)

    def _hand_over(self, frame: can.Message) -> None:
        if self.on_frame is None:
            self._rx.put(frame)
        else:
            self.on_frame(frame)

    # ------------------------------------------------------------------ threads
    def _push(self, delay: float, direction: str, frame: can.Message) -> None:
        with self._heap_cond:
            heapq.heappush(self._heap, (self._clock() + delay, next(self._tie), direction, frame))
            self._heap_cond.notify_all()  # the delay loop, not only a waiting :meth:`settle`

    def settle(self, timeout: float = 5.0) -> None:
        """Block until every delayed frame due by the clock's *now* has been written or handed over.

        For a test that moves an injected clock: after it, what is delayed is exactly what is
        not yet due, whatever the threads' scheduling.  Raises TimeoutError after ``timeout`` s.
        """
        deadline = time.monotonic() + timeout
        with self._heap_cond:
            while self._releasing or (self._heap and self._heap[0][0] <= self._clock()):
                left = deadline - time.monotonic()
                if left <= 0.0 or self._stop.is_set():
                    raise TimeoutError(f"{self.kind}: delayed frames still due after {timeout} s")
                self._heap_cond.notify_all()  # the delay loop re-reads the clock now
                self._heap_cond.wait(min(left, 0.05))

    def _delay_loop(self) -> None:
        while not self._stop.is_set():
            with self._heap_cond:
                while not self._heap and not self._stop.is_set():
                    self._heap_cond.wait()
                if self._stop.is_set():
                    return
                due = self._heap[0][0]
                wait = due - self._clock()
                if wait > 0.0:
                    self._heap_cond.wait(wait)
                    continue
                _, _, direction, frame = heapq.heappop(self._heap)
                self._releasing += 1
            try:
                if self.cut:
                    continue
                if direction == "tx":
                    self._tx(frame)
                else:
                    self._hand_over(frame)
            finally:
                with self._heap_cond:
                    self._releasing -= 1
                    self._heap_cond.notify_all()

    def _io_loop(self) -> None:
        while not self._stop.is_set():
            _ = self.cut  # fires disconnect_at even when no frame is sent
            try:
                self._serve_once(0.005)
            except OSError:
                self.counters["io_errors"] += 1
                self._stop.wait(0.005)
