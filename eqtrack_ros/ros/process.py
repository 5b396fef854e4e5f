"""ROS process plumbing: run_nodes, executors, the compile cache, timer slack, start-up errors (rclpy imported lazily)."""

import contextlib
import ctypes
import importlib.abc
import importlib.util
import os
import faulthandler
import functools
import signal
import sys
import warnings


def enable_compile_cache():
    """Persist XLA compilations across node start-ups (each node jits its control step / dynamics).

    Directory: $EQTRACK_JAX_CACHE, default ~/.cache/eqtrack_ros/jax; set EQTRACK_JAX_CACHE= (empty) to
    disable. Only the node executables call this; importing the package changes no jax setting.
    """
    path = os.environ.get("EQTRACK_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "eqtrack_ros", "jax"))
    if not path:
        return
    # lazy: jax takes seconds to import; only this path needs it
    import jax

    try:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    except Exception:  # an older/newer jax without these options: just compile
        pass


def synchronous_dispatch():
    """Run each jitted call to completion in the calling thread (jax_cpu_enable_async_dispatch off).

    A node makes one small jitted call per message (the tracker's control step, the sim's integration) and
    needs its result at once. With asynchronous CPU dispatch every such call hands the work to another
    thread and waits for it: the in-process control step took 0.26 ms at p50 that way and 0.10 ms
    synchronously (quadrotor policy; BENCHMARKS.md, ROS runtime). Only the node executables call this.
    The option is read when jax creates its CPU client, so it must be set before anything starts jax: no
    module of the package makes a jax array at import (test_ros_executor checks the node modules). Returns
    False, with a warning, when a backend was already running (the option would not take effect).
    """
    # lazy: jax takes seconds to import; only this path needs it
    import jax
    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized():
        warnings.warn("jax was started before synchronous_dispatch(): its CPU dispatch stays asynchronous",
                      RuntimeWarning, stacklevel=2)
        return False
    try:
        jax.config.update("jax_cpu_enable_async_dispatch", False)
    except Exception:  # a jax without this option: dispatch stays as it is
        return False
    return True


class _AfterImport(importlib.abc.MetaPathFinder):
    """An import hook: runs `then()` right after the process's first `import <name>` has executed the package's
    __init__ (whoever imports it, wherever), then leaves sys.meta_path; the module keeps its own loader."""

    def __init__(self, name: str, then):
        self.name, self.then, self._finding = name, then, False

    def find_spec(self, fullname, path=None, target=None):
        if fullname != self.name or self._finding:
            return None
        self._finding = True  # the real finders, not this one, find the real spec
        try:
            spec = importlib.util.find_spec(fullname)
        finally:
            self._finding = False
        if spec is not None and spec.loader is not None:
            spec.loader = _LoaderThen(spec.loader, self)
        return spec


class _LoaderThen(importlib.abc.Loader):
    def __init__(self, loader, hook: _AfterImport):
        self.loader, self.hook = loader, hook

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module):
        module.__spec__.loader = module.__loader__ = self.loader
        self.loader.exec_module(module)
        if self.hook in sys.meta_path:
            sys.meta_path.remove(self.hook)
        self.hook.then()


def node_jax_settings() -> None:
    """The jax settings of a node that computes with jax (run_nodes: enable_compile_cache, synchronous_dispatch),
    applied the moment jax is first imported rather than now (now if it already is).

    Importing jax costs about 1 s of CPU (more on a loaded machine): a node refusing its configuration (an unknown
    system, a value out of range) exits without it, in a fraction of a second, and a node that starts imports jax
    when it builds its robot model, as before. Both settings must be made before jax starts its CPU backend, which
    importing jax does not do (test_ros_executor checks that no node module makes a jax array at import).
    """
    def apply():
        enable_compile_cache()
        synchronous_dispatch()

    if "jax" in sys.modules:
        apply()
    elif not any(isinstance(f, _AfterImport) and f.name == "jax" for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterImport("jax", apply))


def low_timer_slack():
    """Set this thread's Linux timer slack to $EQTRACK_TIMER_SLACK_NS (default 1 ns); threads started later inherit it.

    The kernel lets a timed wait of an ordinary thread end up to its timer slack late (50 µs by default), and
    every rcl_wait with a timeout is such a wait: measured here (2-core VM), an empty rcl_wait(0) took 92 µs
    with the default slack and 25 µs with 1 ns (BENCHMARKS.md, ROS runtime). Called by run_nodes before
    rclpy.init, so the DDS threads inherit it too. `EQTRACK_TIMER_SLACK_NS=` (empty) keeps the kernel's
    default. Returns the slack set, or None where nothing was changed (not Linux, prctl refused).
    """
    ns = timer_slack_ns()
    if ns is None or not sys.platform.startswith("linux"):
        return None
    PR_SET_TIMERSLACK = 29
    try:
        ok = ctypes.CDLL(None, use_errno=True).prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return None
    return ns if ok else None


EXECUTORS = ("lean", "single")


def make_executor(context=None, default: str = "lean"):
    """The executor a node executable spins: $EQTRACK_EXECUTOR, `lean` or `single`; unset: `default` (the
    tracker's is `single`, rclpy's own: docs/reliability.md; `closed_loop` runs its lockstep children `lean`).

    `lean` is executor.LeanExecutor (one thread, a reused wait set, callbacks called in place); `single` is
    rclpy's SingleThreadedExecutor. Lockstep flights, where every message wakes three processes, ran
    1.3-1.6x faster with `lean` (quadrotor 6-7x -> 10x real time; BENCHMARKS.md, ROS runtime).
    rclpy's EventsExecutor (rclpy.experimental, Jazzy 7.1.6) was measured too: idle it keeps about 28 % of a
    core busy per process, and a lockstep closed_loop flight with it hung (all nodes spinning, no step
    advancing), so it is not offered.
    """
    # lazy: rclpy only once a node starts (ROS-free callers, --help)
    import rclpy.executors

    if executor_kind(default) == "lean":
        # lazy: rclpy only once a node starts (ROS-free callers, --help)
        from .executor import LeanExecutor

        return LeanExecutor(context=context)
    return rclpy.executors.SingleThreadedExecutor(context=context)


def timer_slack_ns():
    """$EQTRACK_TIMER_SLACK_NS (default 1) as an int, None when empty (keep the kernel's); ValueError if bad."""
    value = os.environ.get("EQTRACK_TIMER_SLACK_NS", "1")
    if not value:
        return None
    if not (value.isdigit() and int(value) >= 1):
        raise ValueError(f"EQTRACK_TIMER_SLACK_NS must be an integer >= 1 (ns), got {value!r}")
    return int(value)


def process_settings() -> dict:
    """The node executables' settings from the environment, checked (ValueError): executor, timer slack."""
    return {"executor": executor_kind(), "timer_slack_ns": timer_slack_ns()}


FLIGHT_DISCOVERY_PROFILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fastdds_discovery.xml")
_PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def dds_profile(env: dict) -> str | None:
    """The Fast DDS profile file `env` names (FASTRTPS_/FASTDDS_DEFAULT_PROFILES_FILE), or None."""
    return next((env[name] for name in _PROFILE_VARIABLES if env.get(name)), None)


def flight_discovery_env(env: dict) -> dict:
    """`env` with Fast DDS's default profile set to FLIGHT_DISCOVERY_PROFILE (a participant announced every 0.25 s
    instead of 3 s), for the processes closed_loop starts together; unchanged when `env` names a Fast DDS profile
    file of its own or another RMW. Without it a flight's recorder, up seconds before the nodes that import jax,
    was unknown to them until its next announcement: each flight waited 1.8-2.0 s (docs/startup.md)."""
    if dds_profile(env) is not None:
        return dict(env)
    if env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") not in ("", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp"):
        return dict(env)
    return {**env, "FASTRTPS_DEFAULT_PROFILES_FILE": FLIGHT_DISCOVERY_PROFILE}


def executor_kind(default: str = "lean") -> str:
    """$EQTRACK_EXECUTOR (unset: `default`), checked: ValueError naming the choices."""
    kind = os.environ.get("EQTRACK_EXECUTOR") or default
    if kind not in EXECUTORS:
        raise ValueError(f"EQTRACK_EXECUTOR must be one of {', '.join(EXECUTORS)}, got {kind!r}")
    return kind


@contextlib.contextmanager
def interrupted_by_signal_is_done():
    """Ends the block quietly when SIGINT/SIGTERM ended it, re-raises everything else.

    rclpy's signal handler shuts the context down while the process may be in any rclpy call (an executor
    spin, a publish): that call then raises ExternalShutdownException or an rclpy error saying the context is
    invalid. With the context gone, either is the interruption, not a failure. The KeyboardInterrupt that
    Python raises for SIGINT can land anywhere, this block's own exit included, so it is left to the process's
    main() (interrupt_exits_0), the one place that ends it.
    """
    # lazy: rclpy only once a node starts (ROS-free callers, --help)
    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:
        yield
    except ExternalShutdownException:
        pass
    except Exception:
        if rclpy.ok():
            raise


def interrupt_exits_0(main):
    """Decorates a process's main(): a KeyboardInterrupt that escapes it returns 0 (the signal ended it).

    On SIGINT rclpy's C handler shuts the context down at once, so the call in progress (a publish) raises
    "context is invalid" (interrupted_by_signal_is_done ends the block on that), and Python's own handler raises
    KeyboardInterrupt only at the next bytecode, which can be anywhere, the first one of that block's __exit__
    included. So no block inside main() can be sure to catch it; it leaves main() through its `finally` clauses
    (node destroyed, rclpy shut down) and this returns 0.
    """
    @functools.wraps(main)
    def wrapped(*args, **kwargs):
        try:
            return main(*args, **kwargs)
        except KeyboardInterrupt:
            return 0

    return wrapped


def ros_arguments_error(exc) -> str:
    """rcl's message for arguments it could not parse, without the C source locations it appends."""
    text = str(exc).replace("failed to initialize rcl: ", "")
    return text.split(", at /")[0].strip()


def parameters_help(prog: str, parameters) -> str:
    """`prog --help`: usage and the node's parameter table (params.help_text)."""
    # lazy: params imports rcl_interfaces, which only --help needs here
    from .params import help_text

    return help_text(prog, parameters)


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(sig=None):
    """A subprocess.Popen preexec_fn: the child gets `sig` (default SIGKILL) when its parent dies, whatever
    the parent was doing (also SIGKILL): Linux prctl(PR_SET_PDEATHSIG), set in the child between fork and
    exec, before any code of the child runs. None where the platform has no such call (not Linux).

    The kernel sends the signal when the *thread* that forked the child exits, not the process: call Popen
    from the main thread (closed_loop does). A parent that died between fork and prctl is caught by comparing
    the parent pid afterwards. libc is loaded here, before the fork, so the child only makes two system calls.
    """
    if not sys.platform.startswith("linux"):
        return None
    sig = signal.SIGKILL if sig is None else sig
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def preexec():
        prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:  # the parent died before prctl took effect
            os.kill(os.getpid(), sig)

    return preexec


_BUILDS: list[list] = []  # the node lists of the builds in progress, innermost last (see recording_nodes)


@contextlib.contextmanager
def recording_nodes():
    """Collects, in construction order, every Registered node created inside the block (run_nodes wraps build()
    in it, so a failed start can destroy the nodes it had created; the tracker's bag recorder is one of them)."""
    nodes: list = []
    _BUILDS.append(nodes)
    try:
        yield nodes
    finally:  # by identity: lists of equal content compare equal
        del _BUILDS[next(i for i, b in enumerate(_BUILDS) if b is nodes)]


class Registered:
    """Mixin for the package's rclpy Node classes (`class TrackerNode(Registered, Node)`): the node records itself
    in the build in progress (recording_nodes) before rclpy creates it, so a constructor that fails half-way
    still hands it to the start-up error teardown. Outside a build it records nothing."""

    def __init__(self, *args, **kwargs):
        if _BUILDS:
            _BUILDS[-1].append(self)
        super().__init__(*args, **kwargs)


STARTUP_EXIT_GRACE_S = 10.0  # the most a failed start may spend destroying its nodes and shutting rclpy down


def _exit_after_startup_error(built):
    """Destroy the nodes the failed build had created (`built`, in construction order; the last first), shut
    rclpy down, and end the process with code 2.

    Tearing the fresh DDS participant down can spin forever: a fresh-clone CI run had a tracker, started with 21
    others, print its error and then spin at 100 % CPU for over 45 minutes (gdb: rcl_node_fini ->
    rmw_fastrtps_shared_cpp::destroy_participant -> Fast DDS DomainParticipant::set_listener), reached when the
    exception holding the half-built node was freed. So the teardown runs under faulthandler's watchdog (a C
    thread: it needs no GIL, which the spinning call holds): after STARTUP_EXIT_GRACE_S it prints every thread's
    stack and ends the process with code 1. Skipping the teardown (os._exit at once) is not the answer: each such
    exit left its Fast DDS shared-memory segments in /dev/shm (measured: 340 files, ≈ 55 MB after 88 such
    starts). Nothing of a failed start needs finalising (no start-up error can follow an opened bag), so after
    the teardown the process ends with os._exit(2)."""
    # lazy: rclpy only once a node starts (ROS-free callers, --help)
    import rclpy

    faulthandler.dump_traceback_later(STARTUP_EXIT_GRACE_S, exit=True)
    try:
        for node in reversed(built):
            try:
                node.destroy_node()
            except Exception:  # half-built: whatever cannot be destroyed goes with the shutdown
                pass
        if rclpy.ok():
            rclpy.shutdown()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # a closed pipe: nothing more can be said there
                pass
        os._exit(2)


@interrupt_exits_0
def run_nodes(prog: str, build, args=None, *, until=None, finish=None, startup_errors=(Exception,),
              parameters=None, executor: str = "lean",
              uses_jax: bool = True) -> int:
    """The main() of every node executable: init, build, spin, and always finalise and shut down.

    build() -> a node or a list of nodes (the first is the main one); an exception of `startup_errors`
    while building is bad configuration: `prog: error: ...` on stderr, the Registered nodes it had created
    (recording_nodes) destroyed, rclpy
    shut down, and the process exits with code 2 at once (os._exit: nothing is running that interpreter exit
    would finalise, and DDS teardown there is where processes are known to hang). Spins them on
    make_executor(default=executor) until SIGINT/SIGTERM (exit 0: interrupted_by_signal_is_done, interrupt_exits_0), or until the future
    `until(main_node)` completes. finish(nodes) runs before the nodes are destroyed (close a bag, write
    statistics), on every exit path. With `parameters` (the node's table), `-h`/`--help` before any
    `--ros-args` prints parameters_help and exits 0 without starting ROS. A bad $EQTRACK_EXECUTOR or
    $EQTRACK_TIMER_SLACK_NS exits with code 2 before ROS starts, and so do ROS arguments rcl cannot parse
    (a missing or malformed --params-file, a -p rule without :=). With `uses_jax` (default) the persistent
    compile cache and synchronous dispatch are set up the moment the node first imports jax (node_jax_settings:
    a configuration refused before that exits without importing it); a node that computes nothing with jax
    (the recorder) passes False and never imports it (importing jax alone costs about 1 s of CPU; docs/startup.md).
    """
    # lazy: rclpy only once a node starts (ROS-free callers, --help)
    import rclpy

    if hasattr(signal, "SIGUSR1"):  # `kill -USR1 PID` prints every thread's Python stack (a hung node's)
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    argv = list(sys.argv if args is None else args)
    own = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if parameters is not None and ("-h" in own or "--help" in own):
        print(parameters_help(prog, parameters))
        return 0
    try:  # the process settings from the environment, checked before ROS starts
        process_settings()
        low_timer_slack()
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    if uses_jax:  # applied when jax is first imported: a configuration refused before that never imports it
        node_jax_settings()
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rclpy's RCLError: a params file that cannot be read, a malformed -p rule
        print(f"{prog}: error: bad ROS arguments: {ros_arguments_error(exc)}", file=sys.stderr)
        return 2
    nodes = []
    try:
        with recording_nodes() as created:
            try:
                built = build()
            except startup_errors as exc:
                print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
                _exit_after_startup_error(created)
        nodes = list(built) if isinstance(built, (list, tuple)) else [built]
        executor = make_executor(default=executor)
        for node in nodes:
            executor.add_node(node)
        with interrupted_by_signal_is_done():
            if until is not None:
                executor.spin_until_future_complete(until(nodes[0]))
            else:
                executor.spin()
    finally:
        try:
            if finish is not None and nodes:
                finish(nodes)
        finally:
            for node in reversed(nodes):
                node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
    return 0


def qos_profile(qos):
    """interface.Qos -> rclpy QoSProfile (keep-last `depth`)."""
    # lazy: rclpy only once a node starts (ROS-free callers, --help)
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=qos.depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT if qos.reliability == "best_effort"
                      else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if qos.latched else DurabilityPolicy.VOLATILE)
