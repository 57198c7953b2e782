"""What `sitl serve --log` records: an MCAP flight log on the simulation epoch.

Channels (schemas in `companion.flightlog.schema`):

- `/truth`: the true vehicle state at every attitude sample (the control period),
  `truth_message`;
- `/bridge_status`: the bridge's status at its stream rate, as the companion logs it;
- `/event`: arming, mode changes, handback, failsafe actions, touchdown, injected rotor
  failures (`rotor_failure_injected`, detail `{"rotor": n}`);
- `/log`: the STATUSTEXT lines and the SITL's own notices;
- `/link`: the link counters (received, rejected by reason, sent), about once a second.

`/truth` and `/bridge_status` records are taken when they happen (a copy of the state)
and written later by `write_pending`, in the order taken: in real time once a step's
outputs have gone out; in lockstep one record at a time while the server waits for the
companion's command, so the writing fills the wait instead of sitting between the
command's arrival and its handling (`sitl.server`).
The file is flushed at least once a second of wall time (`tick`) and closed cleanly by
`close` (pending records first), so a terminated SITL leaves a readable log.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from pathlib import Path


import numpy as np

from companion.config.vehicle import Vehicle
from companion.flightlog.recorder import bridge_status_message
from companion.flightlog.writer import FlightLog
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import BridgeStatus
from sitl.flight_controller.ulog import UlogEncoder
from sitl.plant import dynamics as plant_dynamics
from sitl.plant.vehicle import SimulatedVehicle
from sitl.scenario import Scenario

FLUSH_INTERVAL_S = 1.0
LOG_NAME = "sitl"


def open_sim_log(path: str | Path, scenario: Scenario, vehicle: Vehicle, seed: int, runner: str,
                 airframe_path: Path | None = None) -> FlightLog:
    """A flight log on the simulation epoch, with the files the flight was made of attached
    (vehicle, mission, scenario, airframe)."""
    log = FlightLog(path, epoch="sim", metadata={
        "vehicle": vehicle.name, "mission": scenario.mission.name, "scenario": scenario.name, "seed": seed,
        "runner": runner, "n_rotors": vehicle.n_rotors,
        "control_rate_hz": scenario.mission.control_rate_hz or vehicle.control.rate_hz,
    })
    log.attach_files(vehicle=vehicle.path, mission=scenario.mission.path, scenario=scenario.path, airframe=airframe_path)
    return log


def truth_message(sim: SimulatedVehicle, t: float, x: np.ndarray, rotor_speeds: np.ndarray, failed_rotor: int) -> dict:
    """The `/truth` message of `sim`'s plant at t (s), from its state vector `x` (13,) and
    rotor speeds (rad/s) then (the plant's own arrays, or a copy taken at t)."""
    rot, tr = sim.true_disturbances(t)
    euler, _ = plant_dynamics.euler_and_tilt(x)
    return {"t": t, "position": x[0:3], "velocity": x[3:6], "quaternion": x[6:10], "euler": euler,
            "body_rates": x[10:13], "rotor_speeds": rotor_speeds, "disturbance_rotation": rot,
            "disturbance_translation": tr, "failed_rotor": failed_rotor}


def _level(severity: int) -> int:
    """MAV_SEVERITY -> `logging` level."""
    if severity <= mavlink.MAV_SEVERITY_CRITICAL:
        return logging.CRITICAL
    if severity == mavlink.MAV_SEVERITY_ERROR:
        return logging.ERROR
    if severity == mavlink.MAV_SEVERITY_WARNING:
        return logging.WARNING
    return logging.DEBUG if severity == mavlink.MAV_SEVERITY_DEBUG else logging.INFO


class SitlLog:
    def __init__(self, log: FlightLog, owns_log: bool = True) -> None:
        """Records into `log`; `close` closes it when `owns_log` (the in-process runner
        shares its log with the companion's recorder and closes it itself)."""
        self._log = log
        self._owns_log = owns_log
        self._flushed_at = time.monotonic()
        self._pending: deque[tuple] = deque()  # (topic, t_us, what to write it from)

    @classmethod
    def open(cls, path: str | Path, scenario: Scenario, vehicle: Vehicle, seed: int,
             airframe_path: Path | None = None) -> "SitlLog":
        return cls(open_sim_log(path, scenario, vehicle, seed, runner="sitl", airframe_path=airframe_path))

    def truth(self, t_us: int, plant: SimulatedVehicle) -> None:
        """The true state of `plant` now (t_us), written by a later `write_pending`."""
        self._pending.append(("/truth", t_us, (plant, plant.state.x.copy(), plant.rotor_speeds.copy(), plant.failed_rotor)))

    def deck(self, t_us: int, plant: SimulatedVehicle) -> None:
        """The deck's true position and velocity now (`/deck`), written by a later `write_pending`."""
        position, velocity = plant.deck_truth()
        self._pending.append(("/deck", t_us, {"t": t_us / 1e6, "position": position, "velocity": velocity,
                                              "on_deck": plant.on_deck, "touchdown": plant.deck_touchdown() or {}}))

    def bridge_status(self, t_us: int, msg: mavlink.MAVLink_bridge_status_message) -> None:
        """A BRIDGE_STATUS sent at t_us, written by a later `write_pending`."""
        self._pending.append(("/bridge_status", t_us, msg))

    @property
    def pending(self) -> int:
        """Records taken and not yet written."""
        return len(self._pending)

    def write_pending(self, limit: int | None = None) -> None:
        """Write the records taken and not yet written, oldest first (at most `limit`)."""
        pending = self._pending
        for _ in range(len(pending) if limit is None else min(limit, len(pending))):
            topic, t_us, source = pending.popleft()
            if topic == "/truth":
                message = truth_message(source[0], t_us / 1e6, *source[1:])
            elif topic == "/deck":
                message = source
            else:
                message = bridge_status_message(t_us / 1e6, BridgeStatus.from_message(source))
            self._log.write(topic, t_us * 1000, message)

    def event(self, t_us: int, kind: str, detail: dict) -> None:
        self._log.event(t_us * 1000, kind, **detail)

    def text(self, t_us: int, severity: int, text: str) -> None:
        """A line on /log; `severity` is a MAV_SEVERITY."""
        self._log.text(t_us * 1000, _level(severity), text, name=LOG_NAME)

    def link(self, t_us: int, counters: dict[str, int]) -> None:
        self._log.write("/link", t_us * 1000, {"t": t_us / 1e6, **counters})

    def tick(self) -> None:
        """Flush if a second of wall time has passed since the last flush."""
        now = time.monotonic()
        if now - self._flushed_at >= FLUSH_INTERVAL_S:
            self._log.flush()
            self._flushed_at = now

    def close(self) -> None:
        self.write_pending()
        if self._owns_log:
            self._log.close()


class UlogFile:
    """The emulated PX4's ULog (`sitl.flight_controller.ulog.UlogEncoder`) written to `path`
    as the flight goes: each message appended whole, so a crash leaves a file that reads to
    its last message; `flush` at least once a second of wall time keeps it on disk."""

    def __init__(self, path: str | Path, encoder: UlogEncoder) -> None:
        self.path = Path(path)
        self.encoder = encoder
        self._fh = open(self.path, "wb")
        self._fh.write(encoder.definitions())
        self._fh.flush()

    def write(self, topic: str, values: dict, instance: int = 0) -> None:
        self._fh.write(self.encoder.data(topic, values, instance))

    def log(self, level: int, timestamp_us: int, text: str) -> None:
        self._fh.write(self.encoder.logged(level, timestamp_us, text))

    def flush(self) -> None:
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> "UlogFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
