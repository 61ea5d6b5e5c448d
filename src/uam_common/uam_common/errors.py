"""Errors shared by every package, and the checks that raise them (pure: no rclpy).

``ConfigError`` is the base of every "bad setting" error of the graph: a frozen settings
dataclass validates itself in ``__post_init__`` with the ``require_*`` helpers, whose message
names the field, its value and the allowed range. A package that wants its own type
(``uam_bridge.errors.BridgeConfigError``) subclasses it.
"""

from typing import Sequence, Type


class ConfigError(ValueError):
    """A setting is invalid; the message names the field, its value and the allowed range."""


class NodeConfigError(ConfigError):
    """A node parameter is invalid; the message names it, its value and the allowed range."""


def require_finite(name: str, value: float, error: Type[ConfigError] = ConfigError) -> float:
    """Return ``value`` as float; raise ``error`` naming ``name`` if NaN/inf/not a number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise error(f'{name} = {value!r} is not a number') from None
    if v != v or v in (float('inf'), float('-inf')):
        raise error(f'{name} = {value!r} must be finite')
    return v


def require_positive(name: str, value: float, error: Type[ConfigError] = ConfigError) -> float:
    """Return ``value`` as float, or raise ``error`` unless it is finite and > 0."""
    v = require_finite(name, value, error)
    if v <= 0.0:
        raise error(f'{name} = {value!r} must be > 0')
    return v


def require_range(name: str, value: float, lo: float, hi: float,
                  error: Type[ConfigError] = ConfigError) -> float:
    """Return ``value`` as float, or raise ``error`` unless finite and in [lo, hi]."""
    v = require_finite(name, value, error)
    if not lo <= v <= hi:
        raise error(f'{name} = {value!r} is outside the allowed range [{lo}, {hi}]')
    return v


def require_choice(name: str, value: str, choices: Sequence[str],
                   error: Type[ConfigError] = ConfigError) -> str:
    """Return ``value``, or raise ``error`` unless it is one of ``choices``."""
    if value not in choices:
        raise error(f'{name} = {value!r} must be one of {", ".join(choices)}')
    return value
