"""Each node's table is covered exactly by config/<node>.yaml + config/vehicle.yaml (defaults)."""

import pathlib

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
    own = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())[name]['ros__parameters']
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
