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
from sitl.carrier_platform_scenario import KIND, CarrierPlatformScenario
from sitl.plant.carrier_platform import CarrierPlatformAirframe


def write_carrier_platform_log(path: str | Path, scenario: CarrierPlatformScenario, vehicle: CarrierPlatformVehicle,
                               airframe: CarrierPlatformAirframe, rec: dict[str, np.ndarray], metrics: dict) -> None:
    """Write the recorded series `rec` (`sitl.carrier_platform_sim`) to `path`."""
    with FlightLog(path, epoch="sim", metadata={
        "vehicle": vehicle.name, "scenario": scenario.name, "seed": scenario.seed, "runner": "in-process",
        "vehicle_kind": KIND, "control_rate_hz": vehicle.rate_hz, "rod_length_m": vehicle.rod_length_m,
        "zero_estimates": scenario.zero_estimates,
        "limits": f"{vehicle.u1_min_n},{vehicle.u1_max_n},{vehicle.u2_max_nm},{vehicle.u3_max_n}",
    }) as log:
        log.attach_files(vehicle=vehicle.path, scenario=scenario.path, airframe=airframe.path)
        # float32 rows made once for the whole flight (the writer would convert each message's arrays)
        r = {key: np.ascontiguousarray(value, dtype=np.float32) for key, value in rec.items() if key != "t"}
        for k, t in enumerate(rec["t"].tolist()):
            t_ns = round(t * 1e9)
            log.write("/carrier_platform/truth", t_ns, {
                "t": t, "q": r["q"][k], "q_dot": r["q_dot"][k], "beta": float(r["beta"][k]),
                "carrier_position": r["carrier"][k], "sigma": r["sigma_true"][k], "u_delivered": r["u_delivered"][k]})
            log.write("/carrier_platform/measurement", t_ns, {"t": t, "q": r["y"][k, :3], "beta": float(r["y"][k, 3])})
            log.write("/carrier_platform/reference", t_ns, {"t": t, "q": r["q_ref"][k, 0], "q_dot": r["q_ref"][k, 1],
                                                            "q_ddot": r["q_ref"][k, 2], "beta_c": float(r["beta_c"][k])})
            log.write("/carrier_platform/estimate", t_ns, {
                "t": t, "states_q": r["q_hat"][k], "states_beta": r["beta_hat"][k],
                "sigma_q": r["sigma_hat"][k, :3], "sigma_beta": float(r["sigma_hat"][k, 3])})
            log.write("/carrier_platform/command", t_ns, {"t": t, "u": r["u_sent"][k], "u_demand": r["u_demand"][k]})
        if metrics.get("stop_reason"):
            log.event(round(float(rec["t"][-1]) * 1e9), "stopped", reason=metrics["stop_reason"])
        log.metadata("metrics", {k: v for k, v in metrics.items() if k not in ("wall_s", "realtime_factor")})
