"""CAN transport for smric: python-can on any interface, the CE 150 message set from a DBC.

- :class:`CanTransport` (``drivers.can.transport``): the ``can`` transport of the registry.
- :class:`CanCodec`, :class:`FrameChecker` (``drivers.can.codec``): encode/decode and checks.
- Device side, for emulators and tests: :class:`Ce150CanDevice` (``drivers.can.device``) on a
  wire: :class:`SlcanDevice` (pty), :class:`SocketcandServer` (loopback TCP),
  :class:`VirtualDevice` (python-can ``virtual``); faults from :class:`FaultConfig`.

See ``docs/can.md``.
"""

from drivers.can.codec import DEFAULT_DBC, CanCodec, CanDatabaseError, FrameChecker
from drivers.can.device import Ce150CanDevice
from drivers.can.faults import FaultConfig, FaultInjector
from drivers.can.slcan_device import SlcanDevice
from drivers.can.socketcand_server import SocketcandServer
from drivers.can.transport import DEFAULT_LIMITS, CanFaultLimit, CanTransport
from drivers.can.virtual_device import VirtualDevice
from drivers.can.wire import WireDevice

__all__ = [
    "DEFAULT_DBC",
    "DEFAULT_LIMITS",
    "CanCodec",
    "CanDatabaseError",
    "CanFaultLimit",
    "CanTransport",
    "Ce150CanDevice",
    "FaultConfig",
    "FaultInjector",
    "FrameChecker",
    "SlcanDevice",
    "SocketcandServer",
    "VirtualDevice",
    "WireDevice",
]
