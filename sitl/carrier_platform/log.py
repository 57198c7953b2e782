"""The MCAP flight log of a carrier-platform simulation (`companion.flightlog`): the
simulation epoch, the files the flight was made of attached, one message per control tick
on each `/carrier_platform/*` channel (`companion.flightlog.schema`), and the flight's
metrics as a metadata record. The `flight` metadata says `vehicle_kind = carrier-platform`,
which is how `companion review` knows what it reads.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.config.carrier_platform import CarrierPlatformVehicle
from companion.flightlog.writer import FlightLog
from sitl.carrier_platform.scenario import KIND, CarrierPlatformScenario
from sitl.plant.carrier_platform import CarrierPlatformAirframe


def write_carrier_platform_log(path: str | Path, scenario: CarrierPlatformScenario, vehicle: CarrierPlatformVehicle,
                               airframe: CarrierPlatformAirframe, rec: dict[str, np.ndarray], metrics: dict) -> None:
    """Write the recorded series `rec` (`sitl.carrier_platform.simulation`) to `path`."""
    with FlightLog(path, epoch="sim", metadata={
        "vehicle": vehicle.name, "scenario": scenario.name, "seed": scenario.seed, "runner": "in-process",
        "vehicle_kind": KIND, "control_rate_hz": vehicle.rate_hz, "rod_length_m": vehicle.rod_length_m,
        "zero_estimates": scenario.zero_estimates,
        "limits": f"{vehicle.u1_min_n},{vehicle.u1_max_n},{vehicle.u2_max_nm},{vehicle.u3_max_n}",
    }) as log:
        log.attach_files(vehicle=vehicle.path, scenario=scenario.path, airframe=airframe.path)
        # the whole series in one call: the same messages as one `write` per channel and tick in
        # a third of the time (float32 columns: 7 significant digits, as `write` logs arrays)
        r = {key: np.asarray(value, dtype=np.float32) for key, value in rec.items() if key != "t"}
        t = rec["t"]
        log.write_ticks(np.round(t * 1e9).astype(np.int64), {
            "/carrier_platform/truth": {"t": t, "q": r["q"], "q_dot": r["q_dot"], "beta": r["beta"],
                                        "carrier_position": r["carrier"], "sigma": r["sigma_true"],
                                        "u_delivered": r["u_delivered"]},
            "/carrier_platform/measurement": {"t": t, "q": r["y"][:, :3], "beta": r["y"][:, 3]},
            "/carrier_platform/reference": {"t": t, "q": r["q_ref"][:, 0], "q_dot": r["q_ref"][:, 1],
                                            "q_ddot": r["q_ref"][:, 2], "beta_c": r["beta_c"]},
            "/carrier_platform/estimate": {"t": t, "states_q": r["q_hat"], "states_beta": r["beta_hat"],
                                           "sigma_q": r["sigma_hat"][:, :3], "sigma_beta": r["sigma_hat"][:, 3]},
            "/carrier_platform/command": {"t": t, "u": r["u_sent"], "u_demand": r["u_demand"]},
        })
        if metrics.get("stop_reason"):
            log.event(round(float(rec["t"][-1]) * 1e9), "stopped", reason=metrics["stop_reason"])
        log.metadata("metrics", {k: v for k, v in metrics.items() if k not in ("wall_s", "realtime_factor")})
