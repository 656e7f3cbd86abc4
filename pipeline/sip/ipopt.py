"""IPOPT through CasADi for problems whose values and sparse Jacobians come from Python (our kernels).

The PyPI Pinocchio has no ``pinocchio.casadi``, so CasADi cannot differentiate the model itself: the problem
supplies exact derivatives and CasADi only carries them to IPOPT. The objective and the constraints are
:class:`casadi.Callback` objects whose Jacobians are other callbacks with a *fixed sparse* output pattern
(declared once, so IPOPT sees the true sparsity, not a dense block), and all of them use ``eval_buffer``
(about 3x cheaper per call than ``eval``). The Hessian is IPOPT's L-BFGS approximation, unless the problem
supplies its own (``hessian_structure`` / ``hessian_values``, e.g. Gauss-Newton for least-squares costs),
passed to CasADi as ``hess_lag``.

A problem implements :class:`NlpProblem`. IPOPT evaluates f, grad f, g and jac g at the same x in separate
calls: problems should cache their kernel evaluations per x (see :class:`EvaluationCache`).
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import casadi as ca
import numpy as np

from pipeline.errors import SolverError

#: IPOPT return statuses that count as success.
SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


class NlpProblem(Protocol):
    """min f(x) s.t. g_lb <= g(x) <= g_ub, x_lb <= x <= x_ub, with exact first derivatives."""

    n: int                      # number of variables
    m: int                      # number of constraints
    x_lb: np.ndarray            # (n,)
    x_ub: np.ndarray            # (n,)
    g_lb: np.ndarray            # (m,)
    g_ub: np.ndarray            # (m,)

    def objective(self, x: np.ndarray) -> float: ...
    def gradient(self, x: np.ndarray) -> np.ndarray: ...           # (n,)
    def constraints(self, x: np.ndarray) -> np.ndarray: ...        # (m,)
    def jacobian_structure(self) -> tuple[np.ndarray, np.ndarray]: ...  # rows, cols (nnz,) each, fixed
    def jacobian_values(self, x: np.ndarray) -> np.ndarray: ...    # (nnz,) in the order of the structure

    # Optional: a Hessian of the Lagrangian (or an approximation, e.g. Gauss-Newton) instead of L-BFGS, used when
    # the problem has these methods (and, if it defines it, ``provides_hessian`` is true):
    #   hessian_structure() -> rows, cols (upper triangle, row <= col), fixed
    #   hessian_values(x, obj_factor, lam_g) -> (nnz,) in that order


class EvaluationCache:
    """Remembers the last evaluation of a function of x (IPOPT asks for f, g and their derivatives apart)."""

    def __init__(self, fn: Callable[[np.ndarray], object]):
        self._fn = fn
        self._key: bytes | None = None
        self._value = None
        self.calls = 0

    def __call__(self, x: np.ndarray):
        key = np.ascontiguousarray(x, dtype=float).tobytes()
        if key != self._key:
            self._value = self._fn(np.array(x, dtype=float))
            self._key = key
            self.calls += 1
        return self._value


class _Fun(ca.Callback):
    """x -> y (dense (size_out,)), with a Jacobian callback."""

    def __init__(self, name, n, size_out, fn, jac_fn, jac_sparsity):
        ca.Callback.__init__(self)
        self._n, self._size_out, self._fn = n, size_out, fn
        self._jac_fn, self._jac_sparsity = jac_fn, jac_sparsity
        self._jac = None
        self.construct(name, {})

    def get_n_in(self): return 1
    def get_n_out(self): return 1
    def get_sparsity_in(self, i): return ca.Sparsity.dense(self._n, 1)
    def get_sparsity_out(self, i): return ca.Sparsity.dense(self._size_out, 1)
    def has_eval_buffer(self): return True

    def eval_buffer(self, arg, res):
        x = np.frombuffer(arg[0], dtype=float, count=self._n)
        out = np.frombuffer(res[0], dtype=float, count=self._size_out)
        out[:] = self._fn(x)
        return 0

    # Without these two, CasADi assumes a dense Jacobian when it builds IPOPT's pattern.
    def has_jac_sparsity(self, oind, iind): return True
    def get_jac_sparsity(self, oind, iind, symmetric): return self._jac_sparsity

    def has_jacobian(self): return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _Jac(name, self._n, self._size_out, self._jac_fn, self._jac_sparsity, opts)
        return self._jac


class _Jac(ca.Callback):
    """(x, nominal y) -> dy/dx with a fixed sparsity."""

    def __init__(self, name, n, size_out, jac_fn, sparsity, opts):
        ca.Callback.__init__(self)
        self._n, self._size_out, self._jac_fn, self._sp = n, size_out, jac_fn, sparsity
        self.construct(name, opts)

    def get_n_in(self): return 2
    def get_n_out(self): return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self._n, 1) if i == 0 else ca.Sparsity.dense(self._size_out, 1)

    def get_sparsity_out(self, i): return self._sp
    def has_eval_buffer(self): return True

    def eval_buffer(self, arg, res):
        x = np.frombuffer(arg[0], dtype=float, count=self._n)
        out = np.frombuffer(res[0], dtype=float, count=self._sp.nnz())
        out[:] = self._jac_fn(x)
        return 0


class _Hess(ca.Callback):
    """(x, p, lam_f, lam_g) -> upper triangle of the problem's Hessian approximation, fixed sparsity."""

    def __init__(self, n, m, fn, sparsity):
        ca.Callback.__init__(self)
        self._n, self._m, self._fn, self._sp = n, m, fn, sparsity
        self.construct("nlp_hess_l", {})

    def get_n_in(self): return 4
    def get_n_out(self): return 1
    def get_name_in(self, i): return ("x", "p", "lam_f", "lam_g")[i]
    def get_name_out(self, i): return "triu_hess_gamma_x_x"

    def get_sparsity_in(self, i):
        return (ca.Sparsity.dense(self._n, 1), ca.Sparsity.dense(0, 1), ca.Sparsity.dense(1, 1),
                ca.Sparsity.dense(self._m, 1))[i]

    def get_sparsity_out(self, i): return self._sp
    def has_eval_buffer(self): return True

    def eval_buffer(self, arg, res):
        x = np.frombuffer(arg[0], dtype=float, count=self._n)
        lam_f = float(np.frombuffer(arg[2], dtype=float, count=1)[0])
        lam_g = np.frombuffer(arg[3], dtype=float, count=self._m)
        out = np.frombuffer(res[0], dtype=float, count=self._sp.nnz())
        out[:] = self._fn(x, lam_f, lam_g)
        return 0


class _Iteration(ca.Callback):
    """IPOPT iteration hook: progress, best iterate, stop requests (time budget, Ctrl-C)."""

    def __init__(self, n, m, on_iterate):
        ca.Callback.__init__(self)
        self._n, self._m, self._on_iterate = n, m, on_iterate
        self.construct("iteration", {})

    def get_n_in(self): return ca.nlpsol_n_out()
    def get_n_out(self): return 1
    def get_name_in(self, i): return ca.nlpsol_out(i)
    def get_name_out(self, i): return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name in ("f",):
            return ca.Sparsity.dense(1, 1)
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self._n, 1)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self._m, 1)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        names = [ca.nlpsol_out(i) for i in range(ca.nlpsol_n_out())]
        x, f, g, lam_x, lam_g = (arg[names.index(k)] for k in ("x", "f", "g", "lam_x", "lam_g"))
        stop = self._on_iterate(np.array(x).ravel(), float(f), np.array(g).ravel(), np.array(lam_x).ravel(),
                                np.array(lam_g).ravel())
        return [1 if stop else 0]


@dataclass
class IpoptResult:
    """What IPOPT returned, and our own check of it."""

    x: np.ndarray
    f: float
    g: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray           # bound multipliers (for a warm start)
    status: str
    success: bool               # IPOPT status in SUCCESS_STATUSES and the returned x is feasible to tol
    iterations: int
    wall_time_s: float
    max_violation: float        # max over bounds and constraints of the violation of the returned x
    best_x: np.ndarray          # best iterate seen (least violation, then objective)
    best_violation: float
    stopped_by: str | None      # "time budget", "interrupt" or None
    history: list[dict] = field(default_factory=list)
    best_lam_g: np.ndarray | None = None            # the multipliers at best_x (for a warm start)
    best_lam_x: np.ndarray | None = None
    timings: dict = field(default_factory=dict)     # see evaluation_timings
    stages: list[dict] = field(default_factory=list)  # one record per IPOPT run (pipeline.sip.solve.solve_sip)


#: The problem's callbacks as CasADi's nlpsol counts them: its stats key -> our name.
_CALLBACKS = {"nlp_f": "objective", "nlp_grad_f": "gradient", "nlp_g": "constraints", "nlp_jac_g": "jacobian",
              "nlp_hess_l": "hessian"}


def evaluation_timings(stats: dict, wall_s: float, callback_s: float) -> dict:
    """Where one IPOPT run's wall time ``wall_s`` [s] went, from CasADi's ``nlpsol`` statistics ``stats``:
    ``{name: {"calls": int, "wall_s": float}}`` for the problem's objective, gradient, constraints, jacobian and
    hessian callbacks, ``iteration_callback`` (our per-iteration hook, ``callback_s``: violation, progress,
    checkpoints), and ``ipopt`` = the rest (IPOPT itself: the KKT factorizations and solves, the line search).
    A problem that caches its kernel pass (:class:`EvaluationCache`) spends it in whichever of the objective,
    constraints or jacobian callbacks IPOPT calls first at a new x."""
    out = {}
    for key, name in _CALLBACKS.items():
        out[name] = {"calls": int(stats.get(f"n_call_{key}", 0)), "wall_s": float(stats.get(f"t_wall_{key}", 0.0))}
    out["iteration_callback"] = {"calls": int(stats.get("iter_count", 0)) + 1, "wall_s": float(callback_s)}
    out["ipopt"] = {"calls": 1, "wall_s": max(wall_s - sum(v["wall_s"] for v in out.values()), 0.0)}
    return out


def row_violations(problem: NlpProblem, g: np.ndarray) -> np.ndarray:
    """Violation of each constraint row at the constraint values ``g`` (m,): distance to [g_lb, g_ub], 0 inside."""
    return np.maximum(problem.g_lb - g, 0.0) + np.maximum(g - problem.g_ub, 0.0)


def violation(problem: NlpProblem, x: np.ndarray, g: np.ndarray) -> float:
    """Max violation of the bounds and constraints at x (0 when feasible)."""
    v = 0.0
    if problem.m:
        v = float(np.max(row_violations(problem, g), initial=0.0))
    v = max(v, float(np.max(np.maximum(problem.x_lb - x, 0.0), initial=0.0)),
            float(np.max(np.maximum(x - problem.x_ub, 0.0), initial=0.0)))
    return v


def worst_row(problem: NlpProblem, g: np.ndarray) -> int | None:
    """Index of the most violated constraint row at the constraint values ``g`` (m,), None when none is."""
    if not problem.m:
        return None
    viol = row_violations(problem, g)
    i = int(np.argmax(viol))
    return i if viol[i] > 0.0 else None


class _StopRequest:
    """Ctrl-C during a solve: the first SIGINT only sets ``requested``, and IPOPT stops at its next iteration
    (through the iteration callback, ``User_Requested_Stop``), so the caller gets the best iterate back; a second
    SIGINT raises KeyboardInterrupt at once. Why not let KeyboardInterrupt fly: raised inside a CasADi callback it
    becomes a failed evaluation, which IPOPT answers with a shorter step, not a stop."""

    def __init__(self):
        self.requested = False

    def _handler(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    @contextlib.contextmanager
    def installed(self):
        """Install the handler for the duration of the block (main thread only; elsewhere a no-op)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = signal.signal(signal.SIGINT, self._handler)
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, previous)


def _stats(solver) -> dict:
    """``solver.stats()``, or {} when an interrupted solve left none."""
    try:
        return dict(solver.stats())
    except RuntimeError:
        return {}


def _constraint_function(problem: NlpProblem) -> "_Fun":
    """g(x) and its sparse Jacobian as a CasADi callback: the problem's triplets sorted once into CasADi's
    column-major order, the values permuted at every call. Duplicate (row, col) entries are refused."""
    n, m = problem.n, problem.m
    rows, cols = (np.asarray(a, dtype=np.int64) for a in problem.jacobian_structure())
    order = np.lexsort((rows, cols))
    key = cols[order] * max(m, 1) + rows[order]
    if np.any(np.diff(key) == 0):
        raise ValueError("jacobian_structure has duplicate (row, col) entries")
    sp_g = ca.Sparsity.triplet(m, n, rows[order].tolist(), cols[order].tolist())
    assert sp_g.nnz() == len(rows)
    return _Fun("g", n, m, problem.constraints, lambda x: np.asarray(problem.jacobian_values(x))[order], sp_g)


def _objective_function(problem: NlpProblem) -> "_Fun":
    """f(x) and its (dense) gradient as a CasADi callback."""
    return _Fun("f", problem.n, 1, lambda x: problem.objective(x), lambda x: problem.gradient(x),
                ca.Sparsity.dense(1, problem.n))


def _hessian_function(problem: NlpProblem) -> "_Hess":
    """The problem's Hessian of the Lagrangian (upper triangle, sorted column-major once) as a CasADi callback."""
    n, m = problem.n, problem.m
    hr, hc = (np.asarray(a, dtype=np.int64) for a in problem.hessian_structure())
    if np.any(hr > hc):
        raise ValueError("hessian_structure must be the upper triangle (row <= col)")
    h_order = np.lexsort((hr, hc))
    sp_h = ca.Sparsity.triplet(n, n, hr[h_order].tolist(), hc[h_order].tolist())
    return _Hess(n, m, lambda xx, lf, lg: np.asarray(problem.hessian_values(xx, lf, lg))[h_order], sp_h)


def _nlpsol_options(it_cb: _Iteration, hess_cb: _Hess | None, feasibility_tol: float,
                    options: dict | None) -> dict:
    """CasADi's ``nlpsol`` options of one run: our defaults (the problem's Hessian ``hess_cb`` as ``hess_lag`` if
    given, else IPOPT's L-BFGS; silent; ``tol`` 1e-6, ``constr_viol_tol`` ``feasibility_tol``, ``max_iter`` 3000;
    the iteration callback ``it_cb``, its errors not ignored), then ``options`` on top (IPOPT's without the
    ``ipopt.`` prefix; a key with a dot, or ``print_time``, as CasADi's own)."""
    opts = {"ipopt.hessian_approximation": "exact" if hess_cb is not None else "limited-memory",
            "ipopt.print_level": 0, "print_time": False,
            "ipopt.sb": "yes", "ipopt.tol": 1e-6, "ipopt.constr_viol_tol": feasibility_tol,
            "ipopt.max_iter": 3000, "iteration_callback": it_cb, "iteration_callback_ignore_errors": False}
    if hess_cb is not None:
        opts["hess_lag"] = hess_cb
    for k, v in (options or {}).items():
        opts[k if "." in k or k in ("print_time",) else f"ipopt.{k}"] = v
    return opts


def _warm_multipliers(lam_g0: np.ndarray | None, lam_x0: np.ndarray | None) -> dict[str, np.ndarray]:
    """The solver call's initial multipliers, those given: ``lam_g0`` (m,) of the constraints, ``lam_x0`` (n,) of
    the bounds (IPOPT uses them with ``warm_start_init_point``)."""
    warm = {} if lam_g0 is None else {"lam_g0": np.asarray(lam_g0, dtype=float)}
    if lam_x0 is not None:
        warm["lam_x0"] = np.asarray(lam_x0, dtype=float)
    return warm


def solve(problem: NlpProblem, x0: np.ndarray, *, options: dict | None = None, time_budget: float | None = None,
          progress: Callable[[dict], None] | None = None, feasibility_tol: float = 1e-6,
          lam_g0: np.ndarray | None = None, lam_x0: np.ndarray | None = None,
          use_problem_hessian: bool | None = None) -> IpoptResult:
    """Solve ``problem`` with IPOPT (L-BFGS Hessian) from ``x0``.

    options: IPOPT options (without the ``ipopt.`` prefix), on top of sensible defaults; time_budget [s]
    stops cleanly after that wall time; progress(record) is called once per iteration with ``iter``, ``f``,
    ``violation``, ``elapsed_s`` and ``best_x`` (the best iterate so far). Ctrl-C also stops cleanly, at the next
    iteration (a second Ctrl-C at once): the result then has ``stopped_by="interrupt"``.
    """
    n, m = problem.n, problem.m
    g_fun, f_fun = _constraint_function(problem), _objective_function(problem)

    t0 = time.perf_counter()
    best = {"x": np.array(x0, dtype=float), "violation": math.inf, "f": math.inf, "lam_g": None, "lam_x": None}
    history: list[dict] = []
    stop_reason = {"why": None}
    stop = _StopRequest()

    callback_time = [0.0]

    def on_iterate(x, f, g, lam_x, lam_g):
        t_cb = time.perf_counter()
        try:
            return _on_iterate(x, f, g, lam_x, lam_g)
        finally:
            callback_time[0] += time.perf_counter() - t_cb

    def _on_iterate(x, f, g, lam_x, lam_g):
        viol = violation(problem, x, g)
        rec = {"iter": len(history), "f": f, "violation": viol, "elapsed_s": time.perf_counter() - t0}
        history.append(rec)
        if (viol, f) < (best["violation"], best["f"]) or (viol <= feasibility_tol and f < best["f"]
                                                          and best["violation"] <= feasibility_tol):
            best.update(x=x.copy(), violation=viol, f=f, lam_g=lam_g.copy(), lam_x=lam_x.copy())
        if progress is not None:
            # best_x and its multipliers best_lam_g, best_lam_x (None before the first): for checkpoints;
            # worst_row: the most violated constraint row (None: none violated); none kept in the history
            progress(dict(rec, best_x=best["x"], best_lam_g=best["lam_g"], best_lam_x=best["lam_x"],
                          worst_row=worst_row(problem, g)))
        if stop.requested:
            stop_reason["why"] = "interrupt"
            return True
        if time_budget is not None and rec["elapsed_s"] > time_budget:
            stop_reason["why"] = "time budget"
            return True
        return False

    it_cb = _Iteration(n, m, on_iterate)
    x = ca.MX.sym("x", n)
    wants = getattr(problem, "provides_hessian", hasattr(problem, "hessian_structure"))
    hess_cb = _hessian_function(problem) if wants and use_problem_hessian is not False else None
    opts = _nlpsol_options(it_cb, hess_cb, feasibility_tol, options)
    solver = ca.nlpsol("solver", "ipopt", {"x": x, "f": f_fun(x), "g": g_fun(x)}, opts)
    try:
        warm = _warm_multipliers(lam_g0, lam_x0)
        with stop.installed():
            sol = solver(x0=np.asarray(x0, dtype=float), lbx=problem.x_lb, ubx=problem.x_ub, lbg=problem.g_lb,
                         ubg=problem.g_ub, **warm)
    except KeyboardInterrupt:
        stop_reason["why"] = "interrupt"
        sol = None
    except RuntimeError as exc:  # a Python error inside a callback surfaces here
        raise SolverError(f"IPOPT stopped on an evaluation error: {exc}") from exc
    wall = time.perf_counter() - t0
    return _result(problem, solver, sol, best, history, wall, callback_time[0], stop_reason["why"],
                   stop.requested, feasibility_tol)


def _result(problem: NlpProblem, solver, sol, best: dict, history: list, wall: float, callback_s: float,
            stopped_by: str | None, stop_requested: bool, feasibility_tol: float) -> IpoptResult:
    """The :class:`IpoptResult` of a run: IPOPT's solution ``sol`` (None when Ctrl-C ended it inside IPOPT: the best
    iterate then), its status and statistics; ``best`` the best iterate seen by the iteration callback."""
    n, m = problem.n, problem.m
    if sol is None:
        xs = best["x"]
        g = problem.constraints(xs)
        return IpoptResult(x=xs, f=problem.objective(xs), g=g, lam_g=np.zeros(m), lam_x=np.zeros(n),
                           status="Interrupted",
                           success=False, iterations=len(history), wall_time_s=wall,
                           max_violation=violation(problem, xs, g), best_x=best["x"],
                           best_violation=best["violation"], stopped_by="interrupt", history=history,
                           best_lam_g=best["lam_g"], best_lam_x=best["lam_x"],
                           timings=evaluation_timings(_stats(solver), wall, callback_s))
    stats = solver.stats()
    xs = np.array(sol["x"]).ravel()
    g = np.array(sol["g"]).ravel()
    viol = violation(problem, xs, g)
    status = str(stats.get("return_status", "unknown"))
    if stop_requested and status not in SUCCESS_STATUSES:   # Ctrl-C after the last iteration callback
        stopped_by = "interrupt"
    if status == "User_Requested_Stop" and stopped_by is None:
        stopped_by = "interrupt"
    return IpoptResult(x=xs, f=float(sol["f"]), g=g, lam_g=np.array(sol["lam_g"]).ravel(),
                       lam_x=np.array(sol["lam_x"]).ravel(), status=status,
                       success=status in SUCCESS_STATUSES and viol <= 10 * feasibility_tol,
                       iterations=int(stats.get("iter_count", len(history))), wall_time_s=wall, max_violation=viol,
                       best_x=best["x"], best_violation=best["violation"], stopped_by=stopped_by,
                       history=history, best_lam_g=best["lam_g"], best_lam_x=best["lam_x"],
                       timings=evaluation_timings(stats, wall, callback_s))
