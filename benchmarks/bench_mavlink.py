"""Benchmark of the MAVLink path: `companion sim` with the SITL and the companion as two
processes, over UDP and over a PTY pair, in lockstep and in real time.

    .venv/bin/python benchmarks/bench_mavlink.py [--scenario mission-ch3]

Prints, per configuration, the real-time factor of the flight (from control start to
disarm, start-up excluded) and the companion's attitude-sample-to-command latency
percentiles and tick periods read back from the flight log's `/timing` channel.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
from pathlib import Path

import numpy as np
import orjson
from mcap.reader import make_reader

from companion.cli import main as companion_main


def run(scenario: str, extra: list[str], out: Path) -> tuple[dict, np.ndarray, np.ndarray]:
    log, metrics = out / "flight.mcap", out / "m.json"
    code = companion_main(["sim", scenario, "--log", str(log), "--metrics", str(metrics), "--quiet", *extra])
    m = json.loads(metrics.read_text())
    m["exit"] = code
    with open(log, "rb") as fh:
        timing = [orjson.loads(msg.data) for _, _, msg in make_reader(fh).iter_messages(topics=["/timing"])]
    return m, np.array([t["latency_s"] for t in timing]), np.array([t["period_s"] for t in timing])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="mission-ch3")
    args = parser.parse_args()
    print(f"machine: {platform.machine()} python {platform.python_version()}  scenario {args.scenario}")
    for label, extra in (("UDP, lockstep", []), ("PTY 921600, lockstep", ["--serial"]),
                         ("UDP, real time", ["--realtime"]), ("PTY 921600, real time", ["--serial", "--realtime"])):
        with tempfile.TemporaryDirectory() as tmp:
            m, lat, period = run(args.scenario, extra, Path(tmp))
        lat_ms = 1e3 * lat
        print(f"{label:22s}: {m['realtime_factor']:5.1f}x real time, RMS {100 * m['position_rms_m']:.1f} cm, "
              f"latency p50 {np.percentile(lat_ms, 50):.2f} ms p99 {np.percentile(lat_ms, 99):.2f} ms max {lat_ms.max():.2f} ms, "
              f"period p50 {1e3 * np.median(period):.2f} ms p99 {1e3 * np.percentile(period, 99):.2f} ms, "
              f"{m['commands_sent']} commands, exit {m['exit']}")


if __name__ == "__main__":
    main()
