import os

import numpy as np
import pytest


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """Before any fixture of the test (a module's shared flight included): the suite runs on two xdist workers (pyproject); the flights on the wall clock (marked
    `xdist_group("wall_clock")`, all on one worker) must not lose their deadlines to the
    other worker's computing: they run at normal priority, everything else niced (the
    processes a test starts inherit it). Lowering the niceness again needs privileges (CI
    runs as root); without them the wall-clock tests simply run unprioritised."""
    wall_clock = item.get_closest_marker("xdist_group") is not None
    try:
        os.setpriority(os.PRIO_PROCESS, 0, 0 if wall_clock else 10)
    except OSError:
        pass


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
