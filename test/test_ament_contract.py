"""The package honours the ament_python contract when built by colcon.

Builds a clean copy of the repository with the colcon that sits next to the
running interpreter (the project venv), then checks the install tree the way
ROS 2 tooling (`ros2 run`, ament_index_python) will use it.
"""
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from registry_testing import SYSTEM_NAMES

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
PKG = 'eqtrack_ros'
# Never copied into the colcon workspace: local envs, previous builds, caches.
_IGNORE = shutil.ignore_patterns(
    '.git', '.venv', 'venv', 'build', 'install', 'log', 'runs',
    '__pycache__', '*.pyc', '*.egg-info', '.pytest_cache')


def _colcon():
    exe = Path(sys.executable).parent / 'colcon'
    if not exe.exists():
        pytest.fail(f'colcon not found next to {sys.executable}; '
                    "install the dev extras: pip install -e '.[dev]'")
    return exe


def _shebang_interpreter(script: Path) -> str:
    """Interpreter a console script will run under.

    setuptools writes '#!/path/python', or for very long paths a
    '#!/bin/sh' + "'''exec' /path/python ..." trampoline.
    """
    lines = script.read_text().splitlines()
    first = lines[0]
    assert first.startswith('#!'), f'{script} has no shebang: {first!r}'
    if first.strip() == '#!/bin/sh' and len(lines) > 1 and "'''exec'" in lines[1]:
        return shlex.split(lines[1].replace("'''exec'", '', 1))[0]
    return shlex.split(first[2:])[0]


def test_manifest_declares_every_ros_package_imported():
    """Every ROS package the nodes import (rclpy, *_msgs, *_interfaces) is an <exec_depend> of package.xml."""
    import re
    import xml.etree.ElementTree as ET

    declared = {e.text.strip() for e in ET.parse(REPO / 'package.xml').getroot().iter('exec_depend')}
    imported = set()
    for path in [*(REPO / 'eqtrack_ros' / 'ros').glob('*.py'), *(REPO / 'sim' / 'eqtrack_sim').glob('*.py')]:
        for m in re.finditer(r'^\s*(?:from|import)\s+(\w+)', path.read_text(), re.M):
            if m.group(1) == 'rclpy' or m.group(1).endswith(('_msgs', '_interfaces')):
                imported.add(m.group(1))
    assert {'rclpy', 'rcl_interfaces', 'builtin_interfaces'} <= imported  # the scan sees them
    assert imported <= declared, f'imported but not in package.xml: {sorted(imported - declared)}'


# colcon_ws: the session's one colcon build (test/conftest.py), shared with test_ros2cli.py


def _sourced(ws: Path, script: str) -> subprocess.CompletedProcess:
    """Run `script` in bash after `source install/setup.bash`."""
    env = dict(os.environ)
    for var in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'PYTHONPATH'):
        env.pop(var, None)
    return subprocess.run(
        ['bash', '-c', f'source {shlex.quote(str(ws / "install" / "setup.bash"))} && {script}'],
        cwd=ws, env=env, stdin=subprocess.DEVNULL,
        capture_output=True, text=True, timeout=300)


def test_repo_not_polluted_by_build(colcon_ws):
    for name in ('build', 'install', 'log'):
        assert not (colcon_ws / 'src' / PKG / name).exists()


def test_executable_installed_in_lib_pkg(colcon_ws):
    exe = colcon_ws / 'install' / PKG / 'lib' / PKG / 'eqtrack'
    assert exe.is_file(), f'missing {exe}'
    assert os.access(exe, os.X_OK), f'{exe} is not executable'


def test_executable_shebang_has_project_deps(colcon_ws):
    exe = colcon_ws / 'install' / PKG / 'lib' / PKG / 'eqtrack'
    interp = _shebang_interpreter(exe)
    assert Path(interp).is_absolute(), interp
    # The interpreter that colcon ran under (the venv) is baked in, and it
    # must be able to import the heavy runtime dependencies.
    assert os.path.realpath(Path(interp).parent) == os.path.realpath(
        Path(sys.executable).parent), (interp, sys.executable)
    proc = subprocess.run([interp, '-c', 'import jax, optax, numpy, yaml, rclpy'],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr


def test_ament_index_marker_and_manifest(colcon_ws):
    prefix = colcon_ws / 'install' / PKG
    assert (prefix / 'share' / 'ament_index' / 'resource_index'
            / 'packages' / PKG).is_file()
    assert (prefix / 'share' / PKG / 'package.xml').is_file()


def test_ament_index_resolves_after_sourcing(colcon_ws):
    prefix = colcon_ws / 'install' / PKG
    code = (
        'import os, eqtrack_ros; '
        'from ament_index_python.packages import '
        'get_package_prefix, get_package_share_directory; '
        f'print(get_package_prefix({PKG!r})); '
        f'print(get_package_share_directory({PKG!r})); '
        'print(os.path.dirname(eqtrack_ros.__file__))'
    )
    proc = _sourced(colcon_ws, f'{shlex.quote(sys.executable)} -c {shlex.quote(code)}')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    got_prefix, got_share, got_mod = proc.stdout.strip().splitlines()[-3:]
    assert os.path.realpath(got_prefix) == os.path.realpath(prefix)
    assert (Path(got_share) / 'package.xml').is_file()
    # The sourced workspace, not the editable checkout, provides the module.
    assert os.path.realpath(got_mod).startswith(os.path.realpath(prefix))


def test_installed_simulator_package(colcon_ws):
    code = 'import eqtrack_sim, os; print(os.path.dirname(eqtrack_sim.__file__))'
    proc = _sourced(colcon_ws, f'{shlex.quote(sys.executable)} -c {shlex.quote(code)}')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    prefix = colcon_ws / 'install' / PKG
    assert os.path.realpath(proc.stdout.strip().splitlines()[-1]).startswith(
        os.path.realpath(prefix))


def test_installed_executable_help(colcon_ws):
    if not (REPO / PKG / 'cli.py').exists():
        pytest.skip('eqtrack_ros/cli.py not written yet')
    exe = colcon_ws / 'install' / PKG / 'lib' / PKG / 'eqtrack'
    proc = _sourced(colcon_ws, f'{shlex.quote(str(exe))} --help')
    assert proc.returncode == 0, proc.stdout + proc.stderr


# --- the ROS runtime executables (issue 5) ---------------------------------------------------------

RUNTIME_EXES = ('tracker', 'sim', 'reference', 'closed_loop')


def test_runtime_executables_installed(colcon_ws):
    for name in RUNTIME_EXES:
        exe = colcon_ws / 'install' / PKG / 'lib' / PKG / name
        assert exe.is_file() and os.access(exe, os.X_OK), f'missing {exe}'
    share = colcon_ws / 'install' / PKG / 'share' / PKG
    for system in SYSTEM_NAMES:
        assert (share / 'ros_params' / f'{system}.yaml').is_file()


def test_installed_tracker_flies_closed_loop(colcon_ws, tmp_path):
    """The colcon-installed closed_loop flies the installed tracker/sim/reference (lockstep, 5 s)."""
    import json
    import random

    lib = colcon_ws / 'install' / PKG / 'lib' / PKG
    policy = REPO / 'policies' / 'particle' / 'tr3xr3.json'
    controller = [] if policy.is_file() else ['--controller', 'pd']  # shipped policy when there is one
    env = dict(os.environ)
    for var in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'PYTHONPATH'):
        env.pop(var, None)
    env['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 200))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    out = tmp_path / 'summary.json'
    cmd = ' '.join(shlex.quote(str(a)) for a in [
        lib / 'closed_loop', '--system', 'particle', '--duration', '5', '--bag', tmp_path / 'bag',
        '--json', out, *controller])
    proc = subprocess.run(
        ['bash', '-c', f'source {shlex.quote(str(colcon_ws / "install" / "setup.bash"))} && {cmd}'],
        cwd=tmp_path, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]
    summary = json.loads(out.read_text())
    assert summary['executables']['tracker'] == str(lib / 'tracker')
    assert summary['executables']['sim'] == str(lib / 'sim')
    assert summary['steps'] == 100 and summary['lockstep_timeouts'] == 0
    assert summary['messages']['/cmd_wrench'] >= 100
    # the discovery profile (process.flight_discovery_env) is the installed package's own file, and Fast DDS read it
    from eqtrack_ros.ros.process import dds_profile
    if dds_profile(env) is None:
        assert summary['dds_profile'].startswith(str(colcon_ws / 'install')), summary['dds_profile']
        assert Path(summary['dds_profile']).is_file()
    assert not any('XMLPARSER' in f.read_text() for f in (tmp_path / 'bag.logs').glob('*.log'))
    if policy.is_file():
        assert summary['controller'] == 'policy:particle/tr3xr3'
        # found in the install's share directory, not in the source checkout
        log = (tmp_path / 'bag.logs' / 'tracker.log').read_text()
        assert 'tracking with policy:particle/tr3xr3' in log
        # the deployed default (policies/particle/deployed.json) of the share directory, and the file it names
        from eqtrack_ros.policy import read_deployed
        share = colcon_ws / 'install' / PKG / 'share' / PKG / 'policies' / 'particle'
        installed = str(share / read_deployed(share / 'deployed.json', 'particle').policy)
        assert installed in log, log
