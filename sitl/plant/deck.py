"""The deck of a ground vehicle: a rigid horizontal platform moving along a path, and the
contact of the multirotor's feet with it (docs/deck-landing.md, docs/equations.md §8).

Frames and units: NED (m, s). The deck is a level rectangle `size_m = [length, width]`
(north, east extents; it translates and does not turn) whose top surface is at
`z = -height_m`; its centre follows the path's `(north(t), east(t))`.

Paths (`[deck.path] type`):
- `sinusoid`: `start + velocity t + sum_k amplitude_k sin(frequency_k t + phase_k)` per
  axis; the seed's `x_p1(t) = [t, 2 cos t]` is velocity [1, 0], amplitude [0, 2],
  frequency [0, 1], phase [0, pi/2];
- `circle`: centre, radius, speed and start angle (from north towards east: clockwise
  seen from above);
- `line`: straight segments through waypoints at a set speed (the velocity turns at once
  at a corner: a ground vehicle cannot, so shipped cases use one segment), carrying on
  along the last segment;
- `driven`: a smooth random drive (seeded): the jerk steers the acceleration towards a
  target drawn anew every `retarget_s`, bounded by `max_jerk_m_s3` and `max_accel_m_s2`,
  and the speed stays under `max_speed_m_s` (the outward acceleration is removed near it).

Every path is tabulated once at `TABLE_DT_S` (position and velocity, exact) and the plant
interpolates the table with cubic Hermite polynomials (`deck_at`): exact for the driven
path (piecewise-constant jerk is a cubic per interval) and within 1e-9 m for the others.

Contact (`contact_wrench`): each foot point (the airframe's `[landing_gear] feet_m`, FRD
from the centre of mass) over the deck's rectangle and below its surface by
`d < MAX_DEPTH_M` is pushed up with `F_n = max(0, k d + c d')` (a stiff spring-damper:
at the shipped k the static penetration is under a millimetre) and dragged by friction
`-mu F_n v_t / sqrt(|v_t|^2 + v_s^2)` (Coulomb, regularised below `v_s`: the foot creeps
at most a few mm/s under the deck's accelerations), with `v_t` the foot's velocity
relative to the deck. A foot beside the deck, or far below its surface (the vehicle has
fallen past the edge), feels nothing: it falls to the ground (`sitl.plant.dynamics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion._kernels.jit import kernel
from companion.config.validated_toml import Table
from companion.models.rotation import rotation_from_quat

TABLE_DT_S = 0.01
MAX_DEPTH_M = 0.1  # deeper than this below the surface a foot is beside the deck, not on it
PATH_TYPES = ("sinusoid", "circle", "line", "driven")


@dataclass(frozen=True)
class DeckMocap:
    """The deck's own motion-capture body (its rate, latency, noise and losses)."""

    body: int = 2
    rate_hz: float = 100.0
    latency_s: float = 0.0
    loss_probability: float = 0.0
    position_std_m: float = 1e-4
    dropouts: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class Deck:
    size_m: tuple[float, float]  # (north, east) extents
    height_m: float  # surface above the ground
    path_type: str
    path: dict = field(repr=False)
    stiffness_n_m: float = 2.0e4  # per foot
    damping_n_s_m: float = 300.0  # per foot
    friction: float = 0.8
    slip_speed_m_s: float = 0.01
    duration_s: float = 300.0  # the path is tabulated this long; later the deck coasts along its last velocity
    mocap: DeckMocap = DeckMocap()

    @property
    def surface_z(self) -> float:
        return -self.height_m

    def table(self, seed: int) -> np.ndarray:
        """(N, 4) `[north, east, v_north, v_east]` at `k TABLE_DT_S`."""
        t = np.arange(int(math.ceil(self.duration_s / TABLE_DT_S)) + 1) * TABLE_DT_S
        p = self.path
        if self.path_type == "sinusoid":
            pos = p["start"][None, :] + p["velocity"][None, :] * t[:, None]
            vel = np.repeat(p["velocity"][None, :], t.size, axis=0)
            for amp, freq, phase in zip(p["amplitude"], p["frequency"], p["phase"]):
                arg = freq[None, :] * t[:, None] + phase[None, :]
                pos = pos + amp[None, :] * np.sin(arg)
                vel = vel + amp[None, :] * freq[None, :] * np.cos(arg)
        elif self.path_type == "circle":
            r, w = p["radius_m"], p["speed_m_s"] / p["radius_m"]
            a = p["start_rad"] + w * t
            pos = p["centre"][None, :] + r * np.stack((np.cos(a), np.sin(a)), axis=1)
            vel = r * w * np.stack((-np.sin(a), np.cos(a)), axis=1)
        elif self.path_type == "line":
            pos, vel = _polyline(p["waypoints"], p["speed_m_s"], t)
        else:
            pos, vel = _driven(p, t, np.random.default_rng(p["seed"] if p["seed"] is not None else seed))
        return np.hstack((pos, vel))

    def truth(self, table: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), velocity (3,)) of the deck's surface centre at t (NED)."""
        s = deck_at(table, TABLE_DT_S, t)
        return np.array([s[0], s[1], self.surface_z]), np.array([s[2], s[3], 0.0])


def _polyline(waypoints: np.ndarray, speed: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    legs = np.diff(waypoints, axis=0)
    lengths = np.linalg.norm(legs, axis=1)
    ends = np.cumsum(lengths)
    s = speed * t
    k = np.minimum(np.searchsorted(ends, s, side="right"), len(legs) - 1)
    direction = legs[k] / lengths[k][:, None]
    along = s - (ends[k] - lengths[k])
    return waypoints[k] + direction * along[:, None], speed * direction


def _driven(p: dict, t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random drive with piecewise-constant jerk on the table's intervals (exact integration)."""
    h = TABLE_DT_S
    v_max, a_max, j_max = p["max_speed_m_s"], p["max_accel_m_s2"], p["max_jerk_m_s3"]
    heading = math.radians(p["heading_deg"])
    pos = np.array(p["start"], float)
    vel = p["speed_m_s"] * np.array([math.cos(heading), math.sin(heading)])
    acc = np.zeros(2)
    target = np.zeros(2)
    retarget = max(1, int(round(p["retarget_s"] / h)))
    out_p, out_v = np.empty((t.size, 2)), np.empty((t.size, 2))
    for i in range(t.size):
        out_p[i], out_v[i] = pos, vel
        if i % retarget == 0:
            r, ang = a_max * math.sqrt(rng.random()), 2.0 * math.pi * rng.random()
            target = r * np.array([math.cos(ang), math.sin(ang)])
        goal = target.copy()
        speed = float(np.hypot(*vel))
        # near the speed limit: no acceleration outwards, and a pull back inside it
        if speed > 0.8 * v_max:
            u = vel / speed
            goal -= max(0.0, float(goal @ u)) * u
            goal -= a_max * min(1.0, (speed - 0.8 * v_max) / (0.2 * v_max)) * u
        jerk = (goal - acc) / (4.0 * h)  # reach the goal in a few steps unless the jerk bound binds
        n = float(np.hypot(*jerk))
        if n > j_max:
            jerk *= j_max / n
        pos = pos + vel * h + acc * h * h / 2 + jerk * h ** 3 / 6
        vel = vel + acc * h + jerk * h * h / 2
        acc = acc + jerk * h
        n = float(np.hypot(*acc))
        if n > a_max:  # (reached only by rounding: the goal is inside the bound)
            acc *= a_max / n
    return out_p, out_v


# --- plant kernels -------------------------------------------------------------------


@kernel
def deck_at(table: np.ndarray, dt: float, t: float):
    """(north, east, v_north, v_east) at t: cubic Hermite between the table's rows; after
    the table's end the deck coasts along its last velocity."""
    n = table.shape[0]
    if t <= 0.0:
        return table[0, 0], table[0, 1], table[0, 2], table[0, 3]
    k = int(t / dt)
    if k >= n - 1:
        extra = t - (n - 1) * dt
        return table[n - 1, 0] + table[n - 1, 2] * extra, table[n - 1, 1] + table[n - 1, 3] * extra, \
            table[n - 1, 2], table[n - 1, 3]
    s = (t - k * dt) / dt
    h00 = 2 * s ** 3 - 3 * s ** 2 + 1
    h10 = s ** 3 - 2 * s ** 2 + s
    h01 = -2 * s ** 3 + 3 * s ** 2
    h11 = s ** 3 - s ** 2
    d00 = (6 * s ** 2 - 6 * s) / dt
    d10 = 3 * s ** 2 - 4 * s + 1
    d01 = (-6 * s ** 2 + 6 * s) / dt
    d11 = 3 * s ** 2 - 2 * s
    out = np.empty(4)
    for a in range(2):
        p0, p1, v0, v1 = table[k, a], table[k + 1, a], table[k, 2 + a], table[k + 1, 2 + a]
        out[a] = h00 * p0 + h10 * dt * v0 + h01 * p1 + h11 * dt * v1
        out[2 + a] = d00 * p0 + d10 * v0 + d01 * p1 + d11 * v1
    return out[0], out[1], out[2], out[3]


@kernel
def contact_wrench(P, table: np.ndarray, feet: np.ndarray, y: np.ndarray, t: float, force: np.ndarray,
                   torque: np.ndarray) -> int:
    """The deck's push on the feet at t for the plant state y = [p, v, q, Omega, ...]:
    `force` (3,) NED (N) and `torque` (3,) FRD about the centre of mass (N m); returns how
    many feet touch. P holds `deck_z`, `deck_half_n`, `deck_half_e`, `deck_k`, `deck_c`,
    `deck_mu`, `deck_slip`, `deck_dt`."""
    dn, de, dvn, dve = deck_at(table, P.deck_dt, t)
    R = rotation_from_quat(y[6:10])
    ox, oy, oz = y[10], y[11], y[12]
    force[:] = 0.0
    torque[:] = 0.0
    touching = 0
    for i in range(feet.shape[0]):
        rx, ry, rz = feet[i, 0], feet[i, 1], feet[i, 2]
        fz = y[2] + R[2, 0] * rx + R[2, 1] * ry + R[2, 2] * rz
        depth = fz - P.deck_z
        if depth <= 0.0 or depth >= MAX_DEPTH_M:
            continue
        fn = y[0] + R[0, 0] * rx + R[0, 1] * ry + R[0, 2] * rz
        fe = y[1] + R[1, 0] * rx + R[1, 1] * ry + R[1, 2] * rz
        if abs(fn - dn) > P.deck_half_n or abs(fe - de) > P.deck_half_e:
            continue
        # foot velocity v + R (Omega x r), relative to the deck
        wx, wy, wz = oy * rz - oz * ry, oz * rx - ox * rz, ox * ry - oy * rx
        vn = y[3] + R[0, 0] * wx + R[0, 1] * wy + R[0, 2] * wz - dvn
        ve = y[4] + R[1, 0] * wx + R[1, 1] * wy + R[1, 2] * wz - dve
        vd = y[5] + R[2, 0] * wx + R[2, 1] * wy + R[2, 2] * wz
        normal = P.deck_k * depth + P.deck_c * vd
        if normal <= 0.0:
            continue  # the damper never pulls the foot down onto the deck
        touching += 1
        scale = -P.deck_mu * normal / math.sqrt(vn * vn + ve * ve + P.deck_slip * P.deck_slip)
        F0, F1, F2 = scale * vn, scale * ve, -normal
        force[0] += F0
        force[1] += F1
        force[2] += F2
        # torque r x (R^T F) in body axes
        bx = R[0, 0] * F0 + R[1, 0] * F1 + R[2, 0] * F2
        by = R[0, 1] * F0 + R[1, 1] * F1 + R[2, 1] * F2
        bz = R[0, 2] * F0 + R[1, 2] * F1 + R[2, 2] * F2
        torque[0] += ry * bz - rz * by
        torque[1] += rz * bx - rx * bz
        torque[2] += rx * by - ry * bx
    return touching


# --- scenario table -------------------------------------------------------------------


def parse_deck(t: Table) -> Deck:
    """`[deck]` of a scenario (see docs/files.md)."""
    size = t.vector("size_m", 2, (1.0, 1.0), positive=True)
    height = t.number("height_m", 0.5, positive=True)
    pt = t.table("path")
    kind = pt.string("type", choices=PATH_TYPES)
    p: dict = {}
    if kind == "sinusoid":
        p["start"] = np.array(pt.vector("start", 2, (0.0, 0.0)))
        p["velocity"] = np.array(pt.vector("velocity_m_s", 2, (0.0, 0.0)))
        amps, freqs, phases = [], [], []
        for s in pt.tables("sinusoid"):
            amps.append(np.array(s.vector("amplitude", 2)))
            freqs.append(np.array(s.vector("frequency_rad_s", 2, nonnegative=True)))
            phases.append(np.array(s.vector("phase_rad", 2, (0.0, 0.0))))
            s.finish()
        p.update(amplitude=amps, frequency=freqs, phase=phases)
    elif kind == "circle":
        p["centre"] = np.array(pt.vector("centre", 2, (0.0, 0.0)))
        p["radius_m"] = pt.number("radius_m", positive=True)
        p["speed_m_s"] = pt.number("speed_m_s", positive=True)
        p["start_rad"] = math.radians(pt.number("start_deg", 0.0))
    elif kind == "line":
        wps = pt._get("waypoints", None)
        if not isinstance(wps, list) or len(wps) < 2 or not all(
                isinstance(w, list) and len(w) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in w)
                for w in wps):
            raise pt.error("waypoints", "expected an array of at least two [north, east] points (m)")
        points = np.array(wps, float)
        if np.any(np.linalg.norm(np.diff(points, axis=0), axis=1) < 1e-6):
            raise pt.error("waypoints", "two consecutive points coincide")
        p["waypoints"] = points
        p["speed_m_s"] = pt.number("speed_m_s", positive=True)
    else:
        p["start"] = np.array(pt.vector("start", 2, (0.0, 0.0)))
        p["heading_deg"] = pt.number("heading_deg", 0.0)
        p["max_speed_m_s"] = pt.number("max_speed_m_s", positive=True)
        p["speed_m_s"] = pt.number("speed_m_s", 0.5 * p["max_speed_m_s"], nonnegative=True)
        if p["speed_m_s"] > p["max_speed_m_s"]:
            raise pt.error("speed_m_s", f"must be <= max_speed_m_s ({p['max_speed_m_s']:g}), got {p['speed_m_s']:g}")
        p["max_accel_m_s2"] = pt.number("max_accel_m_s2", 1.0, positive=True)
        p["max_jerk_m_s3"] = pt.number("max_jerk_m_s3", 2.0, positive=True)
        p["retarget_s"] = pt.number("retarget_s", 2.0, positive=True)
        p["seed"] = pt.integer("seed", lo=0) if pt.has("seed") else None
    pt.finish()
    mt = t.table("mocap", optional=True)
    dropouts = []
    for d in mt.tables("dropout"):
        dropouts.append((d.number("start_s", nonnegative=True), d.number("duration_s", positive=True)))
        d.finish()
    mocap = DeckMocap(
        body=mt.integer("body", 2, lo=2, hi=65535),
        rate_hz=mt.number("rate_hz", 100.0, positive=True),
        latency_s=mt.number("latency_s", 0.0, nonnegative=True),
        loss_probability=mt.number("loss_probability", 0.0, lo=0.0, hi=1.0),
        position_std_m=mt.number("position_std_m", 1e-4, nonnegative=True),
        dropouts=tuple(dropouts),
    )
    mt.finish()
    deck = Deck(
        size_m=(size[0], size[1]), height_m=height, path_type=kind, path=p,
        stiffness_n_m=t.number("stiffness_n_m", 2.0e4, positive=True),
        damping_n_s_m=t.number("damping_n_s_m", 300.0, nonnegative=True),
        friction=t.number("friction", 0.8, nonnegative=True),
        slip_speed_m_s=t.number("slip_speed_m_s", 0.01, positive=True),
        duration_s=t.number("duration_s", 300.0, positive=True),
        mocap=mocap,
    )
    t.finish()
    return deck
