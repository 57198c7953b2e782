"""What a flight controller exposes to the flight session, the flight recorder and the
runners: a `Controller` protocol of accessors, so none of them indexes the controller's
state arrays (which the kernels own and may lay out as they need).

Both `FlightController` (Euler attitude, the failure-mode family) and
`GeometricFlightController` (attitude on SO(3)) implement it. Every vector is NED (m, m/s,
rad/s^2) of the active model (the failure mode now flown); arrays returned are copies the
caller may keep.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from companion._kernels.record import Record
    from companion.control.controller import ControllerOptions


@runtime_checkable
class Controller(Protocol):
    options: ControllerOptions
    period_s: float  # the control period (s)
    modes: tuple[int, ...]  # the failure modes of the family (0: nominal)
    output: Record  # the last tick's outputs (torque, forces, pulses, detector signals, ...)

    def reset(self, position: np.ndarray, velocity: np.ndarray, rotor_speeds: np.ndarray, yaw: float = 0.0) -> None:
        """Start the observers at a known state and the ESC model at the rotors' speeds."""

    def step(self, position: np.ndarray | None, eta: np.ndarray, ref: np.ndarray, psi_r: float, psi_r_dot: float,
             quaternion: np.ndarray | None = None) -> Record:
        """One tick (`companion.control.controller.FlightController.step`)."""

    def switch_to(self, mode: int) -> None:
        """Fly failure mode `mode`'s model from the next tick on."""

    def set_tilt_limit(self, tilt_rad: float | None) -> None:
        """Bound the reference tilt (rad; None: the vehicle file's)."""

    @property
    def mode(self) -> int:
        """The active model: 0 nominal, k the model with rotor k out (docs/fault-tolerance.md)."""

    @property
    def position_estimate(self) -> np.ndarray:
        """(3,) the translational observer's position estimate (NED, m)."""

    @property
    def velocity_estimate(self) -> np.ndarray:
        """(3,) its velocity estimate (NED, m/s)."""

    @property
    def translational_states(self) -> np.ndarray:
        """(3, rho) the translational chain's states: position, velocity, sigma_rho, ..."""

    @property
    def rotational_states(self) -> np.ndarray:
        """(3, rho) the Euler rotational chain's states: attitude, rate, varsigma_xi, ..."""

    @property
    def translational_disturbance(self) -> np.ndarray:
        """(3,) sigma_rho^, the translational disturbance estimate (m/s^2)."""

    @property
    def rotational_disturbance(self) -> np.ndarray:
        """(3,) varsigma_xi^ of the Euler rotational chain (rad/s^2)."""

    @property
    def flown_rotational_disturbance(self) -> np.ndarray:
        """(3,) the rotational disturbance estimate of the attitude law in use (rad/s^2): what
        the session's model watchdog averages (`companion.flight.session`)."""

    @property
    def acceleration_command(self) -> tuple[np.ndarray, np.ndarray]:
        """The last tick's acceleration command f_t (m/s^2) and its rate f_t' (m/s^3), NED."""

    @property
    def attitude_reference(self) -> tuple[np.ndarray, np.ndarray]:
        """The last tick's Euler attitude reference (rad) and its rate (rad/s)."""

    @property
    def thrust_reference(self) -> float:
        """The last tick's collective thrust reference (N), without the trim."""

    @property
    def thrust_command(self) -> float:
        """The collective thrust commanded (N): the reference plus the thrust trim."""

    @property
    def yaw_free(self) -> bool:
        """The active model gives up yaw (a rotor out that leaves yaw uncontrollable)."""

    @property
    def rotor_speeds_model(self) -> np.ndarray:
        """(n,) the ESC model's rotor speeds (rad/s, signed)."""

    @property
    def rotor_forces_model(self) -> np.ndarray:
        """(n,) the rotor forces (N) of those modelled speeds."""

    def take_over_from(self, other: "Controller") -> None:
        """Continue the flight `other` has flown so far: its translational estimates, modelled
        rotor speeds, allocated forces and thrust trim (a flip recovery's switch)."""
