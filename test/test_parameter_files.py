"""Each node's config/<node>.yaml declares exactly its parameter table, with its defaults."""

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
    values = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())[name]['ros__parameters']
    assert set(values) == set(table)
    for key, value in values.items():
        default = table[key][0]
        assert type(value) is type(default), key
        if isinstance(default, list):
            np.testing.assert_allclose(value, default, err_msg=key)
        else:
            assert value == default, key
