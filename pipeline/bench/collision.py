"""Cost of the collision constraints of sit_on_chair: all pairs x all intervals, one evaluation with gradients."""

from __future__ import annotations

import time

import numpy as np

from pipeline.bench.common import smooth_motion


def _best_ms(fn, repeat: int) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * min(times), 1e3 * float(np.median(times))


def initial_guess(robot, scenario, layout, *, scale: float = 0.05, seed: int = 0) -> np.ndarray:
    """Half-sitting plus small smooth joint deviations (see :func:`pipeline.bench.common.smooth_motion`)."""
    return smooth_motion(robot, scenario, layout, seed=seed, scale=scale)


def bench_collision(repeat: int = 15) -> dict:
    """Time one interval-minima evaluation with gradients (ms), its parts, and the fcl audit path (ms/config)."""
    import pinocchio as pin

    from pipeline.trajectory.bspline import SplineLayout
    from pipeline.collision.distance import CollisionModel
    from pipeline.collision.fcl_distance import FclDistance
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario

    robot = load_robot("hrp2")
    scenario = load_scenario("sit_on_chair")
    layout = SplineLayout(scenario.duration_guesses(), scenario.sip.intervals_per_phase)
    P = initial_guess(robot, scenario, layout)
    t0 = time.perf_counter()
    cm = CollisionModel(robot, scenario)
    build_ms = 1e3 * (time.perf_counter() - t0)
    res = cm.interval_minima(P, layout)  # warm-up, and the figures
    best, median = _best_ms(lambda: cm.interval_minima(P, layout), repeat)
    no_grad, _ = _best_ms(lambda: cm.interval_minima(P, layout, gradients=False), repeat)
    coarse = CollisionModel(robot, scenario, activation_distance=-np.inf)  # sampling only
    coarse_ms, _ = _best_ms(lambda: coarse.interval_minima(P, layout, gradients=False), repeat)

    fd = FclDistance(robot.spec, scenario)
    q = robot.half_sitting()
    pin.framesForwardKinematics(robot.model, robot.data, q)
    T = fd.placements_from_pinocchio(robot.model, robot.data)
    fcl_ms, _ = _best_ms(lambda: [fd.distances(T) for _ in range(50)], 5)
    s = res.stats
    return {
        "ms_all_intervals": round(best, 2),
        "ms_all_intervals_median": round(median, 2),
        "target_ms": 50.0,
        "ms_without_gradients": round(no_grad, 2),
        "ms_coarse_sampling_only": round(coarse_ms, 2),
        "ms_build_model": round(build_ms, 2),
        "intervals": layout.n_intervals,
        "pairs": cm.n_pairs,
        "primitive_pairs": cm.n_primitive_pairs,
        "entries": s.n_entries,
        "refined": s.n_refined,
        "refined_pairs": sorted({cm.names[p] for p in res.pair[res.active]}),
        "fallback": s.n_fallback,
        "transition_entries": int(res.transition.sum()),
        "distance_calls": s.n_distance_calls,
        "configurations": s.n_configurations,
        "golden_iterations": s.n_golden_iterations,
        "fcl_ms_per_configuration": round(fcl_ms / 50, 3),
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench_collision(), indent=1))
