"""The node registry (uam_common.nodes) is the one list every launcher reads."""

import importlib.metadata

import pytest
from uam_common.nodes import (config_packages, graph_entries, node_entry, node_names,
                              NODE_REGISTRY, NodeRegistryError, stacks, vehicle_node_names)
from uam_common.ros.onboard import ONBOARD_COMPONENTS
from uam_common.share import data_dirs
from uam_sim.bringup import graph, scenario_params


def test_the_launchers_read_the_registry():
    """uam-graph, the scenario parameters and the onboard container list the same nodes."""
    assert tuple(graph.EXECUTABLES) == node_names()
    assert scenario_params.NODES == node_names()
    assert scenario_params.NODE_PACKAGES == config_packages()
    assert ONBOARD_COMPONENTS == vehicle_node_names()
    assert node_names()[0] == 'sim' and 'sim' not in vehicle_node_names()


def test_every_vehicle_node_is_a_component_and_an_executable():
    """Each vehicle node has a component entry point; each node a console script."""
    components = {ep.name for ep in importlib.metadata.entry_points(
        group='uam_common.components')}
    scripts = {ep.name for ep in importlib.metadata.entry_points(group='console_scripts')}
    for entry in NODE_REGISTRY:
        assert entry.executable in scripts, entry
        if entry.vehicle:
            assert entry.name in components, entry


def test_every_node_has_its_config_file():
    """config/<name>.yaml exists for every registered node, in its package's config dirs."""
    for entry in NODE_REGISTRY:
        found = [d / entry.config_file for d in data_dirs('config', (entry.package,))
                 if (d / entry.config_file).is_file()]
        assert found, f'{entry.config_file} of {entry.package} not found'


def test_one_bridge_per_stack_and_unknown_names_refused():
    """A graph has exactly the bridge of its stack; unknown nodes and stacks are refused."""
    for stack in stacks():
        bridges = [e for e in graph_entries(stack) if e.stack]
        assert [e.stack for e in bridges] == [stack]
    with pytest.raises(NodeRegistryError, match='unknown stack'):
        graph_entries('no_such_stack')
    with pytest.raises(NodeRegistryError, match='unknown node'):
        node_entry('no_such_node')
