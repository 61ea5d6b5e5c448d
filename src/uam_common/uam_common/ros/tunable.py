"""Run-time changes of a node's tunable gains: validated on set, applied after (rclpy).

The pattern of ros2/demos ``set_parameters_callback.py``, written once for every node shell
that retunes a core: the on-set callback builds the core's config from the parameter values
with the change merged in and refuses the change with the config's reason
(``SetParametersResult(successful=False, reason=...)``) if that raises; the post-set callback
builds it again and hands it to the node's ``apply`` (the core's own ``retune``, which keeps
its state), and only then takes the new values.
"""

from typing import Any, Callable, Dict, Iterable, List, Mapping, Tuple

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from uam_common.errors import ConfigError

Merge = Callable[[Mapping[str, Any], Iterable[Tuple[str, Any]]], Dict[str, Any]]


class TunableGains:
    """The on-set / post-set parameter callbacks of one node (see the module docstring).

    Args:
        node: the node the two callbacks are added to.
        values: the node's declared parameter values (name -> value).
        merge: ``(values, ((name, value), ...)) -> values`` with the tunable changes applied
            (others left out: their read-only descriptors refuse them).
        build: ``values -> config``; raises ``ConfigError``, ``TypeError`` or ``ValueError``
            for values the core refuses.
        apply: takes the config of an accepted change (retunes the core, logs).

    Attributes:
        values: the parameter values in force (the declared ones plus accepted changes).
    """

    def __init__(self, node: Node, values: Mapping[str, Any], merge: Merge,
                 build: Callable[[Mapping[str, Any]], Any],
                 apply: Callable[[Any], None]) -> None:
        self.values: Dict[str, Any] = dict(values)
        self._merge = merge
        self._build = build
        self._apply = apply
        node.add_on_set_parameters_callback(self.on_set)
        node.add_post_set_parameters_callback(self.on_post_set)

    def _changed(self, params: List[Any]) -> Dict[str, Any]:
        """Return the values with the tunable changes of ``params`` merged in."""
        return self._merge(self.values, ((prm.name, prm.value) for prm in params))

    def on_set(self, params: List[Any]) -> SetParametersResult:
        """Validate a change (nothing is applied here: see :meth:`on_post_set`)."""
        try:
            self._build(self._changed(params))
        except (ConfigError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def on_post_set(self, params: List[Any]) -> None:
        """Apply an accepted change through the node's ``apply``, then keep the values."""
        new = self._changed(params)
        self._apply(self._build(new))
        self.values = new
