"""
Build script of mas_sync_ros (ament_python; also installable with pip).

Two installations, two sets of commands:

* ``colcon build`` (ament_python) runs ``setup.py egg_info ... install`` (``develop`` with
  ``--symlink-install``) and installs the console scripts into ``lib/mas_sync_ros/``
  (``[install] install_scripts`` and ``[develop] script_dir`` in setup.cfg), where
  ``ros2 run mas_sync_ros <node>`` finds them: the node executables and ``mas-sync``.
* ``pip install [-e] .`` builds a wheel (``dist_info``, ``bdist_wheel``, ``editable_wheel``)
  whose console scripts land on the environment's PATH: there ``mas-sync`` is the only one, so
  a user who activates the venv gets no commands named ``clock`` or ``monitor``.

The packaged scenarios are installed once, as package data (``mas_sync_ros/scenarios/``),
where :func:`mas_sync_ros.core.scenario.packaged_scenarios` finds them in both installations
(the ``scenarios`` folder beside its modules, no ament index needed).
"""

from glob import glob
import sys

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install_scripts import install_scripts

PACKAGE_NAME = 'mas_sync_ros'
#: The user command, on PATH after a pip install.
USER_SCRIPTS = ['mas-sync = mas_sync_ros.tool.cli:main']
#: The node executables, for ``ros2 run``: in ``lib/mas_sync_ros/`` of a colcon install only.
NODE_SCRIPTS = [
    'follower = mas_sync_ros.nodes.follower:main',
    'follower_group = mas_sync_ros.nodes.follower_group:main',
    'leader = mas_sync_ros.nodes.leader:main',
    'fault_injector = mas_sync_ros.nodes.fault_injector:main',
    'monitor = mas_sync_ros.nodes.monitor:main',
    'clock = mas_sync_ros.nodes.clock:main',
    'plant = mas_sync_ros.nodes.plant:main',
    'discovery_server = mas_sync_ros.nodes.discovery_server:main',
]
#: setuptools commands of colcon's ament_python build (pip never runs them: it builds wheels).
AMENT_COMMANDS = ('install', 'develop')


def ament_layout(argv=None) -> bool:
    """Whether this is colcon's ``setup.py install`` / ``develop`` (scripts go to lib/)."""
    return any(arg in AMENT_COMMANDS for arg in (sys.argv[1:] if argv is None else argv))


#: Body of a console script in ``lib/mas_sync_ros/`` (what pip writes for a wheel).
#: setuptools' own template finds the entry point through ``importlib.metadata``, which
#: imports ``email``, ``zipfile``, ``csv`` and more: 2.8 MB resident in every node process
#: for the rest of its run (measured after import, Python 3.11 here).
LEAN_SCRIPT = """import sys

from {module} import {function}

if __name__ == '__main__':
    sys.exit({function}())
"""


def lean_script(name: str, contents: str) -> str:
    """Return the script ``name`` as :data:`LEAN_SCRIPT` under ``contents``' first line."""
    targets = {n.strip(): t.strip() for n, _, t in
               (spec.partition('=') for spec in USER_SCRIPTS + NODE_SCRIPTS)}
    if name not in targets or not contents.startswith('#!'):
        return contents
    module, _, function = targets[name].partition(':')
    return (contents.partition('\n')[0] + '\n'
            + LEAN_SCRIPT.format(module=module, function=function))


class LeanInstallScripts(install_scripts):
    """``install_scripts`` (colcon build) writing :data:`LEAN_SCRIPT` scripts."""

    def write_script(self, script_name, contents, *args, **kwargs):
        super().write_script(script_name, lean_script(script_name, contents), *args, **kwargs)


class LeanDevelop(develop):
    """``develop`` (colcon build --symlink-install) writing :data:`LEAN_SCRIPT` scripts."""

    def write_script(self, script_name, contents, *args, **kwargs):
        super().write_script(script_name, lean_script(script_name, contents), *args, **kwargs)


setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={PACKAGE_NAME: ['scenarios/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        # Params files of runs started by hand (``--ros-args --params-file``), the Fast DDS
        # profile their terminals use and the Foxglove layout of the live view.
        ('share/' + PACKAGE_NAME + '/config',
         sorted(glob('config/*.yaml') + glob('config/*.xml') + glob('config/*.json'))),
    ],
    # The ROS 2 wheels (rclpy, message packages) stay out of install_requires on purpose:
    # a system ROS 2 provides them, and scripts/setup_env.sh installs them only where
    # `import rclpy` fails.  matplotlib (mas-sync report), mcap and rosbags (the monitor's
    # bag: written with mcap >= 1.6, whose Writer.flush closes a chunk on demand; message
    # definitions and CDR from rosbags' type store), foxglove-sdk (the monitor's live
    # view) and pyarrow (Parquet traces) are optional: the code runs without them.
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml'],
    zip_safe=True,
    # No real maintainer address exists yet (see package.xml).
    maintainer='mas_sync_ros maintainers',
    maintainer_email='maintainers@mas-sync-ros.invalid',
    description='Multi-agent synchronization under failing links with the network '
                'transformation mapping, on ROS 2.',
    license='Apache-2.0',
    extras_require={'test': ['pytest', 'hypothesis'],
                    'report': ['matplotlib', 'imageio-ffmpeg>=0.5'],
                    'bag': ['rosbags>=0.10', 'mcap>=1.6'],
                    'live': ['foxglove-sdk>=0.30,<0.31'], 'parquet': ['pyarrow>=14']},
    cmdclass={'install_scripts': LeanInstallScripts, 'develop': LeanDevelop},
    entry_points={
        'console_scripts': USER_SCRIPTS + (NODE_SCRIPTS if ament_layout() else []),
    },
)
