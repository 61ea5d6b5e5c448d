"""The one Mode enum: it is its text everywhere, and src compares against it, not literals."""

import json
import pathlib
import re

import numpy as np
import pytest
from uam_common.modes import COMMANDING, controller_mode_name, FLOWN, FLYING, Mode, MODES
from uam_control import controller, rejoin

SRC = pathlib.Path(__file__).resolve().parents[1] / 'src'
NAMES = '|'.join(m.value for m in Mode)
# a mode literal compared, or a tuple that starts with one (a hand-written mode list)
BARE = re.compile(rf"(==|!=)\s*'({NAMES})'|'({NAMES})'\s*(==|!=)|[(\[{{]\s*'({NAMES})'\s*[,:)]")


@pytest.mark.parametrize('mode', list(Mode))
def test_a_mode_is_its_text_in_formats_json_and_arrays(mode):
    text = mode.value
    assert mode == text and text == mode and hash(mode) == hash(text)
    assert str(mode) == f'{mode}' == '%s' % mode == text
    assert json.dumps({'mode': mode, mode: 1}) == json.dumps({'mode': text, text: 1})
    arr = np.asarray([mode, Mode.IDLE])
    assert arr.dtype.kind == 'U' and arr[0] == text and (arr == mode)[0]
    assert Mode(text) is mode and controller_mode_name(f'{mode}: why') == text


def test_the_two_commanding_sets_differ_on_done_and_teach_only():
    assert MODES == tuple(Mode) and len(set(MODES)) == 9
    assert set(COMMANDING) ^ set(FLOWN) == {Mode.DONE, Mode.TEACH}
    assert Mode.DONE in COMMANDING and Mode.TEACH in FLOWN
    assert Mode.HANDOVER not in COMMANDING + FLOWN and Mode.IDLE not in COMMANDING + FLOWN
    assert set(FLYING) == set(COMMANDING) - {Mode.DONE}


def test_the_controller_constants_are_the_enum_members():
    for mode in Mode:
        assert getattr(controller, mode.name) is mode
    assert controller.MODES is MODES and controller.COMMANDING is COMMANDING
    assert rejoin.start_mode({'armed': True, 'mode': 'AUTO.LOITER'})[0] is Mode.HANDOVER


def test_no_bare_mode_literal_is_compared_in_src():
    hits = []
    for path in sorted(SRC.glob('*/uam_*/**/*.py')):
        if path.name == 'modes.py':
            continue
        for no, line in enumerate(path.read_text(encoding='utf-8').splitlines(), 1):
            if BARE.search(line.split('#', 1)[0]):
                hits.append(f'{path.relative_to(SRC)}:{no}: {line.strip()}')
    assert not hits, 'compare against uam_common.modes.Mode:\n' + '\n'.join(hits)


def test_the_guard_sees_the_literal_forms_it_forbids():
    for bad in ("if mode == 'IDLE':", "'DONE' != final", "FLYING = ('POSITIONING', 'HOLD')",
                "{'IDLE': '#bbb'}"):
        assert BARE.search(bad), bad
    assert not BARE.search("label='SLIDING'") and not BARE.search('x == Mode.IDLE')
