"""Errors raised by the bridge core (the checks are ``uam_common.errors``'s)."""

from uam_common.errors import ConfigError


class BridgeConfigError(ConfigError):
    """A bridge setting is invalid; the message names the field, its value and the range."""
