"""Opens the flight-controller link a connection string names: `dds` or `dds:DOMAIN` for
PX4's uXRCE-DDS (`companion.links.fc.dds`), with `--attitude CONN` both at once
(`companion.links.fc.split`), anything else (`udpin:`, `udpout:`, `DEVICE,BAUD`) for MAVLink
(`companion.links.fc.mavlink`). The DDS modules are imported only when asked for: their
binding (cyclonedds) is optional.
"""

from __future__ import annotations

from pathlib import Path

from companion.config.vehicle import Vehicle
from companion.links.fc.interface import FcLink
from companion.links.fc.mavlink import MavlinkFcLink


def open_fc_link(conn: str, vehicle: Vehicle, tlog_path: str | Path | None = None,
                 px4_release: str | None = None, attitude_conn: str | None = None) -> FcLink:
    """The link `conn` names: `dds[:DOMAIN]` (PX4 uXRCE-DDS, release `px4_release`) or MAVLink;
    with `attitude_conn` (DDS only), attitude from PX4's MAVLink there (`companion.links.fc.split`)."""
    if conn == "dds" or conn.startswith("dds:"):
        domain = conn.partition(":")[2]
        if domain and not domain.isdigit():
            raise ValueError(f"--fc {conn}: the DDS domain must be a number (dds:0)")
        if attitude_conn is not None:
            from companion.links.fc.split import SplitFcLink

            return SplitFcLink(int(domain or 0), attitude_conn, vehicle, px4_release, tlog_path)
        from companion.links.fc.dds import DdsFcLink

        return DdsFcLink(int(domain or 0), vehicle, px4_release)
    if attitude_conn is not None:
        raise ValueError("--attitude is for --fc dds: a MAVLink flight-controller link carries the attitude itself")
    return MavlinkFcLink(conn, vehicle, tlog_path)
