"""The fixture bags record the diagnostics the tracker writes now: fails when the format drifts.

Regenerate the fixtures with scripts/make_fixture_bags.sh when the tracker's diagnostics change on purpose.
"""

from pathlib import Path

import numpy as np
import pytest

from eqtrack_ros.bags.reader import open_bag

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "bags"
SYSTEMS = ("particle", "astrobee", "quadrotor")


def _fresh_values(system_name: str) -> dict:
    """The diagnostics key/values of a TrackerCore with the tracker's default controller (what
    scripts/make_fixture_bags.sh records: the deployed policy, with its digest and, robust, its memory keys) that
    has adopted a reference and answered odometry."""
    from eqtrack_ros.tracker.core import make_tracker_controller
    from eqtrack_ros.ros.tracker import diagnostic_values
    from eqtrack_ros.references.planned import planned_trajectory
    from eqtrack_ros.tracker.core import RuntimeConfig, TrackerCore
    from eqtrack_ros.tracker.inputs import Odometry

    system, controller = make_tracker_controller(system_name)
    core = TrackerCore(system, controller, RuntimeConfig())
    traj = planned_trajectory(system, seed=0, duration=2.0, start=0.0)
    assert core.set_reference(traj)[0]
    cmd, _ = core.on_odometry(Odometry(stamp=0.0, position=traj.positions[0], orientation=traj.orientations[0],
                                       angular=np.zeros(3), linear=np.zeros(3), frame_id="world",
                                       child_frame_id="base_link", stamp_ns=0), now=0.0)
    assert cmd is not None
    return diagnostic_values(core, [0.1], adopt_ms=1.0, adopt_ms_max=1.0, command_subscribers=2)


@pytest.mark.parametrize("system", SYSTEMS)
def test_fixture_diagnostics_match_what_the_tracker_writes(system):
    from eqtrack_ros.ros.tracker import status_name

    bag = open_bag(FIXTURES / system)
    topics = {t.name: t.msgtype for t in bag.topics}
    assert topics.get("/diagnostics") == "diagnostic_msgs/msg/DiagnosticArray", (
        f"{bag.path}: no absolute /diagnostics (topics: {sorted(topics)}); regenerate: scripts/make_fixture_bags.sh")
    statuses = [st for m in bag.messages(["/diagnostics"]) for st in bag.deserialize(m.data, m.msgtype).status]
    trackers = [st for st in statuses if st.name.endswith(": eqtrack tracker")]
    assert trackers, f"{bag.path}: no tracker status on /diagnostics"
    fresh = _fresh_values(system)
    for st in trackers:
        assert st.name == status_name("/tracker"), (st.name, "regenerate: scripts/make_fixture_bags.sh")
        assert st.hardware_id == system
        recorded = [kv.key for kv in st.values]
        assert recorded == list(fresh), (
            f"{bag.path}: recorded diagnostics keys differ from what the tracker writes now "
            f"(missing {sorted(set(fresh) - set(recorded))}, extra {sorted(set(recorded) - set(fresh))}); "
            "regenerate: scripts/make_fixture_bags.sh")
