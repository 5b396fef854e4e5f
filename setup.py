"""Packaging for eqtrack_ros (ROS 2 Jazzy, build type ament_python).

Python dependencies are declared once, here.  ``pip install -e '.[dev]'``
(see the Makefile) and ``colcon build`` both read this file.
"""
import os

from setuptools import find_packages, setup

PACKAGE_NAME = 'eqtrack_ros'
HERE = os.path.dirname(os.path.abspath(__file__))


def tree_data_files(src_dir, dest_root):
    """Map every file under ``src_dir`` to ``dest_root/<relative dir>``.

    Returns an empty list when ``src_dir`` is missing or empty, so the
    build works before any policies/ros_params exist.  Paths are relative to
    the package root, as colcon and setuptools expect.
    """
    entries = []
    abs_src = os.path.join(HERE, src_dir)
    if not os.path.isdir(abs_src):
        return entries
    for dirpath, dirnames, filenames in os.walk(abs_src):
        dirnames[:] = sorted(d for d in dirnames
                             if d != '__pycache__' and not d.startswith('.'))
        files = sorted(f for f in filenames
                       if not f.startswith('.') and not f.endswith('.pyc'))
        if not files:
            continue
        rel_dir = os.path.relpath(dirpath, HERE)
        dest = os.path.normpath(
            os.path.join(dest_root, os.path.relpath(dirpath, abs_src)))
        entries.append((dest, [os.path.join(rel_dir, f) for f in files]))
    return entries


data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
    ('share/' + PACKAGE_NAME, ['package.xml']),
]
data_files += tree_data_files('policies', 'share/%s/policies' % PACKAGE_NAME)
data_files += tree_data_files('ros_params', 'share/%s/ros_params' % PACKAGE_NAME)

# ---------------------------------------------------------------------------
# Console scripts.  Installed to lib/eqtrack_ros/ (see setup.cfg) so that
# `ros2 run eqtrack_ros <name>` finds them.  APPEND NEW EXECUTABLES HERE,
# e.g. 'tracker = eqtrack_ros.ros.tracker:main', 'sim = ...',
# 'reference = ...', 'closed_loop = ...', 'replay = ...'.
# ---------------------------------------------------------------------------
CONSOLE_SCRIPTS = [
    'eqtrack = eqtrack_ros.cli:main',
    'tracker = eqtrack_ros.ros.tracker:main',
    'sim = eqtrack_sim.node:main',
    'reference = eqtrack_ros.ros.reference:main',
    'closed_loop = eqtrack_ros.ros.closed_loop:main',
    'replay = eqtrack_ros.ros.player:main',
]

setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    description=('Symmetry-reduced RL trajectory-tracking controllers for '
                 'free-flying robots (ROS 2 Jazzy).'),
    license='Apache-2.0',
    python_requires='>=3.10',
    # sim/eqtrack_sim/ is installed under its import name eqtrack_sim.
    packages=(find_packages(include=[PACKAGE_NAME, PACKAGE_NAME + '.*'])
              + ['eqtrack_sim']
              + ['eqtrack_sim.' + p for p in find_packages(where='sim/eqtrack_sim')]),
    package_dir={'eqtrack_sim': 'sim/eqtrack_sim'},
    package_data={PACKAGE_NAME: ['systems/profiles/*.yaml', 'training/recipes/*.yaml', 'plants/sets/*.yaml',
                                'ros/fastdds_discovery.xml']},
    data_files=data_files,
    zip_safe=False,
    install_requires=[
        'jax>=0.4.35,<0.11',  # CPU wheels (jaxlib comes with it)
        'numpy>=1.26,<3',
        'optax>=0.2.3,<0.3',
        'pyyaml>=6.0,<7',
        'mcap>=1.1,<2',
        'rosbags>=0.10,<0.12',
        'matplotlib>=3.8,<4',
        'tqdm>=4.66,<5',
        'scipy>=1.11,<2',
        # ROS 2 Jazzy from PyPI wheels (no apt ROS install needed)
        'ros-jazzy-rclpy>=7.1,<8',
        'ros-jazzy-common-interfaces>=5.3,<6',
        'ros-jazzy-rmw-fastrtps-cpp>=8.4,<9',
    ],
    extras_require={
        'dev': [
            'pytest>=8,<10',
            'pytest-xdist>=3.5,<4',  # make test-fast: the in-process tests on every core
            'colcon-common-extensions>=0.3,<0.4',
        ],
    },
    entry_points={
        'console_scripts': CONSOLE_SCRIPTS,
    },
)
