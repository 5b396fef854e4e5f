"""The ROS 2 runtime: the only place (with sim/) that imports rclpy. See README, section ROS runtime."""

import os


def enable_compile_cache():
    """Persist XLA compilations across node start-ups (each node jits its control step / dynamics).

    Directory: $EQTRACK_JAX_CACHE, default ~/.cache/eqtrack_ros/jax; set EQTRACK_JAX_CACHE= (empty) to
    disable. Only the node executables call this; importing the package changes no jax setting.
    """
    path = os.environ.get("EQTRACK_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "eqtrack_ros", "jax"))
    if not path:
        return
    import jax

    try:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    except Exception:  # an older/newer jax without these options: just compile
        pass
