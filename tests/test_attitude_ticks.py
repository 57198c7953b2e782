"""One tick per attitude sample on MAVLink, whichever attitude messages PX4 streams (issue
29): only the stream the link asks for drives the ticks; the other one, which a stock PX4
may keep streaming at its own rate and phase, never reaches the runtime; and the tick
stream's interval is asked back from the flight controller before arming."""

import asyncio

import numpy as np
import pytest

from companion.config.vehicle import load_vehicle
from companion.links.fc.mavlink import MavlinkFcLink, stream_problem
from companion.models.rotation import quat_from_euler
from firmware_bridge.protocol import make_mavlink
from pymavlink.dialects.v20 import common as mavcommon
from sitl.scenario import load_scenario
from sitl.server import ServerConfig
from test_sitl_harness import Mocap, ServerThread


class Samples:
    def __init__(self) -> None:
        self.t: list[float] = []
        self.quaternion: list = []

    def on_attitude(self, t, eta, rx_wall, quaternion=None):
        self.t.append(t)
        self.quaternion.append(quaternion)

    def __getattr__(self, name):  # the other events do not matter here
        return lambda *args, **kwargs: None


def feed(link: MavlinkFcLink, frames) -> None:
    fc = make_mavlink(srcSystem=1, srcComponent=1)
    for msg in frames(fc):
        link._on_message(fc.decode(bytearray(msg.pack(fc))), 0.0)


@pytest.mark.parametrize("vehicle, ticks_on", [("hex550", "ATTITUDE"), ("hex550-geometric", "ATTITUDE_QUATERNION")])
def test_both_attitude_streams_at_other_phases_give_one_tick_per_sample_of_the_stream_asked_for(vehicle, ticks_on):
    """ATTITUDE every 10 ms from 0 and ATTITUDE_QUATERNION every 10 ms from 2 ms (the phase
    PX4 gave it): ticking on both made 2 ms / 8 ms periods."""
    link = MavlinkFcLink("udpout:127.0.0.1:1", load_vehicle(vehicle))
    samples = Samples()
    link._events = samples
    q = quat_from_euler(0.1, -0.05, 0.3).tolist()

    def frames(fc):
        for k in range(5):
            yield fc.attitude_encode(10 * k, 0.1, -0.05, 0.3, 0.0, 0.0, 0.0)
            yield fc.attitude_quaternion_encode(10 * k + 2, *q, 0.0, 0.0, 0.0)
    try:
        feed(link, frames)
        asked = {int(p[0]): p[1] for _, p, _ in link.stream_requests(0.01) if int(p[0]) in (30, 31)}
    finally:
        link.close()
    offset = 0.0 if ticks_on == "ATTITUDE" else 0.002
    assert np.allclose(np.diff(samples.t), 0.01) and samples.t[0] == pytest.approx(offset)
    assert link.ignored_attitude == 5
    assert asked[link.tick_message_id] == 10_000  # the stream it ticks on is the one it asks for
    assert all((qq is not None) == (ticks_on == "ATTITUDE_QUATERNION") for qq in samples.quaternion)


def test_a_reported_interval_other_than_the_one_asked_is_a_reason_not_to_fly():
    assert stream_problem(30, 5_000, 5_000) is None and stream_problem(30, 5_000, 5_400) is None
    assert "every 10 ms, not the 5 ms asked" in stream_problem(30, 5_000, 10_000)
    assert "does not stream ATTITUDE_QUATERNION" in stream_problem(31, 5_000, -1)


def test_the_tick_stream_s_interval_is_asked_back_from_the_flight_controller():
    """Against the SITL's emulated PX4 (MAV_CMD_REQUEST_MESSAGE for MESSAGE_INTERVAL): the
    interval it streams at after the request, and a rate it does not stream refused by name."""
    async def check(port: int) -> tuple[str | None, str | None]:
        link = MavlinkFcLink(f"udpout:127.0.0.1:{port}", load_vehicle("hex550"))
        link.start(asyncio.get_running_loop(), Samples())
        try:
            link.send_command(mavcommon.MAV_CMD_SET_MESSAGE_INTERVAL, (30, 5_000))
            await asyncio.sleep(0.2)
            return await link.verify_streams(0.005), await link.verify_streams(0.0025)
        finally:
            link.close()

    scenario = load_scenario("hover")
    mocap = Mocap()
    st = ServerThread(ServerConfig(scenario=scenario, vehicle=load_vehicle(scenario.vehicle), mavlink="udpin:127.0.0.1:0",
                                   mocap=mocap.address, seed=scenario.seed))
    try:  # (no harness client: the SITL answers the first peer it hears)
        ok, slower = asyncio.run(check(st.port))
    finally:
        st.stop()
        mocap.close()
    assert ok is None
    assert slower is not None and "ATTITUDE every 5 ms, not the 2.5 ms asked" in slower


def test_dds_attitude_samples_that_arrive_before_one_drain_are_each_a_tick():
    """vehicle_attitude is queued on the companion's side: samples a loaded companion did not
    take in time (or a late burst) are each a tick, in order, as MAVLink's socket keeps
    them. Kept one deep, the newest overwrote the others: ticks 20-30 ms apart on the
    sample clock, and the stale-attitude watchdog stopped a real-time flight."""
    import time

    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    from companion.links.dds import px4_msgs as msgs
    from companion.links.fc.dds import DdsFcLink
    from companion.links.dds.participant import QOS, delete_participant, participant

    domain = 200 + __import__("os").getpid() % 30
    link = DdsFcLink(domain, load_vehicle("hex550"))
    samples = Samples()
    link._events = samples
    dp = participant(domain)
    r = link.release
    writer = DataWriter(dp, Topic(dp, r.topic("vehicle_attitude", "out"), r.types["VehicleAttitude"], qos=QOS), qos=QOS)
    try:
        deadline = time.monotonic() + 10
        while writer.get_publication_matched_status().current_count == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        for k in range(4):
            writer.write(msgs.VehicleAttitude(timestamp=0, timestamp_sample=10_000 * (k + 1), q=[1.0, 0.0, 0.0, 0.0],
                                              delta_q_reset=[0.0] * 4, quat_reset_counter=0))
        while len(samples.t) < 4 and time.monotonic() < deadline:
            time.sleep(0.05)  # all four are in before the first drain
            link.poll()
    finally:
        link.close()
        delete_participant(dp)
    assert samples.t == pytest.approx([0.01, 0.02, 0.03, 0.04])
