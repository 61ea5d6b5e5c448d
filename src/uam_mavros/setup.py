"""Install uam_mavros: an ament_python package that colcon and pip both accept."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'uam_mavros'


def _shared_files():
    """Return data_files entries for this package's files in the repo's config/, launch/.

    The repository keeps one config/ folder for all packages; each package installs the
    parameter files of its own nodes into share/<package>/config, where ros2 run users and
    uam-graph find them.
    """
    here = os.path.dirname(os.path.abspath(__file__))
    repo = os.path.normpath(os.path.join(here, '..', '..'))
    wanted = [
        ('config', 'mavros_bridge.yaml'),
    ]
    entries = {}
    for sub, pattern in wanted:
        for path in sorted(glob(os.path.join(repo, sub, pattern))):
            dest = os.path.join('share', package_name, sub)
            entries.setdefault(dest, []).append(os.path.relpath(path, here))
    return sorted(entries.items())


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ] + _shared_files(),
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='UAM inspection maintainers',
    maintainer_email='maintainers@uam-inspection.invalid',
    description=('MAVROS (mavros_msgs): the mavros_bridge front-end of the bridge'
                 ' core: thrust vector to attitude setpoints.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mavros_bridge = uam_mavros.mavros_bridge_node:main',
        ],
        # node classes by name, for the onboard container (uam_common.ros.components)
        'uam_common.components': [
            'mavros_bridge = uam_mavros.mavros_bridge_node:MavrosBridgeNode',
        ],
    },
)
