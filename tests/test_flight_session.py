"""The flight session's watchdogs (companion/flight/session.py), on a real FlightSession fed
samples by hand: an attitude gap, a non-finite attitude sample and an out-of-range or
non-finite controller output each do what the safety rules say."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from companion.config.mission import load_mission
from companion.config.vehicle import load_vehicle
from companion.flight.plan import Phase
from companion.flight.session import ATTITUDE_GAP_PERIODS, FlightSession, controller_options

T = 0.01  # the hover mission's control period
HOVER = np.array([0.0, 0.0, -1.0])


@pytest.fixture(scope="module")
def warm() -> FlightSession:
    vehicle, mission = load_vehicle("hex550"), load_mission("hover")
    s = FlightSession(vehicle, mission, controller_options(mission, vehicle))
    s.warm_up()
    return s


@pytest.fixture
def session(warm) -> FlightSession:
    """A session in control, hovering, after ten good ticks (t = 0 .. 0.09 s)."""
    s = copy.deepcopy(warm)
    s.begin(0.0, HOVER)
    for k in range(10):
        assert s.tick(k * T, HOVER, np.zeros(3), 0.0).pwm is not None
        s.finish_tick()
    assert s.phase.commanding and s.period_s == pytest.approx(T)
    return s


def _assert_stopped_for_good(s: FlightSession, t: float, words: str) -> None:
    assert s.phase == Phase.FAILSAFE and s.finished and words in s.stop_reason
    for k in range(1, 4):  # nothing, ever again, however good the samples
        r = s.tick(t + k * T, HOVER, np.zeros(3), 0.0)
        assert r.pwm is None and r.reason is None


def test_an_attitude_gap_longer_than_three_periods_stops_commanding(session):
    s = session
    limit = ATTITUDE_GAP_PERIODS * T
    r = s.tick(0.09 + limit, HOVER, np.zeros(3), 0.0)  # a gap of exactly the limit is flown through
    assert r.pwm is not None and r.reason is None
    t = 0.09 + limit + limit + 0.002  # 32 ms after the last sample
    r = s.tick(t, HOVER, np.zeros(3), 0.0)
    assert r.pwm is None and "attitude stale" in r.reason and "32 ms" in r.reason
    _assert_stopped_for_good(s, t, "attitude stale")


def test_a_non_finite_attitude_sample_is_dropped_and_the_flight_goes_on(session):
    s = session
    twin = copy.deepcopy(s)  # the same session, never given the bad sample
    for bad in ([math.nan, 0.0, 0.0], [0.0, math.inf, 0.0], [0.0, 0.0, -math.inf]):
        r = s.tick(0.10, HOVER, np.array(bad), 0.0)
        assert r.pwm is None and "non-finite" in r.reason
    assert s.dropped_samples == 3 and s.phase.commanding and s.stop_reason is None
    # the next good sample (20 ms after the last good one: no gap) flies, and the dropped
    # samples left no trace in the controller: the same command as the twin's
    r, ref = s.tick(0.11, HOVER, np.zeros(3), 0.0), twin.tick(0.11, HOVER, np.zeros(3), 0.0)
    assert r.pwm is not None and np.all(np.isfinite(r.pwm))
    np.testing.assert_array_equal(r.pwm, ref.pwm)


@pytest.mark.parametrize("corrupt", ["w_model", "Xt"])
def test_a_non_finite_controller_output_stops_commanding(session, corrupt):
    """A NaN in the controller's state (modelled rotor speeds, or the translational
    observer) makes its thrust NaN; the allocation and the ESC map's clamp would turn that
    into finite pulses (all rotors stopped, in the air), so the session checks the wrench."""
    s = session
    getattr(s.controller.state, corrupt)[:] = math.nan
    r = s.tick(0.10, HOVER, np.zeros(3), 0.0)
    assert r.pwm is None and "controller output not finite or outside the pulse limits" in r.reason
    _assert_stopped_for_good(s, 0.10, "controller output")


def test_an_output_outside_the_pulse_limits_stops_commanding(session):
    """The controller's own ESC map and pulse range corrupted (its map 400 us high, its
    limit 2400 us; the vehicle's ESCs take 1000..2000 us): its hover command is about
    2060 us, which the session refuses to send. The controller itself cannot be driven
    there (its allocation bounds the speeds and its map clamps the pulses): this check is
    the last line behind it."""
    s = session
    hi = s.vehicle.esc.pwm_max_us
    s.controller.params.map_fwd[2] += 400.0
    s.controller.params.set("pwm_max", hi + 400.0)
    r = s.tick(0.10, HOVER, np.zeros(3), 0.0)
    assert r.pwm is None and "outside the pulse limits" in r.reason
    assert np.all(s.controller.output.pwm > hi)  # what it would have sent
    _assert_stopped_for_good(s, 0.10, "outside the pulse limits")


WARM_UP_PROBE = """
import sys
from numba.core.registry import CPUDispatcher
from companion.config.vehicle import load_vehicle
from companion.flight.session import FlightSession, controller_options
from sitl.inprocess import _warm_up, simulate
from sitl.scenario import Failure, load_scenario

def calls():
    return {f"{d.__module__}.{d.__name__}": len(d.signatures) for name, mod in list(sys.modules.items())
            if name.startswith("companion.") for d in list(vars(mod).values()) if isinstance(d, CPUDispatcher)}

scenario = load_scenario("mission-hover").with_overrides(failures=(Failure(3, 3.5),))
vehicle = load_vehicle(scenario.vehicle)
# the companion's warm-up, and the simulator's: a cold-cache plant kernel compiles the shared
# model kernels it calls (speed_from_pwm, rotor_force) with signatures of its own, which are
# not the companion's first calls in flight
_warm_up(FlightSession(vehicle, scenario.mission, controller_options(scenario.mission, vehicle)), vehicle, scenario, 1)
before = calls()
m = simulate(scenario, vehicle=vehicle, seed=1).metrics
after = calls()
print(m["isolated_rotor"], m["landed"], *sorted(k for k in after if after[k] > before.get(k, 0)))
"""


def test_warm_up_calls_every_companion_kernel_a_flight_with_a_rotor_failure_calls():
    """A kernel first called in flight is compiled (cold cache) or loaded there: on a Pi
    seconds, and the attitude watchdog stops the flight. A ground start's warm-up stands on
    the ground, below where the detector runs; before it fed the detector by hand, a
    cold-cache flight stalled 0.6 s at lift-off. A fresh process, so that nothing is called
    already; the flight takes off, loses rotor 3 in the climb and lands under the recovery."""
    import subprocess
    import sys
    from pathlib import Path

    out = subprocess.run([sys.executable, "-c", WARM_UP_PROBE], capture_output=True, text=True, timeout=300,
                         cwd=Path(__file__).parents[1])
    assert out.returncode == 0, out.stderr[-2000:]
    isolated, landed, *first_called_in_flight = out.stdout.split()
    assert isolated == "3" and landed == "True"
    assert first_called_in_flight == [], "kernels warm_up does not call"
