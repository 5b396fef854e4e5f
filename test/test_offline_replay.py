"""`eqtrack replay --offline --recover` on a bag with one corrupt CDR payload: the message is skipped, counted
and named (topic, index, log time) in the report and its JSON; without --recover it is an error naming it
(issue 16 §2)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from eqtrack_ros.bags.reader import BagError, open_bag
from eqtrack_ros.bags.writer import BagWriter
from eqtrack_ros.cli import main as eqtrack

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "bags" / "particle"
BAD_INDEX = 40  # the odometry message whose payload is cut


def corrupt_copy(tmp_path: Path) -> tuple[Path, int]:
    """The particle fixture bag rewritten message by message, odom message BAD_INDEX cut to 12 bytes (rosbags:
    SerdeError, buffer smaller than requested). Returns (bag, log time of the cut message)."""
    src = open_bag(FIXTURE)
    out = tmp_path / "corrupt"
    w = BagWriter(out)
    for t in src.topics:
        w.add_topic(t.name, t.msgtype, t.latched)
    n, bad_time = 0, None
    for m in src.messages():
        data = m.data
        if m.topic == "/odom":
            if n == BAD_INDEX:
                data, bad_time = data[:12], m.log_time_ns
            n += 1
        w.write(m.topic, m.log_time_ns, data)
    w.close()
    assert bad_time is not None
    return out, bad_time


def test_without_recover_the_bag_is_an_error_naming_the_message(tmp_path, capsys):
    bag, _ = corrupt_copy(tmp_path)
    assert eqtrack(["replay", "--offline", str(bag)]) == 2
    err = capsys.readouterr().err
    assert f"cannot decode /odom message {BAD_INDEX}" in err and "--recover" in err and "Traceback" not in err


def test_recover_skips_counts_and_names_the_undecodable_message(tmp_path, capsys):
    bag, bad_time = corrupt_copy(tmp_path)
    out = tmp_path / "r.json"
    assert eqtrack(["replay", "--offline", "--recover", str(bag), "--json", str(out)]) == 0
    captured = capsys.readouterr()
    report = json.loads(out.read_text())
    assert report["undecodable"]["count"] == 1
    (u,) = report["undecodable"]["messages"]
    assert (u["topic"], u["index"], u["log_time_ns"]) == ("/odom", BAD_INDEX, bad_time)
    assert "SerdeError" in u["error"] or "buffer" in u["error"]
    assert "undecodable messages skipped: 1" in captured.out and f"/odom message {BAD_INDEX}" in captured.out
    assert f"skipped 1 undecodable messages: /odom[{BAD_INDEX}]" in captured.err
    # the rest of the flight was replayed: one odometry fewer than recorded
    recorded = open_bag(FIXTURE).topic("/odom").count
    assert report["commands"]["odometry"] == recorded - 1


def test_intact_bag_reports_no_undecodable(tmp_path):
    from eqtrack_ros.bags.flight import load_flight

    bag = open_bag(FIXTURE, recover=True)
    load_flight(bag)
    assert bag.undecodable == []
    with pytest.raises(BagError, match="cannot decode /odom message"):
        load_flight(open_bag(corrupt_copy(tmp_path)[0]))
