"""The one controller interface shared by evaluation, the simulator loop, the ROS node and replay.

A controller maps a tracking state s = (x, x_d, u_d) to an actuator command u (actuator units,
already clipped to the limits). It is a jax-traceable callable, so evaluation can vmap it over
trajectories and the node can jit it once. Learned policies (policy.py) and analytic baselines
(controllers.py) both produce a `Controller`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from .systems import System


@dataclass(frozen=True)
class Controller:
    """`command(s) -> u` plus what a log or a diagnostics message should say about it."""

    name: str  # e.g. "policy:quadrotor/se2xr" or "geometric"
    system: System
    command: Callable[[Any], Any]  # TrackingState -> u (clipped, actuator units)

    def __call__(self, s):
        return self.command(s)
