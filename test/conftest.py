"""Shared test set-up: the `ros` marker (`make test-fast` runs `-m "not ros"`) and the shared fixtures (among
them the session's one `colcon build` of a clean copy of the repository).

A test is marked `ros` when it starts ROS processes, real DDS or colcon: every test of a file named in
ROS_FILES, and any other test whose own source (or a fixture's it uses, defined in its file) starts nodes the
way the suite does it (ros_env() for a child process's domain, rclpy.init, closed_loop()). Helpers for
such tests are in ros_testing.py.
"""

from __future__ import annotations

import inspect
import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROS_FILES = {"test_ament_contract.py", "test_ros2cli.py", "test_process_tree.py"}  # and every test_ros_*.py
ROS_SIGNS = ("ros_env(", "rclpy.init(", "closed_loop(")


def _starts_ros(obj) -> bool:
    try:
        source = inspect.getsource(obj)
    except (OSError, TypeError):
        return False
    return any(sign in source for sign in ROS_SIGNS)


def is_ros_test(item) -> bool:
    name = item.path.name
    if name in ROS_FILES or name.startswith("test_ros_"):
        return True
    if _starts_ros(getattr(item, "function", None)):
        return True
    module = getattr(item, "module", None)
    for fixture in getattr(item, "fixturenames", ()):
        fn = getattr(module, fixture, None)
        if fn is not None and _starts_ros(getattr(fn, "__wrapped__", fn)):
            return True
    return False


def pytest_configure(config):
    config.addinivalue_line("markers", "ros: starts ROS processes, real DDS or colcon (left out by `make test-fast`)")
    # One persistent XLA compile cache for the whole session, from its start: the node executables' own
    # (ros.process.enable_compile_cache: $EQTRACK_JAX_CACHE, default ~/.cache/eqtrack_ros/jax, safe to delete;
    # EQTRACK_JAX_CACHE= turns it off, a cold run). Many tests compile the same programs (an evaluation of the
    # same controller, a verify-symmetry of the same system); most of the in-process suite's time is that.
    # Until 2026-12-22 two module fixtures (test_replay, test_offline_replay) turned it on midway, so the modules
    # after them ran warm and those before cold (test_robust.py alone 315 s cold, 34 s in the suite): now every
    # module runs the same way whatever the order. `make test-fast` names a cache of its own
    # (JAX_COMPILATION_CACHE_DIR), which wins.
    if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        import jax  # noqa: F401  (imported first: the cache is set in jax.config, for this process only; before
        # jax is imported enable_compile_cache sets environment variables, which every subprocess would inherit)

        from eqtrack_ros.ros.process import enable_compile_cache

        enable_compile_cache()


def pytest_collection_modifyitems(config, items):
    for item in items:
        if is_ros_test(item):
            item.add_marker(pytest.mark.ros)


@pytest.fixture
def ctx():
    """An rclpy context of its own on a random domain (in-process DDS tests), shut down after the test."""
    rclpy = pytest.importorskip("rclpy")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=random.SystemRandom().randint(1, 200))
    yield context
    if context.ok():
        rclpy.shutdown(context=context)


REPO = Path(__file__).resolve().parent.parent
PKG = 'eqtrack_ros'
# Never copied into the colcon workspace: local envs, previous builds, caches.
_IGNORE = shutil.ignore_patterns(
    '.git', '.venv', 'venv', 'build', 'install', 'log', 'runs',
    '__pycache__', '*.pyc', '*.egg-info', '.pytest_cache')


@pytest.fixture(scope='session')
def colcon_ws(tmp_path_factory):
    """A colcon workspace (src/, build/, install/, log/) with this repository built into install/ by the colcon
    next to the running interpreter (the project venv); built once per test session."""
    colcon = Path(sys.executable).parent / 'colcon'
    if not colcon.exists():
        pytest.fail(f'colcon not found next to {sys.executable}; '
                    "install the dev extras: pip install -e '.[dev]'")
    ws = tmp_path_factory.mktemp('colcon_ws')
    src = ws / 'src' / PKG
    shutil.copytree(REPO, src, ignore=_IGNORE, symlinks=True)
    env = dict(os.environ)
    env['COLCON_HOME'] = str(ws / 'colcon_home')  # ignore user defaults
    for var in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'CMAKE_PREFIX_PATH'):
        env.pop(var, None)
    # --log-base is a global colcon option: it goes before the verb.
    cmd = [str(colcon), '--log-base', str(ws / 'log'), 'build',
           '--base-paths', str(ws / 'src'),
           '--build-base', str(ws / 'build'),
           '--install-base', str(ws / 'install'),
           '--packages-select', PKG,
           '--event-handlers', 'console_direct+']
    proc = subprocess.run(cmd, cwd=ws, env=env, stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, (
        f'colcon build failed ({proc.returncode})\n'
        f'STDOUT:\n{proc.stdout[-8000:]}\nSTDERR:\n{proc.stderr[-8000:]}')
    return ws
