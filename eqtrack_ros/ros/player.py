"""`replay`: play a rosbag2-MCAP bag into ROS with its recorded timing (ros2 bag play is not needed).

    replay BAG [--topics T ...] [--rate R] [--start-offset S] [--clock [HZ]] [--loop] [--wait-for T ...]
The recorded serialized (CDR) messages are republished as they are, byte for byte, on their recorded
topic names with the recorded QoS durability (a latched `reference` stays transient-local). Message k
goes out at (t_k - t_first) / R wall seconds after playback starts. `--clock` publishes /clock with the
bag's log time (before every message and at HZ between them) so nodes with use_sim_time follow the
bag; the recorded /clock is then not replayed. A latched message is acknowledged by its subscribers
before playback goes on (a tracker has its reference before the odometry that needs it). With `--start-offset S`, messages logged in the first S
s are skipped, except the last message of each latched topic before S, published first (what a node
subscribing late would have received). Topics whose types are not installed are skipped with a warning.
Exit codes: 0 played, 2 the bag cannot be read (the message names the file and the problem).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

from ..bags.reader import BagError, open_bag
from ..interface import CLOCK
from .recorder import get_message
from .process import interrupt_exits_0, interrupted_by_signal_is_done, low_timer_slack

CLOCK_TOPIC = CLOCK[0]


def build_parser():
    ap = argparse.ArgumentParser(prog="replay", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", help="bag directory (metadata.yaml + .mcap) or .mcap file")
    ap.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                    help="play only these topics (absolute or relative names; default: all)")
    ap.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    ap.add_argument("--start-offset", type=float, default=0.0, metavar="S", help="skip the first S s of the bag")
    ap.add_argument("--clock", type=float, nargs="?", const=100.0, default=None, metavar="HZ",
                    help="publish /clock from the bag's log time (default 100 Hz between messages)")
    ap.add_argument("--loop", action="store_true", help="play again from the start until interrupted")
    ap.add_argument("--wait-for", nargs="+", default=[], metavar="TOPIC",
                    help="before playing, wait until these topics have a subscriber (see --wait-timeout)")
    ap.add_argument("--wait-timeout", type=float, default=30.0, help="s to wait for --wait-for (default 30)")
    ap.add_argument("--delay", type=float, default=0.2, help="s between creating publishers and playing")
    ap.add_argument("--recover", action="store_true", help="also read a truncated MCAP file up to the cut")
    return ap


def resolve_types(topics):
    """({topic: message class} for installed types, [(topic, msgtype, reason)] for the others)."""
    known, skipped = {}, []
    for t in topics:
        try:
            known[t.name] = get_message(t.msgtype)
        except (ImportError, AttributeError, ValueError) as exc:
            skipped.append((t.name, t.msgtype, f"{type(exc).__name__}: {exc}"))
    return known, skipped


def select_topics(bag, wanted, clock: bool):
    """The bag's topics to play: `wanted` (names with or without the leading '/'), minus /clock with --clock."""
    names = {t.name for t in bag.topics}
    if wanted:
        norm = ["/" + w.lstrip("/") for w in wanted]
        missing = [w for w in norm if w not in names]
        if missing:
            raise BagError(f"{bag.path}: no topic {', '.join(missing)} in the bag; it holds: "
                           f"{', '.join(sorted(names))}")
        topics = [t for t in bag.topics if t.name in norm]
    else:
        topics = list(bag.topics)
    return [t for t in topics if not (clock and t.name == CLOCK_TOPIC)]


def schedule(messages, start_offset: float, latched: set[str]):
    """Messages to play, in order: latched topics' last message before the offset, then the rest."""
    messages = list(messages)
    if not messages:
        return []
    t0 = messages[0].log_time_ns + int(round(start_offset * 1e9))
    before = {m.topic: m for m in messages if m.log_time_ns < t0 and m.topic in latched}
    return [replace(m, log_time_ns=t0) for m in before.values()] + [m for m in messages if m.log_time_ns >= t0]


def make_player(bag, topics, clock_hz):
    """A node with one publisher per playable topic (and /clock); warns about skipped types."""
    # lazy: keeps this module importable without ROS
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    class Player(Node):
        def __init__(self):
            super().__init__("replay")
            known, skipped = resolve_types(topics)
            for name, msgtype, reason in skipped:
                self.get_logger().warning(f"skipping {name}: type {msgtype} is not installed ({reason})")
            self.pubs = {}
            for t in topics:
                if t.name not in known:
                    continue
                qos = QoSProfile(depth=1 if t.latched else 100, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL if t.latched else DurabilityPolicy.VOLATILE)
                self.pubs[t.name] = self.create_publisher(known[t.name], t.name, qos)
            self.skipped = skipped
            self.latched = {t.name for t in topics if t.latched}
            self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, 10) if clock_hz else None
            self.clock_msg = Clock
            self.published = 0

        def publish_clock(self, ns: int):
            if self.clock_pub is not None:
                msg = self.clock_msg()
                msg.clock.sec, msg.clock.nanosec = int(ns // 1_000_000_000), int(ns % 1_000_000_000)
                self.clock_pub.publish(msg)

    return Player()


def play(node, plan, rate: float, clock_hz) -> int:
    """Publish the plan with its recorded timing scaled by `rate`; returns messages published."""
    if not plan:
        return 0
    t_first = plan[0].log_time_ns
    wall0 = time.monotonic()
    period = 1.0 / clock_hz if clock_hz else None
    n, clock = 0, t_first
    for m in plan:
        pub = node.pubs.get(m.topic)
        if pub is None:
            continue
        due = wall0 + (m.log_time_ns - t_first) * 1e-9 / rate
        while True:
            now = time.monotonic()
            if now >= due:
                break
            time.sleep(due - now if period is None else min(due - now, period))
            now = time.monotonic()
            if period is not None and now < due:  # bag time now, between the last message's and this one's
                clock = min(max(clock, t_first + int((now - wall0) * rate * 1e9)), m.log_time_ns)
                node.publish_clock(clock)
        clock = m.log_time_ns
        node.publish_clock(clock)
        pub.publish(m.data)  # serialized bytes: rclpy publishes them raw, unchanged
        n += 1
        if m.topic in node.latched:  # state-like (a reference): hand it over before what depends on it
            pub.wait_for_all_acked(_duration(1.0))
    return n


def _duration(seconds: float):
    # lazy: keeps this module importable without ROS
    from rclpy.duration import Duration

    return Duration(nanoseconds=int(seconds * 1e9))


def wait_for_subscribers(node, topics, timeout: float) -> list[str]:
    """Topics (of `topics`) still without a subscriber after `timeout` s."""
    names = ["/" + t.lstrip("/") for t in topics]
    deadline = time.monotonic() + timeout
    while True:
        missing = [t for t in names if t not in node.pubs or node.pubs[t].get_subscription_count() == 0]
        if not missing or time.monotonic() > deadline:
            return missing
        time.sleep(0.05)


@interrupt_exits_0
def main(argv=None) -> int:
    # lazy: keeps this module importable without ROS
    import rclpy

    argv = sys.argv if argv is None else ["replay", *argv]
    args = build_parser().parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    if not args.rate > 0:
        print(f"replay: error: --rate must be > 0, got {args.rate}", file=sys.stderr)
        return 2
    try:
        bag = open_bag(args.bag, recover=args.recover)
        topics = select_topics(bag, args.topics, args.clock is not None)
        plan = schedule(bag.messages([t.name for t in topics]), args.start_offset,
                        {t.name for t in topics if t.latched})
    except BagError as exc:
        print(f"replay: error: {exc}", file=sys.stderr)
        return 2
    if bag.warning:
        print(f"replay: warning: {bag.warning}", file=sys.stderr)
    try:
        low_timer_slack()  # its timed sleeps pace the messages: end them on time (README, process settings)
    except ValueError as exc:
        print(f"replay: error: {exc}", file=sys.stderr)
        return 2
    rclpy.init(args=argv)
    node = None
    try:
        with interrupted_by_signal_is_done():  # SIGINT mid-publish: exit 0
            node = make_player(bag, topics, args.clock)
            missing = wait_for_subscribers(node, args.wait_for, args.wait_timeout) if args.wait_for else []
            if missing:
                node.get_logger().warning(f"no subscriber on {', '.join(missing)} after {args.wait_timeout} s; "
                                          "playing anyway")
            time.sleep(max(args.delay, 0.0))
            while rclpy.ok():
                n = play(node, plan, args.rate, args.clock)
                node.get_logger().info(f"played {n} messages from {bag.path}")
                if not args.loop:
                    break
            for pub in node.pubs.values():  # hand the last reliable samples over before the node goes
                pub.wait_for_all_acked(_duration(2.0))
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
