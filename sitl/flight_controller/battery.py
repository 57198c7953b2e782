"""The emulated PX4's view of the battery: what its `battery` library estimates and reports
from the measured voltage and current (PX4's `battery_status`).

PX4 (src/lib/battery) estimates the state of charge two ways: from the voltage, linearly
between `BAT1_V_EMPTY` and `BAT1_V_CHARGED` per cell after compensating the sag with the
internal resistance `BAT1_R_INTERNAL`; and, with `BAT1_CAPACITY` set, by counting the
charge drawn from the voltage-based estimate at power-up. Emulated here: the voltage-based
start, then counting (PX4's slow correction of the count toward the voltage estimate is
left out: over a flight it moves the estimate by well under a percent). Its warning level
rises through `BAT_LOW_THR`, `BAT_CRIT_THR`, `BAT_EMERGEN_THR` of the remaining charge and
never falls back during a flight, as PX4's does.

Units: V, A, mAh, s; `remaining` 0..1, as in battery_status.
"""

from __future__ import annotations

from dataclasses import dataclass

WARNING_NONE, WARNING_LOW, WARNING_CRITICAL, WARNING_EMERGENCY = 0, 1, 2, 3  # battery_status.warning


@dataclass(frozen=True)
class Px4BatteryParameters:
    """PX4's battery parameters (their PX4 names and defaults)."""
    capacity_mah: float  # BAT1_CAPACITY
    cells: int  # BAT1_N_CELLS
    v_empty: float = 3.6  # BAT1_V_EMPTY, per cell (V)
    v_charged: float = 4.05  # BAT1_V_CHARGED, per cell (V)
    r_internal_ohm: float = 0.005  # BAT1_R_INTERNAL, per cell
    low: float = 0.15  # BAT_LOW_THR
    critical: float = 0.07  # BAT_CRIT_THR
    emergency: float = 0.05  # BAT_EMERGEN_THR


class Px4BatteryEstimate:
    def __init__(self, params: Px4BatteryParameters) -> None:
        self.p = params
        self._start_soc: float | None = None
        self.discharged_mah = 0.0
        self.remaining = 1.0
        self.warning = WARNING_NONE
        self._current_average_a: float | None = None

    def voltage_soc(self, voltage_v: float, current_a: float) -> float:
        """PX4's voltage-based state of charge, sag compensated (0..1)."""
        p = self.p
        cell = voltage_v / p.cells + current_a * p.r_internal_ohm
        return min(max((cell - p.v_empty) / (p.v_charged - p.v_empty), 0.0), 1.0)

    def update(self, voltage_v: float, current_a: float, dt_s: float) -> None:
        """One measurement of the pack's voltage and current, `dt_s` after the last one."""
        if self._start_soc is None:
            self._start_soc = self.voltage_soc(voltage_v, current_a)
        else:
            self.discharged_mah += current_a * dt_s / 3.6
        a = self._current_average_a
        self._current_average_a = current_a if a is None else a + min(dt_s / 5.0, 1.0) * (current_a - a)  # ~5 s average
        self.remaining = max(0.0, self._start_soc - self.discharged_mah / self.p.capacity_mah)
        level = (WARNING_EMERGENCY if self.remaining < self.p.emergency else WARNING_CRITICAL
                 if self.remaining < self.p.critical else WARNING_LOW if self.remaining < self.p.low else WARNING_NONE)
        self.warning = max(self.warning, level)

    def status(self, timestamp_us: int, voltage_v: float, current_a: float) -> dict:
        """battery_status as PX4 publishes it (its field names; the rest zero)."""
        avg = self._current_average_a or 0.0
        left_mah = self.remaining * self.p.capacity_mah
        return {
            "timestamp": timestamp_us, "connected": True, "voltage_v": voltage_v, "current_a": current_a,
            "current_average_a": avg, "discharged_mah": self.discharged_mah, "remaining": self.remaining, "scale": 1.0,
            "time_remaining_s": 3.6 * left_mah / avg if avg > 0.1 else float("nan"), "temperature": float("nan"),
            "cell_count": self.p.cells, "capacity": round(self.p.capacity_mah), "warning": self.warning,
            "voltage_cell_v": [voltage_v / self.p.cells] * self.p.cells,
            "internal_resistance_estimate": self.p.r_internal_ohm,
        }
