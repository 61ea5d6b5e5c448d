"""Errors shared by every package, and the checks that raise them (pure: no rclpy).

``ConfigError`` is the base of every "bad setting" error of the graph: a frozen settings
dataclass declares its fields with ``uam_common.settings.setting`` and validates itself in
``__post_init__`` with ``uam_common.settings.validate``, whose message names the field, its
value and the allowed range. ``require_finite`` / ``require_positive`` check arguments that
are not settings (the impedance roots, trajectory primitives). A package that wants its own type
(``uam_bridge.errors.BridgeConfigError``) subclasses it.
"""

from typing import Type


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
