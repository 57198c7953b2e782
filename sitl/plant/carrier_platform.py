"""The simulated carrier-platform vehicle: two rigid bodies and a rod constraint, integrated
from the plant's own description (`sitl/airframes/multibody/*.toml`).

It does not use the controller's model (`companion.models.carrier_platform`, the reduced
coordinates of docs/equations.md §10 / dissertation 4.1): it integrates the Newton-Euler equations of
each body in maximal coordinates `z = [xP, yP, alpha, xQ, yQ, beta]` (vertical plane, y up,
angles counter-clockwise; m, rad) with the joint as a holonomic constraint

    c(z) = pQ - pP - L [-sin alpha, cos alpha] = 0                      (2 equations)

enforced by a Lagrange multiplier (the force the rod carries), so the rod length is a
consequence of the integration, not an assumption of the coordinates:

    Mb z'' = F(z, u) + J^T lambda,   J z'' = -J' z' - 2 w c' - w^2 c    (Baumgarte, w > 0)

`Mb = diag(mP, mP, IP, mQ, mQ, IQ)`, `J = dc/dz`. Forces: gravity on both bodies, the
platform's rotor thrust u3 along `[cos alpha, sin alpha]` at its centre of mass (no
moment), the carrier's thrust u1 along `[-sin beta, cos beta]` and its torque u2 (the
joint sits at the carrier's centre of mass, so the rod puts no moment on the carrier).
The multiplier comes from the 2x2 Schur complement `J Mb^-1 J^T` (Mb is diagonal).

Disturbances (the seed's sigma_q, sigma_beta) are accelerations of the coordinates
`q1 = [xP, yP, alpha]` and of beta. The plant applies them as the inertial forces that
produce exactly those accelerations on each body: platform `mP sigma_xy` and `IP sigma_alpha`,
carrier `mQ (sigma_xy + L [-cos alpha, -sin alpha] sigma_alpha)` (the acceleration of its
point that sigma moves) and `IQ sigma_beta`. So `q1'' = (4.1's) + sigma_q` holds in the
plant's own terms, with no mass matrix borrowed from the controller.

Actuators: each command is clipped to its limit (u1 in [u1_min, u1_max], |u2| <= u2_max,
|u3| <= u3_max) and reaches the body through a first-order lag (rotor spin-up,
`time_constant_s`; 0 = at once). The state `s` (15) is `[z (6), z' (6), u delivered (3)]`;
RK4 at the scenario's plant rate, the commands held over a control tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion._kernels.jit import kernel
from companion._kernels.record import Record
from companion.config.carrier_platform import parse_bodies
from companion.config.validated_toml import Table, hint_missing_keys, load_toml_extending

MULTIBODY_AIRFRAME_DIR = Path(__file__).resolve().parents[1] / "airframes" / "multibody"


@dataclass(frozen=True)
class CarrierPlatformAirframe:
    """The carrier-platform as built (SI units)."""

    name: str
    source: str
    description: str
    carrier_mass_kg: float
    carrier_inertia_kg_m2: float
    platform_mass_kg: float
    platform_inertia_kg_m2: float
    rod_length_m: float
    gravity_m_s2: float
    u1_min_n: float
    u1_max_n: float
    u2_max_nm: float
    u3_max_n: float
    actuator_time_constant_s: float
    baumgarte_rad_s: float
    path: Path | None = None

    def record(self) -> Record:
        """The parameters as the plant kernel reads them."""
        return Record(mP=self.platform_mass_kg, mQ=self.carrier_mass_kg, IP=self.platform_inertia_kg_m2,
                      IQ=self.carrier_inertia_kg_m2, L=self.rod_length_m, g=self.gravity_m_s2,
                      u1_min=self.u1_min_n, u1_max=self.u1_max_n, u2_max=self.u2_max_nm, u3_max=self.u3_max_n,
                      tau_u=self.actuator_time_constant_s, wb=self.baumgarte_rad_s)


def load_carrier_platform_airframe(name_or_path: str | Path) -> CarrierPlatformAirframe:
    path, data = load_toml_extending(str(name_or_path), MULTIBODY_AIRFRAME_DIR, "carrier-platform airframe")
    return parse_carrier_platform_airframe(data, path.name, path.resolve())


@hint_missing_keys
def parse_carrier_platform_airframe(data: dict, source: str = "<airframe>", path: Path | None = None) -> CarrierPlatformAirframe:
    top = Table(data, source)
    top.string("kind", choices=["carrier-platform"])
    name = top.string("name")
    description = top.string("description", "")
    g, mQ, IQ, u1_min, u1_max, u2_max, mP, IP, u3_max, L = parse_bodies(top)
    act = top.table("actuators", optional=True)
    tau_u = act.number("time_constant_s", 0.0, nonnegative=True)
    act.finish()
    cons = top.table("constraint", optional=True)
    wb = cons.number("baumgarte_rad_s", 20.0, positive=True)
    cons.finish()
    top.finish()
    return CarrierPlatformAirframe(name, source, description, mQ, IQ, mP, IP, L, g, u1_min, u1_max, u2_max, u3_max,
                                   tau_u, wb, path)


@kernel
def disturbance_into(t: float, D, out: np.ndarray) -> None:
    """`out = [sigma_xP, sigma_yP, sigma_alpha, sigma_beta]` at t (m/s^2, m/s^2, rad/s^2,
    rad/s^2): per coordinate `amplitude sin(frequency t + phase) + constant`."""
    d = D[0]
    for i in range(4):
        out[i] = d.amplitude[i] * math.sin(d.frequency[i] * t + d.phase[i]) + d.constant[i]


@kernel
def disturbance_at(t: float, D) -> np.ndarray:
    out = np.empty(4)
    disturbance_into(t, D, out)
    return out


@kernel
def derivative_into(s: np.ndarray, cmd: np.ndarray, sigma: np.ndarray, P, out: np.ndarray) -> None:
    """`out = s'` of the constrained two-body system (see the module docstring); no
    allocation (it runs four times per RK4 step)."""
    p = P[0]
    for i in range(6):
        out[i] = s[6 + i]
    ca, sa = math.cos(s[2]), math.sin(s[2])
    cb, sb = math.cos(s[5]), math.sin(s[5])
    u1, u2, u3 = s[12], s[13], s[14]
    L = p.L
    # applied forces on the six maximal coordinates (N, N, N m, N, N, N m)
    F0 = u3 * ca + p.mP * sigma[0]
    F1 = u3 * sa - p.mP * p.g + p.mP * sigma[1]
    F2 = p.IP * sigma[2]
    F3 = -u1 * sb + p.mQ * (sigma[0] - L * ca * sigma[2])
    F4 = u1 * cb - p.mQ * p.g + p.mQ * (sigma[1] - L * sa * sigma[2])
    F5 = u2 + p.IQ * sigma[3]
    w = s[8]  # alpha'
    # constraint and its rate; Jacobian rows J0 = [-1, 0, L ca, 1, 0, 0], J1 = [0, -1, L sa, 0, 1, 0]
    c0 = s[3] - s[0] + L * sa
    c1 = s[4] - s[1] - L * ca
    d0 = s[9] - s[6] + L * ca * w
    d1 = s[10] - s[7] + L * sa * w
    g0 = L * sa * w * w - 2.0 * p.wb * d0 - p.wb * p.wb * c0
    g1 = -L * ca * w * w - 2.0 * p.wb * d1 - p.wb * p.wb * c1
    # Schur complement (J Mb^-1 J^T) lambda = gamma - J Mb^-1 F, written out (Mb diagonal)
    im, ii, iq = 1.0 / p.mP + 1.0 / p.mQ, 1.0 / p.IP, 1.0 / p.mQ
    A00 = im + L * L * ca * ca * ii
    A01 = L * L * ca * sa * ii
    A11 = im + L * L * sa * sa * ii
    b0 = g0 - (-F0 / p.mP + L * ca * F2 * ii + F3 * iq)
    b1 = g1 - (-F1 / p.mP + L * sa * F2 * ii + F4 * iq)
    det = A00 * A11 - A01 * A01
    lam0 = (A11 * b0 - A01 * b1) / det
    lam1 = (A00 * b1 - A01 * b0) / det
    out[6] = (F0 - lam0) / p.mP
    out[7] = (F1 - lam1) / p.mP
    out[8] = (F2 + L * ca * lam0 + L * sa * lam1) * ii
    out[9] = (F3 + lam0) * iq
    out[10] = (F4 + lam1) * iq
    out[11] = F5 / p.IQ
    if p.tau_u > 0.0:
        out[12] = (min(max(cmd[0], p.u1_min), p.u1_max) - u1) / p.tau_u
        out[13] = (min(max(cmd[1], -p.u2_max), p.u2_max) - u2) / p.tau_u
        out[14] = (min(max(cmd[2], -p.u3_max), p.u3_max) - u3) / p.tau_u
    else:
        out[12] = out[13] = out[14] = 0.0


@kernel
def derivative(s: np.ndarray, cmd: np.ndarray, sigma: np.ndarray, P) -> np.ndarray:
    out = np.empty(15)
    derivative_into(s, cmd, sigma, P, out)
    return out


@kernel
def step_plant(s: np.ndarray, cmd: np.ndarray, t0: float, dt: float, n: int, P, D) -> None:
    """In place: n RK4 steps of dt from time t0 with the command held (each command
    clipped to its limit; with no actuator lag the actuators deliver it at once)."""
    p = P[0]
    if p.tau_u <= 0.0:
        s[12] = min(max(cmd[0], p.u1_min), p.u1_max)
        s[13] = min(max(cmd[1], -p.u2_max), p.u2_max)
        s[14] = min(max(cmd[2], -p.u3_max), p.u3_max)
    k1, k2, k3, k4, x = np.empty(15), np.empty(15), np.empty(15), np.empty(15), np.empty(15)
    sig1, sig2, sig3 = np.empty(4), np.empty(4), np.empty(4)
    # the four stages through one call site: numba inlines the derivative once, which cuts
    # this kernel's compilation from about 5 s to 1 s
    stages, sigmas, weights = (k1, k2, k3, k4), (sig1, sig2, sig2, sig3), (0.0, 0.5, 0.5, 1.0)
    t = t0
    for _ in range(n):
        disturbance_into(t, D, sig1)
        disturbance_into(t + 0.5 * dt, D, sig2)
        disturbance_into(t + dt, D, sig3)
        for j in range(4):
            h = weights[j] * dt
            previous = stages[j - 1]
            for i in range(15):
                x[i] = s[i] if j == 0 else s[i] + h * previous[i]
            derivative_into(x, cmd, sigmas[j], P, stages[j])
        for i in range(15):
            s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        t += dt


def disturbance_record(amplitude, frequency, phase, constant) -> Record:
    return Record(amplitude=np.asarray(amplitude, float), frequency=np.asarray(frequency, float),
                  phase=np.asarray(phase, float), constant=np.asarray(constant, float))


class CarrierPlatformPlant:
    """The two bodies in flight; `advance(cmd, t, duration)` integrates over a control tick."""

    def __init__(self, airframe: CarrierPlatformAirframe, disturbance: Record, rate_hz: float,
                 q1: np.ndarray = np.zeros(3), beta: float = 0.0) -> None:
        self.airframe = airframe
        self.P = airframe.record().array
        self.D = disturbance.array
        self.dt = 1.0 / rate_hz
        self.s = np.zeros(15)
        self.place(np.asarray(q1, float), beta)

    def place(self, q1: np.ndarray, beta: float, q1_dot: np.ndarray = np.zeros(3), beta_dot: float = 0.0,
              u: np.ndarray | None = None) -> None:
        """Put the bodies at a pose consistent with the rod; actuators at `u` (default: the
        hover thrust of both bodies, no torque, no platform thrust)."""
        L = self.airframe.rod_length_m
        xP, yP, a = q1
        s = self.s
        s[0:3] = q1
        s[3] = xP - L * math.sin(a)
        s[4] = yP + L * math.cos(a)
        s[5] = beta
        s[6:9] = q1_dot
        s[9] = q1_dot[0] - L * math.cos(a) * q1_dot[2]
        s[10] = q1_dot[1] - L * math.sin(a) * q1_dot[2]
        s[11] = beta_dot
        hover = (self.airframe.platform_mass_kg + self.airframe.carrier_mass_kg) * self.airframe.gravity_m_s2
        s[12:15] = u if u is not None else (hover, 0.0, 0.0)

    def advance(self, cmd: np.ndarray, t0: float, duration: float) -> None:
        n = int(round(duration / self.dt))
        step_plant(self.s, np.asarray(cmd, float), t0, self.dt, n, self.P, self.D)

    # -- truth ----------------------------------------------------------------------
    @property
    def q1(self) -> np.ndarray:
        return self.s[0:3]

    @property
    def q1_dot(self) -> np.ndarray:
        return self.s[6:9]

    @property
    def beta(self) -> float:
        return float(self.s[5])

    @property
    def carrier_position(self) -> np.ndarray:
        return self.s[3:5]

    @property
    def delivered(self) -> np.ndarray:
        """`[u1, u2, u3]` the actuators deliver now (N, N m, N)."""
        return self.s[12:15]

    def disturbance(self, t: float) -> np.ndarray:
        return disturbance_at(t, self.D)

    def rod_length(self) -> float:
        return float(math.hypot(self.s[3] - self.s[0], self.s[4] - self.s[1]))

    def energy(self) -> float:
        """Kinetic plus potential energy of both bodies (J)."""
        a = self.airframe
        v = self.s[6:12]
        m = np.array([a.platform_mass_kg, a.platform_mass_kg, a.platform_inertia_kg_m2,
                      a.carrier_mass_kg, a.carrier_mass_kg, a.carrier_inertia_kg_m2])
        return float(0.5 * m @ (v * v) + a.gravity_m_s2 * (a.platform_mass_kg * self.s[1] + a.carrier_mass_kg * self.s[4]))

    def input_power(self) -> float:
        """Power the actuators put in now (W): `F_u . z'` over the delivered inputs."""
        s = self.s
        u1, u2, u3 = s[12:15]
        return float(u3 * (math.cos(s[2]) * s[6] + math.sin(s[2]) * s[7])
                     + u1 * (-math.sin(s[5]) * s[9] + math.cos(s[5]) * s[10]) + u2 * s[11])

    def accelerations(self, t: float = 0.0) -> np.ndarray:
        """`z''` (6) at the present state (for tests against the controller's model)."""
        return derivative(self.s, self.s[12:15].copy(), disturbance_at(t, self.D), self.P)[6:12]
