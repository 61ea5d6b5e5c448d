"""Components: node classes loaded by name, several of them in one process (rclpy).

rclpy has no component container; this is the small part of ``rclcpp_components`` the
vehicle needs. Each package registers its node classes as Python entry points in the group
``uam_common.components`` (its setup.py: ``tag_detector =
uam_perception.tag_detector_node:TagDetectorNode``), so ``uam_common`` loads them by name
without importing any package above it. The entry point's name is the component's name
and the node name its class gives itself.

A :class:`ComponentSpec` is one node to create: the component, its own command-line
arguments (``--ros-args`` with its params files and remaps, rclpy's node-local
``cli_args``) and the label used in messages. Node-local arguments behave as those of a
separate process: ``-r __node:=other`` renames the node, ``-r a:=b`` remaps only its
topics, ``--params-file`` files are matched by node name (``/**`` for all). The
process-wide ``--ros-args`` of ``rclpy.init`` still apply to every node, as a container's.

:func:`run_components` builds the nodes in order and spins them in one context and one
executor (``uam_common.ros.node.run_nodes``); a key of a node's own params files that it
does not declare refuses the start, as for a separate process (``check_params_files``).
Messages between the nodes go through the one DDS participant of that context: Fast DDS
delivers between the readers and writers of one process without a socket; rclpy has no
zero-copy intra-process path of its own (``benchmarks/bench_onboard.py`` measures it).
"""

from dataclasses import dataclass, field
import importlib.metadata
from typing import Dict, List, Optional, Sequence, Tuple, Type

from rclpy.node import Node
from uam_common.errors import NodeConfigError

from .node import run_nodes

COMPONENT_GROUP = 'uam_common.components'


class ComponentError(NodeConfigError):
    """A component is unknown or cannot be loaded; the message names it and the known ones."""


def component_entry_points() -> Dict[str, importlib.metadata.EntryPoint]:
    """Return ``{name: entry point}`` of the installed components (``COMPONENT_GROUP``)."""
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=COMPONENT_GROUP)}


def component_package(name: str) -> str:
    """Return the top-level package that provides component ``name``.

    Raises:
        ComponentError: for an unknown component.
    """
    ep = _entry_point(name)
    return ep.value.split(':', 1)[0].split('.', 1)[0]


def _entry_point(name: str) -> importlib.metadata.EntryPoint:
    found = component_entry_points()
    if name not in found:
        raise ComponentError(f'component {name!r} is not installed; installed components '
                             f'({COMPONENT_GROUP} entry points): {sorted(found) or "none"}')
    return found[name]


def load_component(name: str) -> Type[Node]:
    """Return the node class registered as component ``name``.

    Raises:
        ComponentError: for an unknown component, or one whose class cannot be imported
            or is not an rclpy ``Node``.
    """
    ep = _entry_point(name)
    try:
        cls = ep.load()
    except (ImportError, AttributeError) as exc:
        raise ComponentError(f'component {name!r} ({ep.value}) cannot be loaded: '
                             f'{exc}') from None
    if not (isinstance(cls, type) and issubclass(cls, Node)):
        raise ComponentError(f'component {name!r} ({ep.value}) is not an rclpy Node class')
    return cls


@dataclass(frozen=True)
class ComponentSpec:
    """One node of a container.

    Attributes:
        component: the registered component name (the entry point's).
        args: the node's own arguments, ``--ros-args ...`` (rclpy ``cli_args``); empty
            for none.
        label: the name used in messages (default: the component name).
    """

    component: str
    args: Tuple[str, ...] = field(default_factory=tuple)
    label: str = ''

    @property
    def name(self) -> str:
        """Return the label of this node in messages."""
        return self.label or self.component


def ros_args(*groups: Sequence[str]) -> Tuple[str, ...]:
    """Return one ``--ros-args ...`` list of several argument groups (each may start with it)."""
    out: List[str] = []
    for group in groups:
        items = list(group)
        if items and items[0] == '--ros-args':
            items = items[1:]
        if items and items[-1] == '--':
            items = items[:-1]
        out.extend(items)
    return ('--ros-args', *out) if out else ()


def _factory(cls: Type[Node], spec: ComponentSpec):
    def make() -> Node:
        return cls(cli_args=list(spec.args)) if spec.args else cls()
    return make


def run_components(specs: Sequence[ComponentSpec], name: str = 'container',
                   args: Optional[Sequence[str]] = None,
                   config_errors: Tuple[Type[BaseException], ...] = (ValueError,),
                   bad_config_code: int = 1, local_delivery: bool = True) -> int:
    """Run the nodes of ``specs`` in one process, one context and one executor.

    Every class is loaded before any node is built, so an unknown component fails before
    a node appears on the graph.

    Args:
        specs: the nodes, in start order (they are destroyed in reverse order, so the
            bridge, last, sends its last words first).
        name: the logger name of the container.
        args: the process-wide arguments for ``rclpy.init``.
        config_errors: exceptions that mean "bad configuration" (logged, not raised).
        bad_config_code: the exit code for a bad configuration or an unknown component.
        local_delivery: messages between the nodes handed over in Python where the
            participant ignores its own endpoints (``uam_common.ros.local_delivery``).

    Returns:
        0 after a signal or an external shutdown, ``bad_config_code`` for a bad one.
    """
    labels = [s.name for s in specs]
    if len(set(labels)) != len(labels):
        raise ComponentError(f'two nodes of the container share a label: {labels}')
    classes = [load_component(s.component) for s in specs]
    return run_nodes([(s.name, _factory(cls, s)) for s, cls in zip(specs, classes)], name,
                     args, config_errors, bad_config_code,
                     node_args={s.name: s.args for s in specs},
                     local_delivery=local_delivery)
