"""CAN transport for smric: python-can on any interface, the CE 150 message set from a DBC."""

from drivers.can.codec import CanCodec, FrameChecker

__all__ = ["CanCodec", "FrameChecker"]
