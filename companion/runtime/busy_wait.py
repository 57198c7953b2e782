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
when the process may run on two or more CPUs of which about two are idle (the 1-minute
load average leaves `FREE_CORES` or more: two spinning processes on a busy machine take
the CPU from each other and from the answer they wait for, and a step then costs
milliseconds instead of microseconds), and each wait spins for at most `SPIN_WINDOW_S`
before it sleeps in `select` as usual (a peer that stopped answering costs no more than
that).
"""

from __future__ import annotations

import os

SPIN_WINDOW_S = 0.005  # longest spin before falling back to a sleeping wait (s)
FREE_CORES = 1.5  # idle cores (CPUs minus the 1-minute load average) below which nobody spins


def busy_wait_possible() -> bool:
    """True when this process may run on two or more CPUs and about two of them are idle (a
    spinning waiter without a free core only takes the time its peer needs to answer)."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # no sched_getaffinity (macOS)
        cpus = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except OSError:  # no load average: assume idle
        load = 0.0
    return cpus >= 2 and cpus - load >= FREE_CORES
