"""The tracker's control step as plain Python: odometry + reference -> command (no rclpy).

The ROS node (ros/tracker.py), offline replay (issue 6) and the tests all drive the same
`TrackerCore`. Per odometry sample it:
  1. validates the input (finite, unit quaternion, increasing stamps, frame ids) and keeps the last
     good state when it rejects one;
  2. samples the reference at the odometry stamp (x_d, u_d) — or holds the first received pose before
     a reference exists / before it starts, and the final point after it ends;
  3. forms s = (x, x_d, u_d) and calls the controller (p(s) -> π̃ -> lift -> clip) in ONE jitted
     function, compiled once at construction;
  4. checks the result: a non-finite command is replaced by the failsafe, and everything is clipped
     to the actuator limits again in numpy, so no command that leaves here can be out of range.
Staleness is driven by `tick(now)`: when no good odometry arrived for `stale_timeout` seconds of the
caller's (steady) clock, `tick` returns the system's failsafe command until fresh odometry returns.

Failsafe (documented per system): the command that holds a level body at rest, u = clip(f⁻¹(x_rest, 0))
from the system's own inverse dynamics: zero force for the particle, zero wrench for Astrobee (coast —
without odometry any feedback would act on stale data), and hover thrust m g / 4 on every rotor for the
quadrotor (zero body torque keeps the angular rate, thrust cancels gravity while level; without
attitude feedback nothing better is possible, an onboard attitude loop should take over).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from . import lie
from .systems import PointMassState, RigidBodyState
from .tracking import TrackingState

# Reasons an input can be rejected; the node warns once per kind and counts them all.
REJECT_KINDS = (
    "non_finite",
    "quaternion_norm",
    "out_of_order",
    "frame_id",
    "child_frame_id",
    "reference_empty",
    "reference_times",
    "reference_non_finite",
    "reference_frame_id",
    "reference_invalid",
)

MODES = ("waiting", "hold_initial", "pre_start", "tracking", "hold_final", "failsafe")


@dataclass(frozen=True)
class Odometry:
    """One odometry sample: pose in the world frame, twist in the body (child) frame."""

    stamp: float  # s (odometry clock)
    position: np.ndarray  # (3,) m, world
    orientation: np.ndarray  # (4,) quaternion (x, y, z, w), world <- body
    angular: np.ndarray  # (3,) rad/s, body
    linear: np.ndarray  # (3,) m/s, body
    frame_id: str = ""
    child_frame_id: str = ""
    stamp_ns: int | None = None  # exact stamp, echoed on the command


@dataclass(frozen=True)
class ReferenceTrajectory:
    """A planned trajectory as it arrives on `reference`: samples at start + times[i].

    Twists are body twists (ω, v); accelerations are their time derivatives (ω̇, v̇) in the body frame
    (for the particle, whose orientation is the identity, these are world velocities/accelerations).
    """

    start: float  # s, header.stamp
    times: np.ndarray  # (N,) s, time_from_start
    positions: np.ndarray  # (N, 3) m
    orientations: np.ndarray  # (N, 4) (x, y, z, w)
    angular: np.ndarray  # (N, 3) rad/s
    linear: np.ndarray  # (N, 3) m/s
    angular_acc: np.ndarray  # (N, 3) rad/s^2
    linear_acc: np.ndarray  # (N, 3) m/s^2
    frame_id: str = ""

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if len(self.times) else 0.0


@dataclass(frozen=True)
class Command:
    """What the tracker publishes: actuator command u plus the equivalent body wrench (mu, f)."""

    stamp: float  # s: the odometry stamp it answers (or the tick time for a failsafe)
    u: np.ndarray  # actuator units, within limits
    torque: np.ndarray  # (3,) N·m, body
    force: np.ndarray  # (3,) N, body
    mode: str
    stamp_ns: int | None = None


@dataclass(frozen=True)
class RuntimeConfig:
    """Input-validation and failsafe settings of the tracker."""

    stale_timeout: float = 0.5  # s of the caller's steady clock without good odometry -> failsafe
    world_frame: str = "world"  # expected odom header.frame_id and reference frame ("" = any)
    body_frame: str = "base_link"  # expected odom child_frame_id ("" = any)
    quaternion_tolerance: float = 0.05  # reject | |q| - 1 | above this


# --- pure conversions (jax-traceable; shared with the simulator and replay) ---------------------


def odometry_state(system, position, orientation, angular, linear):
    """Odometry arrays -> the system's state x (quaternion normalised; particle velocity to world)."""
    position = jnp.asarray(position, jnp.float32)
    R = lie.quat_to_rotation(jnp.asarray(orientation, jnp.float32))
    if system.name == "particle":
        return PointMassState(r=position, v=R @ jnp.asarray(linear, jnp.float32))
    return RigidBodyState(
        R=R, r=position, w=jnp.asarray(angular, jnp.float32), v=jnp.asarray(linear, jnp.float32)
    )


def state_odometry(system, x):
    """The system's state x -> (position, quaternion xyzw, body angular, body linear) arrays."""
    if isinstance(x, PointMassState):
        z = jnp.zeros(3, jnp.float32)
        return x.r, jnp.array([0.0, 0.0, 0.0, 1.0], jnp.float32), z, x.v
    return x.r, lie.rotation_to_quat(x.R), x.w, x.v


def body_wrench(system, u):
    """Actuator command -> equivalent body wrench (torque N·m, force N), for `cmd_wrench`."""
    if hasattr(system, "wrench"):
        mu, f = system.wrench(u)
        return jnp.asarray(mu, jnp.float32), jnp.asarray(f, jnp.float32)
    return jnp.zeros(3, jnp.float32), jnp.asarray(u, jnp.float32)


def wrench_command(system, torque, force):
    """Body wrench on `cmd_wrench` -> actuator command for the particle (force) and Astrobee (mu, f)."""
    if system.name == "particle":
        return np.asarray(force, np.float64)
    return np.concatenate([np.asarray(torque, np.float64), np.asarray(force, np.float64)])


def rest_state(system, position, orientation):
    """x at rest at a pose; with gravity the attitude is levelled to its heading (a holdable pose)."""
    position = jnp.asarray(position, jnp.float32)
    if system.name == "particle":
        return PointMassState(r=position, v=jnp.zeros(3, jnp.float32))
    R = lie.quat_to_rotation(jnp.asarray(orientation, jnp.float32))
    if getattr(system, "gravity", 0.0):
        R = lie.rotz(jnp.arctan2(R[1, 0], R[0, 0]))
    z = jnp.zeros(3, jnp.float32)
    return RigidBodyState(R=R.astype(jnp.float32), r=position, w=z, v=z)


def rest_action(system, x_rest):
    """u_d holding x_rest: inverse dynamics with zero acceleration, clipped."""
    return system.clip(jnp.asarray(system.inverse_dynamics(x_rest, jnp.zeros(_xdot_size(system), jnp.float32))))


def failsafe_command(system) -> np.ndarray:
    """The documented failsafe: the command that holds a level body at rest (see module docstring)."""
    x = rest_state(system, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
    return np.asarray(rest_action(system, x), np.float64)


def _xdot_size(system) -> int:
    return 3 if system.name == "particle" else 6


def build_reference(system, traj: ReferenceTrajectory):
    """ReferenceTrajectory -> references.SampledReference (SE(3) interpolation, u_d by inverse dynamics)."""
    from .references import SampledReference

    return SampledReference.from_arrays(
        system,
        np.asarray(traj.times, np.float64),
        traj.positions,
        quaternions=traj.orientations,
        twists=np.concatenate([traj.angular, traj.linear], axis=1),
        twist_rates=np.concatenate([traj.angular_acc, traj.linear_acc], axis=1),
    )


def validate_reference(traj: ReferenceTrajectory, world_frame: str = "") -> str | None:
    """The reject kind for a malformed reference, or None when it is usable."""
    n = len(traj.times)
    if n == 0:
        return "reference_empty"
    if world_frame and traj.frame_id and traj.frame_id != world_frame:
        return "reference_frame_id"
    arrays = (traj.times, traj.positions, traj.orientations, traj.angular, traj.linear,
              traj.angular_acc, traj.linear_acc)
    if not all(np.all(np.isfinite(a)) for a in arrays) or not math.isfinite(traj.start):
        return "reference_non_finite"
    shapes = [(n,), (n, 3), (n, 4), (n, 3), (n, 3), (n, 3), (n, 3)]
    if any(np.shape(a) != s for a, s in zip(arrays, shapes)):
        return "reference_invalid"
    if np.any(np.diff(traj.times) <= 0):
        return "reference_times"
    if np.any(np.abs(np.linalg.norm(traj.orientations, axis=1) - 1.0) > 0.05):
        return "reference_invalid"
    return None


# --- the tracker core -----------------------------------------------------------------------------


@dataclass
class _Counters:
    rejected: dict = field(default_factory=lambda: {k: 0 for k in REJECT_KINDS})
    accepted: int = 0
    commands: int = 0
    failsafe_count: int = 0  # transitions into failsafe
    failsafe_commands: int = 0
    non_finite_outputs: int = 0


class TrackerCore:
    """The deterministic control step: feed odometry/reference/ticks, get commands back."""

    def __init__(self, system, controller, config: RuntimeConfig | None = None):
        self.system = system
        self.controller = controller
        self.config = config or RuntimeConfig()
        self.lower = np.asarray(system.u_lower, np.float64)
        self.upper = np.asarray(system.u_upper, np.float64)
        self.failsafe = np.clip(failsafe_command(system), self.lower, self.upper)
        fs_mu, fs_f = body_wrench(system, jnp.asarray(self.failsafe, jnp.float32))
        self._failsafe_wrench = (np.asarray(fs_mu, np.float64), np.asarray(fs_f, np.float64))
        self.reset()

        def law(position, orientation, angular, linear, x_d, u_d):
            x = odometry_state(system, position, orientation, angular, linear)
            u = controller.command(TrackingState(x=x, x_d=x_d, u_d=u_d, t=jnp.int32(0)))
            u = jnp.asarray(u, jnp.float32)
            ok = jnp.all(jnp.isfinite(u))
            u = jnp.where(ok, system.clip(u), jnp.asarray(self.failsafe, jnp.float32))
            mu, f = body_wrench(system, u)
            return u, mu, f, ok

        def track(ref, tau, position, orientation, angular, linear):
            x_d, u_d = ref.sample(tau)
            return law(position, orientation, angular, linear, x_d, jnp.asarray(u_d, jnp.float32))

        # One compiled function per path (hold / track); SampledReference is a pytree, so `track` compiles
        # once per reference length, in set_reference, never inside a control step.
        self._law = jax.jit(law)
        self._track = jax.jit(track)
        self._rest = jax.jit(lambda p, q: (lambda x: (x, rest_action(system, x)))(rest_state(system, p, q)))
        self._warm_up()

    # -- set-up ------------------------------------------------------------------------------------
    def reset(self):
        """Forget all inputs (as a freshly started tracker), keeping the compiled control step."""
        self.counters = _Counters()
        self.warned: set[str] = set()
        self.mode = "waiting"
        self.reference = None  # SampledReference
        self.trajectory: ReferenceTrajectory | None = None
        self._hold = None  # (x_d, u_d) for hold modes
        self._hold_kind = None
        self._first_pose = None
        self._last_stamp = -math.inf
        self._last_good_time = None  # caller's steady clock

    def _warm_up(self):
        """Compile the control law once, so the first real odometry sample pays no compile time."""
        p, q = np.zeros(3, np.float32), np.array([0, 0, 0, 1], np.float32)
        x_d, u_d = self._rest(p, q)
        jax.block_until_ready(self._law(p, q, np.zeros(3, np.float32), np.zeros(3, np.float32), x_d, u_d))

    def compile_count(self) -> int:
        """Compiled versions of the control step (hold + one per reference length; never per step)."""
        return int(self._law._cache_size()) + int(self._track._cache_size())

    # -- inputs ------------------------------------------------------------------------------------
    def _reject(self, kind: str) -> str | None:
        """Count a rejected input; returns the kind the first time it occurs (for a one-time warning)."""
        self.counters.rejected[kind] += 1
        if kind in self.warned:
            return None
        self.warned.add(kind)
        return kind

    def set_reference(self, traj: ReferenceTrajectory) -> tuple[bool, str | None]:
        """Adopt a new reference; returns (accepted, reason-to-warn-once or None)."""
        kind = validate_reference(traj, self.config.world_frame)
        if kind is None:
            try:
                ref = build_reference(self.system, traj)
            except (ValueError, ArithmeticError) as exc:  # e.g. references.py rejecting the samples
                self._last_reference_error = str(exc)
                kind = "reference_invalid"
        if kind is not None:
            return False, self._reject(kind)
        z3, q0 = np.zeros(3, np.float32), np.array([0, 0, 0, 1], np.float32)
        jax.block_until_ready(self._track(ref, np.float32(0.0), z3, q0, z3, z3))  # compile now
        self.reference, self.trajectory = ref, traj
        self._hold_kind = None
        return True, None

    def check_odometry(self, odom: Odometry) -> str | None:
        """The reject kind for an odometry sample, or None when it is good."""
        cfg = self.config
        if cfg.world_frame and odom.frame_id != cfg.world_frame:
            return "frame_id"
        if cfg.body_frame and odom.child_frame_id != cfg.body_frame:
            return "child_frame_id"
        arrays = (odom.position, odom.orientation, odom.angular, odom.linear)
        if not math.isfinite(odom.stamp) or not all(np.all(np.isfinite(a)) for a in arrays):
            return "non_finite"
        if abs(float(np.linalg.norm(odom.orientation)) - 1.0) > cfg.quaternion_tolerance:
            return "quaternion_norm"
        if odom.stamp <= self._last_stamp:
            return "out_of_order"
        return None

    def on_odometry(self, odom: Odometry, now: float) -> tuple[Command | None, str | None]:
        """One control step. Returns (command or None if the sample was rejected, reason to warn once)."""
        kind = self.check_odometry(odom)
        if kind is not None:
            return None, self._reject(kind)
        self.counters.accepted += 1
        self._last_stamp = odom.stamp
        self._last_good_time = now
        if self._first_pose is None:
            self._first_pose = (np.asarray(odom.position), np.asarray(odom.orientation))
        args = (np.asarray(odom.position, np.float32), np.asarray(odom.orientation, np.float32),
                np.asarray(odom.angular, np.float32), np.asarray(odom.linear, np.float32))
        mode, hold = self.desired_mode(odom.stamp)
        if hold is None:
            u, mu, f, ok = self._track(self.reference, np.float32(odom.stamp - self.trajectory.start), *args)
        else:
            u, mu, f, ok = self._law(*args, *hold)
        u = np.asarray(u, np.float64)
        mu, f = np.asarray(mu, np.float64), np.asarray(f, np.float64)
        if not bool(ok) or not (np.all(np.isfinite(u)) and np.all(np.isfinite(mu)) and np.all(np.isfinite(f))):
            self.counters.non_finite_outputs += 1
            u, (mu, f) = self.failsafe.copy(), self._failsafe_wrench
        self.mode = mode
        self.counters.commands += 1
        return Command(odom.stamp, np.clip(u, self.lower, self.upper), mu, f, mode, odom.stamp_ns), None

    def desired_mode(self, t: float):
        """(mode, hold point (x_d, u_d) or None when tracking the reference) at odometry time t."""
        if self.reference is None:
            return "hold_initial", self._hold_at("initial", *self._first_pose)
        traj = self.trajectory
        tau = t - traj.start
        if tau < traj.times[0]:
            return "pre_start", self._hold_at("start", traj.positions[0], traj.orientations[0])
        if tau > traj.times[-1]:
            return "hold_final", self._hold_at("final", traj.positions[-1], traj.orientations[-1])
        return "tracking", None

    def desired(self, t: float):
        """(x_d, u_d, mode) at odometry time t: the reference, or a hold point outside it."""
        mode, hold = self.desired_mode(t)
        if hold is None:
            hold = self.reference.sample(np.float32(t - self.trajectory.start))
        return (*hold, mode)

    def _hold_at(self, kind, position, orientation):
        if self._hold_kind != (kind, id(self.trajectory)):
            self._hold = self._rest(np.asarray(position, np.float32), np.asarray(orientation, np.float32))
            self._hold_kind = (kind, id(self.trajectory))
        return self._hold

    def tick(self, now: float, stamp: float | None = None) -> Command | None:
        """Periodic check (control rate): the failsafe command while odometry is stale, else None."""
        last = self._last_good_time
        if last is None or now - last <= self.config.stale_timeout:
            return None
        if self.mode != "failsafe":
            self.counters.failsafe_count += 1
        self.mode = "failsafe"
        self.counters.failsafe_commands += 1
        mu, f = self._failsafe_wrench
        return Command(now if stamp is None else stamp, self.failsafe.copy(), mu.copy(), f.copy(), "failsafe")

    def within_limits(self, u) -> bool:
        u = np.asarray(u, np.float64)
        return bool(np.all(np.isfinite(u)) and np.all(u >= self.lower) and np.all(u <= self.upper))

    def status(self) -> dict:
        """Key/values for the diagnostics message."""
        c = self.counters
        out = {
            "mode": self.mode,
            "controller": self.controller.name,
            "reference": "none" if self.trajectory is None else f"{len(self.trajectory.times)} points",
            "accepted": c.accepted,
            "commands": c.commands,
            "failsafe_count": c.failsafe_count,
            "failsafe_commands": c.failsafe_commands,
            "non_finite_outputs": c.non_finite_outputs,
        }
        out.update({f"rejected.{k}": v for k, v in c.rejected.items()})
        return out


# --- building the tracker's controller from its configuration ------------------------------------


def policy_path(system_name: str, variant: str = "", policy: str = "") -> str:
    """The policy file the tracker loads: `policy`, or the shipped one for (system, variant)."""
    from .policy import default_policy_path
    from .quotients import get_variant

    return policy or str(default_policy_path(system_name, get_variant(system_name, variant or None).name))


def make_tracker_controller(system_name: str, controller: str = "policy", variant: str = "", policy: str = ""):
    """(system, Controller) from the tracker's parameters; raises ConfigError naming the problem.

    controller 'policy' loads `policy` (default: the shipped policies/<system>/<variant>.json, variant
    defaulting to the full reduction) and checks it was trained for this system, profile and variant;
    any other name is an analytic baseline from controllers.py.
    """
    from .config import ConfigError
    from .quotients import get_variant
    from .systems import make_system

    system = make_system(system_name)  # ConfigError for an unknown system
    if controller != "policy":
        if policy:
            raise ConfigError(f"parameter 'policy' is set but controller is '{controller}' (use controller:=policy)")
        try:
            from .controllers import make_controller
        except ImportError as exc:
            raise ConfigError(f"analytic controllers are not available: {exc}") from None
        return system, make_controller(system, controller)
    from .policy import load_policy

    want = get_variant(system_name, variant or None)  # ConfigError for an unknown variant
    path = policy_path(system_name, variant, policy)
    loaded = load_policy(path, system)  # PolicyError: missing/corrupt/other system or profile
    if loaded.variant.name != want.name and (variant or not policy):
        raise ConfigError(f"{loaded.path}: policy is for variant '{loaded.variant.name}', requested '{want.name}'")
    return system, loaded.controller(system)


def planned_trajectory(system, *, seed: int = 0, file: str = "", duration: float = 0.0,
                       sample_rate: float = 0.0, start: float = 0.0, frame_id: str = "world") -> ReferenceTrajectory:
    """A planned reference as points: Lissajous (the evaluation's draw `seed`) or a CSV file, sampled
    at `sample_rate` Hz (default: the control rate) over `duration` s (default: the file's span, or 60 s)."""
    from . import references

    if file:
        ref = references.load_reference_csv(system, file)
        span = float(ref.duration)
        duration = min(duration, span) if duration > 0 else span
    else:
        duration = duration if duration > 0 else 60.0
        ref = references.index(references.lissajous_references(system, 1, seed=seed, duration=duration), 0)
    rate = sample_rate if sample_rate > 0 else 1.0 / system.dt
    n = int(math.floor(duration * rate + 1e-9)) + 1
    times = np.arange(n, dtype=np.float64) / rate
    pts = references.SampledReference.from_reference(ref, times).to_arrays()
    tw, tr = pts["twists"], pts["twist_rates"]
    return ReferenceTrajectory(start=start, times=times, positions=np.asarray(pts["positions"], np.float64),
                               orientations=np.asarray(pts["quaternions"], np.float64),
                               angular=tw[:, :3].astype(np.float64), linear=tw[:, 3:].astype(np.float64),
                               angular_acc=tr[:, :3].astype(np.float64), linear_acc=tr[:, 3:].astype(np.float64),
                               frame_id=frame_id)
