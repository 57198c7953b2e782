"""Test harness for `sitl serve`: a server in a thread on free ports, and a small
companion-side client speaking real MAVLink 2 (pymavlink framing) over a real socket or
serial line, with a mocap socket. Helpers only; the tests are in the other test_sitl_*
files.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import threading
import time
from pathlib import Path

import numpy as np
import orjson
from mcap.reader import make_reader

from companion.links import mocap_datagram
from sitl.scenario import Scenario, load_scenario
from companion.config.vehicle import Vehicle, load_vehicle
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import MotorCommand, make_mavlink
from sitl.server import ServerConfig, SitlServer

COMPANION_SYS, COMPANION_COMP = 1, 191
MODE_FLAG = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def free_port() -> int:
    """A UDP port on loopback nobody holds now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def messages(path: Path, *topics: str) -> list[tuple[str, int, dict]]:
    """(topic, log time ns, message) of the records of `topics` in an MCAP flight log, read with mcap's reader."""
    with open(path, "rb") as fh:
        return [(c.topic, m.log_time, orjson.loads(m.data)) for _, c, m in make_reader(fh).iter_messages(topics=list(topics))]


def scenario_from(text: str, tmp_path: Path, name: str = "test") -> Scenario:
    """A scenario from TOML text (written to tmp_path, loaded as `load_scenario` would)."""
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return load_scenario(path)


def hover_with(**tables: str) -> str:
    """The shipped hover scenario's TOML with extra tables appended (e.g. mocap = '...')."""
    base = (Path(__file__).resolve().parent.parent / "sitl" / "scenarios" / "hover.toml").read_text()
    return base + "".join(f"\n[{name}]\n{body}\n" for name, body in tables.items())


class Mocap:
    """The companion's mocap socket (bound first, so the server can be told where to send)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.address = "127.0.0.1:%d" % self.sock.getsockname()[1]

    def drain(self) -> list[mocap_datagram.MocapSample]:
        out = []
        while True:
            try:
                out.append(mocap_datagram.decode(self.sock.recv(4096)))
            except BlockingIOError:
                return out

    def close(self) -> None:
        self.sock.close()


class Client:
    """The companion's MAVLink side: sysid 1, compid 191, over a UDP socket (to a udpin
    server) or a file descriptor (a serial line)."""

    def __init__(self, *, udp_port: int | None = None, fd: int | None = None) -> None:
        self.mav = make_mavlink(srcSystem=COMPANION_SYS, srcComponent=COMPANION_COMP)
        self.sock = None
        self.fd = fd
        if udp_port is not None:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            self.sock.bind(("127.0.0.1", 0))
            self.sock.setblocking(False)
            self.peer = ("127.0.0.1", udp_port)
        self.seq = 0
        self.pending: list = []  # messages received but not yet consumed

    # -- raw I/O ---------------------------------------------------------------------
    def fileno(self) -> int:
        return self.sock.fileno() if self.sock is not None else self.fd

    def write(self, data: bytes) -> None:
        if self.sock is not None:
            self.sock.sendto(data, self.peer)
        else:
            os.write(self.fd, data)

    def send(self, msg) -> None:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.write(data)

    def read(self, timeout_s: float) -> list:
        """The decodable messages pending now, waiting up to `timeout_s` for the first."""
        r, _, _ = select.select([self.fileno()], [], [], timeout_s)
        out = []
        while r:
            data = self.sock.recv(65535) if self.sock is not None else os.read(self.fd, 65536)
            out += [m for m in (self.mav.parse_buffer(data) or []) if m.get_msgId() >= 0]
            r, _, _ = select.select([self.fileno()], [], [], 0)
        return out

    def read_for(self, duration_s: float) -> list:
        """Every message that arrives during `duration_s`."""
        end = time.monotonic() + duration_s
        out = []
        while (left := end - time.monotonic()) > 0:
            out += self.read(left)
        return out

    # -- helpers ---------------------------------------------------------------------
    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                            0, 0, mavlink.MAV_STATE_ACTIVE))

    def wait(self, predicate, timeout_s: float = 5.0, drop_earlier: bool = False):
        """The first message (pending or new) for which `predicate(msg)` holds; earlier ones
        are kept for later waits, or dropped with `drop_earlier`."""
        deadline = time.monotonic() + timeout_s
        while True:
            for i, m in enumerate(self.pending):
                if predicate(m):
                    found = self.pending.pop(i)
                    if drop_earlier:
                        del self.pending[:i]
                    return found
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no matching message")
            self.pending += self.read(min(left, 0.05))
            del self.pending[:-2000]

    def wait_type(self, kind: str, timeout_s: float = 5.0):
        return self.wait(lambda m: m.get_type() == kind, timeout_s)

    def command(self, command: int, *params: float, timeout_s: float = 5.0, drop_earlier: bool = False,
                attempts: int = 1) -> int:
        """Send a COMMAND_LONG to the FC, up to `attempts` times (UDP may lose one), waiting
        `timeout_s` each; the COMMAND_ACK result (see `wait` for `drop_earlier`)."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(attempts):
            self.send(self.mav.command_long_encode(1, 1, command, attempt, *p))
            try:
                return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s,
                                 drop_earlier).result
            except TimeoutError:
                if attempt == attempts - 1:
                    raise

    def arm(self) -> int:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def set_mode(self, main: int, sub: int = 0, drop_earlier: bool = False) -> int:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, MODE_FLAG, main, sub, drop_earlier=drop_earlier)

    def motor_command(self, time_usec: int, pwm: np.ndarray) -> None:
        self.seq += 1
        cmd = MotorCommand.build(target_system=1, target_component=1, seq=self.seq, time_usec=time_usec,
                                 setpoint=np.zeros(len(pwm)), pwm=np.rint(pwm))
        self.send(cmd.encode(self.mav))

    def vision(self, sample: mocap_datagram.MocapSample) -> None:
        self.send(self.mav.vision_position_estimate_encode(sample.time_usec, *sample.position, 0.0, 0.0, 0.0))

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()


class ServerThread:
    """`SitlServer` serving in a thread."""

    def __init__(self, config: ServerConfig) -> None:
        self.server = SitlServer(config)
        self.thread = threading.Thread(target=self.server.serve, name="sitl", daemon=True)
        self.thread.start()

    @property
    def port(self) -> int:
        return self.server.port.link.transport.local_address[1]

    def stop(self) -> None:
        self.server.stop()
        self.thread.join(10.0)
        assert not self.thread.is_alive()


@contextlib.contextmanager
def serving(scenario: Scenario | str = "hover", *, vehicle: Vehicle | str | None = None, lockstep: bool = True,
            seed: int | None = None, log_path: Path | None = None, mavlink_conn: str = "udpin:127.0.0.1:0",
            timeout_s: float = 0.25):
    """A server in a thread, a mocap socket it sends to and (for UDP) a connected client:
    yields (server thread, client or None, mocap)."""
    scenario = load_scenario(scenario) if isinstance(scenario, str) else scenario
    vehicle = load_vehicle(vehicle or scenario.vehicle) if not isinstance(vehicle, Vehicle) else vehicle
    mocap = Mocap()
    st = ServerThread(ServerConfig(scenario=scenario, vehicle=vehicle, mavlink=mavlink_conn, mocap=mocap.address,
                                   seed=scenario.seed if seed is None else seed, lockstep=lockstep,
                                   log_path=log_path, lockstep_timeout_s=timeout_s))
    client = Client(udp_port=st.port) if mavlink_conn.startswith("udpin") else None
    try:
        if client is not None:
            client.heartbeat()
        yield st, client, mocap
    finally:
        st.stop()
        if client is not None:
            client.close()
        mocap.close()
