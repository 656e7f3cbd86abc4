"""Initial phase durations by TOPP-RA."""

import numpy as np
import pytest

from pipeline.trajectory.timing import initial_durations, topp_duration


def test_single_joint_rest_to_rest_time_is_near_the_bang_bang_bound():
    """One DoF moving by 1 rad, a = 2 rad/s^2, v = 10 rad/s: at least 2 sqrt(1/2) s, and within 20 % of it."""
    T = topp_duration(np.zeros(1), np.ones(1), np.array([10.0]), np.array([2.0]))
    bound = 2 * np.sqrt(1 / 2)
    assert bound - 1e-6 <= T <= 1.2 * bound


def test_velocity_limit_dominates_long_moves():
    """A 10 rad move at 1 rad/s takes at least 10 s."""
    T = topp_duration(np.zeros(2), np.array([10.0, 0.0]), np.array([1.0, 1.0]), np.array([100.0, 100.0]))
    assert T >= 10.0


def test_scenario_durations_win_and_the_floor_applies():
    """A fixed duration is kept; a standing-still phase gets the minimum duration."""
    postures = np.array([[0.0], [0.0], [1.0]])
    timing = initial_durations(postures, np.array([10.0]), np.array([2.0]), safety_factor=1.5,
                               min_duration=0.4, fixed={1: 3.0})
    assert timing.durations[0] == pytest.approx(0.4)
    assert timing.durations[1] == 3.0 and timing.source == ("toppra", "scenario")


def test_near_zero_path_falls_back_to_the_per_dof_bound():
    """Postures 1 mrad apart (where TOPP-RA's reachability is ill-conditioned) still get a duration."""
    from pipeline.trajectory.timing import rest_to_rest_bound

    postures = np.array([[0.0, 0.0], [1e-3, 5e-4]])
    timing = initial_durations(postures, np.array([1.0, 1.0]), np.array([2.0, 2.0]), safety_factor=1.0,
                               min_duration=0.0)
    assert timing.durations[0] >= rest_to_rest_bound(postures[1] - postures[0], np.ones(2), 2 * np.ones(2)) - 1e-12
    assert timing.durations[0] > 0 and timing.source[0] in ("toppra", "bound")


def test_rest_to_rest_bound_matches_bang_bang_and_trapezoid():
    """1 rad at a = 2: 2 sqrt(1/2) s; 10 rad at v = 1, a = 2: 10 + 0.5 s."""
    from pipeline.trajectory.timing import rest_to_rest_bound

    assert rest_to_rest_bound(np.array([1.0]), np.array([10.0]), np.array([2.0])) == pytest.approx(2 * np.sqrt(0.5))
    assert rest_to_rest_bound(np.array([10.0]), np.array([1.0]), np.array([2.0])) == pytest.approx(10.5)
