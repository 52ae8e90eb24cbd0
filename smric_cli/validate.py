"""One checker for numbers read from configs and options, so every message reads the same."""

from __future__ import annotations

import math
from typing import Any

from smric_cli.errors import ConfigError


def number(value: Any, where: str, *, nonneg: bool = False, positive: bool = False, integer: bool = False,
           below_one: bool = False) -> float:
    """``value`` as a finite float, or a :class:`ConfigError` naming ``where`` and what is wrong.

    Parameters
    ----------
    value
        What the TOML or the option held (``bool`` is rejected: TOML ``true`` is not a number).
    where
        The place, e.g. ``configs/example.toml:sim.duration``.
    nonneg, positive, integer, below_one
        Further constraints: ``>= 0``, ``> 0``, a whole number, ``< 1``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"expected a number, got {value!r}", where)
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"must be finite, got {value}", where)
    if nonneg and value < 0:
        raise ConfigError(f"must be >= 0, got {value}", where)
    if positive and value <= 0:
        raise ConfigError(f"must be > 0, got {value}", where)
    if integer and int(value) != value:
        raise ConfigError(f"must be an integer, got {value}", where)
    if below_one and value >= 1:
        raise ConfigError(f"must be in [0, 1), got {value}", where)
    return value
