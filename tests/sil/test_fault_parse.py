"""`follow-sim run --fault KIND@T[:ROBOT][:DURATION]`: what the parser accepts and what it refuses."""

from __future__ import annotations

import pytest

from sim_hil.sil.faults import Fault, parse_fault


def test_robot_and_duration_are_read_in_either_order_with_defaults():
    assert parse_fault("lidar-stall@3.5:r1:1.5") == Fault("lidar-stall", 3.5, "r1", 1.5)
    assert parse_fault("lidar-stall@3:1.5:r1") == Fault("lidar-stall", 3.0, "r1", 1.5)
    assert parse_fault("axis-error@2") == Fault("axis-error", 2.0, "r0", 2.0)
    assert parse_fault("coordinator-kill@4") == Fault("coordinator-kill", 4.0, "", 3.0)
    assert parse_fault("link-cut@1:r2") == Fault("link-cut", 1.0, "r2", 4.0)
    assert parse_fault("target-occlude@3") == Fault("target-occlude", 3.0, "", 5.0)
    assert parse_fault("target-occlude@3:2.5") == Fault("target-occlude", 3.0, "", 2.5)


def test_the_written_form_reads_back_to_the_same_fault():
    for text in ("lidar-garbage@3:r2:1.5", "release@6", "robot-join@4:r3", "coordinator-kill@2:3",
                 "target-occlude@3:5"):
        assert str(parse_fault(text)) == text
        assert parse_fault(str(parse_fault(text))) == parse_fault(text)


@pytest.mark.parametrize(
    "text",
    ["lidar@1", "lidar-stall", "lidar-stall@", "lidar-stall@x", "lidar-stall@-1", "lidar-stall@1:r0:0",
     "lidar-stall@1:r0:nan", "release@1:r0", "coordinator-kill@1:r1", "target-occlude@3:r0"],
)
def test_malformed_faults_are_refused_with_a_value_error(text):
    with pytest.raises(ValueError):
        parse_fault(text)
