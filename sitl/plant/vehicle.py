"""The simulated vehicle as the rest of the SITL sees it: a plant built from its own
airframe description (`sitl.plant.airframe`, never the companion's vehicle file) and a
scenario (mismatch, disturbances, failures, reversal model), stepped with the pulses the
flight controller outputs.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from companion._kernels.record import Record
from companion.config.vehicle import GRAVITY
from companion.models.rotation import euler_from_quat, quat_from_euler, tilt_angle
from sitl.plant import dynamics as plant
from sitl.plant.airframe import Airframe
from sitl.plant.deck import TABLE_DT_S
from sitl.scenario import GROUND_Z_M, Scenario

STALL_SPEED_FRACTION = 0.08  # a braking motor has stopped below 8 % of hover speed


class SimulatedVehicle:
    def __init__(self, airframe: Airframe, scenario: Scenario) -> None:
        mm = scenario.mismatch
        self.airframe = airframe
        self.scenario = scenario
        esc = airframe.esc
        tau_m = esc.time_constant_s * mm.esc_time_constant
        c_fwd = airframe.thrust_coeff_fwd * mm.thrust_coeff
        w_hover = math.sqrt(airframe.mass_kg * mm.mass * GRAVITY / airframe.n_rotors / c_fwd)
        w_stop = STALL_SPEED_FRACTION * w_hover
        rot, tr = scenario.rotation_disturbance, scenario.translation_disturbance
        B_f, B_q = airframe.wrench_matrices()
        deck = scenario.deck
        if deck is not None and airframe.feet.shape[0] == 0:
            raise ValueError(f"{scenario.source}: deck: airframe {airframe.name} has no [landing_gear] feet_m to land on it")
        self.deck = deck
        # the deck's path table and the feet (read by the kernel only with a deck)
        self.deck_table = deck.table(scenario.seed) if deck is not None else np.zeros((2, 4))
        self.params = Record(
            mass=airframe.mass_kg * mm.mass,
            inertia=airframe.inertia * mm.inertia,
            gravity=GRAVITY,
            B_f=B_f, B_q=B_q,
            c_fwd=c_fwd,
            c_rev=max(airframe.thrust_coeff_rev, 1e-12) * mm.thrust_coeff,
            k_fwd=airframe.torque_coeff_fwd * mm.thrust_coeff,
            k_rev=max(airframe.torque_coeff_rev, 1e-12) * mm.thrust_coeff,
            tau_m=tau_m,
            map_fwd=esc.map_fwd.copy(),
            map_rev=esc.map_rev.copy(),
            reversible=esc.reversible,
            pwm_min=esc.pwm_min_us,
            pwm_max=esc.pwm_max_us,
            ideal_reversal=scenario.ideal_reversal,
            w_stop=w_stop,
            dwell_s=plant.dwell_from_reversal_time(esc.reversal_time_s, tau_m, w_hover, w_stop),
            ground_z=GROUND_Z_M,
            rot_amp=rot.amplitude, rot_freq=rot.frequency, rot_phase=rot.phase, rot_const=rot.constant,
            rot_dist_in_body=rot.frame == "body", rot_dist_inertial=rot.frame == "inertial",
            tr_amp=tr.amplitude, tr_freq=tr.frequency, tr_phase=tr.phase, tr_const=tr.constant,
            has_deck=deck is not None, deck_dt=TABLE_DT_S,
            deck_z=deck.surface_z if deck else 0.0,
            deck_half_n=0.5 * deck.size_m[0] if deck else 0.0, deck_half_e=0.5 * deck.size_m[1] if deck else 0.0,
            deck_k=deck.stiffness_n_m if deck else 0.0, deck_c=deck.damping_n_s_m if deck else 0.0,
            deck_mu=deck.friction if deck else 0.0, deck_slip=deck.slip_speed_m_s if deck else 1.0,
            feet=airframe.feet.copy() if deck is not None else np.zeros((1, 3)),
        )
        n = airframe.n_rotors
        self.hover_speed_rad_s = w_hover
        self.state = Record(
            x=np.zeros(13), w=np.zeros(n), phase=np.zeros(n, dtype=np.int64), timer=np.zeros(n),
            health=np.ones(n), time=0.0, landed=False, touchdown_speed=math.nan,
            on_deck=False, deck_touch_time=math.nan, deck_offset=math.nan, deck_speed_v=math.nan,
            deck_speed_h=math.nan, deck_tilt=math.nan,
        )
        self.work = plant.work_record(n)
        self._bind_views()
        self.step_s = 1.0 / scenario.plant_rate_hz
        self._pending_failures = sorted(scenario.failures, key=lambda f: f.time_s)
        for f in self._pending_failures:
            if f.rotor > n:
                raise ValueError(f"{scenario.source}: failure.rotor {f.rotor} but airframe {airframe.name} has {n} rotors")
        self.failed_rotor = 0

    _VIEWS = ("_x", "_w", "_time", "_landed", "_touchdown_speed")

    def _bind_views(self) -> None:
        """Views into the state record, made once: the simulator reads them at every
        instant, and a record's field access costs a microsecond."""
        a = self.state.array
        self._x, self._w = self.state.x, self.state.w
        self._time, self._landed, self._touchdown_speed = a["time"], a["landed"], a["touchdown_speed"]

    def __deepcopy__(self, memo: dict) -> "SimulatedVehicle":
        new = object.__new__(SimulatedVehicle)
        memo[id(self)] = new
        for name, value in self.__dict__.items():
            if name not in self._VIEWS:
                new.__dict__[name] = copy.deepcopy(value, memo)
        new._bind_views()  # views of the copy's record, not copies of this one's
        return new

    # -- set-up -------------------------------------------------------------------
    def reset_hover(self, position: np.ndarray, velocity: np.ndarray | None = None, yaw: float = 0.0) -> np.ndarray:
        """Place the vehicle in trimmed hover (plant's own mass and thrust coefficient);
        returns the rotor speeds it has."""
        S = self.state
        S.x[:] = 0.0
        S.x[0:3] = position
        if velocity is not None:
            S.x[3:6] = velocity
        S.x[6:10] = quat_from_euler(0.0, 0.0, yaw)
        S.w[:] = self.hover_speed_rad_s
        S.phase[:] = plant.RUN
        self._reset_clock(landed=False)
        return S.w.copy()

    def tumble(self, quaternion: np.ndarray, body_rates: np.ndarray) -> None:
        """Set the attitude (w, x, y, z, FRD -> NED) and body rates (rad/s) of a vehicle in the
        air: a scenario's `[start] attitude_deg`, e.g. upside down (the rotors keep their speeds)."""
        q = np.asarray(quaternion, float)
        self.state.x[6:10] = q / np.linalg.norm(q)
        self.state.x[10:13] = body_rates

    def reset_landed(self, position: np.ndarray, yaw: float = 0.0) -> None:
        S = self.state
        S.x[:] = 0.0
        S.x[0:3] = position
        S.x[6:10] = quat_from_euler(0.0, 0.0, yaw)
        S.w[:] = 0.0
        S.phase[:] = plant.RUN
        self._reset_clock(landed=True)

    def _reset_clock(self, landed: bool) -> None:
        self.state.set("time", 0.0)
        self.state.set("landed", landed)
        self.state.set("touchdown_speed", math.nan)
        for name in ("deck_touch_time", "deck_offset", "deck_speed_v", "deck_speed_h", "deck_tilt"):
            self.state.set(name, math.nan)
        self.state.set("on_deck", False)

    # -- stepping -----------------------------------------------------------------
    def advance(self, pwm: np.ndarray, duration_s: float) -> None:
        """Hold `pwm` for `duration_s`, applying scheduled failures at their plant step."""
        t_end = self.time + duration_s
        while self._pending_failures and self._pending_failures[0].time_s < t_end - 1e-12:
            f = self._pending_failures.pop(0)
            if f.time_s > self.time:
                plant.advance(self.params.array, self.state.array, self.work.array, pwm, f.time_s - self.time,
                              self.step_s, self.deck_table)
            self.fail_rotor(f.rotor)
        plant.advance(self.params.array, self.state.array, self.work.array, pwm, t_end - self.time, self.step_s,
                      self.deck_table)

    def fail_rotor(self, rotor: int) -> None:
        self.state.health[rotor - 1] = 0.0
        if not self.failed_rotor:
            self.failed_rotor = rotor

    # -- truth ----------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self._time[0])

    @property
    def position(self) -> np.ndarray:
        return self._x[0:3]

    @property
    def velocity(self) -> np.ndarray:
        return self._x[3:6]

    @property
    def quaternion(self) -> np.ndarray:
        return self._x[6:10]

    @property
    def euler(self) -> np.ndarray:
        return euler_from_quat(self._x[6:10])

    @property
    def body_rates(self) -> np.ndarray:
        return self._x[10:13]

    @property
    def rotor_speeds(self) -> np.ndarray:
        return self._w

    def attitude_truth(self) -> tuple[np.ndarray, float]:
        """(Euler angles, tilt) of the true attitude, in one kernel call."""
        return plant.euler_and_tilt(self.state.x)

    @property
    def tilt_rad(self) -> float:
        return float(tilt_angle(self.state.x[6:10]))

    @property
    def landed(self) -> bool:
        return bool(self._landed[0])

    @property
    def touchdown_speed(self) -> float | None:
        """Vertical speed (m/s, down positive) of the hardest touchdown so far; None before one."""
        v = float(self._touchdown_speed[0])
        return None if math.isnan(v) else v

    @property
    def on_deck(self) -> bool:
        """A foot touches the deck now."""
        return bool(self.state.on_deck)

    def deck_truth(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) of the deck's surface centre (NED) at t (default now)."""
        return self.deck.truth(self.deck_table, self.time if t is None else t)

    def deck_touchdown(self) -> dict | None:
        """The first contact with the deck: time (s), horizontal offset of the centre of mass
        from the deck's centre (m), vertical and horizontal speed relative to the deck
        (m/s) and tilt (deg); None before one."""
        S = self.state
        if math.isnan(float(S.deck_touch_time)):
            return None
        return {"time_s": float(S.deck_touch_time), "offset_m": float(S.deck_offset),
                "speed_m_s": float(S.deck_speed_v), "horizontal_speed_m_s": float(S.deck_speed_h),
                "tilt_deg": math.degrees(float(S.deck_tilt))}

    def true_disturbances(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(rotational, translational) disturbance the plant applies at t (its own kernel's
        sums: the SITL logs them every step)."""
        return plant.disturbances(self.params, t)
