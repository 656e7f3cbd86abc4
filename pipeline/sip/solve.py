"""Solving the SIP: IPOPT's settings, the two-run solve (L-BFGS warm-up, then the exact Hessian), and a plan solve
from a scenario's initial plan with the figures the optimize stages write.

- :func:`ipopt_options`: the IPOPT options of one run;
- :func:`solve_sip`: a :class:`pipeline.sip.problem.SipProblem` (any :class:`pipeline.sip.ipopt.NlpProblem` with the
  SIP's ``constraints`` / ``objective``) from ``x0`` to an :class:`pipeline.sip.ipopt.IpoptResult`;
- :class:`PlanSolver`: builds the problem of a scenario from its initial plan (or a checkpoint), solves it by
  :func:`solve_sip` with per-iteration progress lines and periodic checkpoints, and returns a
  :class:`SolveOutcome` (the plan, the result, the ``summary.json`` figures). It writes no file: the caller
  (``stages/optimize.py``) owns the artifacts.

The measurements behind the settings, and the settings tried and not kept: ``docs/decisions.md``, "Solver
settings: measurements behind the defaults".
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from pipeline.sip.ipopt import IpoptResult, solve
from pipeline.trajectory.plan import Plan
from pipeline.sip.problem import SipOptions, SipProblem

if TYPE_CHECKING:
    from pipeline.scenario.schema import Scenario
    from pipeline.model.robot import RobotModel

#: Iterations between two checkpoints of the best iterate (:meth:`PlanSolver.solve`).
CHECKPOINT_EVERY = 10


def ipopt_options(*, max_iter: int = 1000, tol: float = 1e-4, constr_viol_tol: float = 1e-5,
                  hessian: str = "lbfgs", barrier: str = "monotone") -> dict:
    """IPOPT options of one run of the SIP: an L-BFGS run or, with ``hessian="exact"``, the exact-Hessian run of
    :func:`solve_sip`; ``barrier`` (exact only): ``"monotone"`` or ``"adaptive"`` (:func:`solve_sip`'s retry).

    Every run: ``max_iter``; ``tol``, IPOPT's optimality tolerance (scaled problem); ``constr_viol_tol``, its
    constraint violation tolerance (the scaled rows: torque / limit, force / (m g), residuals in cm, distances in
    dm); the MUMPS AMD ordering (``mumps_pivot_order`` 0), faster on these augmented systems than the automatic
    choice.

    Exact Hessian, ``"monotone"``: the barrier parameter decreases monotonically (Fiacco-McCormick, from the warm
    start's ``mu_init``), each barrier problem solved to ``barrier_tol_factor`` 100 times mu (with IPOPT's
    default 10 a barrier problem can stall with its dual infeasibility just above that tolerance).
    ``"adaptive"``: IPOPT's quality-function update, acceptable complementarity 1e-3. The acceptable level is a
    safety net: 10 consecutive iterates with IPOPT's overall scaled NLP error <= 1, complementarity <= 1e-6
    (monotone: a converged barrier problem at a larger mu is not a solution), violation <= 10
    ``constr_viol_tol`` and a relative objective change <= 1e-4; :func:`solve_sip` then returns the best
    *feasible* iterate of the run (violation <= ``constr_viol_tol``).

    L-BFGS: history 6 (each iteration's low-rank update costs backsolves; a longer history is slower per
    iteration and no better). Acceptable termination (``Solved_To_Acceptable_Level``) is a *stall test on a
    feasible point*: 5 consecutive iterates with constraint violation <= ``constr_viol_tol`` (unscaled),
    complementarity <= 1e-3 and a relative objective change <= 1e-3; the dual infeasibility is not part of it
    (``acceptable_tol`` 1e20, ``acceptable_dual_inf_tol`` 1e10, IPOPT's default), because with the L-BFGS
    Hessian it is dominated by the model error times the step (largest on the phase durations) and stays far
    above ``tol`` while the iterates settle on a feasible point whose objective no longer changes; ``tol`` still
    ends the solve as ``Solve_Succeeded`` when first-order optimality is reached.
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


@dataclass
class WarmStart:
    """The multipliers of an earlier solve of a problem of the same size, to start IPOPT's exact-Hessian run from
    them (:func:`solve_sip`): ``lam_g`` (m,) of the rows, ``lam_x`` (n,) of the variable bounds (CasADi's signs:
    positive where an upper bound binds)."""

    lam_g: np.ndarray
    lam_x: np.ndarray

    def save(self, path: Path) -> Path:
        """Write ``lam_g`` and ``lam_x`` to the ``.npz`` at ``path`` (atomically)."""
        from pipeline.artifacts import atomic_write_npz

        return atomic_write_npz(Path(path), lam_g=self.lam_g, lam_x=self.lam_x)

    @classmethod
    def load(cls, path: Path, n: int, m: int, *, producer: str | None = None) -> "WarmStart | None":
        """The multipliers saved at ``path`` by :meth:`save`, or None when there is no such file or they are for a
        problem of another size than (``n`` variables, ``m`` rows) (a changed scenario: its plan still starts
        the solve, its multipliers cannot); a damaged file is an :class:`~pipeline.errors.ArtifactError`."""
        from pipeline.artifacts import broken_artifact, read_npz

        path = Path(path)
        if not path.exists():
            return None
        z = read_npz(path, ("lam_g", "lam_x"), what="multipliers", producer=producer)
        lam_g, lam_x = (np.asarray(z[k]) for k in ("lam_g", "lam_x"))
        if not all(np.issubdtype(a.dtype, np.number) and a.ndim == 1 and np.all(np.isfinite(a))
                   for a in (lam_g, lam_x)):
            raise broken_artifact("multipliers", path, "is inconsistent (not two vectors of finite numbers)",
                                  producer=producer)
        if lam_g.size != m or lam_x.size != n:
            return None
        return cls(lam_g.astype(float), lam_x.astype(float))

    def ipopt_options(self, problem, x: np.ndarray) -> dict:
        """The IPOPT options of a run warm-started from ``x`` and these multipliers: :data:`WARM_START_OPTIONS`
        and ``mu_init`` at the barrier parameter they sit at (:meth:`barrier`)."""
        return WARM_START_OPTIONS | {"mu_init": self.barrier(problem, x)}

    def barrier(self, problem, x: np.ndarray) -> float:
        """An estimate of the barrier parameter mu at which these multipliers and ``x`` (n,) sit: the median,
        over the rows and variables with a finite bound on the side their multiplier points to, of |multiplier|
        x distance to that bound (at a point of the central path every such product equals mu), clipped to
        [1e-10, 1e-3]."""
        g = problem.constraints(x)
        prods = []
        for val, lo, hi, lam in ((g, problem.g_lb, problem.g_ub, self.lam_g), (x, problem.x_lb, problem.x_ub,
                                                                                  self.lam_x)):
            inequality = lo < hi
            gap = np.where(lam > 0, hi - val, val - lo)
            ok = inequality & np.isfinite(gap) & (lam != 0.0)
            prods.append(np.abs(lam[ok]) * np.maximum(gap[ok], 0.0))
        p = np.concatenate(prods)
        return float(np.clip(np.median(p) if p.size else 1e-3, 1e-10, 1e-3))


#: IPOPT options of the exact-Hessian run started from a :class:`WarmStart`: the multipliers and the point kept
#: as they are (IPOPT's pushes away from the bounds would leave the central path the multipliers are on).
WARM_START_OPTIONS = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9, "warm_start_bound_frac": 1e-9,
                      "warm_start_slack_bound_push": 1e-9, "warm_start_slack_bound_frac": 1e-9,
                      "warm_start_mult_bound_push": 1e-9}


#: Iterations kept from an exact-Hessian run's budget for its warm restart from the best feasible iterate
#: (:func:`_polish`): at most this many, and at most a quarter of what the run has.
POLISH_ITER = 20

#: IPOPT statuses of the exact-Hessian run after which :func:`solve_sip` does not retry with the adaptive barrier
#: update: success, the caller's limits, and a failed evaluation (which the retry would meet again). The time
#: budget and Ctrl-C are the result's ``stopped_by``.
NO_RETRY_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded",
                     "Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded", "Invalid_Number_Detected")


def solve_sip(problem: SipProblem, x0: np.ndarray, *, hessian: str = "exact", warmup_iter: int = 60,
              max_iter: int = 1000, tol: float = 1e-4,
              constr_viol_tol: float = 1e-5, time_budget: float | None = None, progress=None, log_file=None,
              notice=None, warm: WarmStart | None = None) -> IpoptResult:
    """Solve the SIP with IPOPT from ``x0`` (n,): one run with ``hessian`` ("lbfgs", "gauss-newton", or "exact"
    with ``warmup_iter`` 0), or (``hessian="exact"``) an L-BFGS warm-up of ``warmup_iter`` iterations followed by
    an exact-Hessian run.

    Why two runs: far from the optimum (the import plan is infeasible) the Lagrangian's Hessian is strongly
    indefinite, IPOPT's inertia correction adds a large multiple of I, Newton's steps are tiny and the barrier
    parameter climbs; L-BFGS is positive definite by construction and brings the iterate near the feasible set
    cheaply. The exact-Hessian run then starts warm from that iterate and its multipliers
    (``warm_start_init_point``, ``mu_init`` 1e-3, bound pushes 1e-6, the monotone barrier update of
    :func:`ipopt_options`) and converges to IPOPT's tolerance, which a quasi-Newton model of the Lagrangian does
    not reach (it misses the curvature of the rows). Should that run fail otherwise than on a limit
    (:data:`NO_RETRY_STATUSES`), it is run once more from the L-BFGS iterate with IPOPT's adaptive barrier update
    (``notice(message)`` says so). A run that ends on IPOPT's acceptable level returns its best feasible iterate
    (violation <= ``constr_viol_tol``) as a success. An exact-Hessian run that ends unconverged otherwise (its
    iteration limit, the time budget, a failure; not Ctrl-C) is restarted warm from its best feasible iterate and
    that iterate's multipliers for the iterations kept for it (:data:`POLISH_ITER`, :func:`_polish`).

    ``warm`` (exact Hessian only): the multipliers of an earlier solve (:class:`WarmStart`, e.g. of the
    checkpoint ``x0`` comes from): one exact-Hessian run from ``x0`` and them, no warm-up, at the barrier
    parameter they sit at (:meth:`WarmStart.barrier`, :data:`WARM_START_OPTIONS`); a resumed converged plan then
    ends within a few iterations. Should it fail otherwise than on a limit, the solve starts over from ``x0`` as
    without ``warm`` (``notice`` says so).

    ``max_iter`` and ``time_budget`` [s] bound all runs together; ``progress(record)`` sees one iteration
    numbering over all runs (the record of :func:`pipeline.ipopt.solve` with ``iter`` offset and ``elapsed_s``
    [s] since the start); ``log_file``: IPOPT's log (every run, appended). Returns the last run's
    :class:`pipeline.sip.ipopt.IpoptResult` with ``iterations``, ``wall_time_s`` and ``history`` over all runs,
    and ``stages``: one record per run, in order (:func:`stage_record`).
    """
    t0 = time.perf_counter()
    offset = {"iter": 0, "base": 0}            # iteration numbering: "base" = iterations of earlier solves

    def prog(rec):
        if progress is not None:
            progress(dict(rec, iter=rec["iter"] + offset["iter"], elapsed_s=time.perf_counter() - t0))

    def opts(h, n, barrier="monotone"):
        o = ipopt_options(max_iter=n, tol=tol, constr_viol_tol=constr_viol_tol, hessian=h, barrier=barrier)
        if log_file is not None:
            o.update({"output_file": str(log_file), "file_print_level": 5, "file_append": "yes"})
        return o

    def exact_from_warmup(first, done, barrier):
        # the exact-Hessian run, warm from the L-BFGS run ``first`` (its iterate and multipliers), after ``done``
        # iterations of the cold solve
        offset["iter"] = offset["base"] + done + 1
        left = max(max_iter - done, 1)
        o = opts("exact", max(left - min(POLISH_ITER, left // 4), 1), barrier)
        o.update({"warm_start_init_point": "yes", "mu_init": 1e-3, "warm_start_bound_push": 1e-6,
                  "warm_start_mult_bound_push": 1e-6})
        return solve(problem, first.x, options=o, time_budget=remaining(), progress=prog,
                     feasibility_tol=constr_viol_tol, lam_g0=first.lam_g, lam_x0=first.lam_x)

    def remaining():
        return None if time_budget is None else max(time_budget - (time.perf_counter() - t0), 1.0)

    before = None                               # a failed warm-started run, reported before the cold ones
    if warm is not None and hessian == "exact":
        reserve = min(POLISH_ITER, max_iter // 4)
        o = opts("exact", max(max_iter - reserve, 1)) | warm.ipopt_options(problem, x0)
        hot = solve(problem, x0, options=o, time_budget=remaining(), progress=prog, feasibility_tol=constr_viol_tol,
                    lam_g0=warm.lam_g, lam_x0=warm.lam_x)
        hot.stages = [stage_record("exact, warm start", hot)]
        if hot.success or hot.stopped_by is not None or hot.status in NO_RETRY_STATUSES:
            hot = _acceptable_as_success(problem, hot, constr_viol_tol)
            offset["iter"] = offset["base"] + hot.iterations + 1
            hot = _polish(problem, hot, iterations=max_iter - hot.iterations, opts=opts, prog=prog,
                          remaining=remaining, constr_viol_tol=constr_viol_tol, notice=notice)
            hot.wall_time_s = time.perf_counter() - t0
            return hot
        if notice is not None:
            notice(f"the warm-started exact run ended with {hot.status} after {hot.iterations} iterations; "
                   "starting over from the same point without its multipliers")
        before = hot
        offset["iter"] = offset["base"] = hot.iterations + 1
        max_iter = max(max_iter - hot.iterations, 1)
    result = _cold_solve(problem, x0, hessian, warmup_iter, max_iter, opts, prog, remaining, exact_from_warmup,
                         constr_viol_tol, notice, offset)
    if before is not None:
        result.iterations += before.iterations
        result.history = before.history + result.history
        result.stages = before.stages + result.stages
    result.wall_time_s = time.perf_counter() - t0
    return result


def _acceptable_as_success(problem, result: IpoptResult, constr_viol_tol: float) -> IpoptResult:
    """A run that ended on IPOPT's acceptable level with a feasible best iterate returns that iterate as a success
    (see :func:`ipopt_options`)."""
    if (result.status == "Solved_To_Acceptable_Level" and not result.success
            and result.best_violation <= constr_viol_tol):
        xb = result.best_x
        result.x, result.f, result.g = xb, problem.objective(xb), problem.constraints(xb)
        result.max_violation = result.best_violation
        result.success = True
    return result


def certify(problem, x: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray, *, options: dict,
            constr_viol_tol: float) -> IpoptResult:
    """IPOPT's optimality test at (``x``, ``lam_g``, ``lam_x``) alone: a warm-started run with ``max_iter`` 0 from
    that point and those multipliers (``options``: the exact-Hessian run's, :data:`WARM_START_OPTIONS`, the barrier
    parameter they sit at). IPOPT evaluates the point (its slacks set from g(x)) and ends ``Solve_Succeeded`` only
    if its scaled KKT error (dual infeasibility, complementarity, constraint violation) is within ``tol``, else
    ``Maximum_Iterations_Exceeded``. Why: a run's best feasible iterate can satisfy the KKT conditions while
    IPOPT's own iterate (its slacks apart from g(x), its barrier parameter) does not show it, and the run goes on
    alternating around it (sit_on_chair, docs/decisions.md)."""
    warm = WarmStart(np.asarray(lam_g, dtype=float), np.asarray(lam_x, dtype=float))
    o = dict(options) | warm.ipopt_options(problem, x) | {"max_iter": 0}
    return solve(problem, x, options=o, feasibility_tol=constr_viol_tol, lam_g0=warm.lam_g, lam_x0=warm.lam_x)


def _polish(problem, result: IpoptResult, *, iterations: int, opts, prog, remaining, constr_viol_tol: float,
            notice) -> IpoptResult:
    """After an exact-Hessian run that ended unconverged (its iteration limit, the time budget, a failure; not
    Ctrl-C): a warm restart from its best feasible iterate and that iterate's multipliers, at the barrier parameter
    they sit at (:meth:`WarmStart.barrier`), for up to ``iterations`` more (0: IPOPT's optimality test alone,
    :func:`certify`). Why: near a solution the exact run can alternate around it for hundreds of iterations while
    IPOPT's own iterate (its slacks apart from g(x), a barrier problem not yet solved) does not pass the test; the
    restart sets the slacks from g(x) and tests, then converges within a few iterations (sit_on_chair,
    docs/decisions.md). Returns the restart's result if it converged or ended at a better feasible iterate (the
    iterations, history and stage records of both), else ``result`` with the restart's record appended."""
    if (result.success or result.stopped_by == "interrupt" or result.best_lam_g is None
            or result.best_violation > constr_viol_tol):
        return result
    warm = WarmStart(result.best_lam_g, result.best_lam_x)
    o = opts("exact", max(iterations, 0)) | warm.ipopt_options(problem, result.best_x)
    again = solve(problem, result.best_x, options=o, time_budget=remaining(), progress=prog,
                  feasibility_tol=constr_viol_tol, lam_g0=warm.lam_g, lam_x0=warm.lam_x)
    again = _acceptable_as_success(problem, again, constr_viol_tol)
    stages = list(result.stages or []) + [stage_record("exact, from the best feasible iterate", again)]
    better = (again.best_violation <= constr_viol_tol
              and problem.objective(again.best_x) < problem.objective(result.best_x))
    if not (again.success or better):
        result.stages, result.iterations = stages, result.iterations + again.iterations
        result.history = result.history + again.history
        return result
    if again.success and notice is not None:
        notice(f"the exact run ended with {result.status}; from its best feasible iterate and multipliers, "
               f"{again.status} after {again.iterations} more iterations")
    again.iterations += result.iterations
    again.history = result.history + again.history
    again.stages = stages
    return again


def _cold_solve(problem, x0, hessian, warmup_iter, max_iter, opts, prog, remaining, exact_from_warmup,
                constr_viol_tol, notice, offset) -> IpoptResult:
    """:func:`solve_sip` without a warm start: the L-BFGS warm-up and the exact run (or the single run)."""
    if hessian != "exact" or warmup_iter <= 0:
        only = solve(problem, x0, options=opts("lbfgs" if hessian != "exact" else "exact", max_iter),
                     time_budget=remaining(), progress=prog, feasibility_tol=constr_viol_tol)
        only.stages = [stage_record(hessian, only)]
        return only
    first = solve(problem, x0, options=opts("lbfgs", min(warmup_iter, max_iter)), time_budget=remaining(),
                  progress=prog, feasibility_tol=constr_viol_tol, use_problem_hessian=False)
    stages = [stage_record("lbfgs warm-up", first)]
    if first.stopped_by is not None or first.iterations >= max_iter:   # stopped, or max_iter spent on the warm-up
        first.stages = stages
        return first
    second = exact_from_warmup(first, first.iterations, "monotone")
    stages.append(stage_record("exact", second))
    if not second.success and second.stopped_by is None and second.status not in NO_RETRY_STATUSES:
        # the monotone barrier update failed: once more from the warm-up's end point, with IPOPT's adaptive update
        if notice is not None:
            notice(f"exact-Hessian run ended with {second.status} after {second.iterations} iterations; "
                   "again from the L-BFGS iterate with the adaptive barrier update")
        retry = exact_from_warmup(first, first.iterations + second.iterations, "adaptive")
        stages.append(stage_record("exact, adaptive barrier", retry))
        retry.iterations += second.iterations
        retry.history = second.history + retry.history
        second = retry
    second = _acceptable_as_success(problem, second, constr_viol_tol)
    second.stages = stages
    offset["iter"] = offset["base"] + first.iterations + second.iterations + 1
    second = _polish(problem, second, iterations=max_iter - first.iterations - second.iterations, opts=opts,
                     prog=prog, remaining=remaining, constr_viol_tol=constr_viol_tol, notice=notice)
    second.iterations += first.iterations
    second.history = first.history + second.history
    return second


def stage_record(name: str, result: IpoptResult) -> dict:
    """One IPOPT run of :func:`solve_sip` as figures: ``name``, ``status``, ``iterations``, ``wall_s`` [s], and
    per iteration [s]: ``evaluation_s_per_iter`` (objective, gradient, constraints and Jacobian callbacks: one
    kernel pass per new x), ``hessian_s_per_iter``, ``ipopt_s_per_iter`` (inside IPOPT: KKT factorizations and
    solves, line search) and ``callback_s_per_iter`` (our iteration hook); ``timings`` the raw
    :func:`pipeline.sip.ipopt.evaluation_timings`."""
    t = result.timings
    it = max(result.iterations, 1)

    def per_iter(*names):
        return round(sum(t.get(n, {}).get("wall_s", 0.0) for n in names) / it, 4)

    return {"name": name, "status": result.status, "iterations": result.iterations,
            "wall_s": round(result.wall_time_s, 2),
            "evaluation_s_per_iter": per_iter("objective", "gradient", "constraints", "jacobian"),
            "hessian_s_per_iter": per_iter("hessian"), "ipopt_s_per_iter": per_iter("ipopt"),
            "callback_s_per_iter": per_iter("iteration_callback"), "timings": t}


@dataclass(frozen=True)
class SolveSettings:
    """How :class:`PlanSolver` runs :func:`solve_sip` (the optimize stage's options of the same names)."""

    hessian: str = "exact"                 # "exact" (after the L-BFGS warm-up), "lbfgs" or "gauss-newton"
    warmup_iter: int = 60                  # L-BFGS iterations before the exact-Hessian run
    max_iter: int = 1000                   # IPOPT iterations over all runs
    tol: float = 1e-4                      # IPOPT optimality tolerance (scaled problem)
    constr_viol_tol: float = 1e-5          # IPOPT constraint violation tolerance (scaled rows)
    time_budget: float | None = None       # [s] wall time over all runs; None: no limit


@dataclass
class SolveOutcome:
    """A finished (or stopped) solve: ``result`` from :func:`solve_sip`, ``x`` (n,) the returned point (the
    result's ``x`` on success, else its best iterate), ``plan`` the plan at ``x`` (``meta``: stage,
    discretization, status, success), ``wall_time_s`` [s] of the solve, ``log_lines`` one progress line per
    iteration."""

    problem: SipProblem
    result: IpoptResult
    x: np.ndarray
    plan: Plan
    wall_time_s: float
    log_lines: list[str] = field(default_factory=list)
    warm: WarmStart | None = None        # the multipliers at x (a later --resume starts from them)

    def violations(self) -> dict[str, float]:
        """Max scaled violation per family at ``x`` (:meth:`pipeline.sip.problem.SipProblem.family_violations`)."""
        return self.problem.family_violations(self.x)

    def summary(self, scenario: str) -> dict:
        """The figures of ``summary.json`` (see ``stages/optimize.py``) for the scenario named ``scenario``."""
        problem, result, x = self.problem, self.result, self.x
        rows, _ = problem.jacobian_structure()
        viol = problem.family_violations(x)
        rem = problem.approximation_remainder(x)
        return {
            "scenario": scenario, "discretization": problem.options.discretization, "status": result.status,
            "success": bool(result.success), "stopped_by": result.stopped_by, "iterations": result.iterations,
            "wall_time_s": round(self.wall_time_s, 2), "n_variables": problem.n,
            "n_free_variables": free_variables(problem), "n_constraints": problem.m,
            "constraints_by_family": problem.family_sizes(), "jacobian_nonzeros": int(rows.size),
            "objective": problem.cost_terms(x), "max_violation_by_family": viol,
            "max_violation": float(max(viol.values())), "approximation_remainder": rem,
            "durations_s": self.plan.durations.tolist(),
            "worst_constraints": problem.violations(x, top=8),
        }


def free_variables(problem) -> int:
    """Number of variables whose bounds differ (the others are fixed by them)."""
    return int(np.sum(problem.x_lb < problem.x_ub))


class PlanSolver:
    """The SIP of ``scenario`` for ``robot`` (``options``: :class:`pipeline.sip.problem.SipOptions`), built around the
    initial plan ``initial`` and started from ``start`` (a checkpoint's plan; None: ``initial``)."""

    def __init__(self, scenario: Scenario, robot: RobotModel, initial: Plan, options: SipOptions, *,
                 start: Plan | None = None):
        t_build = time.perf_counter()
        self.scenario = scenario
        self.problem = SipProblem(scenario, robot, initial, options)
        self.x0 = self.problem.pack(initial)
        if start is not None:
            self.x0 = self.problem.pack(start)
        self.build_time_s = time.perf_counter() - t_build

    def describe(self) -> str:
        """One line: the problem's size (variables, free ones, rows per family, Jacobian nonzeros) and build time."""
        problem = self.problem
        rows, _ = problem.jacobian_structure()
        sizes = problem.family_sizes()
        return (f"{problem.options.discretization}: {problem.n} variables ({free_variables(problem)} free), "
                f"{problem.m} constraints ({', '.join(f'{k} {v}' for k, v in sizes.items())}), {rows.size} "
                f"Jacobian nonzeros; built in {self.build_time_s:.1f} s")

    def solve(self, settings: SolveSettings, *, echo: Callable[[str], None] | None = None,
              checkpoint: Callable[[Plan, WarmStart | None], None] | None = None, log_file: Path | None = None,
              warm: WarmStart | None = None) -> SolveOutcome:
        """Run :func:`solve_sip` with ``settings`` (and ``warm``, the multipliers of the start, if any).
        ``echo(line)``: progress lines (the first iterations, then at most one a second; while the iterate
        violates a row by more than ``settings.constr_viol_tol``, the line names the most violated one,
        :meth:`pipeline.sip.problem.SipProblem.describe_row`) and the retry notices; ``checkpoint(plan, warm)``:
        the best iterate so far and its multipliers (None before IPOPT reported any), every
        :data:`CHECKPOINT_EVERY` iterations; ``log_file``: IPOPT's log. The outcome's ``warm`` holds the
        returned point's multipliers."""
        problem = self.problem
        log_lines: list[str] = []
        state = {"last_print": 0.0, "best_saved": -1}

        def progress(rec):
            line = (f"iter {rec['iter']:4d}  f {rec['f']:12.5e}  max violation {rec['violation']:9.2e}  "
                    f"{rec['elapsed_s']:7.1f} s")
            if rec.get("worst_row") is not None and rec["violation"] > settings.constr_viol_tol:
                row = problem.describe_row(rec["worst_row"])             # where the infeasibility is
                line += f"  worst {row.get('name', row['family'])}" + (
                    f" (phase {row['phase']})" if row.get("phase", -1) >= 0 else "")
            log_lines.append(line)
            now = time.perf_counter()
            if echo is not None and (now - state["last_print"] > 1.0 or rec["iter"] < 3):
                echo(line)
                state["last_print"] = now
            if checkpoint is not None and rec["iter"] % CHECKPOINT_EVERY == 0 and rec["iter"] != state["best_saved"]:
                state["best_saved"] = rec["iter"]
                lam = (None if rec.get("best_lam_g") is None
                       else WarmStart(rec["best_lam_g"], rec["best_lam_x"]))
                checkpoint(problem.unpack(rec["best_x"]), lam)

        t0 = time.perf_counter()
        result = solve_sip(problem, self.x0, hessian=settings.hessian, warmup_iter=settings.warmup_iter,
                           max_iter=settings.max_iter, tol=settings.tol, constr_viol_tol=settings.constr_viol_tol,
                           time_budget=settings.time_budget, progress=progress, log_file=log_file, notice=echo,
                           warm=warm)
        wall = time.perf_counter() - t0
        x = result.x if result.success else result.best_x
        plan = problem.unpack(x)
        plan.meta.update(stage="optimize", discretization=problem.options.discretization, status=result.status,
                         success=bool(result.success))
        if x is result.best_x or np.array_equal(x, result.best_x):
            lam = None if result.best_lam_g is None else WarmStart(result.best_lam_g, result.best_lam_x)
        else:
            lam = WarmStart(result.lam_g, result.lam_x)
        return SolveOutcome(problem=problem, result=result, x=x, plan=plan, wall_time_s=wall, log_lines=log_lines,
                            warm=lam)
