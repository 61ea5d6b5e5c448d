"""The interface fixtures in ``interfaces/`` are field for field the stacks' pinned releases.

px4_msgs and mavros_msgs have no wheels, so this repository keeps the subset its adapters use
as fixture packages, built only into the test venv. Users build the real packages; an adapter
tested against a fixture that drifted from them would pass here and be silent on a vehicle
(a type mismatch is no error in DDS, only silence). So each fixture file is parsed and compared
with the reference copy beside the checkout (``../shared/stacks``: the upstream files with
their commits) when that folder is there: the same fields in the same order with the same
types, the same constants with the same values.
"""

import pathlib
import re
from typing import Dict, List, Tuple

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
FIXTURES = REPO_ROOT / 'interfaces'
REFERENCE = REPO_ROOT.parent / 'shared' / 'stacks'
# fixture package -> the reference folder it was written from
PINNED = {'px4_msgs': 'px4_msgs_v1.16', 'mavros_msgs': 'mavros_msgs'}
CONSTANT = re.compile(r'^(\S+)\s+([A-Z][A-Z0-9_]*)\s*=\s*(.*)$')
FIELD = re.compile(r'^(\S+)\s+([a-z][a-z0-9_]*)(?:\s+(.*))?$')


def parse_interface(text: str) -> List[Dict[str, object]]:
    """Parse a .msg/.srv text into its sections (split by ``---``).

    Each section is ``{'fields': [(type, name, default)], 'constants': {name: (type, value)}}``;
    comments and blank lines are dropped.
    """
    sections: List[Dict[str, object]] = [{'fields': [], 'constants': {}}]
    for raw in text.splitlines():
        line = raw.strip()
        if line == '---':
            sections.append({'fields': [], 'constants': {}})
            continue
        constant = CONSTANT.match(line)
        if constant:  # a string constant's value runs to the end of the line, '#' included
            kind, name, value = constant.groups()
            if kind != 'string':
                value = value.split('#', 1)[0].strip()
            sections[-1]['constants'][name] = (kind, value.strip())
            continue
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        field = FIELD.match(line)
        assert field, f'not a field or constant: {raw!r}'
        kind, name, default = field.groups()
        sections[-1]['fields'].append((kind, name, (default or '').strip()))
    return sections


def _fixture_files() -> List[Tuple[str, pathlib.Path]]:
    files = []
    for package in sorted(PINNED):
        for path in sorted((FIXTURES / package).glob('*/*.*')):
            if path.suffix in ('.msg', '.srv'):
                files.append((package, path))
    return files


def test_every_fixture_package_has_interfaces():
    """Both fixture packages exist and hold the interfaces the adapters need."""
    names = {p.relative_to(FIXTURES).as_posix() for _, p in _fixture_files()}
    for needed in ('px4_msgs/msg/OffboardControlMode.msg', 'px4_msgs/msg/VehicleStatus.msg',
                   'px4_msgs/msg/VehicleAttitudeSetpoint.msg',
                   'px4_msgs/msg/VehicleCommand.msg', 'px4_msgs/msg/VehicleCommandAck.msg',
                   'px4_msgs/msg/VehicleAttitude.msg', 'mavros_msgs/msg/AttitudeTarget.msg',
                   'mavros_msgs/msg/State.msg', 'mavros_msgs/srv/CommandBool.srv',
                   'mavros_msgs/srv/SetMode.srv'):
        assert needed in names


def test_parser_reads_fields_constants_and_service_sections():
    """The parser is not vacuous: it sees fields, constants (values kept) and srv sections."""
    parsed = parse_interface('uint8 A = 3  # three\nstring M = AUTO.LOITER\n'
                             'float32[4] q  # quaternion\n---\nbool ok\n')
    assert parsed[0]['constants'] == {'A': ('uint8', '3'), 'M': ('string', 'AUTO.LOITER')}
    assert parsed[0]['fields'] == [('float32[4]', 'q', '')]
    assert parsed[1]['fields'] == [('bool', 'ok', '')]


@pytest.mark.parametrize('package,path', _fixture_files(),
                         ids=lambda v: v.name if isinstance(v, pathlib.Path) else v)
def test_fixture_matches_the_pinned_release(package, path):
    """Each fixture interface has exactly the reference file's fields and constants."""
    reference_dir = REFERENCE / PINNED[package]
    if not reference_dir.is_dir():
        pytest.skip(f'reference copy {reference_dir} is not beside this checkout')
    reference = reference_dir / path.parent.name / path.name
    assert reference.is_file(), f'{path.name} is not in {reference_dir}: not a pinned interface'
    mine = parse_interface(path.read_text(encoding='utf-8'))
    theirs = parse_interface(reference.read_text(encoding='utf-8'))
    assert mine == theirs
    assert any(section['fields'] for section in mine), f'{path.name} parsed to no field'
