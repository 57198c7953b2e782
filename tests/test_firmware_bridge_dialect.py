"""The bridge dialect: generated module in sync with the XML, free message ids, common messages."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pymavlink
import pytest

from firmware_bridge import generate
from firmware_bridge.generated import ehgo_bridge as dialect
from firmware_bridge.protocol import MSG_ID_BRIDGE_STATUS, MSG_ID_MOTOR_COMMAND, make_mavlink

OUR_MESSAGES = {"MOTOR_COMMAND": 53000, "BRIDGE_STATUS": 53001}
OUR_ENUMS = {"EHGO_MOTOR_COMMAND_FLAGS", "EHGO_BRIDGE_STATE"}


def test_committed_module_matches_the_generator_byte_for_byte():
    committed = generate.GENERATED_MODULE.read_text(encoding="utf-8")
    regenerated = generate.render()
    assert regenerated == committed, (
        f"firmware_bridge/generated/ehgo_bridge.py ({committed.splitlines()[0]}) differs from what "
        f"ehgo_bridge.xml generates with the installed pymavlink {pymavlink.__version__}: run "
        "`python -m firmware_bridge.generate` and commit the result")
    assert generate.main(["--check"]) == 0


def test_generator_output_follows_the_xml(tmp_path: Path):
    edited = tmp_path / "ehgo_bridge.xml"
    edited.write_text(generate.DIALECT_XML.read_text(encoding="utf-8").replace(
        'name="BRIDGE_STATUS"', 'name="BRIDGE_STATUS_RENAMED"'), encoding="utf-8")
    text = generate.render(edited)
    assert "class MAVLink_bridge_status_renamed_message" in text
    assert "class MAVLink_bridge_status_message" not in text


def test_message_ids_are_as_documented():
    assert (MSG_ID_MOTOR_COMMAND, MSG_ID_BRIDGE_STATUS) == (OUR_MESSAGES["MOTOR_COMMAND"],
                                                          OUR_MESSAGES["BRIDGE_STATUS"])
    root = ET.parse(generate.DIALECT_XML).getroot()
    assert {m.get("name"): int(m.get("id")) for m in root.iter("message")} == OUR_MESSAGES
    assert [i.text for i in root.iter("include")] == ["common.xml"]


def test_ids_and_names_are_free_in_every_dialect_pymavlink_ships():
    files = sorted(generate.PYMAVLINK_DEFINITIONS.glob("*.xml"))
    assert {"common.xml", "ardupilotmega.xml", "all.xml"} <= {f.name for f in files}
    for f in files:
        root = ET.parse(f).getroot()
        ids = {int(m.get("id")) for m in root.iter("message")}
        names = {m.get("name") for m in root.iter("message")}
        enums = {e.get("name") for e in root.iter("enum")}
        assert not ids & set(OUR_MESSAGES.values()), f.name
        assert not names & set(OUR_MESSAGES), f.name
        assert not enums & OUR_ENUMS, f.name


def test_payloads_fit_and_frames_are_mavlink2():
    mav = make_mavlink(srcSystem=1, srcComponent=1)
    assert dialect.MAVLink_motor_command_message.unpacker.size == 89
    assert dialect.MAVLink_bridge_status_message.unpacker.size == 147
    frame = mav.motor_command_encode(1, 1, 1, 0, [0.5] * 12, [1500] * 12, 12, 0).pack(mav)
    assert frame[0] == 0xFD and len(frame) == 10 + 89 + 2


def test_common_messages_pack_and_parse_with_the_dialect():
    fc = make_mavlink(srcSystem=1, srcComponent=1)
    companion = make_mavlink(srcSystem=1, srcComponent=191)
    heartbeat = fc.heartbeat_encode(dialect.MAV_TYPE_QUADROTOR, dialect.MAV_AUTOPILOT_PX4,
                                    dialect.MAV_MODE_FLAG_SAFETY_ARMED, 0x060000, dialect.MAV_STATE_ACTIVE)
    attitude = fc.attitude_encode(123_456, 0.25, -0.5, 1.5, 0.125, -0.0625, 2.0)
    parsed = companion.parse_buffer(heartbeat.pack(fc) + attitude.pack(fc))
    assert [m.get_type() for m in parsed] == ["HEARTBEAT", "ATTITUDE"]
    hb, att = parsed
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status, hb.mavlink_version) == \
        (dialect.MAV_TYPE_QUADROTOR, dialect.MAV_AUTOPILOT_PX4, dialect.MAV_MODE_FLAG_SAFETY_ARMED, 0x060000,
         dialect.MAV_STATE_ACTIVE, 3)
    assert (att.time_boot_ms, att.roll, att.pitch, att.yaw, att.rollspeed, att.pitchspeed, att.yawspeed) == \
        (123_456, 0.25, -0.5, 1.5, 0.125, -0.0625, 2.0)
    assert (att.get_srcSystem(), att.get_srcComponent()) == (1, 1)


def _run(code: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    return subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env,
                          cwd=Path(__file__).resolve().parents[1], timeout=120).stdout.strip()


@pytest.mark.parametrize("module", ["firmware_bridge.bridge", "firmware_bridge.protocol", "firmware_bridge.generate"])
def test_package_is_a_leaf_and_sets_mavlink20(module: str):
    out = _run(f"import os, sys, {module}\n"
               "print(os.environ.get('MAVLINK20'), "
               "sorted(m for m in sys.modules if m.split('.')[0] in ('companion', 'sitl')))")
    assert out == "1 []"
