"""Interoperability with eProsima Fast DDS, the DDS of the Micro XRCE-DDS Agent that bridges
PX4 (issue 12): a peer program built against Fast DDS (Debian's libfastrtps-dev and
fastddsgen, installed by .ci/run) from an IDL of the px4_msgs layouts exchanges
VehicleAttitude, VehicleStatus and ActuatorMotors with the companion's DDS link over loopback;
a hostile Fast DDS peer floods PX4's in topics with bytes that are not samples while the
companion flies the SITL.

The IDL is written here from the px4_msgs digest (the module and struct naming ROS 2 uses:
`px4_msgs::msg::dds_::Name_`); fastddsgen turns it into Fast DDS type support; g++ builds
`tests/interop/fastdds_peer.cpp` against it, and `tests/interop/fastdds_flood.cpp`."""

import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from companion.config.vehicle import load_vehicle  # noqa: E402
from companion.flightlog.merge import merge_logs  # noqa: E402
from companion.links.dds import px4_msgs  # noqa: E402
from companion.links.fc.dds import DdsFcLink  # noqa: E402
from companion.review.metrics import review_metrics  # noqa: E402
from companion.review.reader import read_flight  # noqa: E402
from sitl.inprocess import simulate  # noqa: E402
from sitl.scenario import load_scenario  # noqa: E402
from test_flight_dds import Sitl, private_domain  # noqa: E402
from test_sitl_harness import messages  # noqa: E402

# real-time exchanges and a real-time flight: on the wall-clock worker (pyproject: -n 2)
pytestmark = pytest.mark.xdist_group("wall_clock")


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


def require_fast_dds() -> None:
    missing = [tool for tool in ("fastddsgen", "g++") if shutil.which(tool) is None]
    if missing or not Path("/usr/include/fastdds").is_dir():
        pytest.fail("Fast DDS is not installed (Debian: apt-get install libfastrtps-dev libfastcdr-dev fastddsgen; "
                    ".ci/run does it): " + ", ".join(missing or ["/usr/include/fastdds"]))


@pytest.fixture(scope="module")
def peer(tmp_path_factory) -> Path:
    require_fast_dds()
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

    def on_attitude(self, t, eta, rx_wall, quaternion=None):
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


@pytest.fixture(scope="module")
def flood(tmp_path_factory) -> Path:
    require_fast_dds()
    d = tmp_path_factory.mktemp("flood")
    subprocess.run(["g++", "-O1", "-std=c++17", "-o", "flood", str(HERE / "interop/fastdds_flood.cpp"), "-lfastrtps",
                    "-lfastcdr"], cwd=d, check=True, capture_output=True, timeout=300)
    return d / "flood"


def test_a_flood_of_non_samples_on_px4s_in_topics_is_dropped_and_the_flight_goes_on(flood, tmp_path):
    """10 MB on actuator_motors, offboard_control_mode and vehicle_command while the companion
    flies mission-hover in real time: half random bytes (no valid encapsulation: Cyclone's
    receiver drops them before any reader), half XCDR1 samples of a wrong size (they reach
    the emulated PX4's readers and are counted as undecodable). None of it is taken for a
    command: the flight is the flight without the flood."""
    release = px4_msgs.release("1.16")
    targets = [f"{release.topic(name, 'in')}=px4_msgs::msg::dds_::{message}_="
               f"{len(px4_msgs.default_sample(release.types[message]).serialize()) - 4}"
               for name, message in (("actuator_motors", "ActuatorMotors"),
                                     ("offboard_control_mode", "OffboardControlMode"),
                                     ("vehicle_command", "VehicleCommand"))]
    domain = private_domain()
    sitl_log, companion_log, run_json = tmp_path / "sitl.mcap", tmp_path / "companion.mcap", tmp_path / "run.json"
    sitl = Sitl("mission-hover", domain, "--realtime", log=sitl_log)
    hostile = subprocess.Popen([str(flood), str(domain), "10", "8", "7", *targets], stdout=subprocess.PIPE, text=True)
    try:
        code = subprocess.run([sys.executable, "-m", "companion", "run", "--fc", f"dds:{domain}", "--mocap",
                               sitl.ready.split("mocap=")[1].split()[0], "--mission", "mission-hover", "--log",
                               str(companion_log), "--metrics", str(run_json), "--timeout", "60"],
                              capture_output=True, timeout=90).returncode
        out, _ = hostile.communicate(timeout=60)
    finally:
        hostile.kill()
        sitl.stop()
    sent = dict(item.split("=") for item in out.split()[1:])
    assert sent["matched"] == "1" and float(sent["bytes"]) >= 10e6
    run = json.loads(run_json.read_text())
    assert code == 0 and run["phase"] == "done" and run["watchdog_events"] == 0
    merge_logs(companion_log, sitl_log, tmp_path / "flight.mcap")
    m = review_metrics(read_flight(tmp_path / "flight.mcap"))
    ref = simulate(load_scenario("mission-hover")).metrics
    assert m["landed"] and not m["crashed"]
    assert m["position_rms_m"] < 1.5 * ref["position_rms_m"]  # real time: timing noise, no flood effect
    link = [d for _, _, d in messages(sitl_log, "/link")][-1]
    # the wrong-size samples that reached a reader (best effort on loopback: nearly all) were counted
    assert link["rx_undecodable"] >= 0.8 * int(sent["wrong_layout"])
    assert link["rx_rejected"] == 0 and link["motors_out_of_range"] == 0
    events = [d for _, _, d in messages(sitl_log, "/event")]
    assert not any(d["kind"] in ("failsafe", "crash") for d in events)
