"""Busy-waiting for the next message of a lockstep simulation.

In lockstep the SITL and the companion hand each step to each other: the SITL waits for
the motor command, the companion for the next attitude sample, each for a few hundred
microseconds. A process that sleeps in `select` for that long wakes up slow: on the
workstations and VMs measured, the wake-up itself adds 50-150 us and the first tens of
microseconds of Python after it run two to four times slower (cold caches, idle CPU
states), so a 1 ms lockstep step spent most of its time waking up (docs/design-notes.md,
"The MAVLink path"). Polling the socket without sleeping keeps both processes hot.

It is for lockstep simulation on a machine with a core for each process: it burns a
core while it waits, so it is never on by default for a real flight, it is only used
when the process may run on two or more CPUs of which about two are free when it starts
(`FREE_CORES`; two spinning processes on a busy machine take the CPU from each other and
from the answer they wait for, and a step then costs milliseconds instead of
microseconds), and each wait spins for at most `SPIN_WINDOW_S` before it sleeps in
`select` as usual (a peer that stopped answering costs no more than that). Free is idle
or running niced work (which a spinning process at normal priority displaces), sampled
over `SAMPLE_S` from /proc/stat; the load average would count the flight's own spinning
peer of a moment ago.
"""

from __future__ import annotations

import os
import time

SPIN_WINDOW_S = 0.005  # longest spin before falling back to a sleeping wait (s)
FREE_CORES = 1.5  # free cores (idle or niced work) below which nobody spins
SAMPLE_S = 0.05


def _cpu_times() -> tuple[float, float] | None:
    """(total, free) jiffies of all CPUs so far (free: idle, iowait and nice), None off Linux."""
    try:
        fields = [float(v) for v in open("/proc/stat").readline().split()[1:]]
    except (OSError, ValueError):
        return None
    user, nice, system, idle, iowait = fields[:5]
    return sum(fields[:8]), idle + iowait + nice


def busy_wait_possible() -> bool:
    """True when this process may run on two or more CPUs and about two of them are free now
    (a spinning waiter without a free core only takes the time its peer needs to answer)."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # no sched_getaffinity (macOS)
        cpus = os.cpu_count() or 1
    if cpus < 2:
        return False
    before = _cpu_times()
    if before is None:
        return True
    time.sleep(SAMPLE_S)
    after = _cpu_times()
    total = after[0] - before[0]
    free = cpus * (after[1] - before[1]) / total if total > 0 else cpus
    return free >= FREE_CORES
