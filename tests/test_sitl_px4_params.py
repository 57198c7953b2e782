"""The SITL's emulated PX4 loads a `.params` file (`sitl serve --px4-params`): the file from
`companion px4-params` flies, a wrong value changes what the ESCs see, the failsafe
parameters act, and the parameters can be read over MAVLink's parameter protocol."""

from __future__ import annotations

import json
import math
import struct
import time
from pathlib import Path

import numpy as np
import orjson
import pytest
from mcap.reader import make_reader

from companion.cli import main as companion_main
from companion.config.px4_params import INT32, read_params
from companion.config.vehicle import load_vehicle
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import MotorCommand, make_mavlink, setpoint_from_pwm
from sitl import cli as sitl_cli
from sitl.flight_controller import px4
from sitl.flight_controller.parameters import Px4Parameters
from sitl.inprocess import simulate
from sitl.scenario import load_scenario
from sitl.server import ServerConfig
from sitl.simulator import Simulator
from test_sitl_harness import Client, Mocap, ServerThread

SHORT_MISSION = """name = "short-hover"
description = "take off to 1 m, hover 1 s, land"
vehicle = "hex550"
duration_s = 1.0
[trajectory]
type = "hold"
position = [0.0, 0.0, -1.0]
[phases]
start = "ground"
takeoff_s = 1.5
land_s = 1.5
"""
SHORT_SCENARIO = 'name = "short-hover"\ndescription = "short-hover in still air"\nmission = "short-mission.toml"\n'


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """hex550.params from `companion px4-params hex550`, variants with one change each, and
    a short ground-start scenario."""
    d = tmp_path_factory.mktemp("px4params")
    good = d / "hex550.params"
    assert companion_main(["px4-params", "hex550", "-o", str(good)]) == 0
    text = good.read_text()

    def variant(name: str, *changes: tuple[str, str]) -> Path:
        out = text
        for old, new in changes:
            assert old in out
            out = out.replace(old, new)
        (d / name).write_text(out)
        return d / name

    (d / "short-mission.toml").write_text(SHORT_MISSION)
    (d / "short.toml").write_text(SHORT_SCENARIO)
    return {
        "good": good,
        "max1900": variant("max1900.params", *((f"PWM_MAIN_MAX{j}\t2000\t", f"PWM_MAIN_MAX{j}\t1900\t")
                                               for j in range(1, 7))),
        "norev": variant("norev.params", ("CA_R_REV\t63\t", "CA_R_REV\t0\t")),
        "loss": variant("loss.params", ("COM_OF_LOSS_T\t0.5\t", "COM_OF_LOSS_T\t0.2\t"),
                        ("COM_OBL_RC_ACT\t5\t", "COM_OBL_RC_ACT\t4\t")),
        "noev": variant("noev.params", ("EKF2_EV_CTRL\t11\t", "EKF2_EV_CTRL\t0\t")),
        "badaction": variant("badaction.params", ("COM_OBL_RC_ACT\t5\t", "COM_OBL_RC_ACT\t9\t")),
        "quadcount": variant("quadcount.params", ("CA_ROTOR_COUNT\t6\t", "CA_ROTOR_COUNT\t4\t")),
        "short": d / "short.toml",
    }


@pytest.mark.xdist_group("wall_clock")  # two processes in lockstep (see conftest.py)
def test_companion_px4_params_output_loads_into_the_sitl_and_the_flight_passes(files, tmp_path):
    out = tmp_path / "m.json"
    assert companion_main(["sim", str(files["short"]), "--px4-params", str(files["good"]), "--log",
                           str(tmp_path / "f.mcap"), "--metrics", str(out), "--quiet", "--timeout", "120"]) == 0
    m = json.loads(out.read_text())
    with open(tmp_path / "f.mcap", "rb") as fh:  # the SITL says which parameters it flew with
        texts = [orjson.loads(msg.data)["message"] for _, _, msg in make_reader(fh).iter_messages(topics=["/sitl/log"])]
    assert any(t.startswith("PX4 parameters: hex550.params, ") for t in texts), texts
    assert m["landed"] and not m["crashed"] and m["watchdog_events"] == 0 and m["link_rx_errors"] == 0
    # the file sets the flight controller up exactly as the vehicle file describes it
    ref = simulate(load_scenario(files["short"])).metrics
    assert abs(m["position_rms_m"] / ref["position_rms_m"] - 1) < 0.02


def test_a_wrong_pwm_main_max_changes_the_flight(files):
    scenario = load_scenario(files["short"])
    good = simulate(scenario, parameters=Px4Parameters.from_file(files["good"])).metrics
    wrong = simulate(scenario, parameters=Px4Parameters.from_file(files["max1900"])).metrics
    assert good["landed"] and good["position_rms_m"] == simulate(scenario).metrics["position_rms_m"]
    assert wrong["position_rms_m"] > 1.5 * good["position_rms_m"]


# -- the emulated PX4 on the simulation clock, fed real MAVLink frames or DDS samples ---------

class Fc:
    """A Simulator on the ground, armed and in OFFBOARD, fed motor commands: MOTOR_COMMANDs
    through the real MAVLink framing ("mavlink"), or OffboardControlMode + ActuatorMotors
    samples as its DDS port hands them over ("dds": the heartbeat runs 1.1 s first, as PX4
    wants before OFFBOARD)."""

    def __init__(self, params_file: Path | None, link: str = "mavlink") -> None:
        self.vehicle = load_vehicle("hex550")
        self.link = link
        params = None if params_file is None else Px4Parameters.from_file(params_file)
        self.sim = Simulator(self.vehicle, load_scenario("mission-hover"), 1, frozen=False, link=link,
                             parameters=params)
        self.mav = make_mavlink(srcSystem=1, srcComponent=191)
        self.seq = 0
        if link == "dds":
            for _ in range(110):
                self.heartbeat()
                self.sim.advance_to(self.sim.now_us + 10_000)
        self.vehicle_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)
        self.vehicle_command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4.MAIN_OFFBOARD)
        assert self.sim.autopilot.armed and self.sim.autopilot.mode is px4.OFFBOARD

    def send(self, msg) -> None:
        """Through the real framing: pack, parse, hand to the simulator."""
        (parsed,) = self.mav.parse_buffer(msg.pack(self.mav))
        self.sim.handle(parsed)

    def vehicle_command(self, command: int, p1: float, p2: float) -> None:
        if self.link == "dds":
            self.sim.handle_vehicle_command(command, (p1, p2, 0.0, 0.0), 1, 1, 1, 191)
        else:
            self.send(self.mav.command_long_encode(1, 1, command, 0, p1, p2, 0, 0, 0, 0, 0))

    def heartbeat(self) -> None:
        self.sim.handle_offboard_control_mode({"direct_actuator": True})

    def command(self, pwm_us: float, seconds: float) -> None:
        """The pulse `pwm_us` on every motor, as the companion sends it (MAVLink: the pulse;
        DDS: its normalized control with the vehicle file's output range), every 10 ms."""
        n = self.vehicle.n_rotors
        esc = self.vehicle.esc
        for _ in range(round(seconds / 0.01)):
            self.seq += 1
            if self.link == "dds":
                u = float(setpoint_from_pwm(np.array([pwm_us]), esc.pwm_min_us, esc.pwm_max_us, esc.reversible)[0])
                self.heartbeat()
                assert self.sim.handle_actuator_motors([u] * n + [math.nan] * (12 - n), (1 << n) - 1)
            else:
                cmd = MotorCommand.build(target_system=1, target_component=1, seq=self.seq,
                                         time_usec=self.sim.now_us, setpoint=np.zeros(n), pwm=np.full(n, pwm_us))
                self.send(cmd.encode(self.mav))
            self.sim.advance_to(self.sim.now_us + 10_000)

    def texts(self) -> list[str]:
        return [m.text for kind, m in self.sim.take_outputs() if kind == "mavlink" and m.get_type() == "STATUSTEXT"]


@pytest.mark.parametrize("link", ["mavlink", "dds"])
@pytest.mark.parametrize(("variant", "expected_pulse_us"), [
    ("good", 1700.0),  # the pulse the companion asked for
    ("max1900", 1450.0 + 0.4 * 450.0),  # command 0.4 of 1000..2000 mapped onto 1000..1900
    ("norev", 1000.0 + 0.4 * 1000.0),  # CA_R_REV clear: [0, 1] onto 1000..2000: a reverse pulse for a 3D ESC
])
def test_the_escs_see_the_pulse_px4s_output_mapping_gives(files, variant, expected_pulse_us, link):
    fc = Fc(files[variant], link)
    fc.command(1700.0, 0.5)  # 8 ESC time constants: the rotors have settled
    speed = fc.vehicle.esc.speed(np.array([expected_pulse_us]))[0]
    np.testing.assert_allclose(fc.sim.plant.rotor_speeds, speed, rtol=0.01)
    if variant == "norev":
        assert np.all(fc.sim.plant.rotor_speeds < 0)  # the rotors turn backwards


def test_offboard_loss_timeout_and_action_come_from_the_parameters(files):
    """DDS: PX4 leaves OFFBOARD when OffboardControlMode is COM_OF_LOSS_T old (0.5 s from
    the vehicle file; 0.2 s in the file) and then runs COM_OBL_RC_ACT (hold; land)."""
    default, loaded = Fc(files["good"], "dds"), Fc(files["loss"], "dds")
    for fc in (default, loaded):
        fc.command(1500.0, 0.05)
        fc.texts()  # what came before
        fc.sim.advance_to(fc.sim.now_us + 250_000)  # 0.26 s after the last heartbeat
    assert default.sim.autopilot.mode is px4.OFFBOARD  # still holding the last command
    assert loaded.sim.autopilot.mode is px4.AUTO_LAND
    assert "Failsafe: companion stream lost, landing" in loaded.texts()
    default.sim.advance_to(default.sim.now_us + 250_000)  # 0.51 s
    assert default.sim.autopilot.mode is px4.AUTO_LOITER
    assert "Failsafe: companion stream lost, holding position" in default.texts()


def test_vision_not_fused_without_ekf2_ev_ctrl(files):
    for variant, valid in (("good", True), ("noev", False)):
        fc = Fc(files[variant])
        fc.send(fc.mav.vision_position_estimate_encode(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        assert fc.sim.estimator.position_valid(fc.sim.now_s) is valid


@pytest.mark.parametrize(("variant", "words"), [
    ("badaction", "COM_OBL_RC_ACT = 9: not an offboard-loss action of PX4 (0 position, "),
    ("quadcount", "CA_ROTOR_COUNT = 4: the vehicle file hex550.toml has 6 rotors"),
])
def test_sitl_serve_refuses_parameters_it_cannot_emulate_naming_them(files, capsys, variant, words):
    assert sitl_cli.main(["serve", "hover", "--mavlink", "udpin:127.0.0.1:0", "--mocap", "127.0.0.1:9",
                          "--px4-params", str(files[variant])]) == 2
    assert words in capsys.readouterr().err


# -- the parameter protocol over a real socket ----------------------------------------------------

def test_parameters_are_read_over_mavlinks_parameter_protocol(files):
    expected = read_params(files["good"])
    scenario = load_scenario("hover")
    mocap = Mocap()
    st = ServerThread(ServerConfig(scenario=scenario, vehicle=load_vehicle("hex550"), mavlink="udpin:127.0.0.1:0",
                                   mocap=mocap.address, seed=1, lockstep=False,
                                   px4_params=Px4Parameters.from_file(files["good"])))
    c = Client(udp_port=st.port)
    try:
        c.heartbeat()
        c.send(c.mav.param_request_list_encode(1, 1))
        got: dict[int, object] = {}
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and (not got or len(got) < next(iter(got.values())).param_count):
            m = c.wait_type("PARAM_VALUE", 2.0)
            got[m.param_index] = m
        count = next(iter(got.values())).param_count
        assert len(got) == count >= len(expected)
        values = {}
        for m in got.values():
            raw = m.param_value
            values[m.param_id] = struct.unpack("<i", struct.pack("<f", raw))[0] if m.param_type == INT32 else raw
            if m.param_id in expected:
                assert m.param_type == expected[m.param_id].type
        for name, e in expected.items():
            assert values[name] == pytest.approx(e.value, rel=1e-6), name
        assert values["PWM_MAIN_MAX1"] == 2000 and values["UXRCE_DDS_CFG"] == 102  # bytewise INT32
        # by name, by index; a wrong target gets nothing
        c.send(c.mav.param_request_read_encode(1, 1, b"CA_R_REV", -1))
        m = c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "CA_R_REV", 2.0)
        assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 63
        index = got[5].param_index
        c.send(c.mav.param_request_read_encode(1, 1, b"", index))
        assert c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == index, 2.0).param_id == got[5].param_id
        c.send(c.mav.param_request_read_encode(7, 1, b"CA_R_REV", -1))
        with pytest.raises(TimeoutError):
            c.wait(lambda m: m.get_type() == "PARAM_VALUE", 0.3)
        assert st.server.sim.counters.not_for_us == 1
    finally:
        st.stop()
        c.close()
        mocap.close()
