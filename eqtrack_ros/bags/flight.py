"""One vehicle's recorded flight from a bag: `load_flight`, `RecordedFlight`, `read_flight`."""

from __future__ import annotations

from dataclasses import dataclass, field


from ..interface import DIAGNOSTICS, ODOM, REFERENCE, ROTORS, WRENCH
from . import messages
from .reader import Bag, BagError, open_bag
from ..registry import takes_actuator_commands

TYPES = dict((ODOM, REFERENCE, WRENCH, ROTORS, ("diagnostics", DIAGNOSTICS[1])))  # flight topic (relative) -> type
# the tracker publishes on absolute /diagnostics (status name '<ns>/tracker: ...'); bags recorded before that hold
# '<ns>/diagnostics': both are read
ODOM_TYPE = TYPES["odom"]
WRENCH_CHANNELS = ("torque_x", "torque_y", "torque_z", "force_x", "force_y", "force_z")


@dataclass
class RecordedFlight:
    """One vehicle's flight as the bag holds it (runtime conventions); each `*_log_ns` list holds the recorder
    log times (ns) of the messages in the list before it. Read by `load_flight` (also `read_flight`)."""

    bag: Bag
    namespace: str
    system_name: str  # '' when a lenient read could not tell
    controller_name: str  # from the tracker's diagnostics ('' when none were recorded)
    policy_digest: str = ""  # the flown policy's weights digest (Policy.digest), from the diagnostics; '' if none
    odometry: list = field(default_factory=list)  # tracker.inputs.Odometry
    odometry_log_ns: list = field(default_factory=list)
    references: list = field(default_factory=list)  # tracker.inputs.ReferenceTrajectory, in the order received
    reference_log_ns: list = field(default_factory=list)
    wrench_stamps_ns: list = field(default_factory=list)  # the odometry stamp each cmd_wrench answers
    wrench_torque: list = field(default_factory=list)  # (3,) body torque per cmd_wrench
    wrench_force: list = field(default_factory=list)  # (3,) body force per cmd_wrench
    wrench_log_ns: list = field(default_factory=list)
    rotors: list = field(default_factory=list)  # (4,) thrusts per cmd_rotor_thrusts (quadrotor)
    rotor_log_ns: list = field(default_factory=list)
    diagnostics: list = field(default_factory=list)  # dict of key/values per status
    counts: dict = field(default_factory=dict)  # messages per topic, every topic of the bag (Bag.topics)

    @property
    def reference(self):
        """The last reference received (what the tracker flew at the end), or None."""
        return self.references[-1] if self.references else None


def find_namespace(bag: Bag, namespace: str | None) -> str:
    """The vehicle namespace ('' or '/ns') whose `odom` the bag holds; BagError when none or ambiguous."""
    if namespace is not None:
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        if bag.topic(f"{ns}/odom") is None:
            raise BagError(f"{bag.path}: no '{ns}/odom' topic in the bag; it holds: {_listing(bag)}")
        return ns
    found = [t.name[: -len("/odom")] for t in bag.topics if t.name.endswith("/odom") and t.msgtype == ODOM_TYPE]
    if not found:
        raise BagError(f"{bag.path}: no odometry topic (…/odom, {ODOM_TYPE}) in the bag; it holds: {_listing(bag)}")
    if len(found) > 1:
        raise BagError(f"{bag.path}: several vehicles ({', '.join(n or '/' for n in found)}); choose one with --namespace")
    return found[0]


def _listing(bag: Bag) -> str:
    return ", ".join(f"{t.name} ({t.msgtype}, {t.count})" for t in bag.topics) or "no topics"


def load_flight(bag: Bag, namespace: str | None = None, system_name: str = "", strict: bool = True) -> RecordedFlight:
    """Read one vehicle's odometry, reference, commands and diagnostics from an opened bag.

    `namespace` None finds the one vehicle whose `odom` the bag holds. `strict` (replay) raises BagError
    naming what is missing: odom, reference or cmd_wrench without messages, no system named by `system_name`
    or the tracker's diagnostics, a quadrotor flight without rotor thrusts. `strict=False` (tests, closed_loop's
    summary) reads whatever is there."""
    if strict or namespace is None:
        ns = find_namespace(bag, namespace)
    else:
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    names = {f"{ns}/{k}": k for k in TYPES}
    names[DIAGNOSTICS[0]] = "diagnostics"
    for key in ("odom", "reference", "cmd_wrench") if strict else ():
        t = bag.topic(f"{ns}/{key}")
        if t is None or t.msgtype != TYPES[key]:
            got = "missing" if t is None else f"of type {t.msgtype}"
            raise BagError(f"{bag.path}: needed topic '{ns}/{key}' ({TYPES[key]}) is {got}; the bag holds: "
                           f"{_listing(bag)}")
    flight = RecordedFlight(bag=bag, namespace=ns, system_name=system_name, controller_name="",
                            counts={t.name: t.count for t in bag.topics})
    hardware = set()
    index: dict[str, int] = {}  # per-topic message index, for naming an undecodable message
    for m in bag.messages(list(names)):
        key = names[m.topic]
        if m.msgtype != TYPES[key]:
            continue
        index[m.topic] = index.get(m.topic, -1) + 1
        msg = bag.decode(m, index[m.topic])  # None: undecodable, skipped under --recover (bag.undecodable)
        if msg is None:
            continue
        if key == "odom":
            flight.odometry.append(messages.odometry_from_msg(msg))
            flight.odometry_log_ns.append(m.log_time_ns)
        elif key == "reference":
            flight.references.append(messages.reference_from_msg(msg))
            flight.reference_log_ns.append(m.log_time_ns)
        elif key == "cmd_wrench":
            stamp, torque, force = messages.wrench_from_msg(msg)
            flight.wrench_stamps_ns.append(stamp)
            flight.wrench_torque.append(torque)
            flight.wrench_force.append(force)
            flight.wrench_log_ns.append(m.log_time_ns)
        elif key == "cmd_rotor_thrusts":
            flight.rotors.append(messages.rotors_from_msg(msg))
            flight.rotor_log_ns.append(m.log_time_ns)
        else:
            for st in msg.status:
                node, _, what = st.name.partition(": ")
                if m.topic == DIAGNOSTICS[0] and node.startswith("/") and (
                        what != "eqtrack tracker" or node.rsplit("/", 1)[0] != ns):
                    continue  # another vehicle's tracker, or another node's status (older bags: no leading slash)
                values = {kv.key: kv.value for kv in st.values}
                flight.diagnostics.append(values)
                if st.hardware_id:
                    hardware.add(st.hardware_id)
                flight.controller_name = values.get("controller", flight.controller_name)
                flight.policy_digest = values.get("policy_digest", flight.policy_digest)
    if not flight.system_name and len(hardware) == 1:
        flight.system_name = hardware.pop()
    if not strict:
        return flight
    for key, rows in (("odom", flight.odometry), ("reference", flight.references),
                      ("cmd_wrench", flight.wrench_stamps_ns)):
        if not rows:
            raise BagError(f"{bag.path}: needed topic '{ns}/{key}' holds no messages")
    if not flight.system_name:
        raise BagError(f"{bag.path}: cannot tell which system flew (tracker diagnostics name "
                       f"{sorted(hardware) or 'none'}); pass --system")
    if takes_actuator_commands(flight.system_name) and not flight.rotors:
        raise BagError(f"{bag.path}: needed topic '{ns}/cmd_rotor_thrusts' ({flight.system_name} actuator commands) "
                       f"holds no messages")
    return flight


def read_flight(path, namespace: str = ""):
    """A flight from a bag written by the recorder (topics under `namespace`), read leniently: whatever is
    there (replay.RecordedFlight; `replay.load_flight` is the one reader, strict for offline replay)."""

    return load_flight(open_bag(path), namespace, strict=False)
