"""Each node's table is covered exactly by config/<node>.yaml + config/vehicle.yaml (defaults).

And a node started by hand refuses a params-file key that it does not declare.
"""

import os
import pathlib
import re
import subprocess

import numpy as np
import pytest
from uam_bridge.bridge_node import PARAMETERS as BRIDGE_PARAMETERS
from uam_control.controller_node import PARAMETERS as CTRL_PARAMETERS
from uam_control.observer_node import PARAMETERS as OBS_PARAMETERS
from uam_perception.image_moments_node import PARAMETERS as MOMENTS_PARAMETERS
from uam_perception.tag_detector_node import PARAMETERS as DET_PARAMETERS
import yaml

CONFIG = pathlib.Path(__file__).resolve().parent.parent / 'config'


@pytest.mark.parametrize('name,table', [('tag_detector', DET_PARAMETERS),
                                        ('image_moments', MOMENTS_PARAMETERS),
                                        ('disturbance_observer', OBS_PARAMETERS),
                                        ('hybrid_controller', CTRL_PARAMETERS),
                                        ('mavlink_bridge', BRIDGE_PARAMETERS)])
def test_parameter_files_match_the_tables(name, table):
    # /**/<node>: the node's section in any namespace
    own = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())[f'/**/{name}']['ros__parameters']
    vehicle = yaml.safe_load((CONFIG / 'vehicle.yaml').read_text())['/**']['ros__parameters']
    assert not set(own) & set(vehicle), 'vehicle-wide values belong in vehicle.yaml only'
    values = {**own, **{k: v for k, v in vehicle.items() if k in table}}
    assert set(values) == set(table)
    for key, value in values.items():
        default = table[key][0]
        assert type(value) is type(default), key
        if isinstance(default, list):
            np.testing.assert_allclose(value, default, err_msg=key)
        else:
            assert value == default, key


def test_every_vehicle_value_is_declared_by_a_node():
    from uam_sim.bringup.scenario_params import VEHICLE_KEYS
    vehicle = yaml.safe_load((CONFIG / 'vehicle.yaml').read_text())['/**']['ros__parameters']
    assert set(vehicle) == set(VEHICLE_KEYS)
    tables = (DET_PARAMETERS, MOMENTS_PARAMETERS, OBS_PARAMETERS, CTRL_PARAMETERS,
              BRIDGE_PARAMETERS)
    for key in vehicle:
        assert any(key in t for t in tables), key


def test_a_params_key_nothing_declares_is_an_error():
    from uam_sim.bringup.graph import parse_set
    from uam_sim.bringup.scenario_params import GraphOptions, node_parameters, \
        ScenarioParamsError
    from uam_sim.world.scenario import load_scenario
    scn = load_scenario('paper_sim')
    with pytest.raises(ScenarioParamsError, match=r'hybrid_controller.yaml.*t_lost_sec'):
        node_parameters(scn, GraphOptions(overrides=parse_set(['hybrid_controller.t_lost_sec=1'])))


# ----- a node started by hand with a params file: an undeclared key refuses the start ------

def _params_file(path, sections):
    path.write_text(yaml.safe_dump({name: {'ros__parameters': params}
                                    for name, params in sections.items()}))
    return str(path)


@pytest.mark.parametrize('section', ['tag_detector', '/tag_detector', '/**', '/**/tag_detector'])
def test_an_undeclared_key_in_a_params_file_names_the_file_and_the_key(
        tmp_path, rclpy_context, section):
    from uam_common.errors import NodeConfigError
    from uam_common.ros.node import check_params_files
    from uam_perception.tag_detector_node import TagDetectorNode
    good = _params_file(tmp_path / 'vehicle.yaml', {
        '/**': {'mass_kg': 1.5, 'r_v_zyx_rad': [0.0, 0.0, 0.0], 'use_sim_time': False},
        'hybrid_controller': {'k_c': 2.0}})           # another node's section: not checked
    bad = _params_file(tmp_path / 'typo.yaml', {section: {'tag_id': 0, 'tag_idd': 3}})
    args = ['--ros-args', '--params-file', good, '--params-file', bad]
    node = TagDetectorNode(context=rclpy_context)
    try:
        check_params_files(node, args[:3])             # vehicle keys, rclpy's use_sim_time
        with pytest.raises(NodeConfigError,
                           match=rf"typo\.yaml: {re.escape(section)}: .*'tag_idd'"):
            check_params_files(node, args)
    finally:
        node.destroy_node()


def test_a_nested_params_key_is_checked_by_its_dotted_name(tmp_path, rclpy_context):
    from uam_common.errors import NodeConfigError
    from uam_common.ros.node import check_params_files
    from uam_control.controller_node import ControllerNode
    path = _params_file(tmp_path / 'ctrl.yaml', {'hybrid_controller': {
        'trajectory': {'type': 'ramp_sine', 'x_rate': 0.05}}})
    node = ControllerNode(context=rclpy_context)
    try:
        with pytest.raises(NodeConfigError, match=r'ctrl\.yaml: hybrid_controller: .*'
                                                  r"'trajectory\.x_rate'"):
            check_params_files(node, ['--ros-args', '--params-file', path])
    finally:
        node.destroy_node()


def test_a_node_started_with_an_undeclared_params_key_refuses_to_start(
        tmp_path, venv_bin, ros_domain_id):
    path = _params_file(tmp_path / 'observer.yaml',
                        {'disturbance_observer': {'k_s': 2.0, 'input_timeout_sec': 0.3}})
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    proc = subprocess.run([str(venv_bin / 'disturbance_observer'), '--ros-args',
                           '--params-file', path], env=env, capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'bad configuration' in proc.stderr
    assert 'observer.yaml' in proc.stderr and 'input_timeout_sec' in proc.stderr


def test_graph_method_reaches_the_observer_and_the_controller():
    from uam_sim.bringup.graph import _build_parser
    from uam_sim.bringup.scenario_params import GraphOptions, node_parameters, \
        ScenarioParamsError
    from uam_sim.world.scenario import load_scenario
    scn = load_scenario('paper_experiment_b')
    params = node_parameters(scn, GraphOptions(method='ref23'))
    assert params['disturbance_observer'].params['method'] == 'ref23'
    assert params['hybrid_controller'].params['method'] == 'ref23'
    default = node_parameters(scn, GraphOptions())
    assert default['hybrid_controller'].params['method'] == 'proposed'
    with pytest.raises(ScenarioParamsError, match='method'):
        GraphOptions(method='nope')
    # proposed_ff: the controller's friction model starts from the surface's mu and the
    # sensor the sim flies, as headless (uam_sim.world.scenario_control.friction_config)
    ff = node_parameters(scn, GraphOptions(method='proposed_ff', force_sensor='normal'))
    assert ff['disturbance_observer'].params['method'] == 'proposed_ff'
    ctrl = ff['hybrid_controller'].params
    assert ctrl['method'] == 'proposed_ff'
    assert ctrl['friction.mu0'] == scn.plant.surface.friction_mu
    assert ctrl['friction.sensor_axes'] == 'normal'
    xyz = node_parameters(scn, GraphOptions(method='proposed_ff', force_sensor='xyz'))
    assert xyz['hybrid_controller'].params['friction.sensor_axes'] == 'xyz'
    assert _build_parser().parse_args(['--method', 'ref25']).method == 'ref25'
    assert _build_parser().parse_args(['--method', 'proposed_ff']).method == 'proposed_ff'
