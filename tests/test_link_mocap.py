"""The companion's inputs over real sockets: MAVLink link statistics and the mocap datagram."""

import asyncio
import math
import socket
import time

import numpy as np
import pytest

from companion.links import mocap_datagram
from companion.links.mavlink import AsyncLink
from companion.links.transport import UdpIn
from companion.links.mocap_input import MocapInput
from firmware_bridge.protocol import make_mavlink
from test_sitl_harness import free_port


def test_mocap_datagram_round_trip_and_rejections():
    q = np.array([0.9, 0.1, -0.2, 0.3])
    q /= np.linalg.norm(q)
    data = mocap_datagram.encode(7, 123456, [1.0, -2.0, 3.5], q)
    assert len(data) == mocap_datagram.SIZE == 80
    s = mocap_datagram.decode(data)
    assert s.seq == 7 and s.time_usec == 123456 and np.allclose(s.position, [1, -2, 3.5]) and np.allclose(s.quaternion, q)
    assert mocap_datagram.decode(mocap_datagram.encode(1, 0, [0, 0, 0])).quaternion is None
    bad = bytearray(data)
    bad[30] ^= 0xFF
    cases = {"crc": bytes(bad), "size": data[:-1]}
    for reason, blob in cases.items():
        with pytest.raises(mocap_datagram.MocapDecodeError) as err:
            mocap_datagram.decode(blob)
        assert err.value.reason == reason
    nan = mocap_datagram.encode(1, 0, [math.nan, 0.0, 0.0])
    with pytest.raises(mocap_datagram.MocapDecodeError, match="nonfinite"):
        mocap_datagram.decode(nan)


def _until_kernel_stamped(receive, send, timeout_s: float = 30.0) -> None:
    """Send warm-up datagrams until one is read with the kernel's receive stamp (older than
    its read by the wait between): Linux switches receive timestamping on system-wide,
    lazily, from a work queue, when the first socket asks for it (and off with the last);
    a datagram that arrives meanwhile carries no kernel stamp and is stamped when read. On a
    loaded machine the switch can take longer than any fixed wait."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        send()
        time.sleep(0.02)
        read_at = time.time()
        if any(read_at - arrival >= 0.01 for arrival in receive()):
            return
    raise AssertionError("no datagram carried a kernel receive stamp")


def test_a_stalled_reader_pairs_each_attitude_sample_with_the_frame_that_arrived_before_it():
    # A process stopped for a few periods finds, when it resumes, attitude samples and mocap
    # frames waiting in both sockets. The kernel's arrival stamps keep them in order: the
    # tick of sample k must get frame k, not frame k+2 (a frame from the future), and the
    # clock offset must stay what it is (here 0: frame k is sent just before sample k).
    port = free_port()
    m = MocapInput(f"127.0.0.1:{port}")
    attitude = UdpIn("127.0.0.1", 0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    _until_kernel_stamped(lambda: [arrival for _, _, arrival in attitude.read()],
                          lambda: tx.sendto(b"warm-up", attitude.local_address))
    tx.sendto(b"warm-up", ("127.0.0.1", port))  # and one for the mocap socket, read and dropped
    time.sleep(0.02)
    m.poll()
    for k in range(1, 4):
        tx.sendto(mocap_datagram.encode(k, k * 10_000, [float(k), 0.0, -1.0]), ("127.0.0.1", port))
        tx.sendto(b"attitude %d" % k, attitude.local_address)
        time.sleep(0.002)
    time.sleep(0.05)  # the reader was stalled through all of it
    arrivals = [arrival for _, _, arrival in attitude.read()]
    assert len(arrivals) == 3 and arrivals == sorted(arrivals)
    m.poll()  # reads all three frames at once
    for k, arrival in enumerate(arrivals, start=1):
        m.note_attitude(k * 0.01, arrival)
        assert m.take().position[0] == float(k)
        assert m.age(k * 0.01) == pytest.approx(0.0, abs=1e-9)
    assert m.clock.offset == pytest.approx(0.0, abs=1e-9)
    m.close()
    attitude.close()
    tx.close()


def test_mocap_input_counts_rejections_and_lost_samples():
    port = free_port()
    m = MocapInput(f"127.0.0.1:{port}")
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for seq in (1, 2, 5):  # 3 and 4 lost
        tx.sendto(mocap_datagram.encode(seq, seq * 10_000, [seq, 0.0, -1.0]), ("127.0.0.1", port))
    tx.sendto(b"garbage" * 3, ("127.0.0.1", port))
    tx.sendto(np.random.default_rng(80).bytes(80), ("127.0.0.1", port))  # the right size, a wrong CRC
    asyncio.run(asyncio.sleep(0.05))
    m.poll()
    m.note_attitude(0.06, time.time())  # the samples were taken at 0.01, 0.02, 0.05 s of the same clock
    assert m.stats.rx == 3 and m.stats.lost == 2
    assert m.age(0.06) == pytest.approx(0.0) and m.age(0.36) == pytest.approx(0.3)  # delay floor: 10 ms
    assert m.stats.rejected["size"] == 1 and m.stats.rejected["crc"] == 1
    assert m.take().position[0] == 5.0 and m.take() is None
    m.close()
    tx.close()


def test_link_drops_and_counts_corrupt_frames_and_keeps_parsing():
    port = free_port()
    got = []
    link = AsyncLink(f"udpin:127.0.0.1:{port}", 1, 191, lambda msg, t: got.append(msg.get_type()))
    sender = make_mavlink(srcSystem=1, srcComponent=1)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    good = sender.attitude_encode(1000, 0.1, 0.2, 0.3, 0, 0, 0).pack(sender)
    corrupt = bytearray(good)
    corrupt[12] ^= 0x55
    truncated = good[:20]
    # line noise (seeded): no MAVLink start byte in it, so it is bad data, never a frame start
    noise = np.frombuffer(np.random.default_rng(200).bytes(200), np.uint8).copy()
    noise[(noise == 0xFD) | (noise == 0xFE)] = 0x00
    for blob in (good, bytes(corrupt), noise.tobytes(), truncated, good):
        tx.sendto(blob, ("127.0.0.1", port))
    asyncio.run(asyncio.sleep(0.05))
    link.poll()
    assert got == ["ATTITUDE", "ATTITUDE"]  # a bad or cut datagram never eats the next good one
    assert link.stats.rx_bad_data >= 2 and link.stats.rx_truncated == 1 and link.rx_errors >= 3
    link.close()
    tx.close()


def test_a_second_body_over_mavlink_is_a_landing_target_with_its_body_id():
    """`--mocap mavlink` with a deck: LANDING_TARGET (target_num = the body id, local NED,
    position valid) from a mocap sender reaches the target input through the flight
    controller's link; other bodies, other frames, invalid and non-finite ones are counted
    and dropped, and none of them touches the multirotor's own input."""
    from companion.config.vehicle import load_vehicle
    from companion.links.fc.mavlink import MavlinkFcLink
    from pymavlink.dialects.v20 import common as mavcommon

    port = free_port()
    mocap = MocapInput(None, target_body=2)

    class Events:  # what the runtime does with them (CompanionRuntime.on_vision), the rest unused
        def on_vision(self, msg):
            mocap.accept_mavlink(msg)

        def __getattr__(self, name):
            return lambda *args, **kwargs: None

    link = MavlinkFcLink(f"udpin:127.0.0.1:{port}", load_vehicle("hex550-landing"))
    bridge = make_mavlink(srcSystem=1, srcComponent=197)  # a mocap relay on the link
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ned, body_frd = mavcommon.MAV_FRAME_LOCAL_NED, mavcommon.MAV_FRAME_BODY_FRD

    def target(num, frame=ned, valid=1, x=1.0):
        return bridge.landing_target_encode(20_000, num, frame, 0, 0, 0, 0, 0, x, 2.0, -0.5, (1, 0, 0, 0), 0, valid)

    messages = [bridge.vision_position_estimate_encode(10_000, 0.5, 0.0, -1.0, 0.0, 0.0, 0.0),
                target(3), target(2, frame=body_frd), target(2, valid=0), target(2, x=math.nan), target(2)]

    async def run():
        link.start(asyncio.get_running_loop(), Events())
        for msg in messages:
            tx.sendto(msg.pack(bridge), ("127.0.0.1", port))
        await asyncio.sleep(0.05)
        link.poll()

    asyncio.run(run())
    mocap.note_attitude(0.03, time.time())
    own, deck = mocap.take(), mocap.target.take()
    assert own.position.tolist() == [0.5, 0.0, -1.0] and own.body == 0
    assert deck.position.tolist() == [1.0, 2.0, -0.5] and deck.body == 2 and deck.time_usec == 20_000
    assert deck.quaternion.tolist() == [1.0, 0.0, 0.0, 0.0]
    assert mocap.stats.rejected["other_body"] == 1 and mocap.stats.rejected["landing_target_not_local_ned"] == 2
    assert mocap.target.stats.rejected["nonfinite"] == 1
    assert mocap.stats.rx == 1 and mocap.target.stats.rx == 1
    link.close()
    tx.close()
