"""The simulated battery (sitl/plant/battery.py) and the emulated PX4's estimate of it
(sitl/flight_controller/battery.py)."""

from __future__ import annotations

import pytest

from companion.config.validated_toml import ConfigError, Table
from sitl.flight_controller.battery import (WARNING_CRITICAL, WARNING_EMERGENCY, WARNING_LOW, WARNING_NONE,
                                            Px4BatteryEstimate, Px4BatteryParameters)
from sitl.plant.battery import Battery, BatterySpec, cell_open_circuit_voltage, parse_battery

SPEC = BatterySpec(capacity_mah=5000.0, cells=4, start_percent=100.0, internal_resistance_ohm=0.02, efficiency=0.7,
                   avionics_current_a=0.5)


def test_a_full_pack_rests_at_4_2_volts_a_cell_and_sags_with_the_load():
    b = Battery(SPEC)
    assert b.open_circuit_voltage_v == pytest.approx(16.8)
    b.draw(0.0, 0.01)
    rest = b.voltage_v
    e, r = b.open_circuit_voltage_v, SPEC.internal_resistance_ohm
    b.draw(300.0, 0.01)  # about a 550 mm hexrotor's hover
    # P = V I with V = E - R I: the current the rotors need at the sagging voltage
    assert b.voltage_v == pytest.approx(e - r * b.current_a)
    assert b.voltage_v * b.current_a == pytest.approx(300.0 / 0.7 + e * 0.5, rel=1e-9)
    assert b.voltage_v < rest - 0.5
    assert not b.saturated


def test_charge_is_counted_and_the_voltage_falls_as_the_pack_drains():
    b = Battery(SPEC)
    volts = []
    for _ in range(6):
        for _ in range(600):  # a minute at 1 kHz... in 0.1 s steps
            b.draw(300.0, 0.1)
        volts.append(b.open_circuit_voltage_v)
    drawn = b.discharged_mah
    assert 0.0 < drawn < SPEC.capacity_mah
    assert all(a > c for a, c in zip(volts, volts[1:]))
    # about 28 A for 6 minutes: 2.8 Ah
    assert drawn == pytest.approx(b.current_a * 360.0 / 3.6, rel=0.05)


def test_a_pack_asked_beyond_its_maximum_power_gives_that_and_sits_at_half_its_voltage():
    b = Battery(SPEC)
    e, r = b.open_circuit_voltage_v, SPEC.internal_resistance_ohm
    b.draw(10 * e * e / (4 * r), 0.01)
    assert b.saturated and b.voltage_v == pytest.approx(e / 2)


def test_a_flat_pack_delivers_nothing():
    b = Battery(BatterySpec(100.0, 3, 1.0, 0.05, 0.7, 0.5))
    for _ in range(100):
        b.draw(200.0, 1.0)
    assert b.soc == 0.0 and b.current_a == 0.0 and b.voltage_v == pytest.approx(3 * 3.27)


def test_a_bad_draw_is_refused():
    with pytest.raises(ValueError):
        Battery(SPEC).draw(float("nan"), 0.01)


def test_the_discharge_curve_is_monotone_and_clipped():
    socs = [i / 100 for i in range(101)]
    v = [cell_open_circuit_voltage(s) for s in socs]
    assert all(a < b for a, b in zip(v, v[1:]))
    assert cell_open_circuit_voltage(-1.0) == v[0] and cell_open_circuit_voltage(2.0) == v[-1]


def test_the_table_is_validated_by_name():
    spec = parse_battery(Table({"capacity_mah": 5000, "cells": 4, "start_percent": 60}, "s.toml", "battery"))
    assert spec.start_percent == 60.0 and spec.internal_resistance_ohm == 0.02
    with pytest.raises(ConfigError, match="battery.cells: must be >= 1"):
        parse_battery(Table({"capacity_mah": 5000, "cells": 0}, "s.toml", "battery"))
    with pytest.raises(ConfigError, match="battery.capacity_mah: missing"):
        parse_battery(Table({"cells": 4}, "s.toml", "battery"))
    with pytest.raises(ConfigError, match="did you mean 'start_percent'"):
        parse_battery(Table({"capacity_mah": 5000, "cells": 4, "start_precent": 50}, "s.toml", "battery"))


def test_px4s_estimate_follows_the_pack_and_raises_its_warnings_in_order():
    spec = BatterySpec(capacity_mah=5000.0, cells=4, start_percent=40.0, internal_resistance_ohm=0.02, efficiency=0.7,
                       avionics_current_a=0.5)
    pack = Battery(spec)
    px4 = Px4BatteryEstimate(Px4BatteryParameters(capacity_mah=5000.0, cells=4, r_internal_ohm=0.005))
    px4.update(pack.voltage_v, pack.current_a, 0.0)  # at rest: the start from the voltage
    start = px4.remaining
    assert 0.2 < start < 0.6  # PX4's linear voltage estimate of a 40 % LiPo
    warnings = [px4.warning]
    while pack.soc > 0.0:
        pack.draw(300.0, 0.5)
        px4.update(pack.voltage_v, pack.current_a, 0.5)
        warnings.append(px4.warning)
        # the count follows the pack: its drop since power-up is the charge drawn
        assert start - px4.remaining == pytest.approx(
            min(start, (pack.discharged_mah - 3000.0) / 5000.0), abs=1e-6)
    assert warnings == sorted(warnings)
    assert {WARNING_NONE, WARNING_LOW, WARNING_CRITICAL, WARNING_EMERGENCY} <= set(warnings)
    status = px4.status(123, pack.voltage_v, pack.current_a)
    assert status["remaining"] == pytest.approx(max(0.0, start - (pack.discharged_mah - 3000.0) / 5000.0), abs=1e-6)
    assert status["warning"] == WARNING_EMERGENCY and status["cell_count"] == 4
