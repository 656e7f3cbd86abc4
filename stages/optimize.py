"""Optimize stage: the semi-infinite program of the scenario, solved by IPOPT from the import stage's plan.

Reads ``runs/<scenario>/import/plan.npz``; writes to ``runs/<scenario>/optimize/`` (the grid baseline, the
stage ``optimize-grid`` (:mod:`stages.optimize_grid`), writes the same files to ``optimize-grid/`` through
:func:`optimize`):

- ``plan.npz``: the optimal plan (control points, beta, durations; :class:`pipeline.trajectory.plan.Plan`), or the best
  iterate if IPOPT failed or was stopped; ``checkpoint.npz``: the best iterate, saved while solving
  (``--resume`` restarts from it);
- ``trajectory.npz``: the plan sampled at 1 kHz (:func:`pipeline.trajectory.plan.export_trajectory`);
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
``optimize/checkpoint.npz``. Each plan file has its multipliers beside it (``multipliers.npz``,
``checkpoint_multipliers.npz``, :class:`pipeline.sip.solve.WarmStart`): ``--resume`` then starts IPOPT's
exact-Hessian run from them, without the L-BFGS warm-up (a resumed converged plan ends within a few
iterations), and ``--warm-start PLAN`` starts a variant of the scenario from another run's plan the same way
(its multipliers only if the problem has the same size).
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.artifacts import atomic_write_json, atomic_write_npz, atomic_write_text
from pipeline.errors import ArtifactError, Interrupted, NotConverged, SolverError
from stages.common import nonnegative_int, positive_float, positive_int, stage_command

if TYPE_CHECKING:
    from pipeline.model.robot import RobotModel
    from pipeline.runner import StageContext
    from pipeline.scenario.schema import Scenario
    from pipeline.sip.solve import PlanSolver, SolveOutcome, WarmStart
    from pipeline.trajectory.plan import Plan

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
    start = parser.add_mutually_exclusive_group()
    start.add_argument("--resume", action="store_true",
                        help="start from the saved best iterate (attempt/checkpoint.npz of an interrupted or unkept "
                             "attempt, else checkpoint.npz)")
    start.add_argument("--warm-start", default=None, metavar="PLAN",
                        help="start from this plan instead of the import's: a plan.npz, or an optimize directory "
                             "holding one, of this scenario's phases (e.g. the converged plan of a variant whose "
                             "environment moved), with its multipliers (multipliers.npz beside it) when the "
                             "problem has the same size")
    parser.add_argument("--force", action="store_true",
                        help="let this attempt replace a converged plan even if it does not converge itself")
    parser.add_argument("--max-iter", type=positive_int, default=1000, help="IPOPT iteration limit")
    parser.add_argument("--hessian", choices=("exact", "lbfgs", "gauss-newton"), default="exact",
                        help="exact: the Lagrangian's Hessian (after --warmup-iter L-BFGS iterations); lbfgs: IPOPT's "
                             "L-BFGS only; gauss-newton: a Gauss-Newton model of the cost (constraint curvature "
                             "ignored)")
    parser.add_argument("--cost-curvature", choices=("exact", "gauss-newton"), default="exact",
                        help="with --hessian exact: the torque cost's curvature in the Newton matrix, exact or its "
                             "Gauss-Newton part only (positive semi-definite; see pipeline.sip.problem)")
    parser.add_argument("--warmup-iter", type=nonnegative_int, default=60,
                        help="with --hessian exact: L-BFGS iterations first, from the import plan "
                             "(see pipeline.sip.solve.solve_sip)")
    parser.add_argument("--friction", choices=("pyramid", "cone"), default="cone",
                        help="friction rows: linear 4-face pyramid inscribed in the cone, or the smooth quadratic "
                             "cone (degenerate where a contact unloads)")
    parser.add_argument("--contact", choices=("tolerance", "equality"), default="tolerance",
                        help="contact rows: Bernstein coefficients of the residual within ±--contact-tol (a drift "
                             "bound over each interval), or the paper's monomial coefficients 0..Ne = 0 "
                             "(over-determined for Ne > 0, see pipeline/sip/problem.py)")
    parser.add_argument("--contact-tol", type=positive_float("m, rad"), default=5e-4,
                        help="drift bound of the tolerance form [m, rad]")
    parser.add_argument("--tol", type=positive_float(), default=1e-4,
                        help="IPOPT optimality tolerance (scaled problem)")
    parser.add_argument("--constr-viol-tol", type=positive_float(), default=1e-5,
                        help="IPOPT constraint violation tolerance (scaled rows, see summary.json)")


#: The files of a plan, written together: ``out/`` holds the kept plan's, ``out/attempt/`` the running attempt's.
PLAN_FILES = ("plan.npz", "trajectory.npz", "summary.json", "progress.log", "ipopt.log", "checkpoint.npz",
              "multipliers.npz", "checkpoint_multipliers.npz")
#: The multipliers saved with each plan file (pipeline.sip.solve.WarmStart): --resume and --warm-start read them.
MULTIPLIERS = {"plan.npz": "multipliers.npz", "checkpoint.npz": "checkpoint_multipliers.npz"}
#: Subdirectory of the running (or an unpromoted) attempt.
ATTEMPT_DIR = "attempt"


def converged_plan(out) -> dict | None:
    """The status of the plan kept in ``out`` if it reached IPOPT success (``plan.npz``'s metadata), else None
    (no plan, an unreadable one, or a best iterate of a failed solve)."""
    from pipeline.errors import McsipError
    from pipeline.trajectory.plan import Plan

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


def run(ctx: StageContext) -> dict:
    """Solve the scenario's SIP (see the module docstring)."""
    return optimize(ctx, "sip", ctx.out_dir)


def _start_point(ctx, attempt: Path, out: Path, made_by: str):
    """The plan to start from instead of the import's, and its path: the latest checkpoint with ``--resume`` (the
    attempt's, else the promoted one), the ``--warm-start`` plan (a file, or an optimize directory holding
    plan.npz), else (None, None). A missing or unfit file is an :class:`~pipeline.errors.ArtifactError`."""
    from pipeline.trajectory.plan import Plan

    opts = ctx.options
    start_from = None
    warm_start = getattr(opts, "warm_start", None)
    if opts.resume:
        start_from = next((p for p in (attempt / "checkpoint.npz", out / "checkpoint.npz") if p.exists()), None)
        if start_from is None:
            raise ArtifactError(f"--resume: no checkpoint in {attempt} or {out}; run without --resume first")
    elif warm_start:
        start_from = Path(warm_start)
        if start_from.is_dir():
            start_from = start_from / "plan.npz"
        if not start_from.is_file():
            raise ArtifactError(f"--warm-start {warm_start}: no such plan file (give a plan.npz or an optimize "
                                "directory holding one)")
    if start_from is None:
        return None, None
    resumed = Plan.load(start_from, producer=made_by)
    resumed.check_fits(ctx.scenario, path=start_from, producer=made_by)
    return start_from, resumed


def _unconverged(result, summary: dict, plan_path: Path, constr_viol_tol: float, kept_note: str) -> Exception:
    """The error of a solve that did not converge: :class:`~pipeline.errors.NotConverged` if its best iterate is
    feasible (within ``constr_viol_tol``), else :class:`~pipeline.errors.SolverError` naming the worst rows."""
    why = f"stopped by {result.stopped_by}" if result.stopped_by else f"IPOPT {result.status}"
    if summary["max_violation"] <= constr_viol_tol:
        return NotConverged(f"{why} after {result.iterations} iterations; best iterate feasible (max violation "
                            f"{summary['max_violation']:.1e}), not proven optimal, in {plan_path} "
                            f"(resume with --resume){kept_note}")
    worst = "; ".join(f"{w['name']} (phase {w.get('phase', '-')}, t {w.get('t_start', 0):.2f}-"
                      f"{w.get('t_end', 0):.2f} s) by {w['violation_scaled']:.2e}"
                      for w in summary["worst_constraints"][:3]) or "none"
    return SolverError(f"{why} after {result.iterations} iterations; worst constraints: {worst}; best iterate "
                       f"in {plan_path} (resume with --resume){kept_note}")


def optimize(ctx, discretization: str, out: Path) -> dict:
    """Solve the NLP of ``discretization`` ("sip" or "grid", :class:`pipeline.sip.problem.SipOptions`) from the import
    plan (:class:`pipeline.sip.solve.PlanSolver`) and write the artifacts: in ``out/attempt/`` while solving, then
    moved to ``out/`` unless that would replace a converged plan by a worse attempt (see the module docstring)."""
    from pipeline.scenario.problem_size import check_problem_size
    from pipeline.model.robot import load_robot

    sc, opts = ctx.scenario, ctx.options
    check_problem_size(sc, discretization=discretization, contact_form=opts.contact,
                       friction_form=opts.friction, hessian=opts.hessian)   # before anything of its size
    out = Path(out)
    attempt = out / ATTEMPT_DIR
    made_by = stage_command(ctx, "optimize-grid" if discretization == "grid" else "optimize")
    initial = _initial_plan(ctx)
    start_from, resumed = _start_point(ctx, attempt, out, made_by)   # read before the problem is built
    kept = None if getattr(opts, "force", False) else converged_plan(out)
    robot = load_robot(sc.robot)
    solver, warm = _plan_solver(ctx, discretization, robot, initial, start_from, resumed, made_by)
    print(f"[optimize] {solver.describe()}", flush=True)
    outcome = _solve_in_attempt(ctx, solver, warm, attempt, out=out, kept=kept, made_by=made_by)
    result, plan, wall = outcome.result, outcome.plan, outcome.wall_time_s
    summary = _write_plan_files(attempt, outcome, sc, robot)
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
        kept_note = (f"; the converged plan {out / 'plan.npz'} ({kept['status']}) is kept, this attempt is in "
                     f"{attempt} (--force replaces the plan)" if keep_old else "")
        raise _unconverged(result, summary, where / "plan.npz", opts.constr_viol_tol, kept_note)
    return {k: summary[k] for k in ("status", "success", "iterations", "wall_time_s", "n_variables",
                                    "n_constraints", "max_violation")}


def _initial_plan(ctx: StageContext) -> Plan:
    """The import stage's plan (``import/plan.npz``), checked to fit the scenario (``Plan.check_fits``); if it is
    missing, an :class:`~pipeline.errors.ArtifactError` names the command that writes it."""
    from pipeline.trajectory.plan import Plan

    init_path = ctx.input_dir("import") / "plan.npz"
    if not init_path.exists():
        raise ArtifactError(f"no initial plan at {init_path}: run `{stage_command(ctx, 'import')}` first")
    initial = Plan.load(init_path, producer=stage_command(ctx, "import"))
    initial.check_fits(ctx.scenario, path=init_path, producer=stage_command(ctx, "import"))
    return initial


def _plan_solver(ctx: StageContext, discretization: str, robot: RobotModel, initial: Plan, start_from: Path | None,
                 resumed: Plan | None, made_by: str) -> tuple[PlanSolver, WarmStart | None]:
    """The :class:`~pipeline.sip.solve.PlanSolver` of the stage's options around ``initial``, started from
    ``resumed`` if given, and the multipliers saved beside ``start_from`` (:class:`~pipeline.sip.solve.WarmStart`,
    None if there are none or the problem's size differs)."""
    from pipeline.sip.problem import SipOptions
    from pipeline.sip.solve import PlanSolver, WarmStart

    opts = ctx.options
    solver = PlanSolver(ctx.scenario, robot, initial,
                        SipOptions(discretization=discretization, friction_form=opts.friction, hessian=opts.hessian,
                                   contact_form=opts.contact, cost_curvature=getattr(opts, "cost_curvature", "exact"),
                                   contact_tol=opts.contact_tol), start=resumed)
    warm = None
    if start_from is not None:
        lam_file = start_from.with_name(MULTIPLIERS.get(start_from.name, "multipliers.npz"))
        warm = WarmStart.load(lam_file, solver.problem.n, solver.problem.m, producer=made_by)
        print(f"[optimize] {'resuming' if opts.resume else 'warm start'} from {start_from}"
              + (" and its multipliers (no warm-up)" if warm is not None and opts.hessian == "exact" else ""))
        if warm is None and lam_file.exists():
            print(f"[optimize] {lam_file.name} is for a problem of another size (another scenario or version of "
                  f"the rows; this one: {solver.problem.n} variables, {solver.problem.m} rows): not used, the "
                  "run starts as from an initial plan")
    return solver, warm


def _solve_in_attempt(ctx: StageContext, solver: PlanSolver, warm: WarmStart | None, attempt: Path, *, out: Path,
                      kept: dict | None, made_by: str) -> SolveOutcome:
    """Run the solve with the stage's options in a fresh ``attempt/`` directory: IPOPT's log there, the best
    iterate and its multipliers saved as ``checkpoint.npz`` while solving and at the end, ``progress.log``
    (one line per iteration). Returns the :class:`~pipeline.sip.solve.SolveOutcome`; a Ctrl-C is an
    :class:`~pipeline.errors.Interrupted` naming the kept checkpoint."""
    from pipeline.sip.solve import SolveSettings

    opts = ctx.options
    shutil.rmtree(attempt, ignore_errors=True)      # an older unpromoted attempt (its checkpoint is read above)
    attempt.mkdir(parents=True)
    ckpt = attempt / "checkpoint.npz"

    def save_checkpoint(p, lam):
        p.save(ckpt)
        if lam is not None:
            lam.save(attempt / MULTIPLIERS["checkpoint.npz"])

    outcome = solver.solve(SolveSettings(hessian=opts.hessian, warmup_iter=opts.warmup_iter, max_iter=opts.max_iter,
                                         tol=opts.tol, constr_viol_tol=opts.constr_viol_tol,
                                         time_budget=opts.time_budget),
                           echo=lambda line: print(f"[optimize] {line}", flush=True),
                           checkpoint=save_checkpoint, log_file=attempt / "ipopt.log", warm=warm)
    result = outcome.result
    save_checkpoint(outcome.plan, outcome.warm)
    atomic_write_text(attempt / "progress.log", "\n".join(outcome.log_lines) + "\n")
    if result.stopped_by == "interrupt":
        viol = outcome.violations()
        raise Interrupted(f"interrupted after {result.iterations} iterations; best iterate (max violation "
                          f"{max(viol.values(), default=0.0):.1e}) kept in {ckpt}"
                          + (f", the converged plan in {out / 'plan.npz'} untouched" if kept else "")
                          + f"; continue with `{made_by} --resume`")
    return outcome


def _write_plan_files(attempt: Path, outcome: SolveOutcome, sc: Scenario, robot: RobotModel) -> dict:
    """Write the outcome's ``plan.npz``, its multipliers and ``trajectory.npz`` (the plan at 1 kHz) in ``attempt/``;
    return the figures of ``summary.json`` (not written yet), after printing the approximation remainder."""
    from pipeline.trajectory.plan import export_trajectory

    plan = outcome.plan
    plan.save(attempt / "plan.npz")
    if outcome.warm is not None:
        outcome.warm.save(attempt / MULTIPLIERS["plan.npz"])
    traj = export_trajectory(plan, sc, robot, rate=1000.0)
    atomic_write_npz(attempt / "trajectory.npz", **traj)
    summary = outcome.summary(sc.name)
    rem = summary["approximation_remainder"]
    if rem:
        print("[optimize] approximation remainder |g - p| between the nodes (scaled rows): " + ", ".join(
            f"{fam} {r['max']:.1e} ({r['row']}, interval {r['interval']})" for fam, r in rem.items()), flush=True)
    return summary
