"""The audit: a clean plan passes, planted violations between grid points are caught, the evaluation agrees
with the optimizer's kernel, the prefilter with exact distances, and `mcsip audit` writes its reports and
exits non-zero on a failing plan."""

from __future__ import annotations

import dataclasses
import json
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from pipeline.audit.checks import FAMILIES, DistanceBounds, audit_plan, dense_samples, required_margins
from pipeline.trajectory.bspline import SplineLayout, interpolate_waypoints
from pipeline.trajectory.plan import Plan
from pipeline.audit.reports import audit_report, junit_xml
from pipeline.model.robot import load_robot
from pipeline.scenario.schema import EnvironmentBody, Pose, load_scenario

STAND_YAML = """\
name: stand
description: HRP-2 stands on both feet and moves its arms (audit tests).
robot: hrp2
environment:
  floor:
    shape: box
    size: [4.0, 4.0, 0.1]
    pose: {xyz: [0.0, 0.0, -0.05], rpy: [0.0, 0.0, 0.0]}
    friction: 0.7
contacts:
  LF0:
    surface: l_sole
    env: floor
    target: {xyz: [0.0245, 0.105, 0.0], rpy: [0.0, 0.0, 0.0]}
  RF0:
    surface: r_sole
    env: floor
    target: {xyz: [0.0245, -0.105, 0.0], rpy: [0.0, 0.0, 0.0]}
phases:
  - {contacts: [LF0, RF0], duration: 1.0}
initial_posture: half_sitting
collision:
  margin: 0.01
  pairs:
    robot_environment:
      - [r_foot, floor]
      - [r_hand, floor]
    self:
      - [r_foot, l_foot]
      - [r_hand, r_thigh]
      - [l_hand, l_thigh]
sip:
  intervals_per_phase: 3
duration_bounds: [0.3, 3.0]
"""

RATE = 300.0  # [Hz] puts the knots (every 1/3 s here) on the grid, fast


@pytest.fixture(scope="module")
def robot():
    return load_robot("hrp2")


@pytest.fixture(scope="module")
def stand_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenarios") / "stand.yaml"
    path.write_text(STAND_YAML)
    return path


@pytest.fixture(scope="module")
def stand(stand_path):
    return load_scenario(str(stand_path))


def _dof_names(robot):
    return tuple(robot.model.names[j] for j in range(1, robot.model.njoints))


def arm_plan(robot, scenario, *, swing=0.6, base_shift=(0.0, 0.0), duration=1.0):
    """Standing on both feet, rest to rest: the arms swing forward by ``swing`` [rad]; the base moves by
    ``base_shift`` [m] (x at the start, x added by the end: a nonzero end shift drags the feet)."""
    layout = SplineLayout([duration], scenario.sip.intervals_per_phase)
    q0 = robot.half_sitting()
    q0[0] += base_shift[0]
    q1 = q0.copy()
    q1[0] += base_shift[1]
    for joint, dq in (("RARM_JOINT0", -swing), ("LARM_JOINT0", -0.5 * swing), ("RARM_JOINT1", -0.3 * swing)):
        q1[robot.q_index[robot.joint_index(joint)]] += dq
    return Plan(scenario=scenario.name, robot="hrp2", durations=np.array([duration]),
                intervals_per_phase=scenario.sip.intervals_per_phase,
                ctrl=interpolate_waypoints(layout, np.array([q0, q1])), dof_names=_dof_names(robot),
                beta=[np.ones((2, 2))])


def random_plan(robot, scenario, *, amplitude=0.05, seed=0):
    """Half-sitting plus smooth random deviations of every DoF at the phase boundaries, random beta."""
    rng = np.random.default_rng(seed)
    K = scenario.num_phases
    durations = np.ones(K)
    layout = SplineLayout(durations, scenario.sip.intervals_per_phase)
    Q = robot.half_sitting() + amplitude * rng.uniform(-1, 1, (K + 1, robot.nv))
    beta = [rng.uniform(0.5, 2.0, (len(p.contacts), 2)) for p in scenario.phases]
    return Plan(scenario=scenario.name, robot="hrp2", durations=durations,
                intervals_per_phase=scenario.sip.intervals_per_phase, ctrl=interpolate_waypoints(layout, Q),
                dof_names=_dof_names(robot), beta=beta)


def _knot_rows(result, plan):
    knots = np.concatenate((plan.layout().interval_start, [plan.layout().total_time]))
    return np.any(np.abs(result.samples.t[:, None] - knots[None]) < 1e-9, axis=1)


# ------------------------------------------------------------------------------------------------ verdicts
def test_clean_plan_passes(robot, stand):
    """Standing still with swinging arms: every family passes, feet exactly on their targets."""
    res = audit_plan(arm_plan(robot, stand), stand, robot, rate=RATE)
    assert res.passed, {k: f.worst_margin for k, f in res.failing().items()}
    assert set(res.families) == set(FAMILIES)
    assert res.families["contact_position"].worst_margin > -2e-5      # half-sitting soles vs targets: 1e-5 m
    assert res.families["collision"].worst_margin > 0
    assert res.diagnostics["base_wrench_residual"] < 1e-8


def test_knee_torque_above_its_limit_only_between_grid_points_is_caught(robot, stand):
    """With the knee limit set between its peak at the knots and its peak between them, the audit fails the
    torque family on that knee, in a violation stretch that contains no knot."""
    plan = arm_plan(robot, stand, swing=1.0)
    res = audit_plan(plan, stand, robot, rate=RATE)
    j = robot.joint_index("LLEG_JOINT3")
    tau = np.abs(res.torque[:, j])
    knots = _knot_rows(res, plan)
    on_knots, dense = tau[knots].max(), tau.max()
    assert dense > 1.005 * on_knots                   # the peak is between the knots (t = 0.28 s)
    weak = dataclasses.replace(robot, torque_limit=robot.torque_limit.copy())
    weak.torque_limit[j] = 0.5 * (on_knots + dense)
    bad = audit_plan(plan, stand, weak, rate=RATE)
    assert np.all(bad.series["torque"].margin[knots, j] > 0)      # a check at the knots would pass
    f = bad.families["torque"]
    assert not f.passed and f.worst_constraint == "LLEG_JOINT3"
    assert f.worst_margin == pytest.approx(1.0 - dense / weak.torque_limit[j], rel=1e-12)
    stretches = [v for v in bad.violations if v.family == "torque"]
    assert stretches and not any(v.on_grid for v in stretches)
    assert all(v.grid_gap_s > 0 for v in stretches)
    assert bad.failing().keys() == {"torque"}


def test_collision_between_samples_is_caught(robot, stand):
    """A small box where the swinging hand is at t = 0.5 s (mid-interval): the hand-box distance is above the
    margin at the knots, and the audit reports the penetration between them, prefilter or not."""
    plan = arm_plan(robot, stand)
    q = plan.sample(np.array([0.5]), 0)[0, 0]
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    cap = next(c for c in robot.spec.capsules if c.body == "r_hand")
    centre = data.oMf[robot.model.getFrameId(cap.link)].act(0.5 * (np.array(cap.p_from) + np.array(cap.p_to)))
    env = dict(stand.environment, post=EnvironmentBody(name="post", shape="box", size=(0.02, 0.02, 0.02),
                                                       pose=Pose(xyz=tuple(centre))))
    col = dataclasses.replace(stand.collision,
                              robot_environment=stand.collision.robot_environment + (("r_hand", "post"),))
    sc = dataclasses.replace(stand, environment=env, collision=col)
    res = audit_plan(plan, sc, robot, rate=RATE)
    f = res.families["collision"]
    assert not f.passed and f.worst_constraint == "collision/r_hand-post" and f.exact
    assert f.worst_margin < -0.05 and f.t_worst == pytest.approx(0.5)
    p = res.pair_names.index("collision/r_hand-post")
    ref = audit_plan(plan, sc, robot, rate=RATE, exact_distances=True)
    knots = _knot_rows(ref, plan)
    assert np.all(ref.distance[knots, p] > sc.collision.margin)     # invisible at the knots
    assert not any(v.on_grid for v in res.violations if v.family == "collision")
    assert ref.families["collision"]._replace(constraints=()) == f._replace(constraints=())


def test_drifting_foot_is_caught(robot, stand):
    """The base slides 5 mm forward with rigid legs: both feet drift 5 mm, the contact family fails by that."""
    res = audit_plan(arm_plan(robot, stand, base_shift=(0.0, 0.005)), stand, robot, rate=RATE)
    f = res.families["contact_position"]
    assert not f.passed and f.worst_constraint in ("LF0.x", "RF0.x")
    assert f.worst_margin == pytest.approx(-0.005, abs=2e-5)
    assert f.t_worst == pytest.approx(1.0)
    assert res.families["contact_orientation"].passed


def test_constant_components_are_checked_against_the_contact_start(robot, stand):
    """With x constant (kappa = 0), a foot 2 cm off its target x passes if it stays there, and fails by the
    drift (not the offset) if it slides 5 mm."""
    contacts = {n: dataclasses.replace(c, fixed=("y", "z", "roll", "pitch", "yaw"), constant=("x",))
                for n, c in stand.contacts.items()}
    sc = dataclasses.replace(stand, contacts=contacts)
    still = audit_plan(arm_plan(robot, sc, base_shift=(0.02, 0.0)), sc, robot, rate=RATE)
    assert still.families["contact_position"].passed
    assert still.families["contact_position"].worst_margin > -1e-9
    fixed = audit_plan(arm_plan(robot, stand, base_shift=(0.02, 0.0)), stand, robot, rate=RATE)
    assert fixed.families["contact_position"].worst_margin == pytest.approx(-0.02, abs=2e-5)
    slid = audit_plan(arm_plan(robot, sc, base_shift=(0.02, 0.005)), sc, robot, rate=RATE)
    assert slid.families["contact_position"].worst_margin == pytest.approx(-0.005, abs=1e-9)


def test_friction_violation_is_caught(robot, stand):
    """On a nearly frictionless floor the arm swing needs more tangential force than the cone allows."""
    contacts = {n: dataclasses.replace(c, friction=0.002) for n, c in stand.contacts.items()}
    sc = dataclasses.replace(stand, contacts=contacts)
    res = audit_plan(arm_plan(robot, sc), sc, robot, rate=RATE)
    f = res.families["friction"]
    assert not f.passed and f.worst_constraint.endswith(".cone") and f.time_in_violation_s > 0
    assert all(c.worst_margin > 0 for c in f.constraints if c.name.endswith(".normal"))
    assert res.failing().keys() == {"friction"}


# ------------------------------------------------------------------------------------------ the evaluation
def test_torques_and_forces_agree_with_the_optimizer_kernel(robot):
    """The audit's Appendix A forces (centroidal wrench) and RNEA torques equal the kernel's to 1e-8."""
    from pipeline.trajectory.plan import phase_kernels

    sc = load_scenario("shift_weight")
    plan = random_plan(robot, sc)
    res = audit_plan(plan, sc, robot, rate=30.0)
    S = res.samples
    for k, kernel in enumerate(phase_kernels(sc, robot)):
        sel = np.flatnonzero(S.phase == k)
        ev = kernel.evaluate(S.q[sel], S.v[sel], S.a[sel], plan.beta_at(k, S.tau[sel]))
        cols = [res.point_names.index(n) for n in kernel.contacts.point_names()]
        assert np.allclose(res.torque[sel], ev.torque.value, rtol=0, atol=1e-8 * np.abs(ev.torque.value).max())
        assert np.allclose(res.forces[sel][:, cols], ev.forces, rtol=0, atol=1e-8 * np.abs(ev.forces).max())
        others = np.setdiff1d(np.arange(len(res.point_names)), cols)
        assert not res.force_active[np.ix_(sel, others)].any()


def test_dense_samples_cover_both_sides_of_every_boundary(robot):
    """Samples at i / rate, plus each phase boundary once per adjacent phase; weights sum to the duration;
    q, v, a equal the plan's own spline evaluation."""
    sc = load_scenario("shift_weight")
    plan = random_plan(robot, sc)
    S = dense_samples(plan, 7.0)                       # 1 s phases: boundaries off the grid
    assert S.weight.sum() == pytest.approx(plan.phase_start[-1], rel=1e-12)
    for k, tb in enumerate(plan.phase_start):
        phases = set(S.phase[np.abs(S.t - tb) < 1e-12])
        assert phases == {p for p in (k - 1, k) if 0 <= p < plan.num_phases}
    q, v, a = plan.sample(S.t, 2)
    assert np.allclose(S.q, q, atol=1e-12) and np.allclose(S.v, v, atol=1e-10) and np.allclose(S.a, a, atol=1e-8)


def test_swing_foot_floor_pair_needs_no_margin_near_lift_off_and_touch_down(robot):
    """r_foot-floor in shift_weight: unchecked while standing on it, margin 0 within one interval of the
    boundaries of the swing phase, the scenario margin in between."""
    sc = load_scenario("shift_weight")
    plan = random_plan(robot, sc)
    S = dense_samples(plan, 30.0)
    req = required_margins(sc, S, plan.phase_start, plan.durations, plan.intervals_per_phase,
                           tuple(sc.collision.robot_environment) + tuple(sc.collision.self_pairs))
    p = 0                                              # [r_foot, floor]
    h = plan.durations[1] / plan.intervals_per_phase
    swing = S.phase == 1
    assert np.all(np.isnan(req[~swing, p]))
    near = swing & ((S.t <= plan.phase_start[1] + h) | (S.t >= plan.phase_start[2] - h))
    assert np.all(req[near, p] == 0.0) and np.all(req[swing & ~near, p] == sc.collision.margin)
    assert np.all(req[:, 1:] == sc.collision.margin)   # self pairs: always


def test_a_pairs_own_margin_is_its_required_margin(robot):
    """With [r_foot, floor, 0.03] the swing foot must keep 0.03 m between its lift-off and touch-down
    windows (still 0 within them), the self pairs collision.margin."""
    plain = load_scenario("shift_weight")
    col = dataclasses.replace(plain.collision, pair_margins=((("r_foot", "floor"), 0.03),))
    sc = dataclasses.replace(plain, collision=col)
    plan = random_plan(robot, sc)
    S = dense_samples(plan, 30.0)
    req = required_margins(sc, S, plan.phase_start, plan.durations, plan.intervals_per_phase,
                           tuple(sc.collision.robot_environment) + tuple(sc.collision.self_pairs))
    h = plan.durations[1] / plan.intervals_per_phase
    swing = S.phase == 1
    near = swing & ((S.t <= plan.phase_start[1] + h) | (S.t >= plan.phase_start[2] - h))
    assert (swing & ~near).any() and np.all(req[swing & ~near, 0] == 0.03) and np.all(req[near, 0] == 0.0)
    assert sc.collision.margin == 0.01 and np.all(req[:, 1:] == 0.01)


def test_plan_violating_only_a_pairs_larger_margin_fails_on_that_pair(robot, stand):
    """The clean arm swing keeps every pair beyond collision.margin; giving its closest pair a margin 5 mm above
    that pair's closest approach fails the collision family there, by 5 mm, and nothing else; 5 mm below passes."""
    plan = arm_plan(robot, stand)
    clean = audit_plan(plan, stand, robot, rate=RATE, exact_distances=True)
    assert clean.passed
    closest = np.array([np.nanmin(d) if np.isfinite(d).any() else np.inf for d in clean.distance.T])   # [m]
    p = int(np.nanargmin(closest))
    name = clean.pair_names[p]
    pair = (stand.collision.robot_environment + stand.collision.self_pairs)[p]
    assert closest[p] > stand.collision.margin + 0.005

    def with_margin(value):
        col = dataclasses.replace(stand.collision, pair_margins=((pair, float(value)),))
        return dataclasses.replace(stand, collision=col)

    tight = with_margin(closest[p] + 0.005)
    res = audit_plan(plan, tight, robot, rate=RATE)
    f = res.families["collision"]
    assert not f.passed and f.worst_constraint == name
    assert f.worst_margin == pytest.approx(-0.005, abs=1e-6)
    assert [c.name for c in f.constraints if c.worst_margin is not None and c.worst_margin < 0] == [name]
    assert res.failing().keys() == {"collision"}
    assert np.nanmax(res.required_margin[:, p]) == pytest.approx(closest[p] + 0.005)
    assert audit_plan(plan, with_margin(closest[p] - 0.005), robot, rate=RATE).passed


def test_joint_bounds_tighten_the_joint_position_family(robot, stand):
    """The arm swing takes RARM_JOINT0 0.6 rad below half-sitting, within the robot's limits (the clean plan
    passes); a scenario bound 0.5 rad below half-sitting fails joint_position on that joint by 0.1 rad."""
    plan = arm_plan(robot, stand)
    j = robot.joint_index("RARM_JOINT0")
    start = robot.half_sitting()[robot.q_index[j]]
    sc = dataclasses.replace(stand, joint_bounds={"RARM_JOINT0": (start - 0.5, float(robot.upper[j]))})
    res = audit_plan(plan, sc, robot, rate=RATE)
    f = res.families["joint_position"]
    assert not f.passed and f.worst_constraint == "RARM_JOINT0"
    assert f.worst_margin == pytest.approx(-0.1, abs=1e-9)
    assert res.failing().keys() == {"joint_position"}
    assert audit_plan(plan, stand, robot, rate=RATE).families["joint_position"].passed


def test_distance_prefilter_is_conservative_and_changes_no_result(robot):
    """sit_on_chair, a random plan: every lower bound is below fcl's distance where the bodies are apart, the
    skipped entries are farther than margin + slack, and the prefilter gives the exact audit's verdicts, times
    in violation and (where flagged exact) worst margins."""
    sc = load_scenario("sit_on_chair")
    plan = random_plan(robot, sc, amplitude=0.05, seed=1)
    fast = audit_plan(plan, sc, robot, rate=10.0)
    ref = audit_plan(plan, sc, robot, rate=10.0, exact_distances=True)
    checked = ~np.isnan(ref.required_margin)
    d = ref.distance
    apart = checked & (d > 0)
    assert np.all(fast.distance[apart] <= d[apart] + 1e-12)
    skipped = checked & ~fast.distance_exact
    assert skipped.any() and np.all(d[skipped] > ref.required_margin[skipped] + 0.02)
    same = checked & fast.distance_exact
    assert np.array_equal(fast.distance[same], d[same])
    a, b = fast.families["collision"], ref.families["collision"]
    assert (a.passed, a.time_in_violation_s, a.n_violated) == (b.passed, b.time_in_violation_s, b.n_violated)
    for ca, cb in zip(a.constraints, b.constraints):
        assert ca.time_in_violation_s == cb.time_in_violation_s
        if ca.exact:
            assert (ca.worst_margin, ca.t_worst) == (cb.worst_margin, cb.t_worst)
        else:
            assert 0.02 <= ca.worst_margin <= cb.worst_margin


def test_distance_bounds_are_below_fcl_at_random_configurations(robot):
    """Lower bounds of all 72 sit_on_chair pairs at 30 random configurations never exceed python-fcl's."""
    from pipeline.collision.fcl_distance import FclDistance

    sc = load_scenario("sit_on_chair")
    fd = FclDistance(robot.spec, sc)
    bounds = DistanceBounds(robot.spec, sc, fd.link_names)
    rng = np.random.default_rng(3)
    data = robot.model.createData()
    H, D = [], []
    for _ in range(30):
        q = robot.half_sitting()
        q[robot.q_index] = rng.uniform(robot.lower, robot.upper)
        q[:3] += rng.uniform(-0.4, 0.4, 3)
        pin.framesForwardKinematics(robot.model, data, q)
        H.append(fd.placements_from_pinocchio(robot.model, data))
        D.append(fd.distances(H[-1]))
    lb, D = bounds.lower_bounds(np.array(H)), np.array(D)
    assert np.all(lb[D > 0] <= D[D > 0] + 1e-12)
    assert np.median(D - lb) < 0.05                     # and useful


def test_distance_bounds_on_a_ball_are_below_fcl_and_within_half_a_piece(robot):
    """Against a sphere body (tests/scenarios/shift_weight_ball.yaml) the prefilter's bounds never exceed python-fcl's
    distances and, the point-sphere distance being exact, fall short of them by at most half a capsule piece."""
    from pathlib import Path

    from pipeline.collision.fcl_distance import FclDistance

    sc = load_scenario(Path(__file__).resolve().parent / "scenarios" / "shift_weight_ball.yaml")
    fd = FclDistance(robot.spec, sc)
    bounds = DistanceBounds(robot.spec, sc, fd.link_names)
    cols = [k for k, (a, b) in enumerate(bounds.pairs) if b == "ball"]
    half_piece = max(0.5 * c.length / bounds.pieces for c in robot.spec.capsules
                     if c.body in {bounds.pairs[k][0] for k in cols})
    rng = np.random.default_rng(4)
    data = robot.model.createData()
    H, D = [], []
    for _ in range(30):
        q = robot.half_sitting()
        q[robot.q_index] = np.clip(q[robot.q_index] + rng.uniform(-0.6, 0.6, robot.q_index.size), robot.lower,
                                   robot.upper)
        q[0], q[1], q[2] = rng.uniform(0.0, 0.45), rng.uniform(-0.15, 0.25), q[2] - rng.uniform(0.0, 0.45)
        pin.framesForwardKinematics(robot.model, data, q)
        H.append(fd.placements_from_pinocchio(robot.model, data))
        D.append(fd.distances(H[-1]))
    lb, D = bounds.lower_bounds(np.array(H))[:, cols], np.array(D)[:, cols]
    apart = D > 0
    assert apart.sum() >= 30 and (~apart).sum() >= 5
    assert np.all(lb[apart] <= D[apart] + 1e-12)
    assert np.all(D[apart] - lb[apart] <= half_piece + 1e-12), (D - lb)[apart].max()


# ------------------------------------------------------------------------------------------------ reports
def test_junit_has_one_testcase_per_family_and_failures_carry_the_worst_margin(robot, stand):
    """junit.xml parses, has one test case per family, and each failing family's failure message and property give its
    worst margin; a failing non-gating family (the sliding feet fail contact_velocity) is a skipped case."""
    res = audit_plan(arm_plan(robot, stand, base_shift=(0.0, 0.005)), stand, robot, rate=RATE)
    report = audit_report(res, plan_kind="sip", plan_path="plan.npz", plan_hash="0")
    root = ET.fromstring(junit_xml(report).split("\n", 1)[1])
    cases = root.findall("./testsuite/testcase")
    assert [c.get("name") for c in cases] == list(FAMILIES)
    assert root.find("testsuite").get("failures") == str(len(report["failing_families"])) != "0"
    for case in cases:
        fam = report["families"][case.get("name")]
        fail = case.find("failure")
        skip = case.find("skipped")
        assert (fail is None) == (fam["pass"] or not fam["gating"])
        assert (skip is None) == (fam["pass"] or fam["gating"])
        if skip is not None:
            assert f"{fam['worst_margin']:.6g}" in skip.get("message")
        prop = {p.get("name"): p.get("value") for p in case.iter("property")}
        if fam["worst_margin"] is None:             # a family with no constraint here (no region contact)
            assert prop["worst_margin"] == "" and fam["pass"]
            continue
        assert float(prop["worst_margin"]) == fam["worst_margin"]
        if fail is not None:
            assert f"{fam['worst_margin']:.6g}" in fail.get("message") and fam["worst_constraint"] in fail.text


def _runs(tmp_path, plans: dict):
    runs = tmp_path / "runs"
    for stage, plan in plans.items():
        plan.save(runs / "stand" / stage / "plan.npz")
    return runs


def test_cli_audit_of_a_failing_plan_exits_4_with_one_line_and_writes_every_report(tmp_path, capsys, robot, stand,
                                                                                   stand_path):
    """`mcsip audit` on a drifting plan (a 5 mm slide of the feet: too far and too fast): exit code 4, one stderr
    line naming the families, and audit.json, audit.md, junit.xml and the five plots all written."""
    from pipeline.cli import main

    runs = _runs(tmp_path, {"optimize": arm_plan(robot, stand, base_shift=(0.0, 0.005))})
    code = main(["audit", str(stand_path), "--runs-dir", str(runs), "--rate", "50"])
    err = capsys.readouterr().err.strip()
    assert code == 4
    assert len(err.splitlines()) == 1 and err.startswith("mcsip audit: error:") and "contact_position" in err
    out = runs / "stand" / "audit"
    report = json.loads((out / "audit.json").read_text())
    assert report["pass"] is False and report["failing_families"] == ["contact_position", "contact_velocity"]
    for fam in FAMILIES:
        assert {"worst_margin", "t_worst", "phase_worst", "time_in_violation_s"} <= report["families"][fam].keys()
    assert "FAIL" in (out / "audit.md").read_text()
    ET.parse(out / "junit.xml")
    for png in ("torques", "friction", "distances", "contact_forces", "knee_torques"):
        assert (out / f"{png}.png").read_bytes()[:4] == b"\x89PNG"
    assert json.loads((out / "manifest.json").read_text())["status"] == "failed"


def test_cli_audit_grid_records_a_failing_baseline_and_exits_0(tmp_path, capsys, robot, stand, stand_path):
    """A passing SIP plan and a grid plan that drifts: `mcsip audit` writes only audit/ (not the baseline's),
    `mcsip audit-grid` writes only audit-grid/, exits 0 with the FAIL verdict recorded in audit.json and its
    manifest's summary (the family, violated at and between grid points); `--plan grid` is no longer an audit
    option."""
    from pipeline.cli import main

    good, bad = arm_plan(robot, stand), arm_plan(robot, stand, base_shift=(0.0, 0.005))
    runs = _runs(tmp_path, {"optimize": good, "optimize-grid": bad})
    assert main(["audit", str(stand_path), "--runs-dir", str(runs), "--rate", "50", "--no-plots"]) == 0
    assert not (runs / "stand" / "audit-grid").exists()
    assert sorted(p.name for p in (runs / "stand" / "audit").iterdir()) == ["audit.json", "audit.md", "junit.xml",
                                                                             "manifest.json"]
    sip_before = {p.name: p.read_bytes() for p in (runs / "stand" / "audit").iterdir()}
    assert main(["audit-grid", str(stand_path), "--runs-dir", str(runs), "--rate", "50", "--no-plots"]) == 0
    assert {p.name: p.read_bytes() for p in (runs / "stand" / "audit").iterdir()} == sip_before
    out = runs / "stand" / "audit-grid"
    grid = json.loads((out / "audit.json").read_text())
    assert grid["pass"] is False and grid["plan"]["kind"] == "grid" and "contact_position" in grid["failing_families"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "ok" and manifest["summary"]["pass"] is False
    assert "contact_position" in manifest["summary"]["failing_families"]
    assert set(manifest["summary"]["between_grid_points"]) | set(manifest["summary"]["at_grid_points"]) >= {
        "contact_position"}
    assert "the grid baseline fails the audit" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["audit", str(stand_path), "--plan", "grid", "--runs-dir", str(runs)])
    assert "invalid choice: 'grid'" in capsys.readouterr().err


def test_cli_audit_grid_without_a_grid_plan_says_what_to_run(tmp_path, capsys, stand_path):
    """No optimize-grid/plan.npz: a one-line error naming the file and `mcsip optimize-grid`."""
    from pipeline.cli import main

    code = main(["audit-grid", str(stand_path), "--runs-dir", str(tmp_path / "runs")])
    err = capsys.readouterr().err
    assert code == 2 and "no grid plan at" in err and "run `mcsip optimize-grid stand` first" in err


def test_cli_audit_without_a_plan_says_what_to_run(tmp_path, capsys, stand_path):
    """No optimize/plan.npz: a one-line error that names the missing file and the command to run."""
    from pipeline.cli import main

    code = main(["audit", str(stand_path), "--runs-dir", str(tmp_path / "runs")])
    err = capsys.readouterr().err
    assert code == 2 and "no sip plan at" in err and "run `mcsip optimize stand` first" in err
