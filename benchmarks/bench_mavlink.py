"""Benchmark of the two-process paths: `companion sim` with the SITL and the companion as two
processes, over MAVLink (UDP, a PTY pair) and over PX4's uXRCE-DDS topics (`--link dds`),
in lockstep and in real time.

    .venv/bin/python benchmarks/bench_mavlink.py [--scenario mission-ch3]

Prints, per configuration, the real-time factor of the flight (from control start to
disarm, start-up excluded) and the companion's attitude-sample-to-command latency
percentiles and tick periods read back from the flight log's `/timing` channel, and the
CPU time the hypervisor stole from this machine meanwhile (Linux `/proc/stat`): on a
shared VM the lockstep speed falls with it, and a figure taken under heavy steal says
more about the neighbours than about the code. It also times a fixed pure-Python loop
before and after each flight (`probe`): the VM this was developed on alternates, on its
own and with no steal to show for it, between two speeds about 2x apart for seconds at a
time, and the lockstep speed follows. `--repeat N` flies each configuration N times;
`--lockstep-only` skips the real-time flights (38 s each); `--only LABEL` keeps the
configurations whose label contains LABEL (e.g. `--only DDS`).

Latency bounds are figures here, not test assertions (issue 23: the suite asserts
behaviour and passes on a loaded machine). The test suite used to require, over the PTY
in real time on `mission-hover`, a sample-to-command latency p99 of at most 2 ms and a
median tick period within 0.1 ms of 10 ms: `--scenario mission-hover --only "PTY 921600,
real"` prints both, and says whether this machine met them at this moment.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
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


def cpu_times() -> tuple[float, float] | None:
    """(total, stolen) CPU seconds of this machine so far, None off Linux."""
    try:
        fields = [float(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    hz = os.sysconf("SC_CLK_TCK")
    return sum(fields[:8]) / hz, fields[7] / hz


def probe_ms() -> float:
    """Best of five timings of a fixed pure-Python loop (ms): the machine's speed now."""
    def once() -> float:
        t, acc = time.perf_counter(), 0
        for i in range(100_000):
            acc += i * i
        return time.perf_counter() - t
    return 1e3 * min(once() for _ in range(5))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="mission-ch3")
    parser.add_argument("--repeat", type=int, default=1, help="flights per configuration")
    parser.add_argument("--lockstep-only", action="store_true", help="skip the real-time flights")
    parser.add_argument("--only", default="", help="only the configurations whose label contains this")
    args = parser.parse_args()
    print(f"machine: {platform.machine()} python {platform.python_version()}, {os.cpu_count()} CPUs, "
          f"scenario {args.scenario}")
    configs = [("UDP, lockstep", []), ("PTY 921600, lockstep", ["--serial"]), ("DDS, lockstep", ["--link", "dds"]),
               ("UDP, real time", ["--realtime"]), ("PTY 921600, real time", ["--serial", "--realtime"]),
               ("DDS, real time", ["--link", "dds", "--realtime"])]
    configs = [(label, extra) for label, extra in configs if args.only in label
               and not (args.lockstep_only and "--realtime" in extra)]
    for label, extra in configs:
        for _ in range(args.repeat):
            probe_before = probe_ms()
            before = cpu_times()
            with tempfile.TemporaryDirectory() as tmp:
                m, lat, period = run(args.scenario, extra, Path(tmp))
            after = cpu_times()
            probe = f", probe {probe_before:.1f}/{probe_ms():.1f} ms"
            steal = "" if before is None or after is None else \
                f", {100 * (after[1] - before[1]) / max(after[0] - before[0], 1e-9):.0f} % of CPU time stolen"
            lat_ms = 1e3 * lat
            print(f"{label:22s}: {m['realtime_factor']:5.1f}x real time, RMS {100 * m['position_rms_m']:.1f} cm, "
                  f"latency p50 {np.percentile(lat_ms, 50):.2f} ms p99 {np.percentile(lat_ms, 99):.2f} ms "
                  f"max {lat_ms.max():.2f} ms, period p50 {1e3 * np.median(period):.2f} ms "
                  f"p99 {1e3 * np.percentile(period, 99):.2f} ms, {m['commands_sent']} commands, exit {m['exit']}{steal}{probe}")
            if "real time" in label:  # the bounds the suite asserted on the PTY before issue 23
                met = np.percentile(lat_ms, 99) <= 2.0 and abs(np.median(period) - 0.01) < 1e-4
                print(f"{'':22s}  latency p99 <= 2 ms and period p50 10 +- 0.1 ms: {'met' if met else 'NOT met'}")


if __name__ == "__main__":
    main()
