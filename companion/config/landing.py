"""Landing on a moving target: the vehicle file's `[landing]` (what the aircraft and its
estimator can do) and the mission file's `[landing]` (which body to land on and how to
fly the manoeuvre). Both validated on load; docs/deck-landing.md explains every key.
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.config.validated_toml import Table


@dataclass(frozen=True)
class LandingParams:
    """Vehicle file `[landing]`."""

    gear_height_m: float = 0.20  # centre of mass above the feet (m)
    descend_error_m: float = 0.04  # horizontal error under which the descent may begin (docs/equations.md §8: 4 cm)
    descend_dwell_s: float = 1.0  # ... held this long
    target_eps: float = 0.1  # time scale of the target's fourth-order chain (s; alpha: observer.reference_alpha)
    target_feedforward_s: float = 0.0  # time scale of its acceleration and jerk fed forward (s; 0: the chain's own)
    target_feedforward_noise_m: tuple[float, float] = (0.0, 0.0)  # ... blended in from [0] to [1] of estimated noise (m)
    target_velocity_m_s: float = 5.0  # saturation of the target's estimated velocity (docs/equations.md §5.3)
    target_acceleration_m_s2: float = 5.0  # ... acceleration
    target_jerk_m_s3: float = 20.0  # ... jerk
    gear_radius_m: float = 0.0  # horizontal distance of the feet from the centre of mass (m): a tilt lowers one by r sin(tilt)
    flare_height_m: float = 0.05  # the descent stops with the feet this far above the deck ...
    flare_clearance_m: float = 0.01  # ... and the lowest foot of a tilted vehicle at least this far (m)
    touchdown_tilt_deg: float = 4.0  # ... until the reference tilt is under this and falling (a level touchdown)
    flare_wait_s: float = 4.0  # ... after this long within twice descend_error_m; after twice this long at any tilt
    final_descent_speed_m_s: float = 0.2  # then the feet go down onto the deck at this speed
    final_descent_tilt_deg: float = 0.0  # ... with the reference tilt bounded by this (0: the vehicle's max_tilt_deg)
    touchdown_height_m: float = 0.01  # down: estimated feet within this of the deck's estimated surface
    touchdown_speed_m_s: float = 0.05  # ... and the vertical speed relative to it below this
    touchdown_hold_s: float = 0.15  # ... for this long


@dataclass(frozen=True)
class LandingMission:
    """Mission file `[landing]`: land on the rigid body `target_body` of the mocap stream."""

    target_body: int = 2  # mocap body id of the deck (0 and 1 are the multirotor itself)
    offset_m: float = 1.0  # approach height of the feet above the deck (m)
    approach_speed_m_s: float = 3.0  # peak speed, relative to the deck, of the capture onto the approach point
    approach_accel_m_s2: float = 4.0  # ... and its peak acceleration (a start near the deck: a short capture, not a violent one)
    descent_speed_m_s: float = 0.5  # peak vertical speed of the descent onto the deck (rest to rest)
    press_m: float = 0.05  # the descent's reference ends this far below the deck's surface (settles on the feet)
    lost_after_s: float = 0.25  # the target is lost when its newest sample is older than this
    jump_m: float = 0.5  # ... or a sample jumps this far from the prediction (rejected)
    reacquire_s: float = 0.5  # fresh, consistent samples for this long: the target is back
    lost_timeout_s: float = 3.0  # lost this long: abort to a ground landing
    climb_speed_m_s: float = 0.5  # peak speed of the climb to the hold above the last estimate


def parse_vehicle_landing(t: Table) -> LandingParams:
    d = LandingParams()
    p = LandingParams(
        gear_height_m=t.number("gear_height_m", d.gear_height_m, nonnegative=True),
        descend_error_m=t.number("descend_error_m", d.descend_error_m, positive=True),
        descend_dwell_s=t.number("descend_dwell_s", d.descend_dwell_s, nonnegative=True),
        target_eps=t.number("target_eps", d.target_eps, positive=True),
        target_feedforward_s=t.number("target_feedforward_s", d.target_feedforward_s, lo=0.0, hi=2.0),
        target_feedforward_noise_m=t.vector("target_feedforward_noise_m", 2, d.target_feedforward_noise_m,
                                            nonnegative=True),
        target_velocity_m_s=t.number("target_velocity_m_s", d.target_velocity_m_s, positive=True),
        target_acceleration_m_s2=t.number("target_acceleration_m_s2", d.target_acceleration_m_s2, positive=True),
        target_jerk_m_s3=t.number("target_jerk_m_s3", d.target_jerk_m_s3, positive=True),
        gear_radius_m=t.number("gear_radius_m", d.gear_radius_m, nonnegative=True),
        flare_height_m=t.number("flare_height_m", d.flare_height_m, nonnegative=True),
        flare_clearance_m=t.number("flare_clearance_m", d.flare_clearance_m, nonnegative=True),
        touchdown_tilt_deg=t.number("touchdown_tilt_deg", d.touchdown_tilt_deg, positive=True, hi=45.0),
        flare_wait_s=t.number("flare_wait_s", d.flare_wait_s, nonnegative=True),
        final_descent_speed_m_s=t.number("final_descent_speed_m_s", d.final_descent_speed_m_s, positive=True),
        final_descent_tilt_deg=t.number("final_descent_tilt_deg", d.final_descent_tilt_deg, lo=0.0, hi=45.0),
        touchdown_height_m=t.number("touchdown_height_m", d.touchdown_height_m, positive=True),
        touchdown_speed_m_s=t.number("touchdown_speed_m_s", d.touchdown_speed_m_s, positive=True),
        touchdown_hold_s=t.number("touchdown_hold_s", d.touchdown_hold_s, nonnegative=True),
    )
    if p.target_feedforward_noise_m[1] < p.target_feedforward_noise_m[0]:
        raise t.error("target_feedforward_noise_m",
                      f"[from, to]: to must not be below from, got {list(p.target_feedforward_noise_m)}")
    t.finish()
    return p


def parse_mission_landing(t: Table) -> LandingMission:
    d = LandingMission()
    m = LandingMission(
        target_body=t.integer("target_body", d.target_body, lo=2, hi=65535),
        offset_m=t.number("offset_m", d.offset_m, positive=True),
        approach_speed_m_s=t.number("approach_speed_m_s", d.approach_speed_m_s, positive=True),
        approach_accel_m_s2=t.number("approach_accel_m_s2", d.approach_accel_m_s2, positive=True, hi=9.0),
        descent_speed_m_s=t.number("descent_speed_m_s", d.descent_speed_m_s, positive=True),
        press_m=t.number("press_m", d.press_m, nonnegative=True),
        lost_after_s=t.number("lost_after_s", d.lost_after_s, positive=True),
        jump_m=t.number("jump_m", d.jump_m, positive=True),
        reacquire_s=t.number("reacquire_s", d.reacquire_s, nonnegative=True),
        lost_timeout_s=t.number("lost_timeout_s", d.lost_timeout_s, positive=True),
        climb_speed_m_s=t.number("climb_speed_m_s", d.climb_speed_m_s, positive=True),
    )
    t.finish()
    return m
