"""The emulated PX4's ULog (sitl/flight_controller/ulog.py, written by sitl/sitl_log.py's
UlogFile), read back with pyulog, PX4's own ULog reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from sitl.flight_controller.ulog import TOPIC_LAYOUTS, UlogEncoder, topic_fields
from sitl.sitl_log import UlogFile

DIGEST = json.loads((Path(__file__).parent / "data" / "px4_msgs_layouts.json").read_text())
MESSAGE_OF_TOPIC = {
    "vehicle_attitude": "VehicleAttitude", "actuator_motors": "ActuatorMotors", "actuator_outputs": "ActuatorOutputs",
    "offboard_control_mode": "OffboardControlMode", "timesync_status": "TimesyncStatus",
    "battery_status": "BatteryStatus", "vehicle_status": "VehicleStatus",
}


@pytest.mark.parametrize("release", sorted(TOPIC_LAYOUTS))
def test_every_topic_layout_is_px4_msgs_of_its_release(release):
    for topic, message in MESSAGE_OF_TOPIC.items():
        want = [(name, kind, length) for name, kind, length in DIGEST[release]["messages"][message]["fields"]]
        assert topic_fields(release, topic) == want, f"{release} {topic}"


def _write(path: Path, release: str = "1.16") -> None:
    topics = list(MESSAGE_OF_TOPIC)
    encoder = UlogEncoder(release, topics, start_us=1_000, info={"sys_name": "PX4", "ver_hw": "SITL", "time_ref_utc": 0},
                          parameters={"COM_OF_LOSS_T": 1.0, "MAV_SYS_ID": 1})
    with UlogFile(path, encoder) as log:
        for k in range(50):
            t = 10_000 + 4_000 * k
            log.write("vehicle_attitude", {"timestamp": t, "timestamp_sample": t - 200, "q": [1.0, 0.0, 0.0, 0.001 * k]})
            log.write("actuator_motors", {"timestamp": t + 100, "timestamp_sample": t, "control": [0.5] * 6 + [np.nan] * 6})
            log.write("battery_status", {"timestamp": t, "connected": True, "voltage_v": 16.8 - 0.01 * k,
                                         "remaining": 1.0 - 0.001 * k, "cell_count": 4})
            log.write("actuator_outputs", {"timestamp": t, "noutputs": 6, "output": [1500.0] * 6}, instance=1)
        log.write("vehicle_status", {"timestamp": 300_000, "arming_state": 2, "nav_state": 14, "failsafe": True})
        log.log(4, 300_000, "Failsafe activated: offboard signal lost")


def test_a_log_reads_back_with_pyulog(tmp_path):
    path = tmp_path / "px4.ulg"
    _write(path)
    ulog = ULog(str(path))
    assert ulog.start_timestamp == 1_000
    assert ulog.msg_info_dict["sys_name"] == "PX4"
    assert ulog.initial_parameters == {"COM_OF_LOSS_T": pytest.approx(1.0), "MAV_SYS_ID": 1}
    att = ulog.get_dataset("vehicle_attitude")
    np.testing.assert_array_equal(att.data["timestamp"], 10_000 + 4_000 * np.arange(50))
    np.testing.assert_allclose(att.data["q[3]"], 0.001 * np.arange(50), rtol=1e-6)
    motors = ulog.get_dataset("actuator_motors")
    assert np.all(motors.data["control[0]"] == 0.5) and np.all(np.isnan(motors.data["control[11]"]))
    bat = ulog.get_dataset("battery_status")
    assert bat.data["cell_count"][0] == 4 and bat.data["voltage_v"][-1] == pytest.approx(16.31, abs=1e-5)
    assert ulog.get_dataset("actuator_outputs", 1).data["noutputs"][0] == 6
    status = ulog.get_dataset("vehicle_status")
    assert status.data["nav_state"][0] == 14 and status.data["failsafe"][0] == 1
    (logged,) = ulog.logged_messages
    assert logged.message == "Failsafe activated: offboard signal lost" and logged.log_level_str() == "WARNING"
    assert logged.timestamp == 300_000


def test_the_1_18_layouts_are_written_as_1_18(tmp_path):
    path = tmp_path / "px4.ulg"
    _write(path, "1.18")
    fields = {f.field_name for f in ULog(str(path)).get_dataset("vehicle_status").field_data}
    assert "accepts_offboard_setpoints" in fields and "failure_detector_status" not in fields


def test_a_log_cut_short_reads_to_its_last_whole_message(tmp_path):
    """A crash leaves a readable log: ULog is appended message by message."""
    path = tmp_path / "px4.ulg"
    _write(path)
    data = path.read_bytes()
    path.write_bytes(data[:-25])  # the last message, the logged string, cut in the middle
    ulog = ULog(str(path))
    assert len(ulog.get_dataset("vehicle_attitude").data["timestamp"]) == 50
    assert ulog.logged_messages == []


def test_a_sample_of_an_undeclared_topic_or_a_wrong_array_is_refused():
    encoder = UlogEncoder("1.16", ["actuator_motors"], start_us=0)
    with pytest.raises(KeyError, match="vehicle_attitude"):
        encoder.data("vehicle_attitude", {"timestamp": 1})
    with pytest.raises(ValueError, match="actuator_motors.control: 13 values for 12"):
        encoder.data("actuator_motors", {"timestamp": 1, "control": [0.0] * 13})
    # a refused sample subscribes nothing: the next good one is the topic's first
    assert encoder.data("actuator_motors", {"timestamp": 2})[2] == ord("A")
    with pytest.raises(ValueError, match="no ULog layout of 'vehicle_odometry'"):
        UlogEncoder("1.16", ["vehicle_odometry"], start_us=0)
