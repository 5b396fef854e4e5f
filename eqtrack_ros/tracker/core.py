"""The tracker's control step as plain Python: odometry + reference -> command (no rclpy).

The ROS node (ros/tracker.py), offline replay (issue 6) and the tests all drive the same
`TrackerCore`. Per odometry sample it:
  1. validates the input (finite, unit quaternion, increasing stamps, frame ids) and keeps the last
     good state when it rejects one (`detail(kind)` says what was wrong, e.g. the expected and received
     frame ids); a stamp more than `time_reset_threshold` (1 s) before the last accepted one is a time
     reset (a restarted sim, a looped bag, or a single far-future stamp): it is accepted, warned about
     and counted (`time_resets`), and stamps must increase again from there;
  2. samples the reference at the odometry stamp (x_d, u_d) — or holds the first received pose before
     a reference exists / before it starts, and the final point after it ends;
  3. forms s = (x, x_d, u_d) and calls the controller (p(s) -> π̃ -> lift -> clip) in ONE jitted
     function, compiled once at construction: the reference enters it as the two points around the
     odometry time (references.PackedReference.window, picked in numpy), whose shape never changes, so
     no reference of any length compiles anything and a step costs the same however long it is;
  4. checks the result: a non-finite command is replaced by the failsafe, and everything is clipped
     to the actuator limits again in numpy, so no command that leaves here can be out of range.
Staleness is driven by `tick(now, stamp_ns=clock)`: when no good odometry arrived for `stale_timeout`
seconds of the caller's (steady) clock, `tick` returns the system's failsafe command until fresh odometry
returns. A failsafe never carries the stamp of an odometry message it did not answer: it is stamped with
the caller's (ROS) clock, unless that clock has not advanced by `stale_timeout` past the last accepted
odometry stamp, or equals the stamp of the last odometry message received (a frozen sim clock sits at the
stamp of the odometry a lockstep sim waits on): then it is stamped last accepted stamp + k ns (the k-th
failsafe since that odometry). Failsafe stamps strictly increase.

Every accepted reference is checked against the actuator limits (u_d sampled every control period, as
references.check_feasibility, on the same windows, compiled once): an infeasible one is still
accepted (commands are clipped anyway), counted (`reference_infeasible`) and warned about once, saying
where and by how much. A reference longer than `max_reference_span` (1 h) or with more than
`max_reference_points` (20 000) is rejected ('reference_too_large') before anything proportional to its span is
allocated, and one whose times are not strictly increasing in float32 ('reference_times': absolute wall
times such as 1.7e9 s) too, so the check's work is bounded (docs/reliability.md).

Memory (a robust policy, robust.py: Controller.memory_init / memory_update): the policy's memory (the leaky
integral of the position error and the previous command) is part of the control step. It is carried between
control steps (`memory`, host arrays) and reset (to memory_init of the next step's state) on a new accepted
reference, after a failsafe (stale odometry), on a time reset, after a non-finite output, and by reset().
`memory_resets` counts the resets after the first. A reference beyond the profile's robust envelope is warned
about once (kind 'reference_outside_envelope', counted) and tracked all the same.

Failsafe (documented per system): the command that holds a level body at rest, u = clip(f⁻¹(x_rest, 0))
from the system's own inverse dynamics: zero force for the particle, zero wrench for Astrobee (coast —
without odometry any feedback would act on stale data), and hover thrust m g / 4 on every rotor for the
quadrotor (zero body torque keeps the angular rate, thrust cancels gravity while level; without
attitude feedback nothing better is possible, an onboard attitude loop should take over).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..references import PackedReference, SampledReference, check_feasibility
from ..tracking import TrackingState
from ..systems.odometry import body_wrench, failsafe_command, odometry_state, rest_action, rest_state
from .inputs import REJECT_KINDS, Command, Odometry, ReferenceTrajectory, build_reference, reference_problem
from ..config import ConfigError
from ..policy import default_policy_path, load_policy
from ..systems import make_system
from ..systems.mounting import mounting_for_frame
from ..variants import get_variant
from ..robust import envelope_problem

MODES = ("waiting", "hold_initial", "pre_start", "tracking", "hold_final", "failsafe")


@dataclass(frozen=True)
class RuntimeConfig:
    """Input-validation and failsafe settings of the tracker."""

    stale_timeout: float = 0.5  # s of the caller's steady clock without good odometry -> failsafe
    world_frame: str = "world"  # expected odom header.frame_id and reference frame ("" = any)
    body_frame: str = "base_link"  # expected odom child_frame_id ("" = any)
    quaternion_tolerance: float = 0.05  # reject | |q| - 1 | above this
    time_reset_threshold: float = 1.0  # s: an odometry stamp this far before the last one is a time reset
    # the vehicle's rotor layout when it is not the profile's ('' = the profile's; 'plus' or 'x' for the
    # quadrotor): odometry, references and commands are converted at the wire (systems/mounting.py)
    frame: str = ""
    # references beyond these are rejected ('reference_too_large') before anything proportional to their span
    # is allocated: the feasibility check's work (and the adoption time) is bounded by them
    max_reference_span: float = 3600.0  # s, last time_from_start minus the first
    max_reference_points: int = 20000


REPLAYED_CONFIG = ("world_frame", "body_frame", "quaternion_tolerance", "time_reset_threshold")
REPLAYED_OPTIONAL = ("frame",)  # reported by trackers since the field existed; the default before


def replayed_config(diagnostics: list[dict]) -> dict:
    """RuntimeConfig fields a tracker reported in its diagnostics (`config.<field>` values, as strings), typed;
    {} when the recording has none (bags from before the tracker reported them)."""
    defaults = RuntimeConfig()
    for d in diagnostics:
        if all(f"config.{k}" in d for k in REPLAYED_CONFIG):
            keys = REPLAYED_CONFIG + tuple(k for k in REPLAYED_OPTIONAL if f"config.{k}" in d)
            return {k: type(getattr(defaults, k))(d[f"config.{k}"]) for k in keys}
    return {}


_FEASIBILITY_CHUNK = 256  # u_d samples per call of the jitted feasibility check (a fixed shape: no recompiles)


@dataclass(frozen=True)
class PreparedReference:
    """TrackerCore.prepare_reference's result: the converted, checked reference, or why it is rejected."""

    trajectory: ReferenceTrajectory
    reference: object = None  # SampledReference
    packed: object = None  # PackedReference
    feasibility: object = None  # references.Feasibility
    envelope: str | None = None  # what leaves a robust policy's training envelope (warned), else None
    kind: str | None = None  # a REJECT_KINDS entry when rejected
    detail: str = ""


# --- the tracker core -----------------------------------------------------------------------------


@dataclass
class _Counters:
    rejected: dict = field(default_factory=lambda: {k: 0 for k in REJECT_KINDS})
    accepted: int = 0
    commands: int = 0
    failsafe_count: int = 0  # transitions into failsafe
    failsafe_commands: int = 0
    non_finite_outputs: int = 0
    infeasible_references: int = 0  # accepted references whose u_d leaves the actuator limits
    time_resets: int = 0  # odometry stamps jumping back by more than time_reset_threshold
    memory_resets: int = 0  # a controller with memory: resets after its first step (reference, failsafe, ...)
    outside_envelope: int = 0  # accepted references beyond the robust envelope (robust policies only)


class TrackerCore:
    """The deterministic control step: feed odometry/reference/ticks, get commands back."""

    def __init__(self, system, controller, config: RuntimeConfig | None = None, warm_feasibility: bool = True):
        """warm_feasibility=False leaves the feasibility check's compile to warm_up_feasibility(), for a caller
        that prepares references in a thread of its own (the ROS tracker's adoption worker): the control step
        never needs it, so the node can answer odometry while it compiles."""
        self.system = system
        self.controller = controller
        self.config = config or RuntimeConfig()
        # ConfigError for an unknown frame; None: the vehicle is the profile's layout (no conversion)
        self.mounting = mounting_for_frame(system, self.config.frame)
        self.lower = np.asarray(system.u_lower, np.float64)
        self.upper = np.asarray(system.u_upper, np.float64)
        self.failsafe = np.clip(failsafe_command(system), self.lower, self.upper)
        # jitted: eager, this was a dozen separately compiled ops at start-up (the same values; docs/startup.md)
        fs_mu, fs_f = jax.jit(lambda u: body_wrench(system, u))(jnp.asarray(self.failsafe, jnp.float32))
        self._failsafe_wrench = (np.asarray(fs_mu, np.float64), np.asarray(fs_f, np.float64))
        self.has_memory = getattr(controller, "memory_init", None) is not None
        self._memory_template = None
        self.reset()

        self._rest = jax.jit(lambda p, q: (lambda x: (x, rest_action(system, x)))(rest_state(system, p, q)))
        # the memory's pytree (a controller with memory): its template fixes the packed step's layout
        if self.has_memory:
            x0, u0 = self._rest(np.zeros(3, np.float32), np.array([0, 0, 0, 1], np.float32))
            template = jax.jit(controller.memory_init)(TrackingState(x=x0, x_d=x0, u_d=u0, t=jnp.int32(0)))
            self._memory_template = jax.tree_util.tree_map(np.asarray, template)
            leaves, self._memory_def = jax.tree_util.tree_flatten(self._memory_template)
            self._memory_sizes = [int(a.size) for a in leaves]
            self._memory_shapes = [a.shape for a in leaves]
        # the step's input vector, reused: pose [0:13], the memory's fresh flag [13], its leaves [14:]; the memory
        # lives there between steps (each step's output tail is copied in), `memory` unflattens it on demand
        self._input = np.zeros(14 + sum(getattr(self, "_memory_sizes", ())), np.float32)
        self._reset_memory_values()

        def law(position, orientation, angular, linear, x_d, u_d, *mem):
            # mem: (memory, fresh) for a controller with memory: fresh -> memory_init(s), then the command, then
            # memory_update(s, u) with the command actually sent (returned as a fifth output)
            x = odometry_state(system, position, orientation, angular, linear)
            s = TrackingState(x=x, x_d=x_d, u_d=u_d, t=jnp.int32(0))
            if mem:
                memory, fresh = mem
                memory = jax.tree_util.tree_map(lambda a, b: jnp.where(fresh, a, b), controller.memory_init(s), memory)
                s = TrackingState(x=x, x_d=x_d, u_d=u_d, t=jnp.int32(0), memory=memory)
            u = controller.command(s)
            u = jnp.asarray(u, jnp.float32)
            ok = jnp.all(jnp.isfinite(u))
            u = jnp.where(ok, system.clip(u), jnp.asarray(self.failsafe, jnp.float32))
            mu, f = body_wrench(system, u)
            if mem:
                return u, mu, f, ok, controller.memory_update(s, u)
            return u, mu, f, ok

        # The control step as it runs: one float32 vector in (pose, the memory's fresh flag and leaves) and one
        # out (u, mu, f, ok, the memory's leaves), so a step is one argument transfer and one result transfer
        # (6 arrays each way cost 0.05 ms of the step's 0.3; issue 16 §5). law() above is the same computation.
        def unpack_input(v):
            pose = (v[0:3], v[3:7], v[7:10], v[10:13])
            if not self.has_memory:
                return pose, ()
            leaves, k = [], 14
            for size, shape in zip(self._memory_sizes, self._memory_shapes):
                leaves.append(v[k:k + size].reshape(shape))
                k += size
            return pose, (jax.tree_util.tree_unflatten(self._memory_def, leaves), v[13] > 0.5)

        def pack_output(out):
            u, mu, f, ok = out[:4]
            parts = [u, mu, f, ok.astype(jnp.float32)[None]]
            if self.has_memory:
                parts += [jnp.ravel(a).astype(jnp.float32) for a in jax.tree_util.tree_leaves(out[4])]
            return jnp.concatenate(parts)

        def hold_step(v, x_d, u_d):
            pose, mem = unpack_input(v)
            return pack_output(law(*pose, x_d, u_d, *mem))

        def track_step(window, tau, v):
            # window: the reference's two points around tau (PackedReference.window); same sample as the whole
            x_d, u_d = PackedReference.unpack(system, window).sample(tau)
            pose, mem = unpack_input(v)
            return pack_output(law(*pose, x_d, jnp.asarray(u_d, jnp.float32), *mem))

        def actions(windows, times):  # u_d at `times` (feasibility check), each on its own window
            return jax.vmap(lambda w, t: PackedReference.unpack(system, w).action(t))(windows, times)

        # One compiled function per path (hold / track) and one feasibility check, all compiled here: the
        # reference enters as the fixed-size window around the sampled time, so no reference, whatever its
        # length, compiles anything when it arrives (a compile on the control thread stalled it 0.5-1.2 s)
        # or inside a control step.
        self._law = jax.jit(law)  # the unpacked law (tests, inspection): compiled only when called
        self._hold_step = jax.jit(hold_step)
        self._track_step = jax.jit(track_step)
        self._actions = jax.jit(actions)
        m = system.action_dim
        self._slices = (slice(0, m), slice(m, m + 3), slice(m + 3, m + 6), m + 6)  # u, mu, f, ok in the output
        self._warm_up()
        if warm_feasibility:
            self.warm_up_feasibility()

    # -- set-up ------------------------------------------------------------------------------------
    def reset(self):
        """Forget all inputs (as a freshly started tracker), keeping the compiled control step."""
        self.counters = _Counters()
        self.warned: set[str] = set()
        self.mode = "waiting"
        self.reference = None  # SampledReference (as received)
        self._packed = None  # the same as host points (PackedReference: what the jitted step samples)
        self.trajectory: ReferenceTrajectory | None = None
        self.feasibility = None  # references.Feasibility of the current reference
        self.details: dict[str, str] = {}  # kind -> what was wrong the last time (rejects and WARN_KINDS)
        self._last_reference_error = ""
        self._hold = None  # (x_d, u_d) for hold modes
        self._hold_kind = None
        self._first_pose = None
        self._last_stamp = -math.inf
        self._last_stamp_ns = None  # last accepted odometry stamp, ns
        self._last_seen_ns = None  # last received odometry stamp (accepted or not), ns
        self._last_failsafe_ns = None
        self._failsafe_seq = 0  # failsafe commands since the last accepted odometry
        self._last_good_time = None  # caller's steady clock
        self._memory_fresh = True  # the next control step starts the memory afresh (memory_init)
        self._reset_memory_values()

    def reset_memory(self) -> None:
        """Start the controller's memory afresh at the next control step (a new reference, a failsafe)."""
        if self.has_memory and not self._memory_fresh:
            self.counters.memory_resets += 1
        self._memory_fresh = True

    def _reset_memory_values(self) -> None:
        """The memory's values back to the template's (reset(); the first step after it is fresh anyway)."""
        if self.has_memory and getattr(self, "_input", None) is not None:
            self._input[14:] = np.concatenate([np.ravel(a) for a in jax.tree_util.tree_leaves(self._memory_template)])

    @property
    def memory(self):
        """Host copy of the controller's memory as its pytree (None: stateless)."""
        if not self.has_memory:
            return None
        leaves, k = [], 14
        for size, shape in zip(self._memory_sizes, self._memory_shapes):
            leaves.append(self._input[k:k + size].reshape(shape).copy())
            k += size
        return jax.tree_util.tree_unflatten(self._memory_def, leaves)

    def _step_input(self, position, orientation, angular, linear) -> np.ndarray:
        """The packed step's input vector: pose and the fresh flag written in; the memory's leaves are there."""
        v = self._input
        v[0:3], v[3:7], v[7:10], v[10:13] = position, orientation, angular, linear
        if self.has_memory:
            v[13] = 1.0 if self._memory_fresh else 0.0
        return v

    def _warm_up(self):
        """Compile the control law and the tracking step once, here: neither the first odometry sample nor any
        reference pays compile time on the control path later."""
        p, q = np.zeros(3, np.float32), np.array([0, 0, 0, 1], np.float32)
        x_d, u_d = self._rest(p, q)
        z3 = np.zeros(3, np.float32)
        v = self._step_input(p, q, z3, z3)  # every first step with memory is fresh: its values are replaced
        jax.block_until_ready(self._hold_step(v, x_d, u_d))
        t = np.float32(0.5)
        jax.block_until_ready(self._track_step(self._rest_reference().window(t), t, v))

    def _rest_reference(self) -> PackedReference:
        """A two-point reference at rest at the origin (1 s): what the warm-up compiles on."""
        return PackedReference(SampledReference.from_arrays(self.system, [0.0, 1.0], np.zeros((2, 3)),
                                                            quaternions=np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))))

    def warm_up_feasibility(self) -> None:
        """Compile the feasibility check (prepare_reference's), once; a no-op when it is compiled already."""
        if self.feasibility_compile_count():
            return
        times = np.full(_FEASIBILITY_CHUNK, 0.5, np.float32)
        jax.block_until_ready(self._actions(self._rest_reference().window(times), times))

    def compile_count(self) -> int:
        """Compiled versions of the control step (hold + track): 2 from construction on, whatever references
        arrive; never per step or per reference. The feasibility check's: feasibility_compile_count() (1)."""
        return int(self._hold_step._cache_size()) + int(self._track_step._cache_size())

    def feasibility_compile_count(self) -> int:
        return int(self._actions._cache_size())

    # -- inputs ------------------------------------------------------------------------------------
    def _once(self, kind: str, detail: str) -> str | None:
        """Record what happened; returns the kind the first time it occurs (for a one-time warning)."""
        self.details[kind] = detail
        if kind in self.warned:
            return None
        self.warned.add(kind)
        return kind

    def _reject(self, kind: str, detail: str = "") -> str | None:
        """Count a rejected input; returns the kind the first time it occurs (for a one-time warning)."""
        self.counters.rejected[kind] += 1
        if kind.startswith("reference_"):
            self._last_reference_error = f"{kind}: {detail}" if detail else kind
        return self._once(kind, detail)

    def detail(self, kind: str) -> str:
        """What was wrong the last time an input of this kind was rejected or warned about ("" if never)."""
        return self.details.get(kind, "")

    def set_reference(self, traj: ReferenceTrajectory) -> tuple[bool, str | None]:
        """Adopt a new reference; returns (accepted, kind to warn about once or None).

        A rejected reference keeps the previous one (kind: a REJECT_KINDS entry). An accepted one whose u_d
        leaves the actuator limits is kept all the same (kind 'reference_infeasible' the first time;
        counted, `detail` and `feasibility` say where and by how much).
        prepare_reference + adopt: the node runs the first in a worker thread and only the second (a few
        assignments) where the control step could see it.
        """
        return self.adopt(self.prepare_reference(traj))

    def prepare_reference(self, traj: ReferenceTrajectory) -> "PreparedReference":
        """Check and convert a reference without touching the tracker's state (safe in another thread than
        on_odometry/tick: it reads only the configuration and calls the compiled feasibility check). Bounded
        work: the size limits are checked before anything proportional to the span or point count."""
        kind, detail = reference_problem(traj, self.config.world_frame, self.config.quaternion_tolerance,
                                         self.config.max_reference_points, self.config.max_reference_span)
        if kind is None and self.mounting is not None:
            traj = self._reference_to_profile(traj)
        if kind is None:
            try:
                ref = build_reference(self.system, traj)
                packed = PackedReference(ref)
                feas = self._check_feasibility(packed)
            except (ValueError, ArithmeticError) as exc:  # e.g. references/ rejecting the samples
                kind, detail = "reference_invalid", str(exc)
        if kind is not None:
            return PreparedReference(traj, kind=kind, detail=detail)
        return PreparedReference(traj, ref, packed, feas, envelope=self._envelope_problem(traj))

    def reject_reference(self, kind: str, detail: str = "") -> str | None:
        """Count a reference rejected before it became a ReferenceTrajectory (e.g. by its wire size)."""
        return self._reject(kind, detail)

    def adopt(self, prepared: "PreparedReference") -> tuple[bool, str | None]:
        """Make a prepared reference the current one (or count its rejection): constant time."""
        if prepared.kind is not None:
            return False, self._reject(prepared.kind, prepared.detail)
        self.reference, self._packed, self.trajectory = prepared.reference, prepared.packed, prepared.trajectory
        self._hold_kind = None
        self.reset_memory()  # a new reference: the memory's integral belongs to the old one
        self.feasibility = feas = prepared.feasibility
        envelope = prepared.envelope
        if envelope is not None:
            self.counters.outside_envelope += 1
            self.details["reference_outside_envelope"] = envelope
        if not feas.feasible:
            self.counters.infeasible_references += 1
            return True, self._once("reference_infeasible", (
                f"u_d leaves the actuator limits (accepted; commands are clipped): {feas.channel} = "
                f"{feas.value:.4g} at time_from_start {feas.time:.3f} s, {feas.excess:.4g} beyond its "
                f"{feas.side} limit {feas.limit:.4g}"))
        if envelope is not None:
            return True, self._once("reference_outside_envelope", envelope)
        return True, None

    def _envelope_problem(self, traj) -> str | None:
        """For a robust policy (a controller with memory): what of the reference leaves the profile's training
        envelope (robust.envelope_problem), else None."""
        if not self.has_memory:
            return None

        return envelope_problem(self.controller.system, traj)  # the policy's section (robust.for_variant)

    def _reference_to_profile(self, traj: ReferenceTrajectory) -> ReferenceTrajectory:
        """A reference of the vehicle's body frame -> the profile's (mounting): what the policy tracks."""
        m = self.mounting
        return dataclasses.replace(traj, orientations=m.orientation_to_profile(traj.orientations),
                                   angular=m.vectors_to_profile(traj.angular), linear=m.vectors_to_profile(traj.linear),
                                   angular_acc=m.vectors_to_profile(traj.angular_acc),
                                   linear_acc=m.vectors_to_profile(traj.linear_acc))

    def _to_vehicle(self, u, mu, f):
        """A command in the profile's rotor order and body frame -> the vehicle's (mounting; else unchanged)."""
        if self.mounting is None:
            return u, mu, f
        return self.mounting.command_to_vehicle(u, mu, f)

    def _check_feasibility(self, packed):
        """references.check_feasibility of a packed reference (u_d every control period over its span, at most
        references.feasibility.MAX_SAMPLES times plus its points), evaluated on the reference's windows in
        fixed-size chunks with the check compiled in warm_up_feasibility."""
        # the packed (host) reference: its start and duration are numpy, no per-length jax op
        return check_feasibility(packed, actions=lambda t: self._actions(packed.window(t), t),
                                 chunk=_FEASIBILITY_CHUNK)

    def odometry_problem(self, odom: Odometry) -> tuple[str | None, str]:
        """(reject kind, what is wrong) for an odometry sample, or (None, "") when it is good."""
        cfg = self.config
        if cfg.world_frame and odom.frame_id != cfg.world_frame:
            return "frame_id", (f"odometry header.frame_id is '{odom.frame_id}', expected '{cfg.world_frame}' "
                                f"(parameter world_frame)")
        if cfg.body_frame and odom.child_frame_id != cfg.body_frame:
            return "child_frame_id", (f"odometry child_frame_id is '{odom.child_frame_id}', expected "
                                      f"'{cfg.body_frame}' (parameter body_frame)")
        if not math.isfinite(odom.stamp):
            return "non_finite", f"non-finite stamp {odom.stamp}"
        q = np.asarray(odom.orientation, np.float64)
        if not np.isfinite(np.concatenate((odom.position, q, odom.angular, odom.linear))).all():  # one check
            for name in ("position", "orientation", "angular", "linear"):  # which one, for the message
                a = getattr(odom, name)
                if not np.all(np.isfinite(a)):
                    return "non_finite", f"odometry {name} {np.asarray(a).tolist()} is not finite"
        norm = math.sqrt(float(q @ q))
        if abs(norm - 1.0) > cfg.quaternion_tolerance:
            return "quaternion_norm", (f"quaternion norm {norm:.6g} is not within {cfg.quaternion_tolerance:g} "
                                       f"of 1 (parameter quaternion_tolerance)")
        if odom.stamp <= self._last_stamp and not self._is_time_reset(odom.stamp):
            return "out_of_order", (f"stamp {odom.stamp:.9f} s is not after the last accepted {self._last_stamp:.9f} s")
        return None, ""

    def _is_time_reset(self, stamp: float) -> bool:
        return stamp < self._last_stamp - self.config.time_reset_threshold

    def on_odometry(self, odom: Odometry, now: float) -> tuple[Command | None, str | None]:
        """One control step. Returns (command or None if the sample was rejected, kind to warn about).

        The kind is a rejected input's (once per kind), or 'time_reset' (every time) for an accepted
        stamp more than time_reset_threshold before the last accepted one.
        """
        stamp_ns = odom.stamp_ns if odom.stamp_ns is not None else (
            int(round(odom.stamp * 1e9)) if math.isfinite(odom.stamp) else None)
        if stamp_ns is not None:
            self._last_seen_ns = stamp_ns
        kind, detail = self.odometry_problem(odom)
        if kind is not None:
            return None, self._reject(kind, detail)
        warn = None
        if self._is_time_reset(odom.stamp):
            self.counters.time_resets += 1
            self._once("time_reset", f"odometry stamp jumped back from {self._last_stamp:.9f} s to {odom.stamp:.9f} "
                                     f"s (more than {self.config.time_reset_threshold:g} s): treated as a time "
                                     f"reset, the last stamp is forgotten")
            warn = "time_reset"
            self._last_failsafe_ns = None  # failsafe stamps follow the new clock
            self.reset_memory()
        self.counters.accepted += 1
        self._last_stamp = odom.stamp
        self._last_stamp_ns = stamp_ns
        self._failsafe_seq = 0
        self._last_good_time = now
        pose = (odom.position, odom.orientation, odom.angular, odom.linear)
        if self.mounting is not None:  # the vehicle's body frame -> the profile's, which the policy expects
            pose = self.mounting.odometry_to_profile(*pose)
        if self._first_pose is None:
            self._first_pose = (np.asarray(pose[0]), np.asarray(pose[1]))
        v = self._step_input(*pose)
        mode, hold = self.desired_mode(odom.stamp)
        if hold is None:
            tau = np.float32(odom.stamp - self.trajectory.start)
            out = np.asarray(self._track_step(self._packed.window(tau), tau, v), np.float64)
        else:
            out = np.asarray(self._hold_step(v, *hold), np.float64)
        su, smu, sf, sok = self._slices
        u, mu, f = out[su], out[smu], out[sf]
        ok = out[sok] > 0.5
        if self.has_memory:  # carried to the next step; a non-finite output starts it afresh
            rest = out[sok + 1:]
            if ok and np.isfinite(rest).all():
                self._input[14:] = rest  # float32 values held in float64: exact
                self._memory_fresh = False
            else:
                self.reset_memory()
        if not ok or not np.isfinite(out[:sok]).all():
            self.counters.non_finite_outputs += 1
            u, (mu, f) = self.failsafe.copy(), (a.copy() for a in self._failsafe_wrench)
        self.mode = mode
        self.counters.commands += 1
        u, mu, f = self._to_vehicle(np.clip(u, self.lower, self.upper), mu, f)
        return Command(odom.stamp, u, mu, f, mode, stamp_ns), warn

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

    def stale_in(self, now: float) -> float | None:
        """Seconds (caller's steady clock) until odometry goes stale (< 0: it is), None before any odometry; the
        one definition of staleness, for tick() and the node's watchdog."""
        if self._last_good_time is None:
            return None
        return self._last_good_time + self.config.stale_timeout - now

    def tick(self, now: float, stamp: float | None = None, stamp_ns: int | None = None) -> Command | None:
        """Periodic check (control rate): the failsafe command while odometry is stale, else None.

        now: the caller's steady clock [s] (staleness); stamp_ns (or stamp [s]): the caller's ROS clock for
        the command's stamp, default `now`. See failsafe_stamp_ns for the stamp actually used.
        """
        left = self.stale_in(now)
        if left is None or left >= 0:
            return None
        if self.mode != "failsafe":
            self.counters.failsafe_count += 1
        self.mode = "failsafe"
        self.reset_memory()  # after a failsafe the memory (integral, previous command) is stale
        self.counters.failsafe_commands += 1
        if stamp_ns is None:
            stamp_ns = int(round((now if stamp is None else stamp) * 1e9))
        ns = self.failsafe_stamp_ns(int(stamp_ns))
        u, mu, f = self._to_vehicle(self.failsafe.copy(), *(a.copy() for a in self._failsafe_wrench))
        return Command(ns * 1e-9, u, mu, f, "failsafe", ns)

    def failsafe_stamp_ns(self, clock_ns: int) -> int:
        """The stamp of the next failsafe command, given the caller's clock: never an odometry stamp it did
        not answer (README, "Commands carry the odometry stamp they answer").

        The clock, unless it has not advanced by stale_timeout past the last accepted odometry stamp or
        equals the last received odometry stamp (a frozen/stalled sim clock sits at the stamp of the odometry
        a lockstep sim waits on): then the last accepted stamp + k ns for the k-th failsafe since it.
        Strictly increasing across failsafe commands.
        """
        self._failsafe_seq += 1
        base = self._last_stamp_ns
        stale_ns = self.config.stale_timeout * 1e9
        if base is None or (clock_ns - base >= stale_ns and clock_ns != self._last_seen_ns):
            ns = clock_ns
        else:
            ns = base + self._failsafe_seq
        if self._last_failsafe_ns is not None and ns <= self._last_failsafe_ns:
            ns = self._last_failsafe_ns + 1
        self._last_failsafe_ns = ns
        return ns

    def within_limits(self, u) -> bool:
        """Whether a command (as published: the vehicle's rotor order) is finite and within the limits."""
        u = np.asarray(u, np.float64)
        if self.mounting is not None and u.shape == self.lower.shape:
            u = self.mounting.rotors_to_profile(u)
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
            "reference_infeasible": c.infeasible_references,
            "reference_limit_excess": "" if self.feasibility is None else f"{self.feasibility.excess:.4g}",
            "last_reference_error": self._last_reference_error,
            "time_resets": c.time_resets,
        }
        if self.controller.digest:  # which policy file flew (offline replay finds it by this)
            out["policy_digest"] = self.controller.digest
        if self.has_memory:
            out["memory_resets"] = c.memory_resets
            out["reference_outside_envelope"] = c.outside_envelope
        out.update({f"rejected.{k}": v for k, v in c.rejected.items()})
        # the input checks in force, so that an offline replay of the bag applies the same ones
        out.update({f"config.{k}": getattr(self.config, k) for k in REPLAYED_CONFIG + REPLAYED_OPTIONAL})
        return out


# --- building the tracker's controller from its configuration ------------------------------------


def policy_path(system_name: str, variant: str = "", policy: str = "") -> str:
    """The policy file the tracker loads: `policy`, or the shipped one for (system, variant); with neither, the
    system's deployed default (policies/<system>/deployed.json, else its full reduction)."""
    if policy:
        return policy
    return str(default_policy_path(system_name, get_variant(system_name, variant).name if variant else None))


def make_tracker_controller(system_name: str, controller: str = "policy", variant: str = "", policy: str = ""):
    """(system, Controller) from the tracker's parameters; raises ConfigError naming the problem.

    controller 'policy' loads `policy` (default: the shipped policies/<system>/<variant>.json; with no variant
    either, the system's deployed default, policies/<system>/deployed.json, else its full reduction) and checks it
    was trained for this system, profile and (when one is named) variant; any other name is an analytic baseline
    from controllers.py.
    """
    system = make_system(system_name)  # ConfigError for an unknown system
    if controller != "policy":
        if policy:
            raise ConfigError(f"parameter 'policy' is set but controller is '{controller}' (use controller:=policy)")
        try:  # lazy: inside the try, an ImportError becomes the ConfigError below
            from ..controllers import make_controller
        except ImportError as exc:
            raise ConfigError(f"analytic controllers are not available: {exc}") from None
        return system, make_controller(system, controller)

    want = get_variant(system_name, variant) if variant else None  # ConfigError for an unknown variant
    path = policy_path(system_name, variant, policy)
    loaded = load_policy(path, system)  # PolicyError: missing/corrupt/other system or profile
    if want is not None and loaded.variant.name != want.name:
        raise ConfigError(f"{loaded.path}: policy is for variant '{loaded.variant.name}', requested '{want.name}'")
    return system, loaded.controller(system)
