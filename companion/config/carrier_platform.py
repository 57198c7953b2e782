"""The carrier-platform vehicle file (`companion/vehicles/multibody/*.toml`): what the
companion believes about the chapter 4 vehicle (docs/equations.md §10) and how it is tuned.

A vehicle of its own kind (`kind = "carrier-platform"`): the model's parameters of
(4.1)-(4.2) (masses, inertias, rod length), the input limits the controller respects,
the gains of (4.7) and the EHGO of (4.10) (one chain design for the three platform
coordinates, one for the carrier angle), and the saturation bounds of the estimates the
control sees (docs/equations.md §5.3). Validated on load; an error names the file, the field and the
reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from companion.config.validated_toml import Table, hint_missing_keys, load_toml_extending

MULTIBODY_VEHICLE_DIR = Path(__file__).resolve().parents[1] / "vehicles" / "multibody"


@dataclass(frozen=True)
class ChainTuning:
    eps: float
    alpha: tuple[float, ...]


@dataclass(frozen=True)
class CarrierPlatformVehicle:
    name: str
    source: str
    description: str
    airframe: str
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
    rate_hz: float
    k_q: tuple[float, float]  # k1, k2 of (4.7): platform pose
    k_beta: tuple[float, float]  # k3, k4: carrier angle
    beta_filter_rad_s: float  # bandwidth of the command filter on beta_c
    observer_q: ChainTuning  # xP, yP
    observer_alpha: ChainTuning  # the platform angle (same order as observer_q)
    observer_beta: ChainTuning
    discretisation: str
    rate_bound: tuple[float, float]  # |q1'^| bound: m/s, rad/s
    sigma_bound: tuple[float, float]  # |sigma_q^| bound: m/s^2, rad/s^2
    beta_rate_bound: float  # |beta~2^| (rad/s)
    sigma_beta_bound: float  # |sigma_beta^| (rad/s^2)
    path: Path | None = None


def load_carrier_platform_vehicle(name_or_path: str | Path) -> CarrierPlatformVehicle:
    path, data = load_toml_extending(str(name_or_path), MULTIBODY_VEHICLE_DIR, "carrier-platform vehicle")
    return parse_carrier_platform_vehicle(data, path.name, path.resolve())


class Bodies(NamedTuple):
    """The two bodies as a vehicle file and the plant's airframe file each describe them
    (SI units): gravity, the carrier's mass, inertia and input limits, the platform's mass,
    inertia and thrust limit, the rod's length."""

    g: float
    mQ: float
    IQ: float
    u1_min: float
    u1_max: float
    u2_max: float
    mP: float
    IP: float
    u3_max: float
    L: float


def parse_bodies(top: Table) -> Bodies:
    """`gravity_m_s2`, `[carrier]`, `[platform]` and `[rod]` of a carrier-platform file: the
    vehicle file's (the controller's model) and the airframe file's (the plant's own) share
    this layout, each with its own values."""
    g = top.number("gravity_m_s2", 9.81, positive=True)
    carrier = top.table("carrier")
    mQ = carrier.number("mass_kg", positive=True)
    IQ = carrier.number("inertia_kg_m2", positive=True)
    u1_min = carrier.number("thrust_min_n", 0.0, nonnegative=True)
    u1_max = carrier.number("thrust_max_n", positive=True)
    u2_max = carrier.number("torque_max_nm", positive=True)
    carrier.finish()
    platform = top.table("platform")
    mP = platform.number("mass_kg", positive=True)
    IP = platform.number("inertia_kg_m2", positive=True)
    u3_max = platform.number("thrust_max_n", positive=True)
    platform.finish()
    rod = top.table("rod")
    L = rod.number("length_m", positive=True)
    rod.finish()
    if u1_max <= (mP + mQ) * g:
        raise carrier.error("thrust_max_n", f"{u1_max:g} N cannot hold the {mP + mQ:g} kg of both bodies "
                                            f"({(mP + mQ) * g:.1f} N)")
    if u1_max <= u1_min:
        raise carrier.error("thrust_max_n", f"must exceed thrust_min_n ({u1_min:g}), got {u1_max:g}")
    return Bodies(g, mQ, IQ, u1_min, u1_max, u2_max, mP, IP, u3_max, L)


def _chain(t: Table) -> ChainTuning:
    eps = t.number("eps", positive=True)
    alpha = t.vector("alpha", positive=True, min_length=3)
    t.finish()
    return ChainTuning(eps, alpha)


def _pair(t: Table, key: str) -> tuple[float, float]:
    a, b = t.vector(key, 2, positive=True)
    return a, b


@hint_missing_keys
def parse_carrier_platform_vehicle(data: dict, source: str = "<vehicle>", path: Path | None = None) -> CarrierPlatformVehicle:
    top = Table(data, source)
    top.string("kind", choices=["carrier-platform"])
    name = top.string("name")
    description = top.string("description", "")
    airframe = top.string("airframe", name)
    g, mQ, IQ, u1_min, u1_max, u2_max, mP, IP, u3_max, L = parse_bodies(top)
    control = top.table("control")
    rate = control.number("rate_hz", positive=True)
    k_q = _pair(control, "k_q")
    k_beta = _pair(control, "k_beta")
    beta_filter = control.number("beta_filter_rad_s", positive=True)
    control.finish()
    obs = top.table("observer")
    method = obs.string("discretisation", "exact", choices=["exact", "euler"])
    chain_q = _chain(obs.table("platform"))
    angle = obs.table("platform_angle")
    chain_a = _chain(angle)
    if len(chain_a.alpha) != len(chain_q.alpha):
        raise angle.error("alpha", f"the platform's chains share one order: {len(chain_q.alpha)} gains like "
                                   f"observer.platform.alpha, got {len(chain_a.alpha)}")
    chain_b = _chain(obs.table("carrier"))
    obs.finish()
    sat = top.table("saturation")
    rate_bound = _pair(sat, "rate")
    sigma_bound = _pair(sat, "sigma_q")
    beta_rate = sat.number("beta_rate_rad_s", positive=True)
    sigma_beta = sat.number("sigma_beta_rad_s2", positive=True)
    sat.finish()
    top.finish()
    return CarrierPlatformVehicle(name, source, description, airframe, mQ, IQ, mP, IP, L, g, u1_min, u1_max, u2_max,
                                  u3_max, rate, k_q, k_beta, beta_filter, chain_q, chain_a, chain_b, method, rate_bound, sigma_bound, beta_rate,
                                  sigma_beta, path)
