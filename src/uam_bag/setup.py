"""Install uam_bag: an ament_python package that colcon and pip both accept."""

from setuptools import find_packages, setup

package_name = 'uam_bag'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='UAM inspection maintainers',
    maintainer_email='maintainers@uam-inspection.invalid',
    description=('Flight bags (rosbag2, MCAP): record, play, info and repair; for the vehicle,'
                 ' without the simulator, OpenCV or matplotlib.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'uam-bag = uam_bag.bag_cli:main',
        ],
    },
)
