"""Per-pair collision margins (``[a, b, margin]``) and ``joint_bounds`` reach every consumer: the optimizer's
collision and collision_knot rows and control-point bounds (SIP and grid), the import stage's stance postures and
initial guess. The audit's side is in tests/test_audit.py, the parsing in tests/test_scenario.py.

The problems use ``shift_weight`` (3 phases, feet only) edited in memory.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from pipeline import REPO_ROOT


def _scenario(edit):
    from pipeline.scenario.schema import scenario_from_data

    data = yaml.safe_load((REPO_ROOT / "scenarios" / "shift_weight.yaml").read_text())
    edit(data)
    return scenario_from_data(data, where="edited shift_weight")


def _wide_foot(data):
    """r_foot-floor keeps 3 cm, the knees 0.2 rad or more."""
    data["collision"]["pairs"]["robot_environment"] = [["r_foot", "floor", 0.03]]
    data["joint_bounds"] = {"RLEG_JOINT3": [0.2, None], "LLEG_JOINT3": [0.2, None]}


@pytest.fixture(scope="module")
def robot():
    from pipeline.model.robot import load_robot

    return load_robot("hrp2")


@pytest.fixture(scope="module")
def plain_plan(robot):
    from pipeline.initial.guess import initial_plan
    from pipeline.scenario.schema import load_scenario

    return initial_plan(robot, load_scenario("shift_weight"), progress=lambda s: None).plan


@pytest.mark.parametrize("discretization", ["sip", "grid"])
def test_sip_collision_rows_take_each_pairs_margin_and_knees_their_bounds(robot, plain_plan, discretization):
    """With [r_foot, floor, 0.03]: every non-transition collision row of an r_foot-floor end sphere is bounded
    by 0.03 m, its knot rows by 0.03 m + KNOT_CLEARANCE (the grid: 0.03 m), the transition entries keep
    TRANSITION_BOUND and the self pairs collision.margin; the knee control points are bounded below by 0.2 rad,
    the other free joints by the robot's limits."""
    from pipeline.sip.problem import COLLISION_SCALE, KNOT_CLEARANCE, TRANSITION_BOUND, SipOptions, SipProblem

    sc = _scenario(_wide_foot)
    prob = SipProblem(sc, robot, plain_plan, SipOptions(discretization=discretization))
    names = prob.collision.names
    foot = np.array([n.startswith("collision/r_foot-floor#") for n in names])
    assert foot.sum() >= 2 and not foot.all()                          # end spheres of r_foot, and self pairs
    if discretization == "sip":
        rows = prob.g_lb[prob.col_first: prob.col_first + prob.col_interval.size] / COLLISION_SCALE
        on_foot, tr = foot[prob.col_pair], prob.col_transition
        assert (on_foot & ~tr).any() and (on_foot & tr).any() and (~on_foot).any()
        np.testing.assert_allclose(rows[on_foot & ~tr], 0.03)
        np.testing.assert_allclose(rows[tr], TRANSITION_BOUND)
        np.testing.assert_allclose(rows[~on_foot & ~tr], sc.collision.margin)
    clearance = KNOT_CLEARANCE if discretization == "sip" else 0.0
    knots = prob.g_lb[prob.knot_first: prob.knot_first + prob.knot_interval.size] / COLLISION_SCALE
    on_foot = foot[prob.knot_pair]
    assert on_foot.any() and (~on_foot).any()
    np.testing.assert_allclose(knots[on_foot], 0.03 + clearance)
    np.testing.assert_allclose(knots[~on_foot], sc.collision.margin + clearance)

    free = list(prob.vars.free_dofs)
    for j, name in enumerate(robot.joint_names):
        if name in sc.constant_joints:
            continue
        col = prob.vars.ctrl[3:, free.index(robot.v_index[j])]            # after the 3 fixed start points
        lower = 0.2 if name in ("RLEG_JOINT3", "LLEG_JOINT3") else robot.lower[j]
        assert np.all(prob.x_lb[col] == lower) and np.all(prob.x_ub[col] == robot.upper[j]), name


def test_stance_postures_keep_each_pairs_margin_and_the_joint_bounds(robot):
    """The plain shift_weight stances hold the shanks 7 cm apart (the feet's placement nearly sets it) and bend
    the left knee beyond 0.89 rad; with [r_shank, l_shank, 0.072] and LLEG_JOINT3 <= 0.89 rad every stance keeps
    the shanks 7.2 cm apart and that knee 1 degree (LIMIT_MARGIN) inside the bound, and the initial guess keeps its
    samples within the bound."""
    from pipeline.collision.distance import CollisionModel
    from pipeline.initial.guess import initial_plan
    from pipeline.scenario.schema import load_scenario
    from pipeline.initial.stance import LIMIT_MARGIN

    def edit(data):
        data["collision"]["pairs"]["self"][1] = ["r_shank", "l_shank", 0.072]
        data["sip"]["activation_distance"] = 0.1
        data["joint_bounds"] = {"LLEG_JOINT3": [None, 0.89]}

    sc = _scenario(edit)
    shanks = CollisionModel(robot, sc).names.index("collision/r_shank-l_shank")

    def shank_distance(stances):
        model = CollisionModel(robot, sc)
        return min(model.pair_distances(s.q).value[shanks] for s in stances)

    knee = robot.v_index[robot.joint_index("LLEG_JOINT3")]
    plain = initial_plan(robot, load_scenario("shift_weight"), progress=lambda s: None)
    assert shank_distance(plain.stances) < 0.0705                      # the plain stances break both
    assert max(s.q[knee] for s in plain.stances) > 0.89
    guess = initial_plan(robot, sc, progress=lambda s: None)
    assert shank_distance(guess.stances) >= 0.072
    assert max(s.q[knee] for s in guess.stances) <= 0.89 - LIMIT_MARGIN + 1e-8
    plan = guess.plan
    q = plan.sample(np.linspace(0.0, plan.phase_start[-1], 200), 0)[0]
    assert q[:, robot.q_index[robot.joint_index("LLEG_JOINT3")]].max() <= 0.89 + 1e-6
