"""Build script of mas_sync_ros (ament_python; also installable with pip)."""

from glob import glob
import os

from setuptools import find_packages, setup

PACKAGE_NAME = 'mas_sync_ros'

setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={PACKAGE_NAME: ['scenarios/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        (os.path.join('share', PACKAGE_NAME, 'scenarios'),
         glob(os.path.join(PACKAGE_NAME, 'scenarios', '*.yaml'))),
    ],
    # The ROS 2 wheels (rclpy, message packages) stay out of install_requires on purpose:
    # a system ROS 2 provides them, and scripts/setup_env.sh installs them only where
    # `import rclpy` fails.
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml'],
    zip_safe=True,
    maintainer='mas_sync_ros maintainers',
    maintainer_email='maintainers@mas-sync-ros.invalid',
    description='Multi-agent synchronization under failing links with the network '
                'transformation mapping, on ROS 2.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'mas-sync = mas_sync_ros.cli:main',
            'follower = mas_sync_ros.nodes.follower:main',
            'follower_group = mas_sync_ros.nodes.follower_group:main',
            'leader = mas_sync_ros.nodes.leader:main',
            'fault_injector = mas_sync_ros.nodes.fault_injector:main',
            'monitor = mas_sync_ros.nodes.monitor:main',
            'clock = mas_sync_ros.nodes.clock:main',
        ],
    },
)
