#!/usr/bin/env python3
"""Build the interface fixtures of ``interfaces/`` into a virtual environment.

    .venv/bin/python tools/build_interfaces.py [--interfaces DIR] [--force] [PKG ...]

Each folder of ``interfaces/`` with a ``package.xml`` is a rosidl interface package (a
message package with no PyPI wheel, such as ``tf2_msgs``). It is generated with CMake and
the rosidl generators of ``requirements-build.txt`` and installed into the running
interpreter's prefix (``sys.prefix``: the venv) only when ``import <pkg>.msg`` fails in a
fresh interpreter there: a ROS 2 install's own package (a sourced ``/opt/ros/jazzy``) or a
previous build wins, so a re-run costs one import per package. ``--force`` rebuilds.

The ROS wheels' exported CMake targets name the interpreter they were built with
(``/opt/python/cp3XY-cp3XY/include/python3.X`` and its numpy): those include directories are
rewritten to this interpreter's before the first build (only paths that do not exist are
touched, so the rewrite is idempotent).

Needs ``cmake`` and a C/C++ compiler. When one is missing the script installs Debian's
``cmake build-essential`` if it runs as root, else it stops and prints the command to run.
Exit status: 0 when every package imports, 1 on a failed build (the log's tail is printed),
2 for a missing tool.
"""

import argparse
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import sysconfig
import time
from typing import Dict, List, Optional, Sequence
import xml.etree.ElementTree as ET

REPO = Path(__file__).resolve().parent.parent
PREFIX = Path(sys.prefix)
APT_PACKAGES = ('cmake', 'build-essential')
# Include directories of the build machine's interpreter baked into the wheels' CMake exports.
_FOREIGN_PYTHON_INCLUDE = re.compile(r'/[^";]*?/include/python3\.\d+(?=[";])')
_FOREIGN_NUMPY_INCLUDE = re.compile(r'/[^";]*?/site-packages/numpy/_core/include(?=[";])')


class BuildError(RuntimeError):
    """A fixture did not build or does not import after its build."""


def fixtures(root: Path, names: Sequence[str] = ()) -> Dict[str, Path]:
    """Return ``{package name: folder}`` of the fixtures under ``root`` (``names``: a subset).

    Raises:
        BuildError: for a name that is not a fixture.
    """
    found = {}
    for xml in sorted(root.glob('*/package.xml')):
        name = ET.parse(xml).getroot().findtext('name', '').strip()
        found[name] = xml.parent
    unknown = [n for n in names if n not in found]
    if unknown:
        raise BuildError(f'no fixture {", ".join(unknown)} in {root} (have {", ".join(found)})')
    return {n: found[n] for n in (names or found)}


def importable(package: str) -> bool:
    """Return True when ``import <package>.msg`` works in a fresh interpreter of this prefix."""
    run = subprocess.run([sys.executable, '-c', f'import {package}.msg'],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return run.returncode == 0


def missing_tools() -> List[str]:
    """Return the build tools that are not on PATH (cmake, a C and a C++ compiler)."""
    need = {'cmake': ('cmake',), 'cc': ('cc', 'gcc', 'clang'), 'c++': ('c++', 'g++', 'clang++')}
    return [tool for tool, names in need.items() if not any(shutil.which(n) for n in names)]


def ensure_tools() -> None:
    """Install cmake and a compiler when missing and running as root; else exit 2."""
    missing = missing_tools()
    if not missing:
        return
    cmd = ['apt-get', 'install', '-y', *APT_PACKAGES]
    if hasattr(os, 'geteuid') and os.geteuid() == 0 and shutil.which('apt-get'):
        print(f'build_interfaces: {", ".join(missing)} missing: {" ".join(cmd)}', flush=True)
        env = dict(os.environ, DEBIAN_FRONTEND='noninteractive')
        subprocess.run(['apt-get', 'update'], check=True, env=env)
        subprocess.run(cmd, check=True, env=env)
        if not missing_tools():
            return
    sys.exit(f'build_interfaces: {", ".join(missing)} missing; run: sudo {" ".join(cmd)}')


def fix_cmake_exports(prefix: Path = PREFIX) -> int:
    """Point the wheels' exported Python and numpy include directories at this interpreter.

    Returns the number of files rewritten (0 on a re-run).
    """
    py_include = sysconfig.get_paths()['include']
    try:
        import numpy
        np_include: Optional[str] = numpy.get_include()
    except ImportError:
        np_include = None
    changed = 0
    for path in (prefix / 'share').glob('*/cmake/*.cmake'):
        text = path.read_text(encoding='utf-8', errors='surrogateescape')
        if '/include' not in text:
            continue

        def swap(match: 're.Match', new: Optional[str]) -> str:
            old = match.group(0)
            return old if new is None or os.path.isdir(old) else new

        new_text = _FOREIGN_PYTHON_INCLUDE.sub(lambda m: swap(m, py_include), text)
        new_text = _FOREIGN_NUMPY_INCLUDE.sub(lambda m: swap(m, np_include), new_text)
        if new_text != text:
            path.write_text(new_text, encoding='utf-8', errors='surrogateescape')
            changed += 1
    return changed


def _run(cmd: List[str], log, env: Dict[str, str]) -> None:
    log.write(f'$ {" ".join(cmd)}\n')
    log.flush()
    if subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env).returncode != 0:
        raise BuildError(f'{cmd[0]} failed')


def build(package: str, source: Path, prefix: Path = PREFIX, jobs: int = 2) -> Path:
    """Generate, build and install ``package`` from ``source`` into ``prefix``.

    Returns the build log's path. Raises ``BuildError`` (the log's tail in the message).
    """
    build_dir = prefix / 'build' / 'interfaces' / package
    shutil.rmtree(build_dir, ignore_errors=True)
    build_dir.mkdir(parents=True)
    env = dict(os.environ)
    env['PATH'] = os.pathsep.join([str(Path(sys.executable).parent), env.get('PATH', '')])
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        p for p in (str(prefix), env.get('AMENT_PREFIX_PATH', '')) if p)
    env['CMAKE_PREFIX_PATH'] = os.pathsep.join(
        p for p in (str(prefix), env.get('CMAKE_PREFIX_PATH', '')) if p)
    log_path = build_dir / 'build.log'
    with open(log_path, 'w', encoding='utf-8') as log:
        try:
            _run(['cmake', '-S', str(source), '-B', str(build_dir / 'cmake'),
                  f'-DCMAKE_INSTALL_PREFIX={prefix}', f'-DCMAKE_PREFIX_PATH={prefix}',
                  f'-DPython3_EXECUTABLE={sys.executable}', '-DPython3_FIND_VIRTUALENV=ONLY',
                  '-DBUILD_TESTING=OFF', '-DCMAKE_BUILD_TYPE=Release'], log, env)
            _run(['cmake', '--build', str(build_dir / 'cmake'), '-j', str(jobs)], log, env)
            _run(['cmake', '--install', str(build_dir / 'cmake')], log, env)
        except BuildError as err:
            log.flush()
            tail = log_path.read_text(encoding='utf-8', errors='replace').splitlines()[-30:]
            raise BuildError(f'{package}: {err}; the end of {log_path}:\n' + '\n'.join(tail))
    return log_path


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Build every fixture that does not import yet; return the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('packages', nargs='*', help='fixtures to build (default: all)')
    ap.add_argument('--interfaces', type=Path, default=REPO / 'interfaces')
    ap.add_argument('--force', action='store_true', help='rebuild even if it imports')
    ap.add_argument('--jobs', type=int, default=2)
    ns = ap.parse_args(argv)
    try:
        todo = {name: src for name, src in fixtures(ns.interfaces, ns.packages).items()
                if ns.force or not importable(name)}
        if not todo:
            return 0
        ensure_tools()
        fixed = fix_cmake_exports()
        if fixed:
            print(f'build_interfaces: {fixed} CMake export files now name {sys.executable}')
        for name, src in todo.items():
            t0 = time.monotonic()
            print(f'build_interfaces: building {name} into {PREFIX} ...', flush=True)
            log = build(name, src, jobs=ns.jobs)
            if not importable(name):
                raise BuildError(f'{name} built ({log}) but `import {name}.msg` still fails')
            print(f'build_interfaces: {name} built in {time.monotonic() - t0:.0f} s')
    except BuildError as err:
        print(f'build_interfaces: {err}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
