import fcntl
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """Before any fixture of the test (a module's shared flight included): the suite runs on two xdist workers (pyproject); the flights on the wall clock (marked
    `xdist_group("wall_clock")`, all on one worker) must not lose their deadlines to the
    other worker's computing: they run at normal priority, everything else niced (the
    processes a test starts inherit it). Lowering the niceness again needs privileges (CI
    runs as root); without them the wall-clock tests simply run unprioritised."""
    wall_clock = item.get_closest_marker("xdist_group") is not None or item.get_closest_marker("exclusive") is not None
    try:
        os.setpriority(os.PRIO_PROCESS, 0, 0 if wall_clock else 10)
    except OSError:
        pass


def _lock_path() -> Path:
    """One lock file per test session, shared by its xdist workers."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID", f"solo-{os.getpid()}")
    return Path(tempfile.gettempdir()) / f"ehgo-tests-{run}.lock"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Tests marked `exclusive` (latency bounds of a few milliseconds on the wall clock) run
    with the other worker paused: every test holds a shared lock while it runs, an exclusive
    one an exclusive lock, so it starts once the other worker's current test is done and
    the other worker's next test waits for it."""
    exclusive = item.get_closest_marker("exclusive") is not None
    with open(_lock_path(), "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
