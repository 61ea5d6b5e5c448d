"""Lint per STYLE.md: flake8 with the ament settings of setup.cfg over src/, test/, benchmarks/.

The flake8 plugins (flake8-quotes, flake8-import-order, flake8-docstrings) come from PyPI; a
missing plugin is a failure, not a skip, since flake8 would then silently check less.
"""

import configparser
import pathlib
import subprocess
import sys

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
LINTED = ('src', 'test', 'benchmarks')
FLAKE8_TIMEOUT_S = 300.0
# The settings that STYLE.md and ament_flake8's configuration/ament_flake8.ini agree on.
EXPECTED_SETTINGS = {
    'max-line-length': '99',
    'import-order-style': 'google',
    'inline-quotes': "'",
}
# Codes that ament_flake8 and ament_pep257 ("ament" convention) leave out and STYLE.md needs:
# D203 (blank line before class docstring) and D212 (summary on the first line) contradict the
# D211 / D213 rules pydocstyle checks instead; D404 forbids a summary starting with "This".
REQUIRED_IGNORES = {'D203', 'D212', 'D404'}
REQUIRED_PLUGINS = ('flake8-quotes', 'flake8-import-order', 'flake8-docstrings')


def _flake8_section() -> configparser.SectionProxy:
    parser = configparser.ConfigParser(interpolation=None)
    parser.read(REPO_ROOT / 'setup.cfg', encoding='utf-8')
    assert parser.has_section('flake8'), 'setup.cfg has no [flake8] section'
    return parser['flake8']


@pytest.mark.parametrize('key', sorted(EXPECTED_SETTINGS))
def test_setup_cfg_matches_ament(key):
    """The [flake8] settings in setup.cfg are the ament ones STYLE.md asks for."""
    assert _flake8_section().get(key, '').strip() == EXPECTED_SETTINGS[key]


def test_setup_cfg_ignores():
    """setup.cfg ignores the pep257 codes that ament ignores, and does not switch off E/F/W/Q/I."""
    ignored = {code.strip() for code in _flake8_section().get('extend-ignore', '').split(',')}
    assert REQUIRED_IGNORES <= ignored, sorted(REQUIRED_IGNORES - ignored)
    blanket = sorted(code for code in ignored if len(code) < 4)
    assert not blanket, f'whole families ignored: {blanket}'
    assert 'ignore' not in _flake8_section(), 'use extend-ignore: ignore= drops the defaults'


def test_flake8_plugins_installed():
    """flake8 reports the plugins that implement the quote, import-order and docstring rules."""
    result = subprocess.run([sys.executable, '-m', 'flake8', '--version'], cwd=REPO_ROOT,
                            capture_output=True, text=True, timeout=60.0)
    assert result.returncode == 0, result.stderr
    version = result.stdout.replace('_', '-')
    missing = [plugin for plugin in REQUIRED_PLUGINS if plugin not in version]
    assert not missing, f'flake8 plugins missing: {missing}\n{result.stdout}'


def test_flake8_clean():
    """flake8 finds nothing in src/, test/ and benchmarks/ (offending lines shown on failure)."""
    paths = [folder for folder in LINTED if (REPO_ROOT / folder).is_dir()]
    result = subprocess.run(
        [sys.executable, '-m', 'flake8', '--config', str(REPO_ROOT / 'setup.cfg'),
         '--show-source', *paths],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=FLAKE8_TIMEOUT_S)
    clean = result.returncode == 0 and not result.stdout.strip()
    report = f'flake8 found problems (exit {result.returncode}):\n{result.stdout}{result.stderr}'
    assert clean, report
