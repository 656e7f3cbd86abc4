"""A constraint family added through the protocol of :mod:`pipeline.sip.family` joins the SIP and is honoured.

The toy family is a few lines: the motion lasts at least ``T_MIN``, longer than the unconstrained optimum of
``shift_weight`` (2 intervals per phase), so the row is active at the solution; its Jacobian (against finite
differences), its place in the reports and a malformed family are checked too.
"""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from pipeline import REPO_ROOT
from pipeline.initial.guess import initial_plan
from pipeline.model.robot import load_robot
from pipeline.scenario.schema import scenario_from_data
from pipeline.sip.family import ConstraintFamily, FamilyInput, TotalDuration
from pipeline.sip.problem import SipOptions, SipProblem
from pipeline.sip.solve import solve_sip

T_MIN = 2.0       # [s] longer than shift_weight's optimum with 2 intervals per phase (about 1.2 s)


@pytest.fixture(scope="module")
def small():
    path = REPO_ROOT / "scenarios" / "shift_weight.yaml"
    data = yaml.safe_load(path.read_text())
    data["sip"]["intervals_per_phase"] = 2
    sc = scenario_from_data(data, where="shift_weight (2 intervals per phase)", source=path)
    robot = load_robot(sc.robot)
    return sc, robot, initial_plan(robot, sc, progress=lambda s: None).plan


class MinimumDuration:
    """The toy family: sum of the phase durations >= t_min (one linear row)."""

    name = "minimum_duration"

    def __init__(self, t_min):
        self.t_min = t_min

    def labels(self):
        return ("T",)

    def bounds(self):
        return np.array([self.t_min]), np.array([np.inf])

    def jacobian_structure(self, variables):
        return np.zeros(len(variables.durations), dtype=int), np.asarray(variables.durations)

    def evaluate(self, at):
        return np.array([at.plan.durations.sum()]), np.ones(len(at.plan.durations))

    def hessian_structure(self, variables):
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)

    def hessian(self, at, lam):
        return np.zeros(0)


def test_a_toy_family_joins_the_problem_and_its_row_is_honoured(small):
    sc, robot, plan = small
    toy = MinimumDuration(T_MIN)
    assert isinstance(toy, ConstraintFamily) and isinstance(TotalDuration(), ConstraintFamily)
    base = SipProblem(sc, robot, plan, SipOptions(hessian="exact"))
    prob = SipProblem(sc, robot, plan, SipOptions(hessian="exact"), families=[toy])
    assert prob.m == base.m + 1 and prob.family_sizes()["minimum_duration"] == 1
    row = prob.rest_first - 1
    assert prob.g_lb[row] == T_MIN and prob.g_ub[row] == np.inf
    assert prob.describe_row(row)["name"] == "minimum_duration/T"
    x0 = prob.pack(plan)
    g0 = prob.constraints(x0)
    np.testing.assert_allclose(g0[:row], base.constraints(x0)[:row], rtol=0, atol=0)   # the own rows unchanged
    assert g0[row] == pytest.approx(plan.durations.sum())
    rows, cols = prob.jacobian_structure()
    J = prob.jacobian_values(x0)
    mine = rows == row
    assert set(cols[mine]) == set(prob.vars.durations.tolist())
    e = np.zeros(prob.n)
    e[prob.vars.durations[0]] = 1e-6
    fd = (prob.constraints(x0 + e)[row] - prob.constraints(x0 - e)[row]) / 2e-6
    assert fd == pytest.approx(J[mine][list(cols[mine]).index(prob.vars.durations[0])], rel=1e-6)
    prob.hessian_values(x0, 1.0, np.ones(prob.m))                      # the linear family adds no curvature
    res = solve_sip(prob, x0, hessian="exact", warmup_iter=60, max_iter=500)
    assert res.success, res.status
    T = prob.unpack(res.x).durations.sum()
    assert T >= T_MIN - 1e-6 and T == pytest.approx(T_MIN, abs=1e-3)    # active: the cost wants it shorter
    assert prob.family_violations(res.x)["minimum_duration"] <= 1e-6


def test_a_malformed_family_is_refused(small):
    sc, robot, plan = small

    class Broken(MinimumDuration):
        name = "broken"

        def bounds(self):
            return np.zeros(2), np.ones(2)                       # two bounds for one row

    with pytest.raises(ValueError, match="broken"):
        SipProblem(sc, robot, plan, SipOptions(), families=[Broken(1.0)])
    with pytest.raises(ValueError, match="own"):
        SipProblem(sc, robot, plan, SipOptions(), families=[TotalDuration(name="torque")])


def test_family_input_is_the_iterate(small):
    sc, robot, plan = small
    seen = []

    class Spy(MinimumDuration):
        name = "spy"

        def evaluate(self, at):
            seen.append(at)
            return super().evaluate(at)

    prob = SipProblem(sc, robot, plan, SipOptions(), families=[Spy(0.0)])
    x0 = prob.pack(plan)
    prob.constraints(x0)
    assert isinstance(seen[-1], FamilyInput) and np.array_equal(seen[-1].x, x0)
    np.testing.assert_array_equal(seen[-1].plan.durations, plan.durations)
