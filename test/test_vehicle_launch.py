"""The vehicle launch plan (uam_common.launch_plan) and the launch files' imports.

The ``launch`` packages have no wheel, so the plan the launch file turns into actions is
checked here as data: which processes, which params files in which order, remaps, the
bridge's URL, namespace, respawn, real-time priority and CPUs.
"""

import ast
import pathlib

import pytest
from uam_common.launch_plan import (camera_remappings, LaunchArgumentError, ProcessSpec,
                                    RT_PRIORITY_ENV, vehicle_processes, VehicleLaunchArgs)
from uam_common.nodes import installed_params_files, vehicle_node_names

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
LAUNCH = REPO_ROOT / 'launch'


def _imports(path: pathlib.Path):
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_vehicle_launch_file_imports_nothing_of_the_simulator():
    """vehicle.launch.py runs on a vehicle: no uam_sim (and so no OpenCV) in its process."""
    imports = _imports(LAUNCH / 'vehicle.launch.py')
    assert 'uam_common.launch_plan' in imports
    assert not [name for name in imports if name.split('.')[0] == 'uam_sim']


def test_separate_layout_one_process_per_vehicle_node():
    """Each vehicle node runs with its installed files; the bridge gets the URL."""
    specs = vehicle_processes(VehicleLaunchArgs(fcu_url='udpin:0.0.0.0:14541',
                                                namespace='uav2'))
    assert [s.name for s in specs] == list(vehicle_node_names())
    for spec in specs:
        assert spec.params_files == installed_params_files(spec.name)
        assert spec.namespace == 'uav2' and not spec.respawn and spec.prefix is None
        assert ('camera/image_raw', 'camera/image_raw') in spec.remappings
        assert spec.env == {}
    bridge = specs[-1]
    assert bridge.name == 'mavlink_bridge'
    assert dict(bridge.parameters) == {'fcu_url': 'udpin:0.0.0.0:14541'}
    assert all(not s.parameters for s in specs[:-1])


def test_user_params_dir_is_read_last(tmp_path):
    """The user's vehicle.yaml and <node>.yaml come after the installed ones (override)."""
    (tmp_path / 'vehicle.yaml').write_text('/**:\n  ros__parameters:\n    mass_kg: 3.0\n')
    (tmp_path / 'hybrid_controller.yaml').write_text(
        'hybrid_controller:\n  ros__parameters:\n    retreat_depth_m: 0.55\n')
    specs = {s.name: s for s in vehicle_processes(VehicleLaunchArgs(params_dir=str(tmp_path)))}
    ctrl = specs['hybrid_controller'].params_files
    assert ctrl[:-2] == installed_params_files('hybrid_controller')
    assert ctrl[-2:] == (str(tmp_path / 'vehicle.yaml'), str(tmp_path / 'hybrid_controller.yaml'))
    assert specs['tag_detector'].params_files[-1] == str(tmp_path / 'vehicle.yaml')


def test_composed_layout_is_one_onboard_process(tmp_path):
    """composed: the onboard container with the components, user dir, URL and priority."""
    [spec] = vehicle_processes(VehicleLaunchArgs(
        composed=True, params_dir=str(tmp_path), fcu_url='udpin:0.0.0.0:14541',
        rt_priority=40, cpus='0', respawn=True, respawn_delay_s=1.5, camera='/cam0'))
    assert (spec.package, spec.executable, spec.name) == ('uam_common', 'onboard', None)
    args = list(spec.arguments)
    assert args[args.index('--components') + 1] == ','.join(vehicle_node_names())
    assert args[args.index('--user-params-dir') + 1] == str(tmp_path)
    assert args[args.index('--rt-priority') + 1] == '40'
    assert args[args.index('--node-args') + 1] == 'mavlink_bridge=-p fcu_url:=udpin:0.0.0.0:14541'
    assert spec.prefix == 'taskset -c 0' and spec.respawn and spec.respawn_delay_s == 1.5
    assert spec.remappings == camera_remappings('/cam0')
    assert spec.remappings[0] == ('camera/image_raw', '/cam0/image_raw')


def test_real_time_priority_and_no_bridge():
    """rt_priority reaches separate nodes as the environment; with_bridge False drops it."""
    specs = vehicle_processes(VehicleLaunchArgs(rt_priority=30, with_bridge=False))
    assert 'mavlink_bridge' not in [s.name for s in specs]
    assert all(s.env == {RT_PRIORITY_ENV: '30'} for s in specs)
    assert isinstance(specs[0], ProcessSpec)


@pytest.mark.parametrize('values,match', [
    ({'stack': 'ros1'}, 'stack'),
    ({'rt_priority': '120'}, 'rt_priority'),
    ({'cpus': 'all'}, 'cpus'),
    ({'composed': 'maybe'}, 'composed'),
    ({'namespace': '2uav'}, 'namespace'),
    ({'params_dir': '/no/such/folder'}, 'params_dir'),
    ({'respawn_delay': 'soon'}, 'respawn_delay'),
    ({'colour': 'red'}, 'unknown'),
])
def test_bad_launch_arguments_are_refused(values, match):
    """A bad argument is refused with a message naming it."""
    with pytest.raises(LaunchArgumentError, match=match):
        VehicleLaunchArgs.from_strings(values)


def test_launch_arguments_from_strings():
    """The launch file's strings become typed values."""
    args = VehicleLaunchArgs.from_strings({'composed': 'true', 'respawn': 'False',
                                           'rt_priority': '10', 'namespace': 'uav1'})
    assert args.composed and not args.respawn and args.rt_priority == 10
    assert args.namespace == 'uav1' and args.stack == 'mavlink'


def test_each_stack_gets_its_own_connection_argument():
    """stack:=px4 passes fmu_namespace, stack:=mavros mavros_prefix, to their bridge only."""
    px4 = vehicle_processes(VehicleLaunchArgs(stack='px4', fmu_namespace='/px4_1',
                                              fcu_url='udpin:0.0.0.0:1'))
    assert [s.executable for s in px4][-1] == 'px4_bridge'
    assert dict(px4[-1].parameters) == {'fmu_namespace': '/px4_1'}
    assert all(not s.parameters for s in px4[:-1])
    mavros = vehicle_processes(VehicleLaunchArgs.from_strings(
        {'stack': 'mavros', 'mavros_prefix': '/mavros/mavros', 'composed': 'true'}))
    args = list(mavros[0].arguments)
    assert args[args.index('--node-args') + 1] == \
        'mavros_bridge=-p mavros_prefix:=/mavros/mavros'
    assert 'mavros_bridge' in args[args.index('--components') + 1]
