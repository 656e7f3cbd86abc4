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
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pipeline.model.robot import RobotModel
    from pipeline.scenario.schema import Scenario
    from pipeline.trajectory.plan import Plan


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
        records.append(_solve_start(sc, robot, plan, i, starts=starts, seed=seed, hessian=hessian,
                                    max_iter=max_iter, time_budget=time_budget, log_file=log_i))
    out = {"scenario": sc.name, "hessian": hessian, "import_s": round(t_import, 2)}
    out.update({k: v for k, v in records[0].items() if k not in ("start", "seed")})
    if starts > 1:
        out["starts_summary"] = _starts_summary(records, starts, seed)
    return out


def _solve_start(sc: Scenario, robot: RobotModel, plan: Plan, i: int, *, starts: int, seed: int, hessian: str,
                 max_iter: int, time_budget: float | None, log_file: Path) -> dict:
    """Start ``i`` of :func:`bench_solve`: the SIP built around ``plan`` and solved from it; its record (problem
    size, ``build_s`` and ``evaluation_s`` [s]: the build and one kernel pass, the IPOPT status, iterations, wall
    time and time per iteration [s], objective, violations, ``stages``: per IPOPT run)."""
    from pipeline.sip.problem import SipOptions, SipProblem
    from pipeline.sip.solve import solve_sip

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
                    constr_viol_tol=1e-5, log_file=log_file, progress=progress)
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
        "best_violation": float(res.best_violation), "ipopt_log": str(log_file),
        "stages": [{k: v for k, v in st.items() if k != "timings"} for st in res.stages],
    }
    _say(f"start {i + 1}/{starts}: {res.status}, {res.iterations} iterations, {res.wall_time_s:.1f} s, "
         f"objective {res.f:.6g}")
    return rec


def _starts_summary(records: list[dict], starts: int, seed: int) -> dict:
    """The ``starts_summary`` of :func:`bench_solve`: the perturbation, the successes, median and max wall time
    [s] and iterations over the starts, and one short record per start."""
    walls = [r["wall_time_s"] for r in records]
    its = [r["iterations"] for r in records]
    return {
        "starts": starts, "seed": seed, "perturbation": _perturbation_text(),
        "successes": int(sum(r["success"] for r in records)),
        "median_wall_time_s": float(np.median(walls)), "max_wall_time_s": float(np.max(walls)),
        "median_iterations": float(np.median(its)), "max_iterations": int(np.max(its)),
        "runs": [{k: r[k] for k in ("start", "seed", "status", "success", "iterations", "wall_time_s",
                                     "objective", "durations_s")} for r in records],
    }


def _perturbation_text() -> str:
    """The perturbation of the starts after the first, in words (from StartPerturbation's defaults)."""
    from pipeline.initial.guess import StartPerturbation

    p = StartPerturbation(seed=0)
    return (f"durations x U{p.duration_scale} clipped to the duration bounds; per phase and coordinate a bump "
            f"a sin^2(pi s), a ~ N(0, {p.joint_sigma} rad) on the joints, N(0, {p.base_sigma}) on the base; "
            "then the import's projection onto the contacts")


def _variant_data(scenario: str, shift: float) -> tuple[dict, list[str]]:
    """The scenario's YAML data with the targets of the contacts created at its last boundary moved by ``shift``
    [m] along world x (shift_weight: the right foot put back 2 cm ahead; sit_on_chair: the seat contact 2 cm
    further back or ahead), and the names of the moved contacts."""
    from pipeline.scenario.schema import load_scenario, resolve_scenario_path
    from pipeline.scenario.yaml_io import read_yaml

    sc = load_scenario(scenario)
    path = resolve_scenario_path(scenario)
    data = read_yaml(path, what="scenario file", where=str(path))
    created, _ = sc.boundary_changes(sc.num_phases - 1)
    for name in created:
        data["contacts"][name]["target"]["xyz"][0] += shift
    data["name"] = f"{sc.name}_variant"
    return data, list(created)


def _variant_plan(data: dict):
    """The import plan of the variant ``data`` (run in a child process, as the import stage runs)."""
    from pipeline.initial.guess import initial_plan
    from pipeline.model.robot import load_robot
    from pipeline.perf import single_threaded_blas
    from pipeline.scenario.schema import scenario_from_data

    single_threaded_blas()
    sc = scenario_from_data(data, where="variant")
    return initial_plan(load_robot(sc.robot), sc, progress=lambda s: None).plan


def bench_warm_start(scenario: str = "shift_weight", *, shift: float = 0.02, max_iter: int = 1000,
                     time_budget: float | None = 1800.0) -> dict:
    """Warm starts (:class:`pipeline.sip.solve.WarmStart`), four solves of ``scenario``'s SIP:

    1. cold, from the import plan (the L-BFGS warm-up, then the exact Hessian);
    2. *resumed*: from 1's converged point and multipliers (what ``mcsip optimize --resume`` does);
    3. a *variant*: the contacts created at the last boundary moved ``shift`` [m] along x, cold from its own import
       plan;
    4. the same variant warm-started from 1's plan and multipliers (``mcsip optimize --warm-start``).

    Returns per solve: status, success, iterations, wall time [s], objective."""
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario, scenario_from_data
    from pipeline.sip.problem import SipOptions, SipProblem
    from pipeline.sip.solve import WarmStart, solve_sip

    sc = load_scenario(scenario)
    robot = load_robot(sc.robot)
    data, moved = _variant_data(scenario, shift)
    variant = scenario_from_data(data, where="variant")
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        plan = pool.submit(_initial_plans, scenario, 1, 0).result()[0]
        variant_plan = pool.submit(_variant_plan, data).result()

    def record(res) -> dict:
        return {"status": res.status, "success": bool(res.success), "iterations": res.iterations,
                "wall_time_s": round(res.wall_time_s, 2), "objective": round(float(res.f), 6)}

    def run(label, problem, x0, warm=None):
        _say(f"{label}: solving")
        res = solve_sip(problem, x0, max_iter=max_iter, time_budget=time_budget, warm=warm)
        _say(f"{label}: {res.status}, {res.iterations} iterations, {res.wall_time_s:.1f} s")
        return res

    problem = SipProblem(sc, robot, plan, SipOptions(hessian="exact"))
    cold = run("cold", problem, problem.pack(plan))
    lam = WarmStart(cold.lam_g, cold.lam_x)
    resumed = run("resumed", problem, cold.x, lam)
    vproblem = SipProblem(variant, robot, variant_plan, SipOptions(hessian="exact"))
    v_cold = run("variant, cold", vproblem, vproblem.pack(variant_plan))
    start = problem.unpack(cold.x)
    same = (vproblem.n, vproblem.m) == (problem.n, problem.m)
    v_warm = run("variant, warm start", vproblem, vproblem.pack(start), lam if same else None)
    return {"scenario": sc.name, "variant": f"{', '.join(moved)} moved {shift} m along x",
            "cold": record(cold), "resumed": record(resumed), "variant_cold": record(v_cold),
            "variant_warm_start": record(v_warm), "variant_multipliers_used": same}
