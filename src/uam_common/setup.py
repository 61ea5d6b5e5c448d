"""Install uam_common: an ament_python package that colcon and pip both accept."""

import os

from setuptools import find_packages, setup

package_name = 'uam_common'
# The vehicle side's launch file: installed by the ground package, so a vehicle needs no
# simulator to launch it (``ros2 launch uam_common vehicle.launch.py``).
_HERE = os.path.dirname(os.path.abspath(__file__))
_VEHICLE_LAUNCH = os.path.relpath(
    os.path.join(_HERE, '..', '..', 'launch', 'vehicle.launch.py'), _HERE)

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # onboard's DDS profile (uam_common.ros.local_delivery)
    package_data={package_name: ['ros/*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', [_VEHICLE_LAUNCH]),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='UAM inspection maintainers',
    maintainer_email='maintainers@uam-inspection.invalid',
    description=('The ground every UAM package stands on: geometry, image dynamics, thrust,'
                 ' errors, and (uam_common.ros) the node-shell helpers.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            # the vehicle-side nodes in one process (components loaded by name)
            'onboard = uam_common.ros.onboard:main',
        ],
    },
)
