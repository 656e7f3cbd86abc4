"""Benchmark of the optimize stage's solve: the semi-infinite program of a scenario (default ``sit_on_chair``),
IPOPT with the stage's settings (:func:`pipeline.sip.solve.solve_sip`: exact Hessian after an L-BFGS warm-up, unless
``hessian="lbfgs"``), from the import stage's initial plan (built here the same way) and optionally from
perturbed starts around it (``mcsip bench solve --starts N``).

:func:`bench_solve` returns the problem size, the cost of one NLP evaluation (values, gradient, Jacobian), the
IPOPT status, iterations, wall time, the time per iteration split between the evaluations, the Hessian and IPOPT
itself per IPOPT run, and the final objective and violation. It may take minutes per start: ``time_budget``
(default 1800 s per start, a benchmark's own limit; the optimize stage has none) stops IPOPT cleanly.
"""

from __future__ import annotations

import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def _initial_plans(scenario: str, starts: int, seed: int) -> list:
    """The import stage's initial plan of ``scenario`` and ``starts - 1`` perturbed starts around it (seeds
    ``seed + 1 ...``, :class:`pipeline.initial.guess.StartPerturbation`); run in a child process by
    :func:`bench_solve`."""
    from pipeline.initial.guess import StartPerturbation, initial_plan, perturbed_start
    from pipeline.perf import single_threaded_blas
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario

    single_threaded_blas()
    sc = load_scenario(scenario)
    robot = load_robot(sc.robot)
    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    return [plan] + [perturbed_start(robot, sc, plan, StartPerturbation(seed=seed + i)) for i in range(1, starts)]


def _say(message: str) -> None:
    print(f"[bench solve] {message}", file=sys.stderr, flush=True)


def bench_solve(scenario: str = "sit_on_chair", *, starts: int = 1, seed: int = 0,
                time_budget: float | None = 1800.0, max_iter: int = 1000, hessian: str = "exact",
                log_file=None) -> dict:
    """Solve ``scenario``'s SIP from ``starts`` starts: the import plan, then ``starts - 1`` perturbed ones
    (:class:`pipeline.initial.guess.StartPerturbation`, seeds ``seed + 1, ...``), each with a problem built anew.

    Returns the figures of the first start at the top level (problem size, ``import_s`` for all the starts'
    plans, ``build_s``, ``evaluation_s``: one kernel pass, status, iterations, wall time, ``stages``: per IPOPT run
    the time per iteration in the evaluations, the Hessian, IPOPT itself, see
    :func:`pipeline.sip.solve.stage_record`), and with ``starts`` > 1 ``starts_summary``: successes, median and
    max wall time and iterations, and one record per start. ``time_budget`` [s] and ``max_iter`` apply to each
    start. ``log_file``: IPOPT's log (default ``runs/bench/solve_<scenario>.ipopt.log``; start i > 0 appends
    ``.start<i>``). Progress goes to stderr."""
    from pipeline import REPO_ROOT
    from pipeline.errors import McsipError
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import SipOptions, SipProblem
    from pipeline.sip.solve import solve_sip

    if not isinstance(starts, int) or starts < 1:
        raise McsipError(f"--starts must be a whole number >= 1, got {starts!r}")
    sc = load_scenario(scenario)
    robot = load_robot(sc.robot)
    t0 = time.perf_counter()
    # the import in a fresh process, as `mcsip run` runs it: in this one, its distance queries would change the
    # last bits of the solve's (coal's process-wide state, see pipeline.runner), and so its path
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        plans = pool.submit(_initial_plans, scenario, starts, seed).result()
    t_import = time.perf_counter() - t0
    if log_file is None:
        log_file = REPO_ROOT / "runs" / "bench" / f"solve_{sc.name}.ipopt.log"
    log_file = Path(log_file)
    log_file.parent.mkdir(parents=True, exist_ok=True)
    records = []
    for i, plan in enumerate(plans):
        log_i = log_file if i == 0 else log_file.with_name(f"{log_file.name}.start{i}")
        log_i.unlink(missing_ok=True)                       # solve_sip appends
        label = "import plan" if i == 0 else f"perturbed start, seed {seed + i}"
        _say(f"start {i + 1}/{starts} ({label}): building the problem")
        t0 = time.perf_counter()
        problem = SipProblem(sc, robot, plan, SipOptions(hessian=hessian))
        t_build = time.perf_counter() - t0
        x0 = problem.pack(plan)
        t0 = time.perf_counter()
        problem.invalidate_cache()
        problem.constraints(x0)
        t_eval = time.perf_counter() - t0               # one kernel pass: f, grad f, g and jac g together

        def progress(rec):
            if rec["iter"] % 25 == 0:
                _say(f"start {i + 1}/{starts}: iter {rec['iter']:4d}  f {rec['f']:.5e}  "
                     f"max violation {rec['violation']:.2e}  {rec['elapsed_s']:7.1f} s")

        res = solve_sip(problem, x0, hessian=hessian, max_iter=max_iter, time_budget=time_budget,
                        constr_viol_tol=1e-5, log_file=log_i, progress=progress)
        rows, _ = problem.jacobian_structure()
        rec = {
            "start": i, "seed": None if i == 0 else seed + i, "durations_s": np.round(plan.durations, 4).tolist(),
            "n_variables": problem.n, "n_free_variables": int(np.sum(problem.x_lb < problem.x_ub)),
            "n_constraints": problem.m, "jacobian_nonzeros": int(rows.size),
            "constraints_by_family": problem.family_sizes(),
            "build_s": round(t_build, 2), "evaluation_s": round(t_eval, 4),
            "status": res.status, "success": bool(res.success), "stopped_by": res.stopped_by,
            "iterations": res.iterations, "wall_time_s": round(res.wall_time_s, 2),
            "time_per_iteration_s": round(res.wall_time_s / max(res.iterations, 1), 4),
            "objective": round(float(res.f), 6), "max_violation": float(res.max_violation),
            "best_violation": float(res.best_violation), "ipopt_log": str(log_i),
            "stages": [{k: v for k, v in st.items() if k != "timings"} for st in res.stages],
        }
        _say(f"start {i + 1}/{starts}: {res.status}, {res.iterations} iterations, {res.wall_time_s:.1f} s, "
             f"objective {res.f:.6g}")
        records.append(rec)
    out = {"scenario": sc.name, "hessian": hessian, "import_s": round(t_import, 2)}
    out.update({k: v for k, v in records[0].items() if k not in ("start", "seed")})
    if starts > 1:
        walls = [r["wall_time_s"] for r in records]
        its = [r["iterations"] for r in records]
        out["starts_summary"] = {
            "starts": starts, "seed": seed, "perturbation": _perturbation_text(),
            "successes": int(sum(r["success"] for r in records)),
            "median_wall_time_s": float(np.median(walls)), "max_wall_time_s": float(np.max(walls)),
            "median_iterations": float(np.median(its)), "max_iterations": int(np.max(its)),
            "runs": [{k: r[k] for k in ("start", "seed", "status", "success", "iterations", "wall_time_s",
                                         "objective", "durations_s")} for r in records],
        }
    return out


def _perturbation_text() -> str:
    """The perturbation of the starts after the first, in words (from StartPerturbation's defaults)."""
    from pipeline.initial.guess import StartPerturbation

    p = StartPerturbation(seed=0)
    return (f"durations x U{p.duration_scale} clipped to the duration bounds; per phase and coordinate a bump "
            f"a sin^2(pi s), a ~ N(0, {p.joint_sigma} rad) on the joints, N(0, {p.base_sigma}) on the base; "
            "then the import's projection onto the contacts")
