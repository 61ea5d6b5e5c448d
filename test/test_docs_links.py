"""The docs stand alone: every relative link in the repository's Markdown resolves inside it.

A clone of the repository is all a user has, so a link such as ``../shared/DESIGN.md`` (a file
beside the checkout, not in it) is a broken link for them. Links with a scheme (``https:``) and
in-page anchors are not files and are not checked here.
"""

import pathlib
import re

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
SKIPPED_DIRS = {'.venv', 'build', 'install', 'log', '.git', 'demo_out'}
# [text](target) and [text](target "title"); the target ends at whitespace or ')'.
LINK = re.compile(r'\[[^\]]*\]\(([^)\s]+)(?:\s+"[^"]*")?\)')


def _markdown_files():
    for path in sorted(REPO_ROOT.rglob('*.md')):
        if not SKIPPED_DIRS.intersection(path.relative_to(REPO_ROOT).parts):
            yield path


def _relative_targets(path: pathlib.Path):
    for match in LINK.finditer(path.read_text(encoding='utf-8')):
        target = match.group(1)
        if re.match(r'^[a-z][a-z0-9+.-]*:', target) or target.startswith('#'):
            continue
        yield target.split('#', 1)[0]


def test_there_are_docs_to_check():
    """The walk finds the README and the docs (a glob that finds nothing checks nothing)."""
    names = {p.relative_to(REPO_ROOT).as_posix() for p in _markdown_files()}
    assert {'README.md', 'docs/design.md', 'docs/safety.md'} <= names


@pytest.mark.parametrize('path', list(_markdown_files()),
                         ids=lambda p: p.relative_to(REPO_ROOT).as_posix())
def test_relative_links_stay_in_the_repository(path):
    """Every relative link names a file or folder that exists inside the checkout."""
    problems = []
    for target in _relative_targets(path):
        if not target:
            continue
        resolved = (path.parent / target).resolve()
        if REPO_ROOT not in resolved.parents and resolved != REPO_ROOT:
            problems.append(f'{target}: outside the repository')
        elif not resolved.exists():
            problems.append(f'{target}: no such file')
    assert not problems, f'{path.relative_to(REPO_ROOT)}: ' + '; '.join(problems)
