"""A stock PX4's uXRCE-DDS interface, end to end (issue 12): the SITL's emulated PX4 on a DDS
domain (`sitl serve --dds`), the companion flying it (`companion sim --link dds`), and an
independent client whose types are built here from the px4_msgs digest, not from the
project's `companion.links.dds.px4_msgs`."""

import json
import os
import select
import signal
import subprocess
import sys
import time
import types
from dataclasses import dataclass
from pathlib import Path

import pytest
from mcap.reader import make_reader

from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl import types as idl  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

from companion.cli import main as companion_main  # noqa: E402
from companion.config.vehicle import load_vehicle  # noqa: E402
from companion.links.fc.dds import DdsFcLink  # noqa: E402
from companion.links.dds.participant import QOS, Inbox, participant  # noqa: E402
from sitl.inprocess import simulate  # noqa: E402
from sitl.scenario import load_scenario  # noqa: E402
from test_sitl_harness import free_port, messages  # noqa: E402

# Wall-clock flights (real time, or lockstep with a 250 ms answer timeout): one xdist worker
# runs them one after another, so no two of them compete for the cores (pyproject: -n 2).
pytestmark = pytest.mark.xdist_group("wall_clock")

PY = sys.executable
DIGEST = json.loads((Path(__file__).parent / "data/px4_msgs_layouts.json").read_text())
_domain_counter = iter(range(1000))


def private_domain() -> int:
    """A domain no other flight on this machine uses (pids and a counter)."""
    return 201 + (os.getpid() * 7 + next(_domain_counter)) % 30


def px4_type(release: str, name: str) -> type:
    """An IdlStruct of px4_msgs `name` built from the digest of the release's .msg file."""
    spec = DIGEST[release]["messages"][name]
    annotations = {}
    for field, kind, length in spec["fields"]:
        scalar = bool if kind == "bool" else getattr(idl, kind)
        annotations[field] = idl.array[scalar, length] if length else scalar

    def body(ns):
        ns["__annotations__"] = annotations
    cls = types.new_class(f"{name}_{release.replace('.', '_')}", (IdlStruct,),
                          {"typename": f"px4_msgs::msg::dds_::{name}_"}, body)
    return dataclass(cls)


def topic_name(release: str, name: str, direction: str, message: str) -> str:
    version = DIGEST[release]["messages"][message]["version"]
    return f"rt/fmu/{direction}/{name}" + (f"_v{version}" if version else "")


def zero(cls: type, **values):
    sample = {}
    for field, hint in cls.__annotations__.items():
        length = getattr(hint, "length", None)
        sample[field] = [0] * length if length else (False if hint is bool else 0)
    sample.update(values)
    return cls(**sample)


class Sitl:
    """`sitl serve SCENARIO --dds DOMAIN [ARGS]` as a process (ARGS may add --mavlink CONN)."""

    def __init__(self, scenario: str, domain: int, *args: str, log: Path | None = None) -> None:
        cmd = [PY, "-m", "sitl.cli", "serve", scenario, "--dds", str(domain), "--mocap", f"127.0.0.1:{free_port()}",
               *args] + (["--log", str(log)] if log else [])
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], 60)
        line = self.proc.stdout.readline() if ready else ""
        if not (line.startswith("sitl ready ") and " dds=" in line):
            self.proc.kill()  # a SITL left serving would answer the next test on this domain
            _, err = self.proc.communicate(timeout=30)
            pytest.fail(f"sitl serve did not start: {line!r} {err[-2000:]}")
        self.ready = line

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=30)


@pytest.fixture(scope="module")
def dds_flight(tmp_path_factory):
    """mission-hover over DDS in lockstep, and the same flight in-process."""
    tmp = tmp_path_factory.mktemp("dds")
    log, out = tmp / "flight.mcap", tmp / "m.json"
    code = companion_main(["sim", "mission-hover", "--link", "dds", "--log", str(log), "--metrics", str(out),
                           "--timeout", "120", "--quiet"])
    return code, json.loads(out.read_text()), log, simulate(load_scenario("mission-hover")).metrics


def test_mission_over_dds_lands_and_agrees_with_in_process(dds_flight):
    code, m, log, ref = dds_flight
    assert code == 0 and m["landed"] and not m["crashed"] and ref["landed"]
    assert m["transport"] == "dds" and m["link_rx_errors"] == 0 and m["watchdog_events"] == 0
    assert m["commands_sent"] > 1000
    assert abs(m["position_rms_m"] / ref["position_rms_m"] - 1) < 0.02


def test_dds_flight_log_is_the_same_mcap_log(dds_flight):
    _, m, log, _ = dds_flight
    with open(log, "rb") as fh:
        reader = make_reader(fh)
        topics = {c.topic for c in reader.get_summary().channels.values()}
    assert {"/truth", "/command", "/estimate/rotation", "/timing", "/link", "/sitl/event", "/sitl/link"} <= topics
    links = [d for _, _, d in messages(log, "/sitl/link")]
    # the SITL took every motor command the companion sent, and rejected none
    assert links[-1]["rx_rejected"] == 0 and links[-1]["rx_undecodable"] == 0
    assert links[-1]["rx_msgs"] > m["commands_sent"]  # motors, the keep-alive, vision, commands
    kinds = [d["kind"] for _, _, d in messages(log, "/sitl/event")]
    assert "arming" in kinds and "mode_change" in kinds


@pytest.mark.parametrize("release", ["1.16", "1.18"])
def test_an_independent_client_reads_attitude_and_status_and_arms(release):
    """Written from px4_msgs' layouts (the digest), with PX4's topic names of the release."""
    domain = private_domain()
    sitl = Sitl("mission-hover", domain, "--px4", release, "--realtime")
    try:
        dp = participant(domain)
        inbox = Inbox(dp)
        got: dict[str, list] = {"attitude": [], "status": [], "ack": []}
        Attitude, Status = px4_type(release, "VehicleAttitude"), px4_type(release, "VehicleStatus")
        Command, Ack = px4_type(release, "VehicleCommand"), px4_type(release, "VehicleCommandAck")
        inbox.subscribe(topic_name(release, "vehicle_attitude", "out", "VehicleAttitude"), Attitude,
                        lambda s, t: got["attitude"].append(s))
        inbox.subscribe(topic_name(release, "vehicle_status", "out", "VehicleStatus"), Status,
                        lambda s, t: got["status"].append(s))
        inbox.subscribe(topic_name(release, "vehicle_command_ack", "out", "VehicleCommandAck"), Ack,
                        lambda s, t: got["ack"].append(s))
        writer = DataWriter(dp, Topic(dp, "rt/fmu/in/vehicle_command", Command, qos=QOS), qos=QOS)

        def pump(seconds: float, until=lambda: False) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end and not until():
                inbox.wait(0.05)
                inbox.drain()

        pump(10.0, lambda: len(got["attitude"]) > 50 and got["status"])
        assert len(got["attitude"]) > 50 and got["status"], "nothing from the SITL on DDS"
        q = got["attitude"][-1].q
        assert abs(sum(x * x for x in q) - 1.0) < 1e-4
        stamps = [a.timestamp_sample for a in got["attitude"]]
        assert stamps == sorted(stamps) and stamps[-1] > stamps[0]
        assert got["status"][-1].arming_state == 1  # DISARMED
        for _ in range(20):  # best effort: repeat until acknowledged
            writer.write(zero(Command, command=400, param1=1.0, target_system=1, target_component=1,
                              source_system=1, source_component=191, from_external=True))
            pump(0.25, lambda: got["ack"])
            if got["ack"]:
                break
        assert got["ack"] and got["ack"][0].command == 400 and got["ack"][0].result == 0
        pump(2.0, lambda: got["status"][-1].arming_state == 2)
        assert got["status"][-1].arming_state == 2  # ARMED
        inbox.close()
    finally:
        sitl.stop()


def test_a_companion_of_another_release_is_refused_by_name(tmp_path):
    domain = private_domain()
    sitl = Sitl("mission-hover", domain, "--px4", "1.18", "--realtime")
    try:
        out = tmp_path / "r.json"
        proc = subprocess.run([PY, "-m", "companion", "run", "--fc", f"dds:{domain}", "--px4", "1.16",
                               "--mocap", f"127.0.0.1:{free_port()}", "--mission", "mission-hover",
                               "--log", str(tmp_path / "c.mcap"), "--metrics", str(out), "--timeout", "30"],
                              capture_output=True, text=True, timeout=60)
        result = json.loads(out.read_text())
        assert proc.returncode == 3 and result["commands_sent"] == 0
        assert "vehicle_status_v4" in result["reason"] and "--px4 1.18" in result["reason"]
    finally:
        sitl.stop()


def test_killed_companion_makes_px4_leave_offboard_within_loss_timeout(tmp_path):
    """COM_OF_LOSS_T (the vehicle file's [px4] offboard_loss_timeout_s): the SITL's
    vehicle_status leaves OFFBOARD at most COM_OF_LOSS_T + 0.2 s after the companion dies."""
    domain = private_domain()
    log = tmp_path / "sitl.mcap"
    sitl = Sitl("mission-hover", domain, "--realtime", log=log)
    companion = subprocess.Popen([PY, "-m", "companion", "run", "--fc", f"dds:{domain}", "--mocap",
                                  sitl.ready.split("mocap=")[1].split()[0], "--mission", "mission-hover",
                                  "--log", str(tmp_path / "c.mcap"), "--progress", "--timeout", "60"],
                                 stdout=subprocess.PIPE, stderr=open(tmp_path / "companion.err", "w"), text=True)
    try:
        dp = participant(domain)
        inbox = Inbox(dp)
        status: list[tuple[float, int]] = []
        Status = px4_type("1.16", "VehicleStatus")
        inbox.subscribe(topic_name("1.16", "vehicle_status", "out", "VehicleStatus"), Status,
                        lambda s, t: status.append((time.monotonic(), s.nav_state)))
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # until the companion tracks in the air
            ready, _, _ = select.select([companion.stdout], [], [], 1.0)
            line = companion.stdout.readline() if ready else ""
            if "phase=track" in line:
                break
            inbox.drain()
        else:
            pytest.fail("the companion never reached the track phase: "
                        + (tmp_path / "companion.err").read_text()[-3000:])
        time.sleep(0.5)
        inbox.drain()
        assert status and status[-1][1] == 14  # still OFFBOARD, flying
        companion.kill()
        killed = time.monotonic()
        while time.monotonic() < killed + 3.0:
            inbox.wait(0.05)
            inbox.drain()
        left = next((t for t, nav in status if t > killed and nav != 14), None)
        assert left is not None, "the SITL never left OFFBOARD"
        assert left - killed <= load_vehicle("hex550").px4.offboard_loss_timeout_s + 0.2
        inbox.close()
    finally:
        companion.kill()
        companion.wait(timeout=10)
        sitl.stop()
    sitl_events = [d for _, _, d in messages(log, "/event")]
    assert not any(d["kind"] == "crash" for d in sitl_events)
    failsafe = [d for d in sitl_events if d["kind"] == "failsafe"]
    assert failsafe and failsafe[0]["detail"]["reason"] == "command stream lost"


def test_mavlink_attitude_at_200_hz_with_dds_motors(tmp_path):
    """A user with both links (`--link dds+mavlink`: `companion run --fc dds --attitude CONN`
    against `sitl serve --dds --mavlink`): MAVLink ATTITUDE drives 200 Hz ticks, which DDS
    alone (100 Hz) refuses, and the motors go over DDS; the flight is the in-process one."""
    mission = tmp_path / "hover-200.toml"
    mission.write_text((Path(__file__).parents[1] / "companion/missions/mission-hover.toml").read_text()
                       .replace('name = "mission-hover"', 'name = "hover-200"') + "\n[control]\nrate_hz = 200\n")
    scenario = tmp_path / "hover-200-scenario.toml"
    scenario.write_text((Path(__file__).parents[1] / "sitl/scenarios/mission-hover.toml").read_text()
                        .replace('mission = "mission-hover"', f'mission = "{mission}"'))
    with pytest.raises(ValueError, match="200 Hz needs attitude faster"):
        DdsFcLink(private_domain(), load_vehicle("hex550")).stream_requests(1 / 200)
    log, out = tmp_path / "flight.mcap", tmp_path / "m.json"
    code = companion_main(["sim", str(scenario), "--link", "dds+mavlink", "--log", str(log), "--metrics", str(out),
                           "--timeout", "120", "--quiet"])
    m = json.loads(out.read_text())
    ref = simulate(load_scenario(scenario)).metrics
    assert code == 0 and m["landed"] and m["transport"] == "dds+mavlink" and m["link_rx_errors"] == 0, \
        f"exit {code}, stop reason {m.get('stop_reason')!r}, false alarms {m.get('false_alarms')}"
    assert m["ticks"] == pytest.approx(ref["ticks"], rel=0.01) and m["ticks"] > 2000  # 200 Hz over ~12 s
    assert abs(m["position_rms_m"] / ref["position_rms_m"] - 1) < 0.02
    link = [d for _, _, d in messages(log, "/sitl/link")][-1]
    # the motors came over DDS; nothing was taken from the MAVLink side as a motor command
    assert link["dds_rx_msgs"] > m["commands_sent"] > 2000 and link["rx_ignored"] == 0


def test_deleting_one_participant_leaves_another_on_its_domain_working():
    """`delete_participant` (explicit, not at interpreter shutdown, where Cyclone's deletion
    sometimes hung): a second participant of the same process on the domain keeps receiving;
    the domain goes with the last one and comes back with the next; a second delete is a no-op."""
    from dataclasses import dataclass

    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.types import int32
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    from companion.links.dds import participant as part

    @dataclass
    class Ping(IdlStruct, typename="test::Ping"):
        n: int32

    domain = private_domain()
    a, b = part.participant(domain), part.participant(domain)
    part.delete_participant(a)
    part.delete_participant(a)
    assert part._users[domain] == 1 and domain in part._domains
    cls = Ping
    got = []
    inbox = part.Inbox(b)
    inbox.subscribe("rt/test/status", cls, lambda s, t: got.append(s))
    writer = DataWriter(b, Topic(b, "rt/test/status", cls, qos=part.QOS), qos=part.QOS)
    deadline = time.monotonic() + 5.0
    while not got and time.monotonic() < deadline:
        writer.write(cls(n=1))
        inbox.wait(0.05)
        inbox.drain()
    assert got, "the remaining participant received nothing"
    inbox.close()
    part.delete_participant(b)
    assert part._users[domain] == 0 and domain not in part._domains
    c = part.participant(domain)
    assert domain in part._domains
    part.delete_participant(c)
