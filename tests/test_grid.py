"""The grid baseline: the same problem with every continuous constraint at the spline knots only
(``SipOptions(discretization="grid")``), its stages ``optimize-grid`` and ``audit-grid``, and how ``mcsip run``
treats them (a baseline: recorded, never gating).

The problem tests use ``shift_weight`` (3 phases, feet only) with the import stage's plan; the stage test a copy
with 2 intervals per phase (as tests/test_sip.py's solve) to stay short; the slow test the full sit_on_chair.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.sparse as sp

import stages
from fd import assert_jacobian_close, central_difference


@pytest.fixture(scope="module")
def grid_problem():
    from pipeline.initial.guess import initial_plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import SipOptions, SipProblem

    sc = load_scenario("shift_weight")
    robot = load_robot(sc.robot)
    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    return SipProblem(sc, robot, plan, SipOptions(discretization="grid", hessian="exact")), plan


def test_grid_rows_are_the_constraints_at_the_knots(grid_problem):
    """Per phase, torque, friction and contact rows at its m + 1 knots (no Bernstein coefficients; a row at a phase
    boundary that both phases have, once); collision
    rows are the distances at the knots (no interval minima) bounded by the margin itself; no
    approximation remainder (no polynomial is bounded)."""
    from pipeline.sip.problem import COLLISION_SCALE

    prob, plan = grid_problem
    sc, m = prob.scenario, prob.intervals_per_phase
    sizes = prob.family_sizes()
    assert "collision_knot" not in sizes and prob.col_interval.size == 0
    assert sizes["collision"] == prob.knot_interval.size > 0
    assert sc.sip.load_transfer != "free"          # forces continuous: a boundary's rows are both phases'
    for fam in ("torque", "friction", "contact"):
        labels = [getattr(k, f"{fam}_rows") for k in prob.kernels]
        shared = [0] + [len(set(a) & set(b)) for a, b in zip(labels, labels[1:])]   # counted once, at the end
        assert sizes[fam] == sum(len(w) * (m + 1) - s for w, s in zip(labels, shared)), fam
    col = slice(prob.knot_first, prob.knot_first + prob.knot_interval.size)
    np.testing.assert_allclose(prob.g_lb[col], sc.collision.margin * COLLISION_SCALE)
    # the knots: every interval start of a pair's non-transition run, and the run's end
    assert set(prob.knot_tau) == {0.0, 1.0}
    d = prob.describe_row(prob.knot_first)
    assert d["family"] == "collision" and d["name"].endswith("@knot")
    x = prob.pack(plan)
    assert prob.approximation_remainder(x) == {}
    # a torque row is the value at a knot: the first row of phase 0 is the torque at t = 0, the second at its end
    g = prob.constraints(x)
    blk = prob.blocks[("torque", 0)]
    ev = (prob.evaluation(x).kernel[0].torque.value.reshape(m, prob.tau.size, -1)
          * prob.dynamics._row_scale("torque", prob.kernels[0]))
    assert g[blk.rows[0, 0]] == pytest.approx(ev[0, 0, 0]) and g[blk.rows[0, 1]] == pytest.approx(ev[0, -1, 0])
    assert blk.rows[1, 0] == -1 and g[blk.rows[1, 1]] == pytest.approx(ev[1, -1, 0])


def test_grid_jacobian_and_hessian_match_finite_differences(grid_problem):
    """At a perturbed point, the grid problem's Jacobian (every row, collision knots included) and its exact
    Hessian of the Lagrangian (random multipliers on every row) match central differences on a subset of
    columns (every duration and 30 random free control points)."""
    prob, plan = grid_problem
    rng = np.random.default_rng(1)
    free = prob.x_lb < prob.x_ub
    x = prob.pack(plan) + 1e-3 * rng.normal(size=prob.n) * free
    V = prob.vars
    ctrl_free = V.ctrl.ravel()[free[V.ctrl.ravel()]]
    cols = np.unique(np.concatenate([V.durations, rng.choice(ctrl_free, 30, replace=False)]))
    cols = cols[free[cols]]
    r, c = prob.jacobian_structure()
    J = sp.coo_matrix((prob.jacobian_values(x), (r, c)), shape=(prob.m, prob.n)).toarray()

    def g_of(sub):
        y = x.copy()
        y[cols] = sub
        return prob.constraints(y).copy()

    Jfd = central_difference(g_of, x[cols], eps=np.where(np.isin(cols, V.durations), 1e-5, 1e-6))
    for i in range(prob.m):
        assert_jacobian_close(J[i, cols], Jfd[i], rtol=1e-5, atol=5e-7, name=f"row {prob.describe_row(i)}")
    lam, sigma = rng.normal(size=prob.m), 0.7
    hr, hc = prob.hessian_structure()
    H = sp.coo_matrix((prob.hessian_values(x, sigma, lam), (hr, hc)), shape=(prob.n, prob.n)).toarray()
    H = H + np.triu(H, 1).T

    def grad_lagrangian(y):
        Jy = sp.csr_matrix((prob.jacobian_values(y), (r, c)), shape=(prob.m, prob.n))
        return sigma * prob.gradient(y) + Jy.T @ lam

    for i in cols:
        e = np.zeros(prob.n)
        e[i] = 1e-6
        col = (grad_lagrangian(x + e) - grad_lagrangian(x - e)) / 2e-6
        np.testing.assert_allclose(H[free, i], col[free], rtol=0, atol=1e-6 * max(1.0, np.abs(col).max()),
                                   err_msg=f"Hessian column {i}")


def _short_shift_weight(tmp_path):
    """shift_weight with 2 intervals per phase, as a scenario file (same name, so runs/shift_weight/)."""
    import yaml

    from pipeline import REPO_ROOT

    data = yaml.safe_load((REPO_ROOT / "scenarios" / "shift_weight.yaml").read_text())
    data["sip"]["intervals_per_phase"] = 2
    path = tmp_path / "shift_weight_2.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _grid_stages(scenario: str, runs, *, rate: str = "1000") -> tuple[dict, dict, dict]:
    """`mcsip import`, `optimize-grid`, `audit-grid` in process; (optimize-grid summary.json, audit-grid
    audit.json, audit-grid manifest.json). Each stage's exit code must be 0."""
    from pipeline.cli import main

    for argv in (["import", scenario], ["optimize-grid", scenario], ["audit-grid", scenario, "--rate", rate,
                                                                    "--no-plots"]):
        assert main(argv + ["--runs-dir", str(runs)]) == 0, argv
    name = next(p.name for p in runs.iterdir())
    base = runs / name
    return (json.loads((base / "optimize-grid" / "summary.json").read_text()),
            json.loads((base / "audit-grid" / "audit.json").read_text()),
            json.loads((base / "audit-grid" / "manifest.json").read_text()))


def _check_grid_outcome(summary: dict, audit: dict, manifest: dict) -> None:
    from pipeline.sip.ipopt import SUCCESS_STATUSES

    assert summary["discretization"] == "grid" and summary["success"] is True
    assert summary["status"] in SUCCESS_STATUSES and summary["max_violation"] <= 1e-5
    assert summary["approximation_remainder"] == {}
    assert audit["plan"]["kind"] == "grid" and audit["plan"]["meta"]["discretization"] == "grid"
    s = manifest["summary"]
    assert manifest["status"] == "ok" and s["pass"] == audit["pass"]
    assert s["failing_families"] == audit["failing_families"]
    # a plan feasible at its knots violates only between them
    assert set(s["failing_families"]) <= set(s["between_grid_points"])
    print(f"grid plan: {summary['status']}, {summary['iterations']} iterations, {summary['wall_time_s']} s; audit "
          f"{'PASS' if audit['pass'] else 'FAIL'}, between grid points: {s['between_grid_points']}")


def test_grid_baseline_stages_solve_and_audit_shift_weight(tmp_path):
    """`mcsip optimize-grid` solves the grid problem by the optimize stage's path (solve_sip, exact Hessian after
    the L-BFGS warm-up) to IPOPT success, writing only optimize-grid/; `mcsip audit-grid` audits the plan at 1 kHz,
    exits 0 whatever the verdict, and records which families the grid plan violates between its points (some do
    on this scenario, e.g. the contacts drift between the knots, where the SIP bounds them over each interval)."""
    runs = tmp_path / "runs"
    summary, audit, manifest = _grid_stages(str(_short_shift_weight(tmp_path)), runs)
    _check_grid_outcome(summary, audit, manifest)
    assert sorted(p.name for p in (runs / "shift_weight").iterdir()) == ["audit-grid", "import", "optimize-grid"]
    assert not audit["pass"] and manifest["summary"]["between_grid_points"]


def test_failing_baseline_stages_do_not_stop_the_run(tmp_path, monkeypatch, capsys):
    """A failed grid solve (SolverError) and an audit-grid without a plan (ArtifactError) are recorded as failed
    in their manifests and warned about; the run goes on (compare runs) and exits 0; the next run skips them
    (inputs unchanged) and warns again; a gating stage's failure still stops the run."""
    import stages.compare as cmp
    import stages.optimize_grid as og
    from pipeline.errors import McsipError, SolverError
    from pipeline.runner import run_pipeline

    calls = []

    def failed_solve(ctx):
        raise SolverError("planted: local infeasibility")

    monkeypatch.setattr(stages, "ORDER", ("optimize-grid", "audit-grid", "compare"))
    monkeypatch.setattr(og, "run", failed_solve)
    monkeypatch.setattr(cmp, "run", lambda ctx: calls.append("compare") or {})
    assert run_pipeline("shift_weight", runs_dir=tmp_path, isolate=False) == 0
    out = capsys.readouterr().out
    assert calls == ["compare"] and "planted: local infeasibility" in out and "no grid plan at" in out
    for stage in ("optimize-grid", "audit-grid"):
        manifest = json.loads((tmp_path / "shift_weight" / stage / "manifest.json").read_text())
        assert manifest["status"] == "failed", stage
    assert run_pipeline("shift_weight", runs_dir=tmp_path, isolate=False) == 0
    out = capsys.readouterr().out
    assert "[optimize-grid] up to date" in out and "[audit-grid] up to date" in out
    assert "WARNING: stage 'optimize-grid' (baseline, failed)" in out
    monkeypatch.setattr(cmp, "run", failed_solve)          # compare gates
    with pytest.raises(McsipError, match="stage 'compare' failed"):
        run_pipeline("shift_weight", runs_dir=tmp_path, force=True, isolate=False)


def test_grid_stages_are_subcommands_and_registered():
    """The dashed stage names are subcommands (from stages.ORDER) and map to their modules."""
    from pipeline.cli import build_parser

    assert {"optimize-grid", "audit-grid"} <= set(stages.ORDER)
    assert stages.ORDER.index("optimize-grid") < stages.ORDER.index("audit-grid") < stages.ORDER.index("compare")
    assert stages.stage_module("optimize-grid").__name__ == "stages.optimize_grid"
    assert stages.stage_module("audit-grid").__name__ == "stages.audit_grid"
    args = build_parser().parse_args(["optimize-grid", "shift_weight", "--max-iter", "5"])
    assert args.command == "optimize-grid" and args.max_iter == 5
    args = build_parser().parse_args(["audit-grid", "shift_weight", "--rate", "200"])
    assert args.command == "audit-grid" and args.rate == 200.0


@pytest.mark.slow
def test_grid_baseline_on_sit_on_chair(tmp_path):
    """The full sit_on_chair: import, grid solve to IPOPT success, audit at 1 kHz (exit 0, the verdict and the
    families violated between grid points recorded)."""
    summary, audit, manifest = _grid_stages("sit_on_chair", tmp_path / "runs")
    _check_grid_outcome(summary, audit, manifest)
