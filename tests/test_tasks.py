"""Pose tasks (issue 20: "a robot frame reaches a target"): the SIP's ``task`` rows (pipeline.sip.tasks) have the
exact Jacobian and curvature, a solve of ``tests/scenarios/shift_weight_reach.yaml`` puts the right wrist on its
target at the task's instant (checked by forward kinematics here and by the audit's ``task_pose`` family), and the
audit catches a plan audited against a task it was not solved for."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from cli_harness import run_cli
from fd import assert_jacobian_close, assert_rows_curvature_matches, central_difference

REACH = Path(__file__).resolve().parent / "scenarios" / "shift_weight_reach.yaml"
NAME = "shift_weight_reach"


@pytest.fixture(scope="module")
def reach_problem():
    """The scenario, robot, import plan and exact-Hessian SipProblem of shift_weight_reach."""
    from pipeline.initial.guess import initial_plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import SipOptions, SipProblem

    sc = load_scenario(REACH)
    robot = load_robot(sc.robot)
    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    return sc, robot, plan, SipProblem(sc, robot, plan, SipOptions(hessian="exact"))


def _frame_position(robot, plan, task) -> np.ndarray:
    """The task frame's world position [m] at the task's instant, by Pinocchio forward kinematics on the plan's
    configuration there (the plan's own spline evaluation at t)."""
    q = plan.sample([task.time(plan.durations)], order=0)[0, 0]
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return np.array(data.oMf[robot.frame_id(task.frame)].translation)


def test_task_rows_are_the_frame_offset_at_the_instant(reach_problem):
    """The rows are 100 (p - p_target) at t = sum(T[:k]) + f T_k (the fraction 1.0 of phase 1: its last interval,
    tau = 1), bounded by +- 100 tolerance; the import plan is off by more than the tolerance."""
    sc, robot, plan, prob = reach_problem
    task = sc.tasks[0]
    assert prob.tasks[0][1:3] == (2 * sc.sip.intervals_per_phase - 1, 1.0)
    rows = slice(prob.task_first, prob.task_first + 3)
    g = prob.constraints(prob.pack(plan))[rows]
    p = _frame_position(robot, plan, task)
    np.testing.assert_allclose(g, 100.0 * (p - np.array(task.position)), atol=1e-9)
    np.testing.assert_allclose(prob.g_ub[rows], 100.0 * task.tolerance)
    np.testing.assert_allclose(prob.g_lb[rows], -100.0 * task.tolerance)
    assert np.abs(p - np.array(task.position)).max() > 2 * task.tolerance          # the solve has work to do
    assert [prob.describe_row(prob.task_first + a)["name"] for a in range(3)] == [
        "task/reach.x", "task/reach.y", "task/reach.z"]


@pytest.mark.parametrize("fraction", [1.0, 0.4])
def test_task_jacobian_matches_finite_differences(reach_problem, fraction):
    """At a perturbed point, the rows' Jacobian in the 4 control points of the instant's interval (every free DoF)
    and in the durations matches central differences (the instant moves with the durations)."""
    from dataclasses import replace

    from pipeline.sip.tasks import PoseTasks

    sc, robot, plan, prob = reach_problem
    task = replace(sc.tasks[0], fraction=fraction)
    j, tau = task.interval(sc.sip.intervals_per_phase)
    fam = PoseTasks([(task, j, tau, robot.frame_id(task.frame))], robot.model, prob.chain, scale=100.0)
    rng = np.random.default_rng(3)
    P = plan.ctrl + 1e-2 * rng.normal(size=plan.ctrl.shape)
    T = plan.durations * (1 + 0.1 * rng.uniform(-1, 1, plan.durations.size))
    free = prob.vars.free_dofs
    _, jac = fam.rows(P, plan.layout().with_durations(T))

    def f(z):
        Pz = P.copy()
        Pz[j:j + 4, free] = z[: 4 * free.size].reshape(4, -1)
        return fam.rows(Pz, plan.layout().with_durations(z[4 * free.size:]))[0]

    z0 = np.concatenate([P[j:j + 4, free].ravel(), T])
    J_fd = central_difference(f, z0, eps=1e-6)
    assert np.abs(J_fd[:, 4 * free.size:]).max() > 1e-3                       # the durations move the instant
    assert_jacobian_close(jac, J_fd, rtol=1e-6, atol=1e-8, name=f"task rows at fraction {fraction}")


def test_task_curvature_matches_finite_differences(reach_problem):
    """The Hessian of lam . g (lam on the task rows only) along random directions equals central differences of the
    exact Jacobian's J^T lam."""
    _, _, plan, prob = reach_problem
    rng = np.random.default_rng(4)
    x = prob.pack(plan)
    lam = np.zeros(prob.m)
    lam[prob.task_first: prob.task_first + 3] = rng.uniform(-2.0, 2.0, 3)
    assert_rows_curvature_matches(prob, x, lam, rng)


@pytest.fixture(scope="module")
def solved(tmp_path_factory) -> Path:
    """A runs directory holding the import, the optimize and the audit stages of shift_weight_reach (one solve
    shared by the tests below); the optimize and audit exit codes are asserted by the tests."""
    runs = tmp_path_factory.mktemp("reach")
    assert run_cli(["import", str(REACH), "--runs-dir", str(runs), "--no-plot"]).code == 0
    codes = {"optimize": run_cli(["optimize", str(REACH), "--runs-dir", str(runs)]).code}
    codes["audit"] = run_cli(["audit", str(REACH), "--runs-dir", str(runs), "--no-plots"]).code
    (runs / "codes.json").write_text(json.dumps(codes))
    return runs


def test_solve_puts_the_wrist_on_its_target(solved):
    """``mcsip optimize`` succeeds and the right wrist is within the tolerance of its target at the end of phase 1
    (forward kinematics of the solved plan, independent of the optimizer's rows)."""
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.trajectory.plan import Plan

    assert json.loads((solved / "codes.json").read_text())["optimize"] == 0
    summary = json.loads((solved / NAME / "optimize" / "summary.json").read_text())
    assert summary["success"], summary["status"]
    sc = load_scenario(REACH)
    robot = load_robot(sc.robot)
    plan = Plan.load(solved / NAME / "optimize" / "plan.npz")
    task = sc.tasks[0]
    err = np.abs(_frame_position(robot, plan, task) - np.array(task.position))
    assert err.max() <= task.tolerance + 1e-6, err


def test_audit_passes_its_task_pose_family(solved):
    """``mcsip audit`` writes its reports (exit 0, or 4 if another family fails) and its task_pose family passes:
    the task's three axes, the worst error within the tolerance, at the task's instant."""
    code = json.loads((solved / "codes.json").read_text())["audit"]
    report = json.loads((solved / NAME / "audit" / "audit.json").read_text())
    fam = report["families"]["task_pose"]
    assert code == (0 if report["pass"] else 4) and "task_pose" not in report["failing_families"]
    assert fam["pass"] and fam["gating"] and fam["n_constraints"] == 3
    assert set(fam["constraints"]) == {"reach.x", "reach.y", "reach.z"}
    d = fam["details"]["tasks"]["reach"]
    assert d["pass"] and d["worst_error_m"] <= 0.005 + 1e-4 and d["frame"] == "r_wrist"
    assert d["t"] == pytest.approx(report["phase_start"][2], abs=1e-6)
    assert "task_pose" in (solved / NAME / "audit" / "junit.xml").read_text()
    assert "## Pose tasks" in (solved / NAME / "audit" / "audit.md").read_text()


def test_audit_catches_a_target_moved_by_5_cm(solved, tmp_path):
    """The solved plan audited against a copy of the scenario whose target is 5 cm away fails with exit code 4,
    task_pose named among the failing families in audit.json (where the solved scenario's audit does not name it,
    test_audit_passes_its_task_pose_family), the worst error about 5 cm, in y."""
    data = yaml.safe_load(REACH.read_text())
    data["tasks"]["reach"]["position"][1] += 0.05
    wrong = tmp_path / "shift_weight_reach.yaml"
    wrong.write_text(yaml.safe_dump(data, sort_keys=False))
    plan = solved / NAME / "optimize" / "plan.npz"
    res = run_cli(["audit", str(wrong), "--runs-dir", str(tmp_path / "runs"), "--plan-file", str(plan),
                   "--no-plots"])
    assert res.code == 4, res.stderr
    report = json.loads((tmp_path / "runs" / NAME / "audit" / "audit.json").read_text())
    assert not report["pass"] and "task_pose" in report["failing_families"]
    fam = report["families"]["task_pose"]
    assert fam["worst_constraint"] == "reach.y" and fam["worst_margin"] < -0.04
    assert fam["details"]["tasks"]["reach"]["axis"] == "y" and not fam["details"]["tasks"]["reach"]["pass"]
    assert "task_pose" in res.stderr
