"""The audit's issue-17 families: ``contact_velocity`` (rate of every fixed and constant contact component, against
finite differences of the placements) and ``force_jump`` (planned force jumps at phase boundaries); a planted
sliding contact and a planted force jump are caught; contact_velocity gates, force_jump gates except with the
paper's ``sip.load_transfer: free`` (audit.default_gating)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest
from scipy.interpolate import BSpline

from pipeline import GRAVITY
from pipeline.audit.checks import FAMILIES, GATING, audit_plan
from pipeline.trajectory.bspline import SplineLayout, interpolate_waypoints
from pipeline.trajectory.plan import Plan
from pipeline.audit.reports import audit_markdown, audit_report
from pipeline.scenario.schema import Phase, load_scenario
from tests.test_audit import RATE, STAND_YAML, arm_plan, random_plan


@pytest.fixture(scope="module")
def robot():
    from pipeline.model.robot import load_robot

    return load_robot("hrp2")


@pytest.fixture(scope="module")
def stand(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenarios") / "stand.yaml"
    path.write_text(STAND_YAML)
    sc = load_scenario(str(path))        # the paper's beta per phase: the planted beta jumps below
    return dataclasses.replace(sc, sip=dataclasses.replace(sc.sip, load_transfer="free"))


def _weight(robot):
    return float(sum(i.mass for i in robot.model.inertias)) * GRAVITY


def _rates(res, family="contact_velocity"):
    """|rate| of every named component from its margin 1 - |rate| / limit: name -> (n,) (NaN where inactive)."""
    lin, ang = res.details["contact_velocity"]["limit"].values()
    s = res.series[family]
    return {nm: (1.0 - s.margin[:, j]) * (lin if nm.split(".")[1] in ("x", "y", "z") else ang)
            for j, nm in enumerate(s.names)}


def two_phase(stand, second):
    """``stand`` with two 0.5 s phases: both feet, then the contacts ``second``."""
    phases = (Phase(index=0, contacts=("LF0", "RF0"), duration=0.5), Phase(index=1, contacts=second, duration=0.5))
    return dataclasses.replace(stand, phases=phases)


def two_phase_plan(robot, scenario, beta):
    """Half-sitting, arms swinging slightly over two 0.5 s phases; ``beta`` per phase, (nc, 2)."""
    layout = SplineLayout([0.5, 0.5], scenario.sip.intervals_per_phase)
    q0 = robot.half_sitting()
    Q = np.array([q0, q0, q0])
    Q[1, robot.q_index[robot.joint_index("RARM_JOINT0")]] -= 0.2
    Q[2, robot.q_index[robot.joint_index("RARM_JOINT0")]] -= 0.4
    names = tuple(robot.model.names[j] for j in range(1, robot.model.njoints))
    return Plan(scenario=scenario.name, robot="hrp2", durations=np.array([0.5, 0.5]),
                intervals_per_phase=scenario.sip.intervals_per_phase, ctrl=interpolate_waypoints(layout, Q),
                dof_names=names, beta=[np.asarray(b, dtype=float) for b in beta])


# ---------------------------------------------------------------------------------------------- contact velocity
def test_contact_rates_agree_with_finite_differences_of_the_placements(robot, stand):
    """Random motion of every DoF (the feet move in all six components): the audit's rates (Pinocchio J v, Jlog3)
    equal central finite differences of R_t^T (p - p_t) and log3(R_t^T R) from the placements, to 1e-6 of the
    rate scale."""
    plan = random_plan(robot, stand, amplitude=0.05, seed=3)
    res = audit_plan(plan, stand, robot, rate=RATE)
    rates = _rates(res)
    assert set(rates) == {f"{c}.{k}" for c in ("LF0", "RF0") for k in ("x", "y", "z", "roll", "pitch", "yaw")}
    spline = BSpline(plan.layout().knots, plan.ctrl, 3, extrapolate=True)
    model, data = robot.model, robot.model.createData()
    h = 1e-6
    rows = np.arange(5, res.samples.t.size - 5, 17)                  # inside (0, T): the FD stencil fits
    for name in ("LF0", "RF0"):
        c = stand.contacts[name]
        fid = robot.frame_id(c.surface)
        Rt, pt = c.target.rotation(), c.target.translation()

        def e(t):
            pin.framesForwardKinematics(model, data, spline(t))
            M = data.oMf[fid]
            return np.concatenate(((M.translation - pt) @ Rt, pin.log3(Rt.T @ M.rotation)))

        for s in rows:
            t = res.samples.t[s]
            fd = (e(t + h) - e(t - h)) / (2 * h)
            got = np.array([rates[f"{name}.{k}"][s] for k in ("x", "y", "z", "roll", "pitch", "yaw")])
            assert got == pytest.approx(np.abs(fd), abs=1e-6 * max(1.0, np.abs(fd).max()))
    assert np.nanmax(np.concatenate(list(rates.values()))) > 0.01      # the check is not on a still plan


def test_still_feet_pass_and_a_planted_slide_is_caught(robot, stand):
    """Feet still: contact_velocity passes. A 0.9 mm slide of the base over 1 s (feet dragged along) against a
    0.5 mm/s limit (the audit allows twice the limit, the planner's approximation error): the position family
    passes (within its 1 mm tolerance) but contact_velocity fails on the x rate, and its worst rate is the base's x
    speed, per contact with time and place; it gates (the audit fails) unless told not to."""
    still = audit_plan(arm_plan(robot, stand), stand, robot, rate=RATE)
    assert still.families["contact_velocity"].passed
    assert max(still.details["contact_velocity"]["contacts"]["LF0"]["linear"]["worst_m_s"],
               still.details["contact_velocity"]["contacts"]["RF0"]["linear"]["worst_m_s"]) < 1e-6

    slow = dataclasses.replace(stand, contact_velocity_limit=(5e-4, 1e-3))
    plan = arm_plan(robot, slow, base_shift=(0.0, 0.0009))
    res = audit_plan(plan, slow, robot, rate=RATE)
    assert res.families["contact_position"].passed
    f = res.families["contact_velocity"]
    assert not f.passed and f.worst_constraint in ("LF0.x", "RF0.x") and f.time_in_violation_s > 0.1
    vx = np.abs(res.samples.v[:, 0])                                  # ZYX root: v[0] = base x velocity, world
    assert 1e-3 < vx.max() < 5e-3
    assert f.worst_margin == pytest.approx(1.0 - vx.max() / 5e-4, rel=1e-6) and f.worst_margin < -1.0
    d = res.details["contact_velocity"]["contacts"][f.worst_constraint.split(".")[0]]["linear"]
    assert d["worst_m_s"] == pytest.approx(vx.max(), abs=1e-7) and d["component"] == "x" and not d["pass"]
    assert d["t"] == pytest.approx(res.samples.t[np.argmax(vx)]) and len(d["surface_xyz"]) == 3
    assert not res.passed and list(res.failing()) == ["contact_velocity"]
    ungated = audit_plan(plan, slow, robot, rate=RATE, gating=dict(GATING, contact_velocity=False))
    assert ungated.passed and "contact_velocity" in ungated.failing_non_gating()


def test_the_limit_is_the_scenario_setting(robot, stand):
    """A 1 cm/s limit lets the 0.9 mm slide pass: the bound is contact_velocity_limit, read from the scenario."""
    sc = dataclasses.replace(stand, contact_velocity_limit=(1e-2, 1e-3))
    res = audit_plan(arm_plan(robot, sc, base_shift=(0.0, 0.0009)), sc, robot, rate=RATE)
    assert res.families["contact_velocity"].passed
    assert res.details["contact_velocity"]["limit"] == {"linear_m_s": 1e-2, "angular_rad_s": 1e-3}


def test_scenario_field_defaults_and_is_validated(stand, tmp_path):
    """contact_velocity_limit is optional (default 1 mm/s, 1 mrad/s); a bad value is one error naming the field."""
    from pipeline.errors import ScenarioError

    assert stand.contact_velocity_limit == (1e-3, 1e-3)
    good = tmp_path / "good.yaml"
    good.write_text(STAND_YAML + "contact_velocity_limit: [0.002, 0.003]\n")
    assert load_scenario(str(good)).contact_velocity_limit == (0.002, 0.003)
    assert load_scenario("sit_on_chair").contact_velocity_limit == (1e-3, 1e-3)
    for value in ("[0.0, 0.001]", "[0.001]", "fast"):
        bad = tmp_path / "bad.yaml"
        bad.write_text(STAND_YAML + f"contact_velocity_limit: {value}\n")
        with pytest.raises(ScenarioError, match="contact_velocity_limit"):
            load_scenario(str(bad))


# ---------------------------------------------------------------------------------------------------- force jump
def test_continuous_load_passes_and_a_planted_beta_jump_is_caught(robot, stand):
    """Two phases on both feet: with beta continuous at the boundary the planned forces are continuous (jump ~ 0);
    a beta jump 1 -> 4 of the left foot moves load between the feet at the boundary and is caught, at the
    boundary, with no time in violation (a jump is instantaneous)."""
    sc = two_phase(stand, ("LF0", "RF0"))
    ok = audit_plan(two_phase_plan(robot, sc, [np.ones((2, 2)), np.ones((2, 2))]), sc, robot, rate=RATE)
    f = ok.families["force_jump"]
    assert f.passed and f.n_constraints == 2 and f.worst_margin > 0.05 * _weight(robot) - 1e-6
    assert ok.details["force_jump"]["contacts"]["LF0"]["jump_N"] < 1e-6

    bad = audit_plan(two_phase_plan(robot, sc, [np.ones((2, 2)), [[4.0, 4.0], [1.0, 1.0]]]), sc, robot, rate=RATE)
    f = bad.families["force_jump"]
    assert not f.passed and f.t_worst == pytest.approx(0.5) and f.phase_worst == 1
    assert f.time_in_violation_s == 0.0
    d = bad.details["force_jump"]["contacts"]
    assert d["LF0"]["kind"] == "held" and d["LF0"]["boundary"] == 1
    assert d["LF0"]["normal_after_N"] < d["LF0"]["normal_before_N"] - 0.05 * _weight(robot)
    assert f.worst_margin == pytest.approx(0.05 * _weight(robot) - max(d["LF0"]["jump_N"], d["RF0"]["jump_N"]),
                                           abs=1e-3)                  # details are rounded to 1 mN
    assert bad.passed and "force_jump" in bad.failing_non_gating()


def test_force_jump_gates_with_continuous_load_transfer(robot, stand):
    """With ``sip.load_transfer: continuous`` (weights gamma) force_jump gates: the right foot's weight ramped to 0
    at its release passes (no jump at the boundary), the same foot released with its weight fails the audit."""
    sc = dataclasses.replace(two_phase(stand, ("LF0",)), sip=dataclasses.replace(stand.sip, load_transfer="continuous"))
    ramp = audit_plan(two_phase_plan(robot, sc, [[[1.0, 1.0], [1.0, 0.0]], [[1.0, 1.0]]]), sc, robot, rate=RATE)
    assert ramp.gating["force_jump"] and ramp.families["force_jump"].passed
    assert ramp.details["force_jump"]["contacts"]["RF0"]["jump_N"] < 1e-6
    step = audit_plan(two_phase_plan(robot, sc, [np.ones((2, 2)), [[1.0, 1.0]]]), sc, robot, rate=RATE)
    assert not step.families["force_jump"].passed and "force_jump" in step.failing()


def test_a_foot_released_under_load_is_a_jump_of_its_whole_load(robot, stand):
    """The right foot released at the boundary while carrying about half the weight: its jump is that load
    (released, normal 0 after), the left foot's jump the load it takes over; both about 50 % of m g."""
    sc = two_phase(stand, ("LF0",))
    res = audit_plan(two_phase_plan(robot, sc, [np.ones((2, 2)), np.ones((1, 2))]), sc, robot, rate=RATE)
    d = res.details["force_jump"]["contacts"]
    assert d["RF0"]["kind"] == "released" and d["RF0"]["normal_after_N"] == 0.0
    assert d["RF0"]["jump_N"] == pytest.approx(np.hypot(d["RF0"]["normal_before_N"], 0.0), rel=0.05)
    assert 0.35 < d["RF0"]["jump_fraction_of_weight"] < 0.65 and not d["RF0"]["pass"]
    assert d["LF0"]["normal_after_N"] - d["LF0"]["normal_before_N"] == pytest.approx(d["RF0"]["normal_before_N"],
                                                                                     rel=0.05)


def test_reports_carry_the_new_families_and_say_they_do_not_gate(robot, stand):
    """audit.json has both families with their gating flag and per-contact details; audit.md says which families do
    not gate and lists the per-contact rates and jumps."""
    sc = two_phase(stand, ("LF0",))
    res = audit_plan(two_phase_plan(robot, sc, [np.ones((2, 2)), np.ones((1, 2))]), sc, robot, rate=RATE)
    report = json.loads(json.dumps(audit_report(res, plan_kind="sip", plan_path="plan.npz", plan_hash="0")))
    assert list(report["families"]) == list(FAMILIES)
    assert report["families"]["force_jump"]["gating"] is False and report["families"]["torque"]["gating"] is True
    assert "force_jump" in report["failing_non_gating"] and "force_jump" not in report["failing_families"]
    assert report["families"]["force_jump"]["details"]["contacts"]["RF0"]["kind"] == "released"
    assert "LF0" in report["families"]["contact_velocity"]["details"]["contacts"]
    md = audit_markdown(report)
    assert "Not gating" in md and "**FAIL** (not gating)" in md
    assert "Largest planned force jump per contact" in md and "Contact velocity per contact" in md
