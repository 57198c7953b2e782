"""Trajectories: analytic derivatives to 4th order, rest-to-rest boundary conditions."""

import math

import numpy as np
import pytest

from companion.flight.trajectory import Circle, FigureEight, Hold, RestToRest, Sequence

TRAJECTORIES = [
    RestToRest(np.array([0.0, 0.0, -1.0]), np.array([2.0, 1.0, -1.4]), 8.0, 0.0, 1.0),
    Circle(np.array([0.0, 0.0, -2.0]), 1.5, 6.0, 0.3),
    FigureEight(np.array([1.0, 0.0, -1.5]), (2.0, 1.0), 5.0),
]


@pytest.mark.parametrize("trajectory", TRAJECTORIES, ids=["rest-to-rest", "circle", "figure-eight"])
def test_each_derivative_is_the_time_derivative_of_the_previous(trajectory):
    h = 1e-5
    for t in np.linspace(0.5, 7.5, 9):
        d, _, _ = trajectory.sample(t)
        plus, _, _ = trajectory.sample(t + h)
        minus, _, _ = trajectory.sample(t - h)
        fd = (plus - minus) / (2 * h)
        scale = np.abs(d).max() + 1
        assert np.abs(fd[:4] - d[1:]).max() < 1e-5 * scale


def test_rest_to_rest_starts_and_ends_at_rest():
    tr = TRAJECTORIES[0]
    for t in (0.0, 8.0, -1.0, 9.0):
        d, _, yaw_rate = tr.sample(t)
        np.testing.assert_allclose(d[1:], 0.0, atol=1e-9)
        assert yaw_rate == 0.0
    np.testing.assert_allclose(tr.sample(0.0)[0][0], [0, 0, -1])
    np.testing.assert_allclose(tr.sample(8.0)[0][0], [2, 1, -1.4])
    assert tr.sample(8.0)[1] == pytest.approx(1.0)
    # 9th order: the first four derivatives leave zero smoothly (|d^k p| ~ t^(5-k))
    d_small, _, _ = tr.sample(1e-3)
    assert np.abs(d_small[4]).max() < 1e-3


def test_sequence_is_continuous_and_holds_the_last_segment():
    hold = Hold(np.array([0.0, 0.0, -1.0]), 0.0, 2.0)
    move = RestToRest(np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, -1.0]), 4.0)
    seq = Sequence([hold, move, Hold(np.array([1.0, 0.0, -1.0]))])
    assert seq.duration_s == math.inf
    for t in (2.0, 6.0):
        np.testing.assert_allclose(seq.sample(t - 1e-9)[0], seq.sample(t + 1e-9)[0], atol=1e-6)
    np.testing.assert_allclose(seq.sample(100.0)[0][0], [1, 0, -1])
    with pytest.raises(ValueError):
        Sequence([Hold(np.zeros(3)), move])
