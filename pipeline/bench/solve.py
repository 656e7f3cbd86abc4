"""Benchmark of the optimize stage's solve: the semi-infinite program of a scenario (default ``sit_on_chair``),
IPOPT with the stage's settings (:func:`pipeline.sip.solve.solve_sip`: exact Hessian after an L-BFGS warm-up, unless
``hessian="lbfgs"``), from the import stage's initial plan (built here the same way).

:func:`bench_solve` returns the problem size, the cost of one NLP evaluation (values, gradient, Jacobian), the
IPOPT status, iterations, wall time and time per iteration, and the final objective and violation. It may take
minutes (``time_budget``, default 1800 s, the optimize stage's, stops IPOPT cleanly).
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def _initial_plan(scenario: str):
    """The import stage's initial plan of ``scenario`` (run in a child process by :func:`bench_solve`)."""
    from pipeline.initial.guess import initial_plan
    from pipeline.perf import single_threaded_blas
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario

    single_threaded_blas()
    sc = load_scenario(scenario)
    return initial_plan(load_robot(sc.robot), sc, progress=lambda s: None).plan


def bench_solve(scenario: str = "sit_on_chair", *, time_budget: float | None = 1800.0, max_iter: int = 1000,
                hessian: str = "exact", log_file=None) -> dict:
    """``log_file``: IPOPT's log (default ``runs/bench/solve_<scenario>.ipopt.log``)."""
    from pipeline import REPO_ROOT
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import SipOptions, SipProblem
    from pipeline.sip.solve import solve_sip

    sc = load_scenario(scenario)
    robot = load_robot(sc.robot)
    t0 = time.perf_counter()
    # the import in a fresh process, as `mcsip run` runs it: in this one, its distance queries would change the
    # last bits of the solve's (coal's process-wide state, see pipeline.runner), and so its path
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        plan = pool.submit(_initial_plan, scenario).result()
    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    problem = SipProblem(sc, robot, plan, SipOptions(hessian=hessian))
    t_build = time.perf_counter() - t0
    x0 = problem.pack(plan)
    t0 = time.perf_counter()
    problem.invalidate_cache()
    problem.constraints(x0)
    t_eval = time.perf_counter() - t0                   # one kernel pass: f, grad f, g and jac g together
    if log_file is None:
        log_file = REPO_ROOT / "runs" / "bench" / f"solve_{sc.name}.ipopt.log"
        log_file.parent.mkdir(parents=True, exist_ok=True)
        log_file.unlink(missing_ok=True)                 # solve_sip appends
    res = solve_sip(problem, x0, hessian=hessian, max_iter=max_iter, time_budget=time_budget, constr_viol_tol=1e-5,
                    log_file=log_file)
    rows, _ = problem.jacobian_structure()
    return {
        "scenario": sc.name, "hessian": hessian, "n_variables": problem.n,
        "n_free_variables": int(np.sum(problem.x_lb < problem.x_ub)),
        "n_constraints": problem.m, "jacobian_nonzeros": int(rows.size),
        "constraints_by_family": problem.family_sizes(),
        "import_s": round(t_import, 2), "build_s": round(t_build, 2), "evaluation_s": round(t_eval, 4),
        "status": res.status, "success": bool(res.success), "stopped_by": res.stopped_by,
        "iterations": res.iterations, "wall_time_s": round(res.wall_time_s, 2),
        "time_per_iteration_s": round(res.wall_time_s / max(res.iterations, 1), 4),
        "objective": round(float(res.f), 6), "max_violation": float(res.max_violation),
        "best_violation": float(res.best_violation), "ipopt_log": str(log_file),
    }
