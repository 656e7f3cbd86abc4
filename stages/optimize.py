"""Optimize stage: the semi-infinite program of the scenario, solved by IPOPT from the import stage's plan.

Reads ``runs/<scenario>/import/plan.npz``; writes to ``runs/<scenario>/optimize/`` (the grid baseline, the
stage ``optimize-grid`` (:mod:`stages.optimize_grid`), writes the same files to ``optimize-grid/`` through
:func:`optimize`):

- ``plan.npz``: the optimal plan (control points, beta, durations; :class:`pipeline.plan.Plan`), or the best
  iterate if IPOPT failed or was stopped; ``checkpoint.npz``: the best iterate, saved while solving
  (``--resume`` restarts from it);
- ``trajectory.npz``: the plan sampled at 1 kHz (:func:`pipeline.plan.export_trajectory`);
- ``ipopt.log`` (IPOPT's own log) and ``progress.log`` (one line per iteration);
- ``summary.json``: ``status``, ``success``, ``iterations``, ``wall_time_s``, ``n_variables``,
  ``n_constraints``, constraint rows per family, the cost terms of eq. 6.1, the max violation per family as the
  solver saw it (scaled rows: torque / limit, force / (m g), residuals in cm, distances in dm), and, on failure,
  the worst constraints by name, phase and time, and ``approximation_remainder``: per family, the max of
  |g - p| between the interpolation nodes on 41 samples per interval (the remainder of §5.2, scaled units;
  empty for the grid, which bounds no polynomial).

Nothing computed is lost. An attempt writes these files in ``optimize/attempt/`` while it runs (the checkpoint
every 10 iterations) and moves them to ``optimize/`` when it ends, with one exception: an attempt that does not
reach IPOPT success never replaces a plan that did (``plan.npz`` with ``success`` in its metadata). It stays in
``attempt/`` (its ``summary.json`` says ``not_kept``), the later stages keep reading the converged plan, and the
error message says which is where; ``--force`` replaces the converged plan anyway. Ctrl-C stops the solve at the
next iteration (:func:`pipeline.ipopt.solve`), keeps the best iterate in ``attempt/checkpoint.npz`` and raises
:class:`~pipeline.errors.Interrupted` (exit code 130); ``--resume`` continues from that checkpoint, else from
``optimize/checkpoint.npz``.
"""
from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np

from pipeline.artifacts import atomic_write_json, atomic_write_npz, atomic_write_text
from pipeline.errors import ArtifactError, Interrupted, NotConverged, SolverError
from stages.common import nonnegative_int, positive_float, positive_int, stage_command

HELP = "plan the motion: semi-infinite program with interval polynomial bounds, IPOPT"
DEPENDS = ("import",)
#: Options that say how to reach the plan, not which plan: left out of the stage's input hash, so that a plan
#: finished with ``--resume`` counts as up to date for ``mcsip run``.
UNHASHED_OPTIONS = ("resume", "force")


def add_arguments(parser) -> None:
    parser.add_argument("--time-budget", type=positive_float("s"), default=None,
                        help="stop cleanly after this wall time [s] (the best iterate is kept; --resume continues). "
                             "Off by default: a wall-clock limit makes the plan depend on the machine's speed and "
                             "load; --max-iter bounds the solve")
    parser.add_argument("--resume", action="store_true",
                        help="start from the saved best iterate (attempt/checkpoint.npz of an interrupted or unkept "
                             "attempt, else checkpoint.npz)")
    parser.add_argument("--force", action="store_true",
                        help="let this attempt replace a converged plan even if it does not converge itself")
    parser.add_argument("--max-iter", type=positive_int, default=1000, help="IPOPT iteration limit")
    parser.add_argument("--hessian", choices=("exact", "lbfgs", "gauss-newton"), default="exact",
                        help="exact: the Lagrangian's Hessian (after --warmup-iter L-BFGS iterations); lbfgs: IPOPT's "
                             "L-BFGS only; gauss-newton: a Gauss-Newton model of the cost (constraint curvature "
                             "ignored)")
    parser.add_argument("--warmup-iter", type=nonnegative_int, default=60,
                        help="with --hessian exact: L-BFGS iterations first, from the import plan (see solve_sip)")
    parser.add_argument("--friction", choices=("pyramid", "cone"), default="cone",
                        help="friction rows: linear 4-face pyramid inscribed in the cone, or the smooth quadratic "
                             "cone (degenerate where a contact unloads)")
    parser.add_argument("--contact", choices=("tolerance", "equality"), default="tolerance",
                        help="contact rows: Bernstein coefficients of the residual within ±--contact-tol (a drift "
                             "bound over each interval), or the paper's monomial coefficients 0..Ne = 0 "
                             "(over-determined for Ne > 0, see pipeline/sip.py)")
    parser.add_argument("--contact-tol", type=positive_float("m, rad"), default=5e-4,
                        help="drift bound of the tolerance form [m, rad]")
    parser.add_argument("--tol", type=positive_float(), default=1e-4,
                        help="IPOPT optimality tolerance (scaled problem)")
    parser.add_argument("--constr-viol-tol", type=positive_float(), default=1e-5,
                        help="IPOPT constraint violation tolerance (scaled rows, see summary.json)")


def ipopt_options(*, max_iter: int = 1000, tol: float = 1e-4, constr_viol_tol: float = 1e-5,
                  hessian: str = "lbfgs", barrier: str = "monotone") -> dict:
    """IPOPT settings of the SIP (also used by ``bench/solve.py`` and the tests), for an L-BFGS solve or, with
    ``hessian="exact"``, the exact-Hessian stage of :func:`solve_sip`; ``barrier`` (exact only): "monotone", or
    "adaptive" (IPOPT's quality-function update and acceptable complementarity 1e-3, :func:`solve_sip`'s retry).

    Exact Hessian: ``Solve_Succeeded`` at ``tol`` (sit_on_chair: see :func:`solve_sip`). The barrier parameter
    decreases monotonically (Fiacco-McCormick, from the warm start's ``mu_init``), each barrier problem solved to
    ``barrier_tol_factor`` 100 times mu (IPOPT's default 10). Why, measured on sit_on_chair from two L-BFGS end
    points (scripted, exact stage only): IPOPT's adaptive update (quality function) took 116 and more than 225
    iterations (the second still wandering at objective 60.7 with violations of 0.1-0.9 after steps cut by the
    fraction-to-the-boundary rule, mu swinging between 1e-11 and 1e-5); monotone with the default factor 10: 115
    iterations (Solve_Succeeded) from the first, and from the second a stall in the barrier problem at mu = 3.2e-5
    (its scaled dual infeasibility flat at 6e-4, above the factor-10 tolerance 3.2e-4, for 130 iterations:
    objective 62.44); monotone with factor 100: Solve_Succeeded after 135 iterations (objective 61.75) from the
    second, 158 (61.33) from the first. The second is the stage's own start: ``make run`` from a fresh clone and
    ``mcsip bench solve`` ended at the script's point (objective 61.7457) after 60 + 132 iterations, 491 and 501
    s. Acceptable level, a safety net: 10 consecutive iterates with IPOPT's overall scaled NLP error <= 1,
    complementarity <= 1e-6 (a converged barrier problem at a larger mu is not a solution), violation <= 10
    ``constr_viol_tol`` and a relative objective change <= 1e-4;
    :func:`solve_sip` then returns the best *feasible* iterate of the run (violation <= ``constr_viol_tol``). Before
    the collision rows had their exact curvature (the witnesses' sliding and the normal's turning, the interval
    minimum's argmin motion), sit_on_chair approached the optimum only linearly (a Hessian regularization of
    0.03-0.3 at every iteration, the violation alternating between 5e-5 and 2e-3) and stopped on this level or on
    the time budget; with it, IPOPT's regularization vanishes near the optimum and the solve ends at ``tol``.

    L-BFGS history 6: each iteration's low-rank update costs backsolves, and on ``shift_weight`` 6 is both cheaper
    (0.34 vs 0.52 s per iteration) and no worse than 30.

    Acceptable termination (IPOPT's ``Solved_To_Acceptable_Level``) is a *stall test on a feasible point*:
    ``acceptable_iter`` consecutive iterates with constraint violation <= ``constr_viol_tol`` (unscaled),
    complementarity <= 1e-3 and a relative objective change <= 1e-3; the dual infeasibility is not part of it
    (``acceptable_tol`` 1e20, ``acceptable_dual_inf_tol`` IPOPT's default 1e10). Why: with the L-BFGS Hessian the
    dual infeasibility does not go below ~1e0-1e2 on these problems (it is dominated by the model error times the
    step, largest on the phase durations), while the iterates settle on a feasible point whose objective no
    longer changes; ``tol`` still ends the solve as ``Solve_Succeeded`` when first-order optimality is reached.

    Tried on ``shift_weight`` (3 intervals per phase, 400 iterations, final objective; L-BFGS with these settings:
    13.08) and not adopted: L-BFGS history 20 (12.84, 18 % slower per iteration), variable scaling by the
    Gauss-Newton diagonal (13.22), ``mu_strategy`` monotone from ``mu_init`` 1e-3 (13.08, mu never decreases),
    limited-memory SR1 updates (a false stall at 21.6); an exact-Hessian mode with the cost's Gauss-Newton model plus
    per-interval partitioned quasi-Newton models of the constraint curvature (SR1: IPOPT regularizes by 1e3 and
    stalls at 29.2; Powell-damped BFGS: 27.4 after 300 iterations); the Gauss-Newton model alone from a feasible
    sit_on_chair point (it leaves the feasible set, 0.37 scaled). None converges to IPOPT's tolerance: the slow
    tail comes from the curvature of the rows that a quasi-Newton model of the Lagrangian does not capture. The
    exact Hessian (``SipOptions(hessian="exact")``, :func:`solve_sip`) does: shift_weight, Solve_Succeeded after
    55 iterations in 29 s, objective 12.26, where L-BFGS is at 12.94 after 400 iterations (102 s), unconverged.

    MUMPS ordering AMD (``mumps_pivot_order`` 0 instead of 7, automatic choice): on ``sit_on_chair`` (2365 variables,
    36190 rows, 3.38 M Jacobian nonzeros), 8 iterations from the import plan, the same iterates: 2.0 vs 3.9 s per
    iteration wall (time inside IPOPT, evaluations excluded, 1.0 vs 2.85 s; the augmented-system solves 6.7 vs 21.5 s
    in all), reproduced 4 times (2.0-2.1 s); with the former 4.22 M-nonzero pattern 2.6 vs 4.2 s. Over 15
    iterations, this and the sparser pattern together: 38 vs 72 s (IPOPT without evaluations 15.5 vs 48.6 s).
    AMF (2) 4.1 s, SCOTCH (3), PORD (4), METIS (5), QAMD (6), ``mumps_permuting_scaling`` 0, ``mumps_scaling`` 0 / 8,
    ``mumps_mem_percent`` 100, ``linear_system_scaling`` slack-based, ``nlp_scaling_method`` none: 4.1-5.0 s with
    the automatic ordering, no clear gain (run-to-run noise ~15 %); with AMD, ``mumps_scaling`` 0: 1.9 s (kept off).
    """
    common = {"max_iter": max_iter, "tol": tol, "constr_viol_tol": constr_viol_tol, "mumps_pivot_order": 0}
    if hessian == "exact":
        mu = ({"mu_strategy": "monotone", "barrier_tol_factor": 100.0, "acceptable_compl_inf_tol": 1e-6}
              if barrier == "monotone" else {"mu_strategy": "adaptive", "acceptable_compl_inf_tol": 1e-3})
        return common | mu | {"acceptable_tol": 1.0, "acceptable_iter": 10,
                              "acceptable_constr_viol_tol": 10 * constr_viol_tol, "acceptable_obj_change_tol": 1e-4}
    return common | {"mu_strategy": "adaptive", "limited_memory_max_history": 6,
                     "acceptable_tol": 1e20, "acceptable_dual_inf_tol": 1e10,
                     "acceptable_constr_viol_tol": constr_viol_tol, "acceptable_compl_inf_tol": 1e-3,
                     "acceptable_obj_change_tol": 1e-3, "acceptable_iter": 5}


#: IPOPT statuses of the exact-Hessian run after which :func:`solve_sip` does not retry with the adaptive barrier
#: update: success, the caller's limits, and a failed evaluation (which the retry would meet again). The time
#: budget and Ctrl-C are the result's ``stopped_by``.
NO_RETRY_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded",
                     "Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded", "Invalid_Number_Detected")


def solve_sip(problem, x0, *, hessian: str = "exact", warmup_iter: int = 60, max_iter: int = 1000, tol: float = 1e-4,
              constr_viol_tol: float = 1e-5, time_budget: float | None = None, progress=None, log_file=None,
              notice=None):
    """Solve the SIP with IPOPT: an L-BFGS solve, or (``hessian="exact"``) two IPOPT runs.

    Why two: from the import plan (infeasible, far from the optimum) the Lagrangian's Hessian is strongly
    indefinite and IPOPT's inertia correction adds up to 1e3 I, so Newton's steps are tiny and the barrier parameter
    climbs (sit_on_chair from the import plan, exact Hessian throughout: mu 10^2.8 and objective 533 after 20
    iterations; with mu capped at 0.1, 451 after 50); L-BFGS
    is positive definite by construction and brings the iterate near the feasible set cheaply (sit_on_chair: 60
    iterations, objective 283, 5e-2 infeasible). The exact-Hessian run then starts warm from that iterate and its
    multipliers (``warm_start_init_point``, mu_init 1e-3, the monotone barrier update: see :func:`ipopt_options`)
    and converges to IPOPT's tolerance. Should that run fail otherwise than on a limit (:data:`NO_RETRY_STATUSES`),
    it is run once more from the L-BFGS iterate with IPOPT's adaptive barrier update (``notice(message)`` says
    so): shift_weight (2 intervals per phase) ends in local infeasibility after a long step at mu = 1e-3 in
    monotone mode, then solves adaptively (163 iterations in all). The iteration count moves by tens of percent
    with small changes of the arithmetic, even with the in-process history (the adaptive update: 159 to 288
    iterations on sit_on_chair over sessions 4 and 5). Tried and not kept (adaptive update): 30 warm-up
    iterations (acceptable level after 182, 782 s); capping the barrier parameter at the warm start's (``mu_max``
    1e-3; the adaptive update had climbed back to 4e-3): 251 iterations, 778 s.

    ``progress(record)`` sees one iteration numbering over all runs; ``time_budget`` [s] covers them all;
    ``log_file``: IPOPT's log (every run, appended). Returns the last :class:`pipeline.ipopt.IpoptResult` with
    ``iterations`` and ``wall_time_s`` summed over the runs.
    """
    from pipeline.ipopt import solve

    t0 = time.perf_counter()
    offset = {"iter": 0}

    def prog(rec):
        if progress is not None:
            progress(dict(rec, iter=rec["iter"] + offset["iter"], elapsed_s=time.perf_counter() - t0))

    def opts(h, n, barrier="monotone"):
        o = ipopt_options(max_iter=n, tol=tol, constr_viol_tol=constr_viol_tol, hessian=h, barrier=barrier)
        if log_file is not None:
            o.update({"output_file": str(log_file), "file_print_level": 5, "file_append": "yes"})
        return o

    def exact_from_warmup(done, barrier):
        # the exact-Hessian run, warm from the L-BFGS iterate and its multipliers, after ``done`` iterations
        offset["iter"] = done + 1
        o = opts("exact", max(max_iter - done, 1), barrier)
        o.update({"warm_start_init_point": "yes", "mu_init": 1e-3, "warm_start_bound_push": 1e-6,
                  "warm_start_mult_bound_push": 1e-6})
        return solve(problem, first.x, options=o, time_budget=remaining(), progress=prog,
                     feasibility_tol=constr_viol_tol, lam_g0=first.lam_g, lam_x0=first.lam_x)

    def remaining():
        return None if time_budget is None else max(time_budget - (time.perf_counter() - t0), 1.0)

    if hessian != "exact" or warmup_iter <= 0:
        return solve(problem, x0, options=opts("lbfgs" if hessian != "exact" else "exact", max_iter),
                     time_budget=remaining(), progress=prog, feasibility_tol=constr_viol_tol)
    first = solve(problem, x0, options=opts("lbfgs", min(warmup_iter, max_iter)), time_budget=remaining(),
                  progress=prog, feasibility_tol=constr_viol_tol, use_problem_hessian=False)
    if first.stopped_by is not None or first.iterations >= max_iter:   # stopped, or max_iter spent on the warm-up
        return first
    second = exact_from_warmup(first.iterations, "monotone")
    if not second.success and second.stopped_by is None and second.status not in NO_RETRY_STATUSES:
        # the monotone barrier update failed (shift_weight: local infeasibility after a long step at mu = 1e-3):
        # once more from the warm-up's end point, with IPOPT's adaptive update
        if notice is not None:
            notice(f"exact-Hessian run ended with {second.status} after {second.iterations} iterations; "
                   "again from the L-BFGS iterate with the adaptive barrier update")
        retry = exact_from_warmup(first.iterations + second.iterations, "adaptive")
        retry.iterations += second.iterations
        retry.history = second.history + retry.history
        second = retry
    if second.status == "Solved_To_Acceptable_Level" and not second.success and second.best_violation <= constr_viol_tol:
        xb = second.best_x                                   # the best feasible iterate (see ipopt_options)
        gb = problem.constraints(xb)
        second.x, second.f, second.g = xb, problem.objective(xb), gb
        second.max_violation = second.best_violation
        second.success = True
    second.iterations += first.iterations
    second.wall_time_s = time.perf_counter() - t0
    second.history = first.history + second.history
    return second


#: The files of a plan, written together: ``out/`` holds the kept plan's, ``out/attempt/`` the running attempt's.
PLAN_FILES = ("plan.npz", "trajectory.npz", "summary.json", "progress.log", "ipopt.log", "checkpoint.npz")
#: Subdirectory of the running (or an unpromoted) attempt.
ATTEMPT_DIR = "attempt"


def converged_plan(out) -> dict | None:
    """The status of the plan kept in ``out`` if it reached IPOPT success (``plan.npz``'s metadata), else None
    (no plan, an unreadable one, or a best iterate of a failed solve)."""
    from pipeline.errors import McsipError
    from pipeline.plan import Plan

    path = Path(out) / "plan.npz"
    if not path.is_file():
        return None
    try:
        meta = Plan.load(path).meta
    except McsipError:
        return None
    return {"status": meta.get("status"), "path": str(path)} if meta.get("success") else None


def _promote(attempt: Path, out: Path) -> None:
    """Move the attempt's files over the kept plan's (each file atomically), then remove the attempt directory."""
    for name in PLAN_FILES:
        src = attempt / name
        if src.exists():
            os.replace(src, out / name)
        else:
            (out / name).unlink(missing_ok=True)        # no stale file of an older plan next to the new one
    shutil.rmtree(attempt, ignore_errors=True)


def run(ctx) -> dict:
    """Solve the scenario's SIP (see the module docstring)."""
    return optimize(ctx, "sip", ctx.out_dir)


def optimize(ctx, discretization: str, out: Path) -> dict:
    """Build the NLP of ``discretization`` ("sip" or "grid", :class:`pipeline.sip.SipOptions`) from the import
    plan, solve it (:func:`solve_sip`) and write the artifacts: in ``out/attempt/`` while solving, then moved to
    ``out/`` unless that would replace a converged plan by a worse attempt (see the module docstring)."""
    from pipeline.plan import Plan, export_trajectory
    from pipeline.problem_size import check_problem_size
    from pipeline.robot import load_robot
    from pipeline.sip import SipOptions, SipProblem

    sc, opts = ctx.scenario, ctx.options
    check_problem_size(sc, discretization=discretization, contact_form=opts.contact,
                       friction_form=opts.friction, hessian=opts.hessian)   # before anything of its size
    out = Path(out)
    attempt = out / ATTEMPT_DIR
    made_by = stage_command(ctx, "optimize-grid" if discretization == "grid" else "optimize")
    init_path = ctx.input_dir("import") / "plan.npz"
    if not init_path.exists():
        raise ArtifactError(f"no initial plan at {init_path}: run `{stage_command(ctx, 'import')}` first")
    initial = Plan.load(init_path, producer=stage_command(ctx, "import"))
    initial.check_fits(sc, path=init_path, producer=stage_command(ctx, "import"))
    resumed = None
    if opts.resume:                                  # read before the problem is built: a bad file costs nothing
        ckpt_in = next((p for p in (attempt / "checkpoint.npz", out / "checkpoint.npz") if p.exists()), None)
        if ckpt_in is None:
            raise ArtifactError(f"--resume: no checkpoint in {attempt} or {out}; run without --resume first")
        resumed = Plan.load(ckpt_in, producer=made_by)
        resumed.check_fits(sc, path=ckpt_in, producer=made_by)
    kept = None if getattr(opts, "force", False) else converged_plan(out)
    robot = load_robot(sc.robot)
    t_build = time.perf_counter()
    problem = SipProblem(sc, robot, initial, SipOptions(discretization=discretization, friction_form=opts.friction,
                                                    hessian=opts.hessian, contact_form=opts.contact,
                                                    contact_tol=opts.contact_tol))
    x0 = problem.pack(initial)
    if resumed is not None:
        x0 = problem.pack(resumed)
        print(f"[optimize] resuming from {ckpt_in}")
    rows, _ = problem.jacobian_structure()
    n_free = int(np.sum(problem.x_lb < problem.x_ub))
    sizes = problem.family_sizes()
    print(f"[optimize] {discretization}: {problem.n} variables ({n_free} free), {problem.m} constraints "
          f"({', '.join(f'{k} {v}' for k, v in sizes.items())}), {rows.size} Jacobian nonzeros; built in "
          f"{time.perf_counter() - t_build:.1f} s", flush=True)

    shutil.rmtree(attempt, ignore_errors=True)      # an older unpromoted attempt (its checkpoint is read above)
    attempt.mkdir(parents=True)
    ckpt = attempt / "checkpoint.npz"
    log_lines: list[str] = []
    state = {"last_print": 0.0, "best_saved": -1}

    def progress(rec):
        line = (f"iter {rec['iter']:4d}  f {rec['f']:12.5e}  max violation {rec['violation']:9.2e}  "
                f"{rec['elapsed_s']:7.1f} s")
        log_lines.append(line)
        now = time.perf_counter()
        if now - state["last_print"] > 1.0 or rec["iter"] < 3:
            print(f"[optimize] {line}", flush=True)
            state["last_print"] = now
        if rec["iter"] % 10 == 0 and rec["iter"] != state["best_saved"]:
            state["best_saved"] = rec["iter"]
            problem.unpack(rec["best_x"]).save(ckpt)

    t0 = time.perf_counter()
    result = solve_sip(problem, x0, hessian=opts.hessian, warmup_iter=opts.warmup_iter, max_iter=opts.max_iter,
                       tol=opts.tol, constr_viol_tol=opts.constr_viol_tol, time_budget=opts.time_budget,
                       progress=progress, log_file=attempt / "ipopt.log",
                       notice=lambda m: print(f"[optimize] {m}", flush=True))
    wall = time.perf_counter() - t0
    x = result.x if result.success else result.best_x
    plan = problem.unpack(x)
    plan.meta.update(stage="optimize", discretization=discretization, status=result.status,
                     success=bool(result.success))
    plan.save(ckpt)
    atomic_write_text(attempt / "progress.log", "\n".join(log_lines) + "\n")
    if result.stopped_by == "interrupt":
        viol = problem.family_violations(x)
        raise Interrupted(f"interrupted after {result.iterations} iterations; best iterate (max violation "
                          f"{max(viol.values(), default=0.0):.1e}) kept in {ckpt}"
                          + (f", the converged plan in {out / 'plan.npz'} untouched" if kept else "")
                          + f"; continue with `{made_by} --resume`")
    plan.save(attempt / "plan.npz")
    traj = export_trajectory(plan, sc, robot, rate=1000.0)
    atomic_write_npz(attempt / "trajectory.npz", **traj)
    viol = problem.family_violations(x)
    rem = problem.approximation_remainder(x)
    if rem:
        print("[optimize] approximation remainder |g - p| between the nodes (scaled rows): " + ", ".join(
            f"{fam} {r['max']:.1e} ({r['row']}, interval {r['interval']})" for fam, r in rem.items()), flush=True)
    summary = {
        "scenario": sc.name, "discretization": discretization, "status": result.status,
        "success": bool(result.success), "stopped_by": result.stopped_by, "iterations": result.iterations,
        "wall_time_s": round(wall, 2), "n_variables": problem.n, "n_free_variables": n_free,
        "n_constraints": problem.m, "constraints_by_family": sizes, "jacobian_nonzeros": int(rows.size),
        "objective": problem.cost_terms(x), "max_violation_by_family": viol,
        "max_violation": float(max(viol.values())), "approximation_remainder": rem,
        "durations_s": plan.durations.tolist(),
        "worst_constraints": problem.violations(x, top=8),
    }
    keep_old = kept is not None and not result.success
    if keep_old:
        summary["not_kept"] = (f"this attempt did not replace the converged plan {out / 'plan.npz'} "
                               f"({kept['status']}); rerun with --force to replace it")
    atomic_write_json(attempt / "summary.json", summary)
    where = attempt if keep_old else out
    if not keep_old:
        _promote(attempt, out)
    print(f"[optimize] {result.status} after {result.iterations} iterations in {wall:.1f} s; objective "
          f"{summary['objective']['total']:.4g}, max violation {summary['max_violation']:.2e}, total duration "
          f"{plan.durations.sum():.2f} s -> {where}")
    if not result.success:
        worst = "; ".join(f"{w['name']} (phase {w.get('phase', '-')}, t {w.get('t_start', 0):.2f}-"
                          f"{w.get('t_end', 0):.2f} s) by {w['violation_scaled']:.2e}"
                          for w in summary["worst_constraints"][:3]) or "none"
        why = f"stopped by {result.stopped_by}" if result.stopped_by else f"IPOPT {result.status}"
        kept_note = (f"; the converged plan {out / 'plan.npz'} ({kept['status']}) is kept, this attempt is in "
                     f"{attempt} (--force replaces the plan)" if keep_old else "")
        if summary["max_violation"] <= opts.constr_viol_tol:
            raise NotConverged(f"{why} after {result.iterations} iterations; best iterate feasible (max violation "
                               f"{summary['max_violation']:.1e}), not proven optimal, in {where / 'plan.npz'} "
                               f"(resume with --resume){kept_note}")
        raise SolverError(f"{why} after {result.iterations} iterations; worst constraints: {worst}; best iterate "
                          f"in {where / 'plan.npz'} (resume with --resume){kept_note}")
    return {k: summary[k] for k in ("status", "success", "iterations", "wall_time_s", "n_variables",
                                    "n_constraints", "max_violation")}
