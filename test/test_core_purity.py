"""Core purity: every core module imports with rclpy and the ROS message packages blocked.

Modules are discovered by walking ``src/*/uam_*/``, so a new core is covered as soon as it exists.
The rule that tells a node shell (allowed to use ROS) from a core (numpy/OpenCV only):

1. a module in a ``ros`` subpackage (``uam_common.ros``, ...) is ROS glue;
2. a file whose name ends in ``_node.py`` is a node shell;
3. a file whose name ends in ``_cli.py`` is a command-line front end (it may start ROS);
4. a module listed in ``SHELL_MODULES`` below, each with its reason, is a shell;
5. everything else, package ``__init__`` files included, is a core.

Each core is imported in a fresh interpreter with ``sys.modules[name] = None`` for every name in
``BLOCKED``, which makes ``import rclpy`` (and ``from std_msgs.msg import ...``) raise ImportError.
Cores and node shells must not call ``print(``: nodes log through ``get_logger()``, cores return
values or raise (STYLE.md); only command-line front ends write to the terminal.
"""

import ast
import pathlib
import subprocess
import sys
from typing import Dict, List

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
SRC = REPO_ROOT / 'src'
BLOCKED = (
    'rclpy', 'std_msgs', 'geometry_msgs', 'sensor_msgs', 'nav_msgs', 'builtin_interfaces',
    'std_srvs', 'rosgraph_msgs', 'rcl_interfaces', 'diagnostic_msgs', 'visualization_msgs',
    'rosidl_runtime_py', 'px4_msgs', 'mavros_msgs',
)
# Modules that are ROS glue although their name does not say so.
SHELL_MODULES: Dict[str, str] = {
    'uam_sim.bringup.graph': 'uam-graph: starts and supervises the node processes',
    'uam_sim.bringup.watcher': 'uam-graph: the rclpy node that watches and brings up the graph',
    'uam_sim.bringup.mission': 'MissionClient: an rclpy node with the verbs of a mission',
    'uam_sim.eval.demo': 'uam-demo: runs the whole graph and writes the figures',
    'uam_bag.ros_qos': 'maps stored rosbag2 QoS to rclpy QoS profiles',
    'uam_bag.recorder': 'rclpy node with raw subscriptions that records a bag',
    'uam_bag.player': 'rclpy node that republishes the serialized messages of a bag',
}
IMPORT_TIMEOUT_S = 60.0


def _module_name(path: pathlib.Path) -> str:
    package_dir = path.relative_to(SRC).parts[0]
    parts = list(path.relative_to(SRC / package_dir).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def discover_modules() -> Dict[str, pathlib.Path]:
    """Return ``{dotted module name: file}`` for every module under ``src/*/uam_*/``."""
    modules = {}
    for path in sorted(SRC.glob('*/uam_*/**/*.py')):
        if '__pycache__' in path.parts or path.parent.name.endswith('.egg-info'):
            continue
        modules[_module_name(path)] = path
    return modules


def is_shell(module: str, path: pathlib.Path) -> bool:
    """Return True when ``module`` is a node shell or front end by the rule of this file."""
    in_ros = 'ros' in module.split('.')[1:]
    return in_ros or path.name.endswith(('_node.py', '_cli.py')) or module in SHELL_MODULES


MODULES = discover_modules()
CORES = sorted(name for name, path in MODULES.items() if not is_shell(name, path))
NODES = sorted(name for name, path in MODULES.items() if path.name.endswith('_node.py'))

# Run in a fresh interpreter: block the names argv[2:], then import the module argv[1].
_IMPORT_BLOCKED = '\n'.join([
    'import importlib, sys',
    'for name in sys.argv[2:]:',
    '    sys.modules[name] = None',
    'importlib.import_module(sys.argv[1])',
    'leaked = sorted(n for n in sys.argv[2:] if sys.modules.get(n) is not None)',
    'if leaked:',
    '    sys.exit("imported although blocked: " + ", ".join(leaked))',
])


def test_discovery_finds_the_base_package():
    """The walk sees the modules that exist from the start, classified by the rule."""
    assert {'uam_common', 'uam_common.geometry', 'uam_common.stamps'} <= set(CORES)
    assert 'uam_common.ros.qos' in MODULES and 'uam_common.ros.qos' not in CORES


def test_shell_allowlist_is_current():
    """Every module in SHELL_MODULES exists and has a reason (a stale entry hides nothing)."""
    missing = sorted(name for name in SHELL_MODULES if name not in MODULES)
    assert not missing, f'SHELL_MODULES names modules that do not exist: {missing}'
    assert all(reason.strip() for reason in SHELL_MODULES.values())


@pytest.mark.parametrize('module', CORES)
def test_core_imports_without_ros(module):
    """The core imports in a fresh interpreter in which rclpy and the message packages fail."""
    result = subprocess.run([sys.executable, '-c', _IMPORT_BLOCKED, module, *BLOCKED],
                            cwd=REPO_ROOT, capture_output=True, text=True,
                            timeout=IMPORT_TIMEOUT_S)
    assert result.returncode == 0, (
        f'{module} ({MODULES[module].relative_to(REPO_ROOT)}) needs ROS; a core must not. '
        f'Move the ROS part into a *_node.py shell.\n{result.stderr}')


def print_calls(path: pathlib.Path) -> List[int]:
    """Return the line numbers at which ``path`` calls the builtin ``print``."""
    tree = ast.parse(path.read_text(encoding='utf-8'), filename=str(path))
    return sorted(node.lineno for node in ast.walk(tree)
                  if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                  and node.func.id == 'print')


def test_print_detector_sees_calls(tmp_path):
    """print_calls finds a real call and ignores the word in strings and attribute calls."""
    sample = tmp_path / 'sample.py'
    sample.write_text("x = 'print(1)'\nlog.print(2)\n\n\ndef f():\n    print(3)\n")
    assert print_calls(sample) == [6]


@pytest.mark.parametrize('module', CORES + NODES)
def test_no_print(module):
    """Cores and node shells never call print (nodes log, cores return or raise)."""
    lines = print_calls(MODULES[module])
    assert not lines, f'{MODULES[module].relative_to(REPO_ROOT)} calls print at lines {lines}'
