"""The simulated flight battery: a lithium-polymer pack drained by the rotors.

The pack is an open-circuit voltage that falls with the charge drawn (a LiPo cell's
discharge curve, `CELL_OCV_V`) behind an internal resistance: the terminal voltage sags
with the current, and the current is what the rotors' shaft power needs at that voltage,

    P = P_shaft / efficiency + V I_avionics,    V = E(soc) - R I,    P = V I
    =>  I = (E - sqrt(E^2 - 4 R P)) / (2 R)

(the smaller root: the pack's operating point below its maximum-power point E/2). Asked
for more than its maximum power E^2 / (4 R), the pack gives that and its voltage is E / 2.
The shaft power of rotor j is |Q_j w_j|, its drag torque times its speed, from the plant's
own airframe (`sitl.plant.airframe`). State of charge is counted in mAh. A scenario's
`[battery]` table sets the pack (docs/files.md); without one the plant has an ideal supply.

Units: V, A, ohm, W, mAh, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.config.validated_toml import Table

# A LiPo cell's open-circuit voltage at 0, 5, ..., 100 % state of charge (V): the usual
# resting-voltage table of hobby packs.
CELL_OCV_V = np.array([3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84,
                       3.85, 3.87, 3.91, 3.95, 3.98, 4.02, 4.08, 4.11, 4.15, 4.20])
_SOC_GRID = np.linspace(0.0, 1.0, CELL_OCV_V.size)


@dataclass(frozen=True)
class BatterySpec:
    capacity_mah: float
    cells: int
    start_percent: float  # state of charge at power-up
    internal_resistance_ohm: float  # the whole pack's, wiring included
    efficiency: float  # rotor shaft power / electrical power into the ESCs
    avionics_current_a: float  # flight controller, companion, receiver: drawn whatever the rotors do


def parse_battery(t: Table) -> BatterySpec:
    """`[battery]` of a scenario (see docs/files.md)."""
    spec = BatterySpec(
        capacity_mah=t.number("capacity_mah", positive=True),
        cells=t.integer("cells", lo=1, hi=14),
        start_percent=t.number("start_percent", 100.0, lo=0.0, hi=100.0),
        internal_resistance_ohm=t.number("internal_resistance_ohm", 0.02, positive=True),
        efficiency=t.number("efficiency", 0.7, positive=True, hi=1.0),
        avionics_current_a=t.number("avionics_current_a", 0.5, nonnegative=True),
    )
    t.finish()
    return spec


def cell_open_circuit_voltage(soc: float) -> float:
    """A cell's resting voltage (V) at state of charge `soc` (0..1; clipped)."""
    return float(np.interp(min(max(soc, 0.0), 1.0), _SOC_GRID, CELL_OCV_V))


def shaft_power(drag_torque: np.ndarray, speed: np.ndarray) -> float:
    """The rotors' mechanical power (W): sum of |Q_j w_j| (drag torque N m, speed rad/s)."""
    return float(np.abs(drag_torque * speed).sum())


class Battery:
    """The pack's state; `draw` advances it over a step."""

    def __init__(self, spec: BatterySpec) -> None:
        self.spec = spec
        self.discharged_mah = spec.capacity_mah * (1.0 - spec.start_percent / 100.0)
        self.current_a = spec.avionics_current_a
        self.voltage_v = self.open_circuit_voltage_v - spec.internal_resistance_ohm * self.current_a
        self.saturated = False  # asked for more than the pack's maximum power at the last step

    @property
    def soc(self) -> float:
        """State of charge, 0..1 (0: the pack is flat)."""
        return max(0.0, 1.0 - self.discharged_mah / self.spec.capacity_mah)

    @property
    def open_circuit_voltage_v(self) -> float:
        return self.spec.cells * cell_open_circuit_voltage(self.soc)

    def draw(self, shaft_power_w: float, dt_s: float) -> None:
        """The rotors' shaft power `shaft_power_w` for `dt_s` seconds."""
        if not (math.isfinite(shaft_power_w) and shaft_power_w >= 0.0 and dt_s >= 0.0):
            raise ValueError(f"battery draw of {shaft_power_w} W for {dt_s} s")
        s = self.spec
        e, r = self.open_circuit_voltage_v, s.internal_resistance_ohm
        # electrical power at the terminals: the rotors' through the ESCs and motors, and the
        # avionics' (a constant current at the terminal voltage, taken at the open-circuit one)
        p = shaft_power_w / s.efficiency + e * s.avionics_current_a
        disc = e * e - 4.0 * r * p
        self.saturated = disc < 0.0
        current = e / (2.0 * r) if self.saturated else (e - math.sqrt(disc)) / (2.0 * r)
        if self.soc <= 0.0:
            current = 0.0  # (a flat pack: its protection has cut it off)
        self.current_a = current
        self.voltage_v = e - r * current
        self.discharged_mah += current * dt_s / 3.6
