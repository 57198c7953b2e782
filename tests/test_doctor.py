"""`companion doctor` against the SITL (`sitl serve` in real time, real sockets, the doctor
in its own process) with a good and with a wrong configuration, and its checks on facts."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from companion.cli import main as companion_main
from companion.config.px4_params import read_params
from companion.config.vehicle import load_vehicle
from companion.preflight import host_facts
from companion.preflight.checks import Expected, Facts, Limits, run_checks
from sitl.flight_controller.parameters import Px4Parameters
from sitl.scenario import load_scenario
from sitl.server import ServerConfig
from test_sitl_harness import ServerThread

PY = sys.executable


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def realtime_sitl(mocap_port: int, params: Px4Parameters | None) -> ServerThread:
    return ServerThread(ServerConfig(scenario=load_scenario("mission-hover"), vehicle=load_vehicle("hex550"),
                                     mavlink="udpin:127.0.0.1:0", mocap=f"127.0.0.1:{mocap_port}", seed=1,
                                     lockstep=False, px4_params=params))


def doctor(port: int, mocap_port: int, params: Path, log_dir: Path) -> subprocess.Popen:
    """The doctor against a MAVLink SITL (a bridge firmware: any release from 1.15 on)."""
    return subprocess.Popen([PY, "-m", "companion", "doctor", "--fc", f"udpout:127.0.0.1:{port}", "--mocap",
                             f"127.0.0.1:{mocap_port}", "--params", str(params), "--window", "0.8", "--px4", "any",
                             "--log-dir", str(log_dir)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.xdist_group("wall_clock")  # real-time SITLs and rates measured on the wall clock (see conftest.py)
def test_doctor_passes_on_a_good_sitl_and_names_a_wrong_pwm_main_max_and_a_missing_mocap_stream(tmp_path):
    good_file = tmp_path / "hex550.params"
    assert companion_main(["px4-params", "hex550", "-o", str(good_file)]) == 0
    wrong_file = tmp_path / "wrong.params"
    wrong_file.write_text(good_file.read_text().replace("PWM_MAIN_MAX3\t2000\t", "PWM_MAIN_MAX3\t1900\t"))
    good_mocap, wrong_mocap, silent_mocap = free_udp_port(), free_udp_port(), free_udp_port()
    # one SITL at a time: two serving threads in one process would share the GIL and show
    # each other's waits as attitude jitter
    runs, outputs = [], []
    for mocap, params, listen in ((good_mocap, None, good_mocap),  # set up for hex550
                                  (wrong_mocap, Px4Parameters.from_file(wrong_file), silent_mocap)):  # one range wrong,
        sitl = realtime_sitl(mocap, params)                                                       # no mocap there
        try:
            runs.append(doctor(sitl.port, listen, good_file, tmp_path))
            outputs.append(runs[-1].communicate(timeout=60))
        finally:
            sitl.stop()
    (ok_out, ok_err), (bad_out, bad_err) = outputs
    assert runs[0].returncode == 0, ok_out + ok_err
    assert "FAIL" not in ok_out and "ready to fly" in ok_out
    for line in ("ok    link", "ok    px4       PX4 v1.15", "ok    attitude  ", "(asked 100 Hz)", "ok    clock",
                 "ok    timesync", "ok    mocap     ", f"ok    params    {len(read_params(good_file))} parameters "
                 "match hex550.params", "ok    disk"):
        assert line in ok_out, line
    assert runs[1].returncode == 1, bad_out + bad_err
    fails = [line for line in bad_out.splitlines() if line.startswith("FAIL")]
    assert all("; fix: " in line for line in fails)
    assert {line.split()[1] for line in fails} <= {"params", "mocap", "latency"}  # (latency: a loaded machine)
    assert ("FAIL  params    PWM_MAIN_MAX3 = 1900 on the flight controller, 2000 expected (hex550.params); "
            "fix: param set PWM_MAIN_MAX3 2000") in bad_out
    assert f"FAIL  mocap     no motion-capture frames on 127.0.0.1:{silent_mocap}" in bad_out
    assert "ok    attitude" in bad_out  # the rest of the wrong configuration is fine


def test_a_link_that_cannot_be_opened_is_one_line_naming_the_fix(tmp_path, capsys):
    assert companion_main(["doctor", "--fc", "/dev/ttyNOPE0,921600", "--mocap", "127.0.0.1:0", "--window", "0.5",
                           "--log-dir", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    fails = [line for line in out.splitlines() if line.startswith("FAIL")]
    assert len(fails) == 1 and fails[0].startswith("FAIL  link      cannot open /dev/ttyNOPE0,921600: ")
    assert "; fix: check --fc: the device path" in fails[0]


# -- the checks on facts (pure) --------------------------------------------------------------

def good_facts() -> Facts:
    return Facts(link="udpout:x", heartbeat=True, autopilot=12, px4_release=(1, 16, 0), window_s=1.0,
                 attitude_rate_hz=100.0, attitude_jitter_ms=0.5, fc_clock_rate=1.0, timesync_rtt_ms=1.0,
                 clock_offset_ms=-3.0, clock_offset_source="TIMESYNC", mocap_source="x:1", mocap_rate_hz=100.0,
                 mocap_age_ms=2.0, params={"CA_R_REV": (63, 6), "COM_OF_LOSS_T": (0.1, 9)}, log_dir="/logs",
                 free_bytes=10 << 30, governors={"cpu0": "performance", "cpu1": "performance"})


def expected() -> Expected:
    from companion.config.px4_params import parse_params

    return Expected(parse_params("1\t1\tCA_R_REV\t63\t6\n1\t1\tCOM_OF_LOSS_T\t0.1\t9\n"), "v.params")


def failures(facts: Facts) -> list[str]:
    return [r.line() for r in run_checks(facts, Limits(attitude_rate_hz=100.0, px4_release="1.16"), expected())
            if not r.ok]


def test_good_facts_pass():
    assert failures(good_facts()) == []


@pytest.mark.parametrize(("change", "words"), [
    (dict(heartbeat=False), "no HEARTBEAT from the flight controller on udpout:x; fix: check the cable"),
    (dict(autopilot=3), "is not PX4"),
    (dict(armed=True), "the flight controller is armed; fix: land and disarm first"),
    (dict(px4_release=(1, 14, 3)), "PX4 v1.14.3; fix: flash PX4 v1.15 or later"),
    (dict(px4_release=(1, 17, 1)), 'PX4 v1.17.1, the companion\'s DDS messages are for 1.16; fix: set [px4] release = "1.17"'),
    (dict(attitude_rate_hz=50.0), "attitude  50 Hz (asked 100 Hz)"),
    (dict(attitude_jitter_ms=12.0), "attitude arrival jitter 12.0 ms p95 (limit 10 ms: one control period)"),
    (dict(fc_clock_rate=0.0), "lockstep"),
    (dict(mocap_rate_hz=None), "no motion-capture frames on x:1"),
    (dict(mocap_rate_hz=20.0), "mocap     20 Hz"),
    (dict(mocap_age_ms=120.0), "newest frame 120.0 ms old"),
    (dict(params={"CA_R_REV": (0, 6), "COM_OF_LOSS_T": (0.1, 9)}), "CA_R_REV = 0 on the flight controller, 63 expected"),
    (dict(params={"CA_R_REV": (63, 6)}), "COM_OF_LOSS_T missing on the flight controller"),
    (dict(params=None), "parameters not read: no MAVLink parameter protocol"),
    (dict(params={}, params_note="0 of 2 read by name"), "no parameter answered (0 of 2 read by name)"),
    (dict(target_body=2, target_rate_hz=None), "deck      no frames of mocap body 2 (the deck) on x:1"),
    (dict(target_body=2, target_rate_hz=20.0, target_age_ms=5.0), "deck      body 2: 20 Hz on x:1"),
    (dict(target_body=2, target_rate_hz=100.0, target_age_ms=120.0), "deck-age  body 2: newest frame 120.0 ms old"),
    (dict(link_error="No such file or directory"), "cannot open udpout:x: No such file or directory"),
    (dict(mocap_error="Address already in use"), "cannot receive on x:1: Address already in use"),
    (dict(free_bytes=100 << 20), "0.1 GiB free in /logs"),
    (dict(governors={"cpu0": "performance", "cpu1": "ondemand"}), "CPU governor cpu1 ondemand; fix: sudo systemctl"),
])
def test_each_failure_is_one_line_naming_the_fix(change, words):
    facts = good_facts()
    for key, value in change.items():
        setattr(facts, key, value)
    lines = failures(facts)
    assert len(lines) == 1 and words in lines[0] and "; fix: " in lines[0], lines


def test_a_deck_s_good_stream_passes_and_is_not_watched_without_a_mocap_input():
    facts = good_facts()
    facts.target_body, facts.target_rate_hz, facts.target_age_ms = 2, 100.0, 5.0
    assert failures(facts) == []
    facts.mocap_error = "Address already in use"
    lines = [r.line() for r in run_checks(facts, Limits(attitude_rate_hz=100.0, px4_release="1.16"), expected())]
    assert "skip  deck      body 2 not watched: the mocap input did not open" in lines


@pytest.mark.xdist_group("wall_clock")
def test_doctor_checks_the_deck_s_body_of_a_landing_mission_and_names_a_missing_one():
    """A real-time SITL of the seed's deck case (the deck is mocap body 2): `--mission
    land-on-target` checks body 2 (ok), `--target-body 3` finds no frames of it. (The scenario
    starts in the air, so the doctor also says the vehicle is armed: not judged here.)"""
    mocap_port = free_udp_port()
    sitl = ServerThread(ServerConfig(scenario=load_scenario("land-moving-deck"), vehicle=load_vehicle("hex550-landing"),
                                     mavlink="udpin:127.0.0.1:0", mocap=f"127.0.0.1:{mocap_port}", seed=1,
                                     lockstep=False, px4_params=None))
    try:
        outputs = []
        for extra in (["--mission", "land-on-target"], ["--vehicle", "hex550-landing", "--target-body", "3"]):
            run = subprocess.run([PY, "-m", "companion", "doctor", "--fc", f"udpout:127.0.0.1:{sitl.port}", "--mocap",
                                  f"127.0.0.1:{mocap_port}", "--no-params", "--window", "0.8", "--px4", "any", *extra],
                                 capture_output=True, text=True, timeout=60)
            outputs.append(run.stdout + run.stderr)
    finally:
        sitl.stop()
    good, missing = outputs
    assert "ok    deck      body 2: " in good and "deck-age  body 2: newest frame" in good, good
    assert "FAIL  deck      no frames of mocap body 3 (the deck)" in missing, missing
    assert "ok    mocap     " in missing  # the multirotor's own stream is there
    assert "ok    deck" not in missing


def test_a_mission_that_lands_on_another_body_than_the_one_named_is_refused(capsys):
    for extra, words in ((["--mission", "land-on-target", "--target-body", "3"],
                          "--target-body 3: the mission land-on-target lands on body 2"),
                         (["--target-body", "1"], "--target-body 1: bodies 0 and 1 are the multirotor's own")):
        assert companion_main(["doctor", "--fc", "udpout:127.0.0.1:9", "--mocap", "127.0.0.1:0", *extra]) == 2
        assert words in capsys.readouterr().err


def test_host_facts_read_the_governor_and_say_when_there_is_none(tmp_path):
    assert host_facts.governors(tmp_path) is None  # no cpufreq: reported, not failed
    for cpu, gov in (("cpu0", "performance"), ("cpu1", "schedutil")):
        (tmp_path / cpu / "cpufreq").mkdir(parents=True)
        (tmp_path / cpu / "cpufreq" / "scaling_governor").write_text(gov + "\n")
    assert host_facts.governors(tmp_path) == {"cpu0": "performance", "cpu1": "schedutil"}
    facts = good_facts()
    facts.governors = None
    assert failures(facts) == []
    assert host_facts.free_bytes(tmp_path / "not" / "yet") > 0  # the nearest existing parent


def dds_doctor(domain: int, mocap: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "companion", "doctor", "--fc", f"dds:{domain}", "--mocap", mocap, "--window", "0.8",
                           *args], capture_output=True, text=True, timeout=60)


@pytest.mark.xdist_group("wall_clock")
def test_doctor_over_dds_passes_names_a_release_mismatch_and_reads_parameters_over_mavlink_beside_it(tmp_path):
    from test_flight_dds import Sitl, private_domain

    domain = private_domain()
    sitl = Sitl("mission-hover", domain, "--realtime")
    mocap = sitl.ready.split("mocap=")[1].split()[0]
    try:
        good = dds_doctor(domain, mocap, "--no-params", "--log-dir", str(tmp_path))
        mismatch = dds_doctor(domain, mocap, "--no-params", "--px4", "1.18")
        no_params = dds_doctor(domain, mocap)
    finally:
        sitl.stop()
    assert good.returncode == 0, good.stdout + good.stderr
    for line in (f"ok    link      PX4 rt/fmu/out/vehicle_status_v1 on dds:{domain}", "ok    px4       ",
                 "ok    attitude  ", "ok    clock", "ok    mocap     "):
        assert line in good.stdout, line
    # the rate measured on a loaded machine may read 98 or 99 Hz: the check's own tolerance judges it
    assert re.search(r"ok    attitude  \d+ Hz \(asked 100 Hz\)", good.stdout), good.stdout
    assert mismatch.returncode == 1
    assert ("FAIL  px4       PX4 publishes rt/fmu/out/vehicle_status_v1 (release 1.16), the companion's DDS messages "
            "are for 1.18; fix: set [px4] release = \"1.16\"") in mismatch.stdout
    assert no_params.returncode == 1
    assert "FAIL  params    parameters not read: PX4 has no parameter topics on DDS; fix: " in no_params.stdout
    # both links: the attitude, the version and the parameters over MAVLink, the rest over DDS
    port = free_udp_port()
    sitl = Sitl("mission-hover", domain, "--realtime", "--mavlink", f"udpin:127.0.0.1:{port}")
    mocap = sitl.ready.split("mocap=")[1].split()[0]
    try:
        both = dds_doctor(domain, mocap, "--attitude", f"udpout:127.0.0.1:{port}", "--log-dir", str(tmp_path))
    finally:
        sitl.stop()
    assert both.returncode == 0, both.stdout + both.stderr
    for line in ("ok    link      PX4 rt/fmu/out/vehicle_status_v1 on dds:", "ok    px4       PX4 v1.16.0",
                 "ok    timesync", "parameters match `companion px4-params hex550`"):
        assert line in both.stdout, line


@pytest.mark.xdist_group("wall_clock")
def test_doctor_over_dds_checks_the_deck_s_body_and_names_a_missing_one():
    from test_flight_dds import Sitl, private_domain

    domain = private_domain()
    sitl = Sitl("land-moving-deck", domain, "--realtime")  # (starts in the air: armed, not judged here)
    mocap = sitl.ready.split("mocap=")[1].split()[0]
    try:
        good = dds_doctor(domain, mocap, "--no-params", "--mission", "land-on-target")
        missing = dds_doctor(domain, mocap, "--no-params", "--vehicle", "hex550-landing", "--target-body", "3")
    finally:
        sitl.stop()
    assert "ok    deck      body 2: " in good.stdout and "deck-age  body 2: newest frame" in good.stdout, good.stdout
    assert "FAIL  deck      no frames of mocap body 3 (the deck)" in missing.stdout, missing.stdout
    assert "ok    mocap     " in missing.stdout


def test_a_control_rate_above_what_dds_sends_fails_with_the_fix():
    facts = Facts(link="dds:0", link_kind="dds", heartbeat=True, autopilot=12, status_topic="rt/fmu/out/vehicle_status_v1",
                  attitude_rate_hz=100.0)
    (attitude,) = [r for r in run_checks(facts, Limits(attitude_rate_hz=200.0, px4_release="1.16"), Expected())
                   if r.name == "attitude"]
    assert not attitude.ok and "--attitude CONN" in attitude.fix
