"""Facts about the companion computer itself: free disk for the flight logs and the CPU
frequency governor (a governor other than `performance` lets the clock drop between
ticks and adds latency to the first instructions of each)."""

from __future__ import annotations

import shutil
from pathlib import Path

CPU_SYSFS = Path("/sys/devices/system/cpu")


def free_bytes(log_dir: str | Path) -> int | None:
    """Free bytes on the file system of `log_dir` (its nearest existing parent); None
    when none can be read."""
    path = Path(log_dir).resolve()
    while not path.exists() and path != path.parent:
        path = path.parent
    try:
        return shutil.disk_usage(path).free
    except OSError:
        return None


def governors(cpu_root: str | Path = CPU_SYSFS) -> dict[str, str] | None:
    """cpuN -> its cpufreq scaling_governor; None when the kernel reports none (no
    cpufreq: a VM or a kernel without frequency scaling)."""
    out = {}
    for path in sorted(Path(cpu_root).glob("cpu[0-9]*/cpufreq/scaling_governor")):
        try:
            out[path.parent.parent.name] = path.read_text().strip()
        except OSError:
            continue
    return out or None
