"""Start-up work of the nodes (issue 16 §4; docs/startup.md): what was made cheaper computes the same thing.

Times are never asserted here (bench/startup.py measures them): these tests pin that the recorder runs without
jax, that the jitted failsafe is the eager one bitwise, that the sim's pre-built plant reset to a pose is the
plant built there, and that the persistent compile cache is safe to delete.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def _env(**extra):
    env = dict(os.environ)
    env.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(ROOT / "sim"), env.get("PYTHONPATH", "")])
    env.update(extra)
    return env


@pytest.mark.parametrize("name", ["particle", "astrobee", "quadrotor"])
def test_failsafe_command_is_the_eager_value_bitwise(name):
    import jax.numpy as jnp

    from eqtrack_ros.systems import make_system
    from eqtrack_ros.systems.odometry import body_wrench, failsafe_command, rest_action, rest_state

    system = make_system(name)
    eager = np.asarray(rest_action(system, rest_state(system, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))),
                       np.float64)  # op by op, as before
    assert np.array_equal(failsafe_command(system), eager)
    from eqtrack_ros.tracker.core import TrackerCore
    from eqtrack_ros.controllers import make_controller

    core = TrackerCore(system, make_controller(system))
    mu, f = body_wrench(system, jnp.asarray(core.failsafe, jnp.float32))
    assert np.array_equal(core._failsafe_wrench[0], np.asarray(mu, np.float64))
    assert np.array_equal(core._failsafe_wrench[1], np.asarray(f, np.float64))


@pytest.mark.parametrize("plant", [None, "realistic", "stress"])  # stress: odometry latency (a buffer of x0)
def test_plant_reset_is_the_plant_built_at_that_state(plant):
    """The sim builds its plant (compiles its step) while it waits and resets it to the reference's start pose:
    flown with the same commands, the reset plant gives the same odometry as one built at that pose."""
    sys.path.insert(0, str(ROOT / "sim"))
    from eqtrack_sim.plant import Plant, initial_state

    from eqtrack_ros.systems import make_system

    system = make_system("quadrotor")
    kw = dict(substep_factor=2, seed=5, noise_position_std=0.01, noise_attitude_std=0.01, disturbance_std=0.1,
              plant=plant)
    x0 = initial_state(system, np.array([0.5, -0.3, 1.2]), np.array([0.0, 0.0, 0.3826834, 0.9238795]),
                       [0.2, -0.2, 0.1])
    built = Plant(system, x0, **kw)
    reset = Plant(system, initial_state(system, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])), **kw)
    reset.reset(x0)
    rng = np.random.default_rng(0)
    for k in range(30):
        for a, b in zip(built.measurement(), reset.measurement()):
            np.testing.assert_array_equal(a, b, err_msg=f"step {k}")
        u = built.failsafe + 0.2 * rng.standard_normal(system.action_dim)
        assert built.command(u) == reset.command(u)
        built.step()
        reset.step()


def test_recorder_never_imports_jax(tmp_path):
    """The recorder copies serialized messages: its process runs (bag opened, node built, spun, bag closed)
    without jax in sys.modules."""
    probe = f"""
import os, signal, sys
import eqtrack_ros.ros.recorder as r
made = r.Recorder
def recorder(*a, **k):
    node = made(*a, **k)
    print("JAX_IMPORTED", "jax" in sys.modules, flush=True)
    # once spinning: SIGINT (rclpy's handler) ends the spin, finish closes the bag
    node.create_timer(0.1, lambda: os.kill(os.getpid(), signal.SIGINT))
    return node
r.Recorder = recorder
rc = r.record_main(["recorder", {str(tmp_path / 'bag')!r}, "--system", "quadrotor", "--start-after", "reference"])
# as closed_loop starts it
print("JAX_AT_EXIT", "jax" in sys.modules, flush=True)
sys.exit(rc)
"""
    out = subprocess.run([sys.executable, "-c", probe], env=_env(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "JAX_IMPORTED False" in out.stdout and "JAX_AT_EXIT False" in out.stdout, out.stdout + out.stderr
    assert (tmp_path / "bag" / "metadata.yaml").is_file()


BUILD = """
from eqtrack_ros.ros.process import enable_compile_cache, synchronous_dispatch
enable_compile_cache(); synchronous_dispatch()
from eqtrack_ros.controllers import make_controller
from eqtrack_ros.systems import make_system
from eqtrack_ros.tracker.core import TrackerCore
from eqtrack_ros.tracker.inputs import Odometry, ReferenceTrajectory
import numpy as np
system = make_system("particle")
core = TrackerCore(system, make_controller(system))
z = np.zeros((2, 3))
ok, kind = core.set_reference(ReferenceTrajectory(start=0.0, times=np.array([0.0, 10.0]), positions=z,
                              orientations=np.tile([0, 0, 0, 1.0], (2, 1)), angular=z, linear=z, angular_acc=z,
                              linear_acc=z, frame_id="world"))
assert ok, kind
cmd, _ = core.on_odometry(Odometry(stamp=1.0, position=np.zeros(3), orientation=np.array([0, 0, 0, 1.0]),
                                   angular=np.zeros(3), linear=np.zeros(3), frame_id="world",
                                   child_frame_id="base_link"), now=0.0)
print("COMMAND", cmd is not None and np.all(np.isfinite(cmd.u)))
"""


def test_compile_cache_is_safe_to_delete(tmp_path):
    """A tracker core builds and answers odometry with the cache directory missing (created and filled), after it
    was deleted (the same), and with the cache off (EQTRACK_JAX_CACHE empty: nothing written)."""
    import shutil

    cache = tmp_path / "cache"

    def build(value):
        out = subprocess.run([sys.executable, "-c", BUILD], env=_env(EQTRACK_JAX_CACHE=value), capture_output=True,
                             text=True, timeout=600, cwd=tmp_path)
        assert out.returncode == 0 and "COMMAND True" in out.stdout, out.stdout + out.stderr

    build(str(cache))
    assert cache.is_dir() and any(cache.iterdir())  # filled
    shutil.rmtree(cache)
    build(str(cache))
    assert any(cache.iterdir())  # recreated
    shutil.rmtree(cache)
    build("")
    assert not cache.exists()
