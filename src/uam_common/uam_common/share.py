"""Where the data files of a package are: params, scenarios, launch files (pure: no rclpy).

One lookup for every data file of the graph (``uam-graph``'s ``config/<node>.yaml``, the
scenarios, the launch file), in this order:

1. the source checkout: the repository's top-level ``config/`` and ``launch/`` when the
   packages run from ``src/`` (an editable ``pip install -e`` or ``PYTHONPATH=src/*``);
2. a colcon install: ``<share>/<package>/`` found through the ament index
   (``ament_index_python.get_package_share_directory``, i.e. ``AMENT_PREFIX_PATH``);
3. a pip install: ``<sys.prefix>/share/<package>/``, where the setup.py ``data_files`` go.

Each setup.py installs the repository's ``config/...`` and ``launch/...`` files under the
same relative path in ``share/<package>/``, so ``relpath`` is the same in all three.
"""

import os
import pathlib
import sys
from typing import List, Optional, Tuple

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

# src/uam_common/uam_common/share.py -> the repository root
_REPO = pathlib.Path(__file__).resolve().parents[3]


def source_root() -> Optional[pathlib.Path]:
    """Return the repository root when running from a source checkout, else None."""
    marker = _REPO / 'src' / 'uam_common' / 'uam_common' / 'share.py'
    return _REPO if marker.is_file() and (_REPO / 'config').is_dir() else None


def share_dirs(package: str) -> Tuple[pathlib.Path, ...]:
    """Return the existing roots under which ``package``'s data files may lie, in order."""
    roots: List[pathlib.Path] = []
    repo = source_root()
    if repo is not None:
        roots.append(repo)
    try:
        roots.append(pathlib.Path(get_package_share_directory(package)))
    except (PackageNotFoundError, OSError, ValueError):
        pass    # not in the ament index, or none set up (AMENT_PREFIX_PATH unset)
    roots.append(pathlib.Path(sys.prefix) / 'share' / package)
    unique: List[pathlib.Path] = []
    for root in roots:
        if root.is_dir() and root.resolve() not in [u.resolve() for u in unique]:
            unique.append(root)
    return tuple(unique)


def data_dirs(relpath: str, packages: Tuple[str, ...]) -> Tuple[pathlib.Path, ...]:
    """Return every existing folder ``<root>/<relpath>`` of ``packages``, first found first.

    Args:
        relpath: the folder inside the share directory, e.g. ``config/scenarios``.
        packages: the packages that may install it, searched in this order.
    """
    found: List[pathlib.Path] = []
    for package in packages:
        for root in share_dirs(package):
            folder = root / relpath
            if folder.is_dir() and folder.resolve() not in [f.resolve() for f in found]:
                found.append(folder)
    return tuple(found)


def find_data_file(relpath: str, packages: Tuple[str, ...]) -> Optional[pathlib.Path]:
    """Return the first existing file ``<root>/<relpath>`` of ``packages``, or None."""
    folder, name = os.path.split(relpath)
    for d in data_dirs(folder, packages):
        if (d / name).is_file():
            return d / name
    return None
