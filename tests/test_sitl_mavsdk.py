"""An independent client: MAVSDK (PyPI mavsdk 4.x, the in-process C library) must take
`sitl serve` for a PX4 autopilot, read an attitude that matches the plant's and arm it."""

from __future__ import annotations

import asyncio
import math
import socket
from pathlib import Path

import pytest

# mavsdk is a declared test dependency (pyproject.toml [project.optional-dependencies] test):
# a missing or broken install is a failure of this test, never a skip
from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from test_sitl_harness import scenario_from, serving

# Wall-clock flights (real time, or lockstep with a 250 ms answer timeout): one xdist worker
# runs them one after another, so no two of them compete for the cores (pyproject: -n 2).
pytestmark = pytest.mark.xdist_group("wall_clock")

ROOT = Path(__file__).resolve().parent.parent
YAW_DEG = 30.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _fly_with_mavsdk(port: int) -> dict:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=10.0)
        assert system is not None, "MAVSDK found no autopilot"
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        async for euler in telemetry.subscribe_attitude_euler():
            if not math.isnan(euler.roll_deg):
                break
        armed_before = await telemetry.armed()
        await action.arm()  # raises ActionError unless the SITL acknowledges with ACCEPTED
        async for armed in telemetry.subscribe_armed():
            if armed:
                break
        return {"autopilot": await system.autopilot_type(), "vehicle": await system.vehicle_type(),
                "euler": euler, "armed_before": armed_before, "mode": await telemetry.flight_mode()}


def test_mavsdk_discovers_px4_reads_the_attitude_and_arms(tmp_path: Path):
    mission = (ROOT / "companion" / "missions" / "mission-ch3.toml").read_text()
    (tmp_path / "mission-yawed.toml").write_text(
        mission.replace('type = "rest-to-rest"', f'type = "rest-to-rest"\nyaw_deg = {YAW_DEG}'))
    text = (ROOT / "sitl" / "scenarios" / "mission-ch3.toml").read_text()
    scenario = scenario_from(text.replace('mission = "mission-ch3"', 'mission = "mission-yawed.toml"'), tmp_path, "yawed")
    port = _free_udp_port()
    with serving(scenario, mavlink_conn=f"udpout:127.0.0.1:{port}") as (st, _, _mocap):
        result = asyncio.run(asyncio.wait_for(_fly_with_mavsdk(port), 30.0))
        truth = st.server.sim.plant.euler  # lockstep before the flight: the clock is frozen
        assert st.server.sim.autopilot.armed
    assert result["autopilot"] == Autopilot.PX4 and result["vehicle"] == Vehicle.MULTICOPTER
    euler = result["euler"]
    assert math.degrees(truth[2]) == pytest.approx(YAW_DEG)
    for got, want in zip((euler.roll_deg, euler.pitch_deg, euler.yaw_deg), truth):
        assert got == pytest.approx(math.degrees(want), abs=0.6)  # 0.1 deg attitude noise
    assert not result["armed_before"] and result["mode"] == FlightMode.HOLD
