"""The IPOPT bridge: exact sparse Jacobians from Python reach IPOPT, results are checked."""

import numpy as np
import pytest

from pipeline.sip.ipopt import solve


class HS071:
    """Hock-Schittkowski 71: min x0 x3 (x0 + x1 + x2) + x2, optimum f = 17.014."""

    n, m = 4, 2
    x_lb = np.ones(4)
    x_ub = 5 * np.ones(4)
    g_lb = np.array([25.0, 40.0])
    g_ub = np.array([np.inf, 40.0])

    def objective(self, x):
        return x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2]

    def gradient(self, x):
        return np.array([x[3] * (2 * x[0] + x[1] + x[2]), x[0] * x[3], x[0] * x[3] + 1, x[0] * (x[0] + x[1] + x[2])])

    def constraints(self, x):
        return np.array([np.prod(x), np.sum(x**2)])

    def jacobian_structure(self):
        # deliberately row-major (CasADi wants column-major): the bridge must permute
        return np.repeat([0, 1], 4), np.tile(np.arange(4), 2)

    def jacobian_values(self, x):
        p = np.prod(x)
        return np.concatenate([p / x, 2 * x])


def test_hs071_solves_to_the_known_optimum():
    """HS071 from (1, 5, 5, 1): f* = 17.0140173, x* = (1, 4.743, 3.821, 1.379)."""
    res = solve(HS071(), np.array([1.0, 5.0, 5.0, 1.0]))
    assert res.success, res.status
    assert res.f == pytest.approx(17.0140173, rel=1e-6)
    assert np.allclose(res.x, [1.0, 4.7429994, 3.8211503, 1.3794082], atol=1e-5)
    assert res.max_violation < 1e-6 and res.iterations > 0 and len(res.history) > 0


class Chain:
    """A sparse problem: min sum (x_i - i)^2 s.t. x_{i+1} - x_i <= 0.5 (banded Jacobian)."""

    def __init__(self, n):
        self.n, self.m = n, n - 1
        self.x_lb, self.x_ub = -np.inf * np.ones(n), np.inf * np.ones(n)
        self.g_lb, self.g_ub = -np.inf * np.ones(n - 1), 0.5 * np.ones(n - 1)

    def objective(self, x):
        return float(np.sum((x - np.arange(self.n)) ** 2))

    def gradient(self, x):
        return 2 * (x - np.arange(self.n))

    def constraints(self, x):
        return np.diff(x)

    def jacobian_structure(self):
        r = np.arange(self.m)
        return np.concatenate([r, r]), np.concatenate([r, r + 1])

    def jacobian_values(self, x):
        return np.concatenate([-np.ones(self.m), np.ones(self.m)])


def test_sparse_problem_matches_the_analytic_solution():
    """With unit steps wanted and 0.5 allowed, the optimum is a line of slope 0.5 through the mean."""
    n = 200
    res = solve(Chain(n), np.zeros(n))
    assert res.success
    expected = (n - 1) / 2 + 0.5 * (np.arange(n) - (n - 1) / 2)
    assert np.allclose(res.x, expected, atol=1e-5)


def test_ipopt_sees_the_sparse_pattern(capfd):
    """IPOPT reports the declared nonzeros (2 per row), not a dense 199 x 200 block."""
    solve(Chain(200), np.zeros(200), options={"print_level": 5, "max_iter": 1})
    out = capfd.readouterr().out
    line = next(ln for ln in out.splitlines() if "inequality constraint Jacobian" in ln)
    assert int(line.split(":")[-1]) == 2 * 199


def test_time_budget_stops_cleanly_with_the_best_iterate():
    """A zero time budget stops after the first iteration, not successful, best iterate kept."""
    res = solve(HS071(), np.array([1.0, 5.0, 5.0, 1.0]), time_budget=0.0)
    assert not res.success and res.stopped_by == "time budget"
    assert res.best_x.shape == (4,) and np.isfinite(res.best_violation)


def test_progress_names_the_most_violated_row():
    """Each progress record carries the most violated row at the iterate (None once feasible): at the start of
    HS071 from x = 1 (x0 x1 x2 x3 = 1 < 25, sum x^2 = 4 != 40) the equality row 1 is the worse (36 against 24)."""
    from pipeline.sip.ipopt import worst_row

    prob = HS071()
    assert worst_row(prob, prob.constraints(np.ones(4))) == 1
    assert worst_row(prob, np.array([30.0, 40.0])) is None
    records = []
    solve(prob, np.ones(4), options={"print_level": 0, "tol": 1e-8}, progress=records.append)
    assert records[0]["worst_row"] == 1 and records[-1]["violation"] < 1e-6
    assert all((r["worst_row"] is None) == (r["violation"] == 0.0) for r in records)


class HS071Exact(HS071):
    """HS071 with its exact Hessian of the Lagrangian (upper triangle, all 10 entries)."""

    provides_hessian = True
    _rows, _cols = np.triu_indices(4)

    def hessian_structure(self):
        return self._rows, self._cols

    def hessian_values(self, x, obj_factor, lam):
        hf = np.array([[2 * x[3], x[3], x[3], 2 * x[0] + x[1] + x[2]],
                       [x[3], 0.0, 0.0, x[0]],
                       [x[3], 0.0, 0.0, x[0]],
                       [2 * x[0] + x[1] + x[2], x[0], x[0], 0.0]])
        p = np.prod(x)
        hp = p / np.outer(x, x)
        np.fill_diagonal(hp, 0.0)
        H = obj_factor * hf + lam[0] * hp + lam[1] * 2.0 * np.eye(4)
        return H[self._rows, self._cols]


def test_timings_account_for_the_wall_time():
    """evaluation_timings: every callback IPOPT made is counted, and the callbacks, the iteration hook and IPOPT
    itself add up to the run's wall time (IPOPT's part is the remainder, so it is >= 0 and the sum is exact up to
    the few statements outside the solver call)."""
    res = solve(HS071Exact(), np.array([1.0, 5.0, 5.0, 1.0]))
    t = res.timings
    assert set(t) == {"objective", "gradient", "constraints", "jacobian", "hessian", "iteration_callback", "ipopt"}
    for name in ("objective", "gradient", "constraints", "jacobian", "hessian"):
        assert t[name]["calls"] >= res.iterations, (name, t[name])
    assert t["iteration_callback"]["calls"] == res.iterations + 1
    assert all(v["wall_s"] >= 0.0 for v in t.values())
    assert sum(v["wall_s"] for v in t.values()) == pytest.approx(res.wall_time_s, abs=0.05)


def test_solve_sip_reports_each_ipopt_run():
    """solve_sip with the exact Hessian: one stage record for the L-BFGS warm-up and one for the exact run, whose
    iterations add up to the result's, with per-iteration times; the exact run reaches HS071's optimum."""
    from pipeline.sip.solve import solve_sip

    res = solve_sip(HS071Exact(), np.array([1.0, 5.0, 5.0, 1.0]), warmup_iter=3, tol=1e-8, constr_viol_tol=1e-8)
    assert res.success and res.f == pytest.approx(17.0140173, rel=1e-6)
    assert [s["name"] for s in res.stages] == ["lbfgs warm-up", "exact"]
    assert res.stages[0]["iterations"] == 3
    assert sum(s["iterations"] for s in res.stages) == res.iterations
    for s in res.stages:
        assert s["hessian_s_per_iter"] >= 0.0 and s["ipopt_s_per_iter"] >= 0.0 and s["evaluation_s_per_iter"] > 0
    assert res.stages[0]["timings"]["hessian"]["calls"] == 0            # L-BFGS: IPOPT's own approximation
    assert res.stages[1]["timings"]["hessian"]["calls"] >= res.stages[1]["iterations"]


def test_a_warm_start_from_a_solution_ends_within_a_few_iterations(tmp_path):
    """solve_sip from HS071's solution with its multipliers (WarmStart, saved and read back): one warm-started
    exact run, no warm-up, at most 3 iterations to the same optimum; without the multipliers the same point takes
    the whole warm-up and exact stages again. Multipliers of another problem size are not used (None)."""
    from pipeline.sip.solve import WarmStart, solve_sip

    p = HS071Exact()
    cold = solve_sip(p, np.array([1.0, 5.0, 5.0, 1.0]), warmup_iter=3, tol=1e-8, constr_viol_tol=1e-8)
    assert cold.success
    path = WarmStart(cold.lam_g, cold.lam_x).save(tmp_path / "multipliers.npz")
    warm = WarmStart.load(path, p.n, p.m)
    assert 0.0 < warm.barrier(p, cold.x) < 1e-6
    hot = solve_sip(p, cold.x, warmup_iter=3, tol=1e-8, constr_viol_tol=1e-8, warm=warm)
    assert hot.success and hot.f == pytest.approx(cold.f, rel=1e-9)
    assert [s["name"] for s in hot.stages] == ["exact, warm start"] and hot.iterations <= 3, hot.iterations
    again = solve_sip(p, cold.x, warmup_iter=3, tol=1e-8, constr_viol_tol=1e-8)
    assert again.iterations > hot.iterations
    assert WarmStart.load(path, p.n + 1, p.m) is None and WarmStart.load(tmp_path / "none.npz", p.n, p.m) is None


def test_certify_accepts_a_kkt_point_and_refuses_others():
    """certify (IPOPT's optimality test alone, max_iter 0): HS071's solution with its multipliers passes
    (Solve_Succeeded, 0 iterations, the same point); the same multipliers at a point 1e-3 away, and the solution
    with zero multipliers, do not (IPOPT would have to iterate)."""
    from pipeline.sip.solve import certify, ipopt_options, solve_sip

    p = HS071Exact()
    sol = solve_sip(p, np.array([1.0, 5.0, 5.0, 1.0]), warmup_iter=3, tol=1e-8, constr_viol_tol=1e-8)
    assert sol.success
    opts = ipopt_options(max_iter=0, tol=1e-6, constr_viol_tol=1e-8, hessian="exact")
    ok = certify(p, sol.x, sol.lam_g, sol.lam_x, options=opts, constr_viol_tol=1e-8)
    assert ok.success and ok.status == "Solve_Succeeded" and ok.iterations == 0
    np.testing.assert_allclose(ok.x, sol.x, rtol=0, atol=1e-7)
    off = certify(p, sol.x + np.array([1e-3, -1e-3, 1e-3, 0.0]), sol.lam_g, sol.lam_x, options=opts,
                  constr_viol_tol=1e-8)
    assert not off.success and off.status == "Maximum_Iterations_Exceeded"
    blind = certify(p, sol.x, np.zeros(p.m), np.zeros(p.n), options=opts, constr_viol_tol=1e-8)
    assert not blind.success


def test_an_unconverged_exact_run_is_restarted_from_its_best_feasible_iterate():
    """solve_sip's last step after an exact run stopped unconverged (_polish): a warm restart from the run's best
    feasible iterate and its multipliers. Planted as the best iterate of a 2-iteration run: HS071's solution and
    multipliers pass at once (0 iterations: IPOPT's test alone); a point 1e-3 away with 0 iterations left does not,
    and with 10 it converges to the solution; an interrupted run is left alone. The result carries the iterations
    and stage records of both runs."""
    from pipeline.sip.solve import _polish, ipopt_options, solve_sip

    p = HS071Exact()
    sol = solve_sip(p, np.array([1.0, 5.0, 5.0, 1.0]), warmup_iter=3, tol=1e-8, constr_viol_tol=1e-8)

    def opts(h, n):
        return ipopt_options(max_iter=n, tol=1e-6, constr_viol_tol=1e-8, hessian=h)

    def stopped(best_x, stopped_by=None):
        r = solve(p, np.array([1.0, 5.0, 5.0, 1.0]), options={"max_iter": 2})
        assert not r.success and r.status == "Maximum_Iterations_Exceeded"
        r.best_x, r.best_violation, r.best_lam_g, r.best_lam_x = best_x, 0.0, sol.lam_g, sol.lam_x
        r.stopped_by, r.stages = stopped_by, [{"name": "exact"}]
        return r

    def polish(r, n):
        return _polish(p, r, iterations=n, opts=opts, prog=lambda rec: None, remaining=lambda: None,
                       constr_viol_tol=1e-8, notice=None)

    good = polish(stopped(sol.x), 0)
    assert good.success and good.status == "Solve_Succeeded" and good.f == pytest.approx(sol.f, rel=1e-9)
    assert [s["name"] for s in good.stages] == ["exact", "exact, from the best feasible iterate"]
    assert good.iterations == 2 and len(good.history) >= 2
    np.testing.assert_allclose(good.x, sol.x, rtol=0, atol=1e-7)
    off = sol.x + np.array([1e-3, -1e-3, 1e-3, 0.0])
    bad = polish(stopped(off), 0)
    assert not bad.success and bad.status == "Maximum_Iterations_Exceeded"
    assert bad.stages[-1]["name"] == "exact, from the best feasible iterate"
    fixed = polish(stopped(off), 10)
    assert fixed.success and fixed.f == pytest.approx(sol.f, rel=1e-7) and 2 < fixed.iterations <= 12
    stop = polish(stopped(sol.x, "interrupt"), 10)
    assert not stop.success and [s["name"] for s in stop.stages] == ["exact"]
