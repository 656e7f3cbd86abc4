"""Wall time of the audit of sit_on_chair at 1 kHz (target: under 10 s), with and without the distance prefilter."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np


def _plan(robot, scenario, runs_dir: Path):
    """The SIP plan if the optimizer wrote one, else the imported plan, else a synthetic one; and its origin."""
    from pipeline.trajectory.bspline import SplineLayout
    from pipeline.trajectory.plan import Plan

    for stage in ("optimize", "import"):
        path = runs_dir / scenario.name / stage / "plan.npz"
        if path.exists():
            return Plan.load(path), str(path)
    from pipeline.bench.collision import initial_guess

    durations = np.array([p.duration or 1.0 for p in scenario.phases], dtype=float)
    layout = SplineLayout(durations, scenario.sip.intervals_per_phase)
    names = tuple(robot.model.names[j] for j in range(1, robot.model.njoints))
    beta = [np.ones((len(p.contacts), 2)) for p in scenario.phases]
    plan = Plan(scenario=scenario.name, robot=robot.spec.name, durations=durations,
                intervals_per_phase=scenario.sip.intervals_per_phase, ctrl=initial_guess(robot, scenario, layout),
                dof_names=names, beta=beta)
    return plan, "synthetic (half-sitting + smooth deviations, pipeline.bench.collision.initial_guess)"


def bench_audit(rate: float = 1000.0, runs_dir: str = "runs") -> dict:
    """Audit wall time [s] on sit_on_chair at ``rate`` [Hz], its parts, and the all-pairs fcl variant."""
    from pipeline.audit.checks import audit_plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario

    robot = load_robot("hrp2")
    scenario = load_scenario("sit_on_chair")
    plan, origin = _plan(robot, scenario, Path(runs_dir))
    audit_plan(plan, scenario, robot, rate=10.0)          # warm-up: imports, fcl objects
    t0 = time.perf_counter()
    res = audit_plan(plan, scenario, robot, rate=rate)
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    exact = audit_plan(plan, scenario, robot, rate=rate, exact_distances=True)
    wall_exact = time.perf_counter() - t0
    d = res.diagnostics
    return {
        "plan": origin,
        "rate_hz": rate,
        "duration_s": float(plan.phase_start[-1]),
        "n_samples": d["n_samples"],
        "wall_s": round(wall, 3),
        "target_s": 10.0,
        "parts_s": {k: round(v, 3) for k, v in d["wall_time_s"].items()},
        "fcl_pair_evaluations": d["distance"]["fcl_evaluations"],
        "checked_pair_entries": d["distance"]["checked_entries"],
        "wall_exact_distances_s": round(wall_exact, 3),
        "same_verdicts": all(res.families[k].passed == exact.families[k].passed for k in res.families),
        "passed": res.passed,
    }
