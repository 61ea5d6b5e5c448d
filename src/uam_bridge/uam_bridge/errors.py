"""Errors raised by the bridge core."""

import math


class BridgeConfigError(ValueError):
    """A bridge setting is invalid; the message names the field, its value and the range."""


def require_range(name: str, value: float, lo: float, hi: float) -> float:
    """Return ``value`` as float, or raise ``BridgeConfigError`` unless finite and in [lo, hi]."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise BridgeConfigError(f'{name} = {value!r} is not a number') from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise BridgeConfigError(f'{name} = {value!r} is outside the allowed range [{lo}, {hi}]')
    return v


def require_choice(name: str, value: str, choices: tuple) -> str:
    """Return ``value``, or raise ``BridgeConfigError`` unless it is one of ``choices``."""
    if value not in choices:
        raise BridgeConfigError(f'{name} = {value!r} must be one of {", ".join(choices)}')
    return value
