"""The one registry of the graph's nodes: package, executable, component, config file, side.

Every launcher reads it: ``uam-graph`` (executables, start order), the scenario-to-parameters
step (which nodes get a params file, which packages install their ``config/``), the
``onboard`` container (the vehicle-side components) and the launch files. A new node, or a
bridge to another drone stack, is one entry here.

- ``name``: the node name, the params file's section and the component's entry-point name in
  the group ``uam_common.components`` (vehicle-side nodes register one in their setup.py);
- ``package`` / ``executable``: what ``ros2 run <package> <executable>`` starts;
- ``vehicle``: deployed on the vehicle (the onboard process, the vehicle launch file) rather
  than on the bench (the simulator);
- ``stack``: for a bridge to the autopilot, the drone stack it speaks (``mavlink``, ``px4``
  (PX4 uXRCE-DDS), ``mavros``);
  a graph runs the vehicle nodes with exactly one bridge, the one of its stack.

The parameters file of a node is ``config/<name>.yaml`` of its package, beside the vehicle
file ``config/vehicle.yaml`` that every node reads.
"""

from dataclasses import dataclass
import os
from typing import Optional, Tuple

from uam_common.errors import ConfigError
from uam_common.share import find_data_file

DEFAULT_STACK = 'mavlink'


@dataclass(frozen=True)
class NodeEntry:
    """One node of the graph (module docstring)."""

    name: str
    package: str
    executable: str
    vehicle: bool
    stack: Optional[str] = None

    @property
    def config_file(self) -> str:
        """The node's own parameters file name, ``<name>.yaml`` under its ``config/``."""
        return f'{self.name}.yaml'


# In start order: the simulator first (it stands in for the camera and the autopilot), the
# pipeline from the image down, the bridge last.
NODE_REGISTRY: Tuple[NodeEntry, ...] = (
    NodeEntry('sim', 'uam_sim', 'sim', vehicle=False),
    NodeEntry('tag_detector', 'uam_perception', 'tag_detector', vehicle=True),
    NodeEntry('image_moments', 'uam_perception', 'image_moments', vehicle=True),
    NodeEntry('disturbance_observer', 'uam_control', 'disturbance_observer', vehicle=True),
    NodeEntry('hybrid_controller', 'uam_control', 'hybrid_controller', vehicle=True),
    NodeEntry('mavlink_bridge', 'uam_bridge', 'mavlink_bridge', vehicle=True,
              stack='mavlink'),
    NodeEntry('px4_bridge', 'uam_px4', 'px4_bridge', vehicle=True, stack='px4'),
    NodeEntry('mavros_bridge', 'uam_mavros', 'mavros_bridge', vehicle=True, stack='mavros'),
)


class NodeRegistryError(ConfigError):
    """A node or a stack the registry does not know; the message lists the known ones."""


def stacks() -> Tuple[str, ...]:
    """Return the drone stacks a bridge in the registry speaks, in registry order."""
    return tuple(dict.fromkeys(e.stack for e in NODE_REGISTRY if e.stack))


def node_entry(name: str) -> NodeEntry:
    """Return the entry of node ``name``; raises :class:`NodeRegistryError` if unknown."""
    for entry in NODE_REGISTRY:
        if entry.name == name:
            return entry
    raise NodeRegistryError(f'unknown node {name!r}; known: {[e.name for e in NODE_REGISTRY]}')


def graph_entries(stack: str = DEFAULT_STACK) -> Tuple[NodeEntry, ...]:
    """Return the nodes of a graph on ``stack``, in start order: all but the other bridges."""
    if stack not in stacks():
        raise NodeRegistryError(f'unknown stack {stack!r}; known: {list(stacks())}')
    return tuple(e for e in NODE_REGISTRY if e.stack in (None, stack))


def node_names(stack: str = DEFAULT_STACK) -> Tuple[str, ...]:
    """Return the node names of a graph on ``stack``, in start order."""
    return tuple(e.name for e in graph_entries(stack))


def vehicle_node_names(stack: str = DEFAULT_STACK) -> Tuple[str, ...]:
    """Return the vehicle-side node names on ``stack``, in start order."""
    return tuple(e.name for e in graph_entries(stack) if e.vehicle)


def config_packages() -> Tuple[str, ...]:
    """Return the packages that install node parameter files, in registry order."""
    return tuple(dict.fromkeys(e.package for e in NODE_REGISTRY))


VEHICLE_FILE = 'vehicle.yaml'


def installed_params_files(name: str) -> Tuple[str, ...]:
    """Return the installed params files of node ``name``: ``vehicle.yaml``, ``<name>.yaml``.

    Found with :mod:`uam_common.share` (source checkout, colcon install, pip install) in the
    node's own package first, then in the other node packages (``vehicle.yaml`` is installed
    by each of them). Raises :class:`NodeRegistryError` when the node's own file is missing.
    """
    entry = node_entry(name)
    own = find_data_file(f'config/{entry.config_file}', (entry.package,))
    if own is None:
        raise NodeRegistryError(f'config/{entry.config_file} of {entry.package} is not '
                                'installed')
    packages = (entry.package,) + tuple(p for p in config_packages() if p != entry.package)
    vehicle = find_data_file(f'config/{VEHICLE_FILE}', packages)
    return ((str(vehicle),) if vehicle is not None else ()) + (str(own),)


def user_params_files(name: str, folder: str) -> Tuple[str, ...]:
    """Return the files of a user's params folder that apply to node ``name``, in order.

    ``vehicle.yaml`` and ``<name>.yaml`` where present: they are read after the installed
    files, so a key there overrides the installed value (and one the node does not declare
    refuses its start, naming the file and the key: ``uam_common.ros.node``).
    """
    base = os.path.abspath(os.path.expanduser(folder))
    if not os.path.isdir(base):
        raise NodeRegistryError(f'params folder {folder!r} does not exist')
    return tuple(path for path in (os.path.join(base, VEHICLE_FILE),
                                   os.path.join(base, node_entry(name).config_file))
                 if os.path.isfile(path))
