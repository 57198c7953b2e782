"""Interoperability with eProsima Fast DDS, the DDS of the Micro XRCE-DDS Agent that bridges
PX4 (issue 12): a peer program built against Fast DDS (Debian's libfastrtps-dev and
fastddsgen, installed by .ci/run) from an IDL of the px4_msgs layouts exchanges
VehicleAttitude, VehicleStatus and ActuatorMotors with the companion's DDS link over loopback.

The IDL is written here from the px4_msgs digest (the module and struct naming ROS 2 uses:
`px4_msgs::msg::dds_::Name_`); fastddsgen turns it into Fast DDS type support; g++ builds
`tests/interop/fastdds_peer.cpp` against it."""

import json
import math
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from companion.config.vehicle import load_vehicle  # noqa: E402
from companion.links.dds.link import DdsFcLink  # noqa: E402


HERE = Path(__file__).parent
DIGEST = json.loads((HERE / "data/px4_msgs_layouts.json").read_text())
IDL_TYPES = {"uint64": "unsigned long long", "int64": "long long", "uint32": "unsigned long", "int32": "long",
             "uint16": "unsigned short", "int16": "short", "uint8": "octet", "bool": "boolean", "float32": "float",
             "float64": "double"}
MESSAGES = ("VehicleAttitude", "ActuatorMotors", "VehicleStatus")


def px4_idl(release: str) -> str:
    structs = []
    for name in MESSAGES:
        members = "".join(f"  {IDL_TYPES[kind]} {field}{f'[{length}]' if length else ''};\n"
                          for field, kind, length in DIGEST[release]["messages"][name]["fields"])
        structs.append(f"struct {name}_ {{\n{members}}};\n")
    return "module px4_msgs { module msg { module dds_ {\n" + "".join(structs) + "}; }; };\n"


@pytest.fixture(scope="module")
def peer(tmp_path_factory) -> Path:
    missing = [tool for tool in ("fastddsgen", "g++") if shutil.which(tool) is None]
    if missing or not Path("/usr/include/fastdds").is_dir():
        pytest.fail("Fast DDS is not installed (Debian: apt-get install libfastrtps-dev libfastcdr-dev fastddsgen; "
                    ".ci/run does it): " + ", ".join(missing or ["/usr/include/fastdds"]))
    d = tmp_path_factory.mktemp("fastdds")
    (d / "px4.idl").write_text(px4_idl("1.16"))
    subprocess.run(["fastddsgen", "-replace", "px4.idl"], cwd=d, check=True, capture_output=True, timeout=120)
    shutil.copy(HERE / "interop/fastdds_peer.cpp", d)
    subprocess.run(["g++", "-O1", "-std=c++17", "-o", "peer", "fastdds_peer.cpp", "px4.cxx", "px4PubSubTypes.cxx",
                    "-lfastrtps", "-lfastcdr"], cwd=d, check=True, capture_output=True, timeout=300)
    return d / "peer"


class Recorder:
    """The runtime's side of the link, as far as this test needs it."""

    def __init__(self):
        self.attitude, self.status = [], []

    def on_attitude(self, t, eta, rx_wall):
        self.attitude.append((t, eta))

    def on_status(self, armed, companion_control, mode, rx_wall):
        self.status.append((armed, companion_control))

    def on_ack(self, command, result): ...

    def on_link_fault(self, reason):
        raise AssertionError(reason)


def test_companion_and_a_fast_dds_peer_exchange_attitude_status_and_motors(peer):
    domain = 232
    proc = subprocess.Popen([str(peer), str(domain), "6"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    vehicle = load_vehicle("hex550")
    link = DdsFcLink(domain, vehicle, "1.16")
    events = Recorder()
    link._events = events  # start() would also hand the link to an event loop; this test polls it
    sent = {}
    try:
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            link.poll(wait_s=0.02)
            if events.status and events.attitude and len(sent) < 100:
                t, _ = events.attitude[-1]
                t_us = round(t * 1e6)
                if t_us not in sent:
                    pwm = np.linspace(vehicle.esc.pwm_min_us + 10, vehicle.esc.pwm_max_us - 10, vehicle.n_rotors)
                    pwm = np.round(pwm + (len(sent) % 7))
                    link.send_motors(pwm, t_us, recovery=False)
                    sent[t_us] = pwm
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        link.close()
    assert proc.returncode == 0, err
    # attitude: Fast DDS -> Cyclone, the quaternion turned into the runtime's Euler angles
    assert len(events.attitude) > 200
    t, eta = events.attitude[-1]
    k = round(t * 100)
    assert abs(t - k * 0.01) < 1e-9
    assert eta[0] == pytest.approx(math.remainder(2 * k / 200, 2 * math.pi), abs=1e-5)  # roll about x, wrapped
    assert events.status[-1] == (True, True)
    # motors: Cyclone -> Fast DDS, every field as sent
    lines = [line.split() for line in out.splitlines() if line.startswith("motors ")]
    got = {int(f[1]): (int(f[2]), [float(x) for x in f[3:]]) for f in lines}
    assert len(sent) == 100 and len(got) >= 90  # best effort on loopback: nearly all
    flags = (1 << vehicle.n_rotors) - 1 if vehicle.esc.reversible else 0
    esc = vehicle.esc
    offset, scale = ((esc.pwm_min_us + esc.pwm_max_us) / 2, (esc.pwm_max_us - esc.pwm_min_us) / 2) if esc.reversible \
        else (esc.pwm_min_us, esc.pwm_max_us - esc.pwm_min_us)
    for t_us, (reversible_flags, control) in got.items():
        assert reversible_flags == flags
        np.testing.assert_allclose(control[:vehicle.n_rotors], (sent[t_us] - offset) / scale, atol=1e-6)
        assert all(math.isnan(c) for c in control[vehicle.n_rotors:])
