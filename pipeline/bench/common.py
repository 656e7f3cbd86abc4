"""Helpers shared by the benchmarks (and the tests that need the same synthetic motions)."""

from __future__ import annotations

import time

import numpy as np


def best_time(fn, repeat: int = 5, number: int = 1) -> float:
    """Best mean wall time of ``fn()`` over ``repeat`` runs of ``number`` calls [s]."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return float(best)


def smooth_motion(robot, scenario, layout, *, seed: int = 0, scale: float = 0.05) -> np.ndarray:
    """Control points (n_ctrl, nv) through half-sitting + N(0, scale) [rad] joint deviations (clipped to the
    limits) at the phase boundaries, at rest at both ends: a smooth motion for benchmarks and tests."""
    from pipeline.trajectory.bspline import interpolate_waypoints

    rng = np.random.default_rng(seed)
    q0 = robot.half_sitting()
    Q = np.tile(q0, (scenario.num_phases + 1, 1))
    dev = rng.normal(scale=scale, size=(scenario.num_phases + 1, robot.q_index.size))
    Q[:, robot.q_index] = np.clip(q0[robot.q_index] + dev, robot.lower, robot.upper)
    return interpolate_waypoints(layout, Q)
