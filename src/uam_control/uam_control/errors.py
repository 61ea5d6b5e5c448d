"""Errors raised by the control core."""


class ConfigError(ValueError):
    """A setting is invalid; the message names the field, its value and the allowed range."""


def require_finite(name: str, value: float) -> float:
    """Return ``value`` as float; raise ``ConfigError`` naming ``name`` if NaN/inf/not a number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f'{name} = {value!r} is not a number') from None
    if v != v or v in (float('inf'), float('-inf')):
        raise ConfigError(f'{name} = {value!r} must be finite')
    return v


def require_positive(name: str, value: float) -> float:
    """Return ``value`` as float, or raise ``ConfigError`` unless it is finite and > 0."""
    v = require_finite(name, value)
    if v <= 0.0:
        raise ConfigError(f'{name} = {value!r} must be > 0')
    return v


def require_range(name: str, value: float, lo: float, hi: float) -> float:
    """Return ``value`` as float, or raise ``ConfigError`` unless finite and in [lo, hi]."""
    v = require_finite(name, value)
    if not lo <= v <= hi:
        raise ConfigError(f'{name} = {value!r} is outside the allowed range [{lo}, {hi}]')
    return v
