"""Packaging checks: colcon build, package.xml manifests and the venv's console scripts.

The expected executables are read from the ``console_scripts`` of every ``src/uam_*/setup.py``
(parsed, not executed), so a new node is covered as soon as it is declared. A console script is
a node executable when its target module ends in ``_node``; each node reads
``config/<executable>.yaml``, which its package installs into ``share/<pkg>/config``.

The colcon test copies ``src/``, ``config/`` and ``launch/`` into a temporary workspace (the
setup.py files read ``../../config`` and ``../../launch``) and builds there with the venv's
colcon, so the repository itself is never written to. No ``--symlink-install`` is needed: the
PyPI colcon-common-extensions (colcon-ros) build ament_python packages with plain setuptools.
"""

import ast
import importlib.metadata
import json
import os
import pathlib
import shutil
import subprocess
import sys
from typing import Dict, List, NamedTuple
import xml.etree.ElementTree as ET

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
SRC = REPO_ROOT / 'src'
PACKAGES = ('uam_common', 'uam_perception', 'uam_control', 'uam_bridge', 'uam_px4', 'uam_mavros',
            'uam_bag', 'uam_sim')
# The node executables of the design (DESIGN.md section 9); the parsed entry points must hold them.
REQUIRED_NODES = {
    'uam_perception': {'tag_detector', 'image_moments'},
    'uam_control': {'disturbance_observer', 'hybrid_controller'},
    'uam_bridge': {'mavlink_bridge'},
    'uam_px4': {'px4_bridge'},
    'uam_mavros': {'mavros_bridge'},
    'uam_sim': {'sim'},
}
COLCON_TIMEOUT_S = 180.0
ENTRY_POINT_TIMEOUT_S = 120.0


class Script(NamedTuple):
    """One console script declared in a package's setup.py."""

    package: str
    name: str
    module: str
    attr: str

    @property
    def is_node(self) -> bool:
        """Return True when the script starts a ROS node (its module ends in ``_node``)."""
        return self.module.rsplit('.', 1)[-1].endswith('_node')


def _console_scripts_of(setup_py: pathlib.Path) -> List[str]:
    """Return the literal ``console_scripts`` strings of a setup.py, parsed with ``ast``."""
    tree = ast.parse(setup_py.read_text(encoding='utf-8'), filename=str(setup_py))
    for node in ast.walk(tree):
        if not isinstance(node, ast.Dict):
            continue
        for key, value in zip(node.keys, node.values):
            if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                return [ast.literal_eval(item) for item in value.elts]
    return []


def declared_scripts() -> List[Script]:
    """Return every console script declared by the packages' setup.py files."""
    scripts = []
    for package in PACKAGES:
        for spec in _console_scripts_of(SRC / package / 'setup.py'):
            name, target = (part.strip() for part in spec.split('=', 1))
            module, attr = (part.strip() for part in target.split(':', 1))
            scripts.append(Script(package, name, module, attr))
    return scripts


SCRIPTS = declared_scripts()
NODES = [script for script in SCRIPTS if script.is_node]


def _ids(scripts: List[Script]) -> List[str]:
    return [f'{script.package}/{script.name}' for script in scripts]


def test_required_nodes_are_declared():
    """Every node executable of the design is declared, by the right package, as a node."""
    declared = {package: set() for package in PACKAGES}
    for script in NODES:
        declared[script.package].add(script.name)
    for package, names in REQUIRED_NODES.items():
        assert names <= declared[package], (
            f'{package}/setup.py lacks node executables {sorted(names - declared[package])}')


def test_script_names_are_unique():
    """No two packages declare the same console script (the venv's bin/ would clash)."""
    names = [script.name for script in SCRIPTS]
    assert len(names) == len(set(names)), names


# --- (b) package manifests -----------------------------------------------------------------


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml(package):
    """package.xml is format 3, names its folder, and exports build_type ament_python."""
    root = ET.parse(SRC / package / 'package.xml').getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == package
    assert root.findtext('export/build_type') == 'ament_python'
    for field in ('version', 'description', 'license'):
        assert (root.findtext(field) or '').strip(), f'{package}/package.xml: empty <{field}>'
    maintainer = root.find('maintainer')
    assert maintainer is not None and maintainer.get('email'), f'{package}: no maintainer email'


@pytest.mark.parametrize('package', PACKAGES)
def test_package_layout(package):
    """The ament resource marker exists and setup.cfg sends scripts to lib/<pkg>."""
    assert (SRC / package / 'resource' / package).is_file()
    setup_cfg = (SRC / package / 'setup.cfg').read_text(encoding='utf-8')
    assert f'script_dir=$base/lib/{package}' in setup_cfg.replace(' ', '')
    assert f'install_scripts=$base/lib/{package}' in setup_cfg.replace(' ', '')
    assert (SRC / package / package / '__init__.py').is_file()


# --- (a) colcon build ----------------------------------------------------------------------


def _colcon_env(home: pathlib.Path) -> Dict[str, str]:
    """Return an environment free of any sourced ROS/colcon workspace, with a private home."""
    env = {key: value for key, value in os.environ.items() if not key.startswith((
        'AMENT_', 'COLCON_', 'CMAKE_PREFIX_PATH', 'ROS_PACKAGE_PATH', 'PYTHONPATH'))}
    env['COLCON_HOME'] = str(home)
    env['PATH'] = os.pathsep.join([str(pathlib.Path(sys.executable).parent), env.get('PATH', '')])
    env['PYTHONDONTWRITEBYTECODE'] = '1'
    return env


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory) -> pathlib.Path:
    """Build a copy of the workspace with the venv's colcon; return its install base."""
    colcon = pathlib.Path(sys.executable).parent / 'colcon'
    assert colcon.is_file(), f'{colcon} missing: colcon-common-extensions is not installed'
    work = tmp_path_factory.mktemp('colcon')
    workspace = work / 'ws'
    ignore = shutil.ignore_patterns('*.egg-info', '__pycache__', 'build', 'install', 'log')
    shutil.copytree(SRC, workspace / 'src', ignore=ignore)
    for folder in ('config', 'launch'):
        if (REPO_ROOT / folder).is_dir():
            shutil.copytree(REPO_ROOT / folder, workspace / folder, ignore=ignore)
    install = work / 'install'
    cmd = [str(colcon), '--log-base', str(work / 'log'), 'build',
           '--base-paths', 'src', '--build-base', str(work / 'build'),
           '--install-base', str(install), '--event-handlers', 'console_cohesion+']
    result = subprocess.run(cmd, cwd=workspace, env=_colcon_env(work / 'colcon_home'),
                            capture_output=True, text=True, timeout=COLCON_TIMEOUT_S)
    assert result.returncode == 0, (
        f'colcon build failed ({result.returncode}):\n{result.stdout}\n{result.stderr}')
    return install


def test_colcon_builds_every_package(colcon_install):
    """Colcon finds and installs every package, each with an ament resource marker."""
    for package in PACKAGES:
        share = colcon_install / package / 'share'
        assert (share / package / 'package.xml').is_file(), package
        assert (share / 'ament_index' / 'resource_index' / 'packages' / package).is_file()
        site = list((colcon_install / package / 'lib').glob(f'python3*/site-packages/{package}'))
        assert site and (site[0] / '__init__.py').is_file(), f'{package}: python package missing'


@pytest.mark.parametrize('script', SCRIPTS, ids=_ids(SCRIPTS))
def test_colcon_installs_executable(colcon_install, script):
    """Each console script lands in install/<pkg>/lib/<pkg>/, where ``ros2 run`` looks."""
    exe = colcon_install / script.package / 'lib' / script.package / script.name
    assert exe.is_file(), f'{exe} missing'
    assert os.access(exe, os.X_OK), f'{exe} is not executable'
    first_line = exe.read_text(encoding='utf-8').splitlines()[0]
    assert first_line.startswith('#!') and 'python' in first_line, first_line


@pytest.mark.parametrize('script', NODES, ids=_ids(NODES))
def test_node_has_config_file(script):
    """Every node reads a parameters file config/<node>.yaml (DESIGN.md section 9)."""
    source = REPO_ROOT / 'config' / f'{script.name}.yaml'
    assert source.is_file(), f'{source.relative_to(REPO_ROOT)} missing'


@pytest.mark.parametrize('script', NODES, ids=_ids(NODES))
def test_colcon_installs_node_config(colcon_install, script):
    """A node's parameter file config/<node>.yaml, when the repo has one, is installed."""
    source = REPO_ROOT / 'config' / f'{script.name}.yaml'
    if not source.is_file():
        pytest.skip(f'{source.relative_to(REPO_ROOT)} absent: see test_node_has_config_file')
    installed = colcon_install / script.package / 'share' / script.package / 'config'
    assert (installed / source.name).is_file(), f'{source.name} not installed into {installed}'
    assert (installed / source.name).read_bytes() == source.read_bytes()


def test_colcon_installs_scenarios_and_launch(colcon_install):
    """uam_sim installs every scenario and launch file; uam_common the vehicle launch file."""
    share = colcon_install / 'uam_sim' / 'share' / 'uam_sim'
    for source in sorted((REPO_ROOT / 'config' / 'scenarios').glob('*.yaml')):
        assert (share / 'config' / 'scenarios' / source.name).is_file(), source.name
    for source in sorted((REPO_ROOT / 'launch').glob('*.launch.py')):
        assert (share / 'launch' / source.name).is_file(), source.name
    # the vehicle's launch file comes with the ground package: a vehicle needs no simulator
    vehicle = colcon_install / 'uam_common' / 'share' / 'uam_common' / 'launch'
    assert (vehicle / 'vehicle.launch.py').is_file()


def _install_env(install: pathlib.Path, home: pathlib.Path) -> Dict[str, str]:
    """Return the environment ``source install/setup.bash`` would give: only the install."""
    env = _colcon_env(home)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(str(install / p) for p in PACKAGES)
    sites = [site for p in PACKAGES
             for site in (install / p / 'lib').glob('python3*/site-packages')]
    env['PYTHONPATH'] = os.pathsep.join(str(site) for site in sites)
    return env


def test_colcon_install_finds_scenarios_and_params(colcon_install, tmp_path):
    """With only the install's environment, scenarios and params come from its share dirs."""
    code = '\n'.join([
        'import uam_sim',
        'from uam_sim.world.scenario import resolve_scenario_path',
        'from uam_sim.bringup.scenario_params import config_dirs',
        'print(uam_sim.__file__)',
        'print(resolve_scenario_path("paper_sim"))',
        'print(*config_dirs(), sep="\\n")',
    ])
    result = subprocess.run([sys.executable, '-c', code], cwd=tmp_path,
                            env=_install_env(colcon_install, tmp_path / 'home'),
                            capture_output=True, text=True, timeout=ENTRY_POINT_TIMEOUT_S)
    assert result.returncode == 0, result.stderr
    module, scenario, *configs = result.stdout.split()
    assert pathlib.Path(module).is_relative_to(colcon_install), module
    assert pathlib.Path(scenario) == (colcon_install / 'uam_sim' / 'share' / 'uam_sim' / 'config'
                                      / 'scenarios' / 'paper_sim.yaml')
    for package in ('uam_sim', 'uam_perception', 'uam_control', 'uam_bridge'):
        assert str(colcon_install / package / 'share' / package / 'config') in configs, configs
    assert not any(str(REPO_ROOT) in c for c in configs), configs


# --- (c) console scripts of the installed venv ------------------------------------------------


def _normalise(name: str) -> str:
    return name.replace('-', '_').lower()


def test_venv_entry_points_match_setup_py():
    """The venv's installed metadata declares exactly the console scripts of the setup.py files.

    A difference means the editable install is stale: re-run ``make setup``.
    """
    ours = {_normalise(package) for package in PACKAGES}
    installed = {
        (_normalise(ep.dist.name), ep.name, ep.value.replace(' ', ''))
        for ep in importlib.metadata.entry_points(group='console_scripts')
        if ep.dist is not None and _normalise(ep.dist.name) in ours
    }
    declared = {(script.package, script.name, f'{script.module}:{script.attr}')
                for script in SCRIPTS}
    assert installed == declared, (
        f'only in setup.py: {sorted(declared - installed)}; '
        f'only in the venv: {sorted(installed - declared)}')


# Run in a fresh interpreter: import each (module, attr) of argv[1] and report the outcome.
_RESOLVE = '\n'.join([
    'import importlib, json, sys, traceback',
    'results = {}',
    'for module, attr in json.loads(sys.argv[1]):',
    '    key = module + ":" + attr',
    '    try:',
    '        target = getattr(importlib.import_module(module), attr)',
    '        results[key] = "ok" if callable(target) else "not callable"',
    '    except Exception:',
    '        results[key] = traceback.format_exc()',
    'sys.stdout.write(json.dumps(results))',
])


@pytest.fixture(scope='module')
def resolved_targets() -> Dict[str, str]:
    """Import every console script target in one fresh interpreter; map target to outcome."""
    targets = sorted({(script.module, script.attr) for script in SCRIPTS})
    result = subprocess.run([sys.executable, '-c', _RESOLVE, json.dumps(targets)],
                            cwd=REPO_ROOT, capture_output=True, text=True,
                            timeout=ENTRY_POINT_TIMEOUT_S)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


@pytest.mark.parametrize('script', SCRIPTS, ids=_ids(SCRIPTS))
def test_console_script_target_resolves(resolved_targets, script):
    """The module of each console script imports and has a callable ``main``."""
    outcome = resolved_targets[f'{script.module}:{script.attr}']
    assert outcome == 'ok', f'{script.name} -> {script.module}:{script.attr}:\n{outcome}'


@pytest.mark.parametrize('script', SCRIPTS, ids=_ids(SCRIPTS))
def test_console_script_in_venv_bin(script):
    """``make setup`` put each console script next to the interpreter."""
    exe = pathlib.Path(sys.executable).parent / script.name
    assert exe.is_file() and os.access(exe, os.X_OK), f'{exe} missing or not executable'
