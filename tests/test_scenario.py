"""Scenario loader: the shipped scenarios load and are coherent, malformed ones give one-line CLI errors."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline import REPO_ROOT
from pipeline.errors import McsipError, ScenarioError
from pipeline.scenario.schema import (
    POSE_COMPONENTS,
    Pose,
    available_scenarios,
    load_scenario,
    rpy_to_rotation,
    scenario_from_data,
)

BAD_DIR = Path(__file__).resolve().parent / "bad_scenarios"
SHIPPED = ("shift_weight", "sit_on_chair")
#: shift_weight with a ball (a `sphere` environment body) on the floor and collision pairs naming it.
BALL = Path(__file__).resolve().parent / "scenarios" / "shift_weight_ball.yaml"


def _raw(name: str) -> dict:
    return yaml.safe_load((REPO_ROOT / "scenarios" / f"{name}.yaml").read_text())


def _run_check(arg: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "pipeline.cli", "check", arg], cwd=REPO_ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


# ---------------------------------------------------------------------------------------------------------------
# Shipped scenarios
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_loads_and_summary_mentions_every_phase(name):
    """Both scenarios load by name; the summary lists each phase with its contacts."""
    sc = load_scenario(name)
    assert sc.name == name and sc.source == REPO_ROOT / "scenarios" / f"{name}.yaml"
    text = sc.summary()
    for p in sc.phases:
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(f"phase {p.index:2d}".strip()))
        assert " ".join(p.contacts) in line
    assert name in available_scenarios()


@pytest.mark.parametrize("name", SHIPPED)
def test_cli_check_prints_summary(name):
    """`mcsip check NAME` exits 0 and prints the summary."""
    res = _run_check(name)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f"scenario {name!r}") and "phase  0" in res.stdout


def test_load_by_path_equals_load_by_name():
    """A path to the file and the bare name give the same scenario."""
    assert load_scenario(REPO_ROOT / "scenarios" / "shift_weight.yaml") == load_scenario("shift_weight")
    assert load_scenario("scenarios/shift_weight.yaml").name == "shift_weight"


def test_shift_weight_accessors():
    """Spans, stances, boundary changes and phase contacts follow the phase list."""
    sc = load_scenario("shift_weight")
    assert sc.num_phases == 3
    assert [c.name for c in sc.phase_contacts(1)] == ["LF0"]
    assert sc.contact_spans() == {"LF0": (0, 2), "RF0": (0, 0), "RF1": (2, 2)}
    assert sc.stances() == (("LF0", "RF0"), ("LF0",), ("LF0",), ("LF0", "RF1"))
    assert sc.boundary_changes(1) == ((), ("RF0",)) and sc.boundary_changes(2) == (("RF1",), ())
    assert sc.contacts["RF0"].target == sc.contacts["RF1"].target  # same place, a new contact name
    assert sc.total_duration() == pytest.approx(1.0)            # only phase 1 has a duration; TOPP-RA does the rest
    assert list(sc.duration_guesses(0.5)) == [0.5, 1.0, 0.5]
    with pytest.raises(ScenarioError, match="phases are 0..2"):
        sc.phase_contacts(3)


def test_robot_environment_pair_skipped_while_its_body_touches_that_env_body():
    """r_foot-floor is checked only while the right foot is lifted."""
    sc = load_scenario("shift_weight")
    assert sc.contact_bodies("RF0") == ("r_foot",)
    assert [sc.robot_environment_pairs(k) for k in range(3)] == [(), (("r_foot", "floor"),), ()]


def test_defaults_and_kappa_masks():
    """Planar contacts default to all six fixed; point contacts to x, y, z fixed and free rotations."""
    data = _raw("sit_on_chair")
    del data["contacts"]["RW"]["fixed"], data["contacts"]["RW"]["constant"]
    sc = scenario_from_data(data)
    lf = sc.contacts["LF0"]
    assert lf.fixed == POSE_COMPONENTS and lf.constant == () and lf.is_fully_defined()
    assert lf.type == "planar" and lf.points == ("l_sole_p0", "l_sole_p1", "l_sole_p2", "l_sole_p3")
    rw = sc.contacts["RW"]
    assert rw.type == "point" and rw.fixed == ("x", "y", "z") and rw.free == ("roll", "pitch", "yaw")
    lw = sc.contacts["LW"]
    assert lw.fixed == ("z",) and lw.constant == ("x", "y")
    np.testing.assert_array_equal(lw.fixed_mask(), [False, False, True, False, False, False])
    np.testing.assert_array_equal(lw.constant_mask(), [True, True, False, False, False, False])
    assert lw.friction == sc.environment["table_top"].friction and lw.alpha == 1000.0


def test_edge_contact_uses_two_surface_points():
    """type: edge takes p0, p1 of the surface unless two of its points are named."""
    data = _raw("shift_weight")
    data["contacts"]["RF1"]["type"] = "edge"
    assert scenario_from_data(data).contacts["RF1"].points == ("r_sole_p0", "r_sole_p1")
    data["contacts"]["RF1"]["points"] = ["r_sole_p2", "r_sole_p3"]
    assert scenario_from_data(data).contacts["RF1"].points == ("r_sole_p2", "r_sole_p3")


def test_pose_rotation_is_rz_ry_rx():
    """rotation() is Rz(yaw) Ry(pitch) Rx(roll), translation() the xyz."""
    r, p, y = 0.3, -0.7, 1.9

    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    pose = Pose(xyz=(1.0, 2.0, 3.0), rpy=(r, p, y))
    np.testing.assert_allclose(pose.rotation(), rz(y) @ ry(p) @ rx(r), atol=1e-15)
    np.testing.assert_allclose(rpy_to_rotation((r, p, y)), pose.rotation())
    np.testing.assert_array_equal(pose.translation(), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(pose.transform()[:3, 3], [1.0, 2.0, 3.0])
    assert pose.component("pitch") == p


def test_sit_on_chair_matches_the_paper_sequence():
    """13 phases in the paper's contact order, the paper's 70 pairs (36 + 34) and the two wrist pads' with the
    table, head and wrist joints constant."""
    sc = load_scenario("sit_on_chair")
    expected = [
        "LF0 RF0", "LF0 RF0 LW", "LF0 LW", "LF0 RF1 LW", "LF0 RF1 LW RW", "RF1 LW RW", "LF1 RF1 LW RW",
        "LF1 LW RW", "LF1 RF2 LW RW", "RF2 LW RW", "LF2 RF2 LW RW", "LF2 RF2 LW", "LF2 RF2 LW SEAT",
    ]
    assert [" ".join(p.contacts) for p in sc.phases] == expected
    assert len(sc.collision.robot_environment) == 38 and len(sc.collision.self_pairs) == 34
    assert sc.sip.intervals_per_phase == 6 and sc.sip.poly_order == 5
    assert (sc.cost.torque, sc.cost.jerk, sc.cost.duration) == (1e-2, 1e-5, 4.0)
    assert set(sc.constant_joints) == {"HEAD_JOINT0", "HEAD_JOINT1", "RARM_JOINT4", "RARM_JOINT5", "RARM_JOINT6",
                                       "LARM_JOINT4", "LARM_JOINT5", "LARM_JOINT6"}
    assert sc.contact_spans()["LW"] == (1, 12) and sc.contact_spans()["RW"] == (4, 10)
    assert sc.stances()[-1] == ("LF2", "RF2", "LW", "SEAT")


def test_sit_on_chair_targets_lie_on_their_bodies():
    """Feet on the floor top, the seat on the seat top, wrist pads one radius above the table top, all inside."""
    from robots import robot_spec

    sc = load_scenario("sit_on_chair")
    pad = {s.name: s.radius for s in robot_spec("hrp2").surfaces if s.kind == "point"}
    for c in sc.contacts.values():
        body = sc.environment[c.env]
        lift = pad.get(c.surface, 0.0)
        assert c.target.xyz[2] == pytest.approx(body.top_height() + lift, abs=1e-9), c.name
        local = body.pose.rotation().T @ (c.target.translation() - body.pose.translation())
        assert np.all(np.abs(local[:2]) < body.half_extents()[:2]), c.name
        if c.type == "planar":
            assert c.target.rpy == (0.0, 0.0, 0.0)
    # the feet step back toward the chair, one foot at a time
    xs = [sc.contacts[n].target.xyz[0] for n in ("RF0", "RF1", "RF2")]
    assert xs[0] > xs[1] > xs[2]
    assert sc.contacts["SEAT"].target.xyz[0] < sc.environment["chair_seat"].pose.xyz[0] + 0.2


@pytest.mark.parametrize("name", SHIPPED)
def test_initial_posture_puts_the_first_stance_on_its_targets(name):
    """With the waist at the half-sitting height, the initial posture places phase 0's soles on their targets."""
    import pinocchio as pin

    from pipeline.model.robot import load_robot

    sc = load_scenario(name)
    robot = load_robot(sc.robot)
    q = robot.configuration(sc.initial_posture, base_xyz=(0.0, 0.0, robot.spec.half_sitting_waist_height))
    pin.framesForwardKinematics(robot.model, robot.data, q)
    for c in sc.phase_contacts(0):
        placement = robot.data.oMf[robot.frame_id(c.surface)]
        np.testing.assert_allclose(placement.translation, c.target.translation(), atol=1e-4, err_msg=c.name)
        np.testing.assert_allclose(placement.rotation, c.target.rotation(), atol=1e-9, err_msg=c.name)


def test_initial_posture_override_and_constant_joint_order():
    """A posture mapping overrides half-sitting joint by joint; constant joints come in the robot's order."""
    from robots import robot_info

    sc = load_scenario("sit_on_chair")
    hs = robot_info("hrp2").half_sitting
    assert sc.initial_posture["RARM_JOINT5"] == -1.2 and sc.initial_posture["RLEG_JOINT3"] == hs["RLEG_JOINT3"]
    assert list(sc.initial_posture) == list(robot_info("hrp2").joint_names)
    data = _raw("shift_weight")
    data["constant_joints"] = ["LARM_JOINT6", "HEAD_JOINT0"]
    assert scenario_from_data(data).constant_joints == ("HEAD_JOINT0", "LARM_JOINT6")
    assert load_scenario("shift_weight").initial_posture == {j: float(v) for j, v in hs.items()}


def test_pair_margins_and_joint_bounds_are_read_with_their_defaults():
    """A pair's third element is its margin [m], the others keep collision.margin (a self pair in either order);
    joint_bounds tighten the robot's limits (null: the robot's), the other joints keep theirs."""
    from pipeline.model.robot import load_robot

    data = _raw("shift_weight")
    data["collision"]["pairs"]["robot_environment"] = [["r_foot", "floor", 0.03]]
    data["collision"]["pairs"]["self"][0] = ["r_foot", "l_foot", 0.02]
    data["joint_bounds"] = {"RLEG_JOINT3": [0.2, None], "LLEG_JOINT2": [-1.0, 0.5]}
    sc = scenario_from_data(data)
    col = sc.collision
    assert col.robot_environment == (("r_foot", "floor"),) and col.self_pairs[0] == ("r_foot", "l_foot")
    assert col.pair_margin("r_foot", "floor") == 0.03 and col.pair_margin("l_foot", "r_foot") == 0.02
    assert col.pair_margin("r_shank", "l_shank") == col.margin == 0.01
    np.testing.assert_array_equal(col.margins(), [0.03, 0.02, 0.01, 0.01, 0.01])
    assert col.max_margin == 0.03
    robot = load_robot("hrp2")
    lower, upper = sc.joint_limits(robot)
    knee, hip = robot.joint_index("RLEG_JOINT3"), robot.joint_index("LLEG_JOINT2")
    assert sc.joint_bounds == {"LLEG_JOINT2": (-1.0, 0.5), "RLEG_JOINT3": (0.2, float(robot.upper[knee]))}
    assert (lower[knee], upper[knee], lower[hip], upper[hip]) == (0.2, robot.upper[knee], -1.0, 0.5)
    others = np.setdiff1d(np.arange(len(robot.joint_names)), [knee, hip])
    assert np.array_equal(lower[others], robot.lower[others]) and np.array_equal(upper[others], robot.upper[others])
    plain = load_scenario("shift_weight")
    assert plain.joint_bounds == {} and plain.collision.pair_margins == ()
    assert np.array_equal(plain.joint_limits(robot)[0], robot.lower)


def test_pose_tasks_are_read_with_their_default_tolerance_and_instant():
    """``tasks``: a frame (a surface or another frame of the robot), the instant (phase, fraction), the target and the
    tolerance (default 5 mm); the instant is phase k's start + f T_k, in interval k m + min(floor(f m), m - 1)."""
    from pipeline.scenario.schema import TASK_TOLERANCE, PoseTask

    data = _raw("shift_weight")
    assert scenario_from_data(data).tasks == ()
    data["tasks"] = {"reach": {"frame": "r_hand", "at": {"phase": 1, "fraction": 1}, "position": [0.1, -0.3, 0.7]},
                     "early": {"frame": "r_wrist", "at": {"phase": 0, "fraction": 0.5}, "position": [0, 0, 1],
                               "tolerance": 0.01}}
    sc = scenario_from_data(data)
    assert sc.tasks == (PoseTask(name="reach", frame="r_hand", phase=1, fraction=1.0, position=(0.1, -0.3, 0.7)),
                        PoseTask(name="early", frame="r_wrist", phase=0, fraction=0.5, position=(0.0, 0.0, 1.0),
                                 tolerance=0.01))
    assert sc.tasks[0].tolerance == TASK_TOLERANCE == 0.005
    assert sc.tasks[0].time([0.5, 1.0, 0.7]) == pytest.approx(1.5) and sc.tasks[1].time([0.5, 1.0, 0.7]) == 0.25
    assert sc.tasks[0].interval(3) == (5, 1.0) and sc.tasks[1].interval(3) == (1, pytest.approx(0.5))
    assert "task reach: r_hand at phase 1" in sc.summary()


def test_scenario_with_a_ball_loads_and_its_pairs_resolve():
    """A sphere body loads with its radius only, is no ground, tops out at centre + radius; its collision pairs are
    checked in every phase and resolve to the optimizer's (coal) and the audit's (fcl) pairs of the same names."""
    from pipeline.collision.distance import CollisionModel
    from pipeline.collision.fcl_distance import FclDistance
    from pipeline.model.robot import load_robot

    sc = load_scenario(BALL)
    ball = sc.body("ball")
    assert (ball.shape, ball.radius, ball.size, ball.length, ball.friction) == ("sphere", 0.15, None, None, 0.5)
    np.testing.assert_array_equal(ball.half_extents(), [0.15, 0.15, 0.15])
    assert ball.top_height() == pytest.approx(0.30) and not ball.is_ground()
    pairs = [("r_foot", "ball"), ("r_shank", "ball"), ("r_hand", "ball")]
    assert sc.collision.robot_environment == (("r_foot", "floor"), *pairs)
    assert all(set(pairs) <= set(sc.robot_environment_pairs(k)) for k in range(sc.num_phases))
    res = _run_check(str(BALL))
    assert res.returncode == 0 and "ball (sphere)" in res.stdout and "Jacobian nonzeros" in res.stdout, res.stderr
    robot = load_robot("hrp2")
    names = [f"collision/{a}-{b}" for a, b in pairs]
    cm, fd = CollisionModel(robot, sc), FclDistance(robot.spec, sc)
    assert set(names) <= set(cm.names) and fd.names == cm.names
    assert cm.checked[:, [cm.names.index(n) for n in names]].all()
    # a wrong-typed value in any field of the ball is a ScenarioError naming it, never another exception
    for key in ("shape", "radius", "pose", "friction"):
        for bad in ("oops", {"oops": 1}, [1, 2], None, -1.5, True):
            data = yaml.safe_load(BALL.read_text())
            data["environment"]["ball"][key] = bad
            with pytest.raises(ScenarioError, match=r"^fuzz\.yaml:.*environment\.ball"):
                scenario_from_data(data, where="fuzz.yaml")


def test_wrong_types_anywhere_raise_scenario_error_only():
    """Replacing any value of a valid file by a wrong-typed one gives a ScenarioError, never another exception."""
    base = _raw("sit_on_chair")

    def paths(node, prefix=()):
        yield prefix
        if isinstance(node, dict):
            for k, v in node.items():
                yield from paths(v, prefix + (k,))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                yield from paths(v, prefix + (i,))

    count = 0
    for path in list(paths(base))[1:]:
        for bad in ("oops", {"oops": 1}, [1, 2], None, -1.5, True):
            data = copy.deepcopy(base)
            node = data
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = bad
            try:
                scenario_from_data(data, where="fuzz.yaml")
            except ScenarioError as exc:
                assert str(exc).startswith("fuzz.yaml") and "\n" not in str(exc)
                count += 1
    assert count > 500


# ---------------------------------------------------------------------------------------------------------------
# Malformed scenarios through the CLI
# ---------------------------------------------------------------------------------------------------------------


def _set(path: str, value):
    """Return an edit that sets ``data[path]`` (dotted, list indices as numbers)."""

    def edit(data):
        keys = [int(k) if k.isdigit() else k for k in path.split(".")]
        node = data
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value

    return edit


def _append(path: str, value):
    def edit(data):
        node = data
        for k in [int(k) if k.isdigit() else k for k in path.split(".")]:
            node = node[k]
        node.append(value)

    return edit


def _rename_key(path: str, old: str, new: str):
    def edit(data):
        node = data
        for k in [int(k) if k.isdigit() else k for k in path.split(".")] if path else []:
            node = node[k]
        node[new] = node.pop(old)

    return edit


def _delete(path: str):
    def edit(data):
        keys = [int(k) if k.isdigit() else k for k in path.split(".")]
        node = data
        for k in keys[:-1]:
            node = node[k]
        del node[keys[-1]]

    return edit


def _edits(*edits):
    """Return an edit that applies ``edits`` in order."""

    def edit(data):
        for e in edits:
            e(data)

    return edit


#: A ball (sphere body) on the floor, clear of the shipped scenarios' robot and furniture.
_BALL = {"shape": "sphere", "radius": 0.15, "pose": {"xyz": [1.0, 1.0, 0.15]}}

# (case id, base scenario, edit, substrings the one-line message must contain: field path, bad value, valid)
#: A valid pose task of shift_weight (``tasks``), the base of the malformed ones.
_TASK = {"frame": "r_wrist", "at": {"phase": 1, "fraction": 1.0}, "position": [0.08, -0.27, 0.74]}

EDITED_CASES = [
    ("unknown_surface", "shift_weight", _set("contacts.LF0.surface", "l_foot"),
     ["contacts.LF0.surface", "'l_foot'", "valid (surfaces of hrp2): l_sole, l_wrist, r_sole"]),
    ("unknown_robot", "shift_weight", _set("robot", "hrp3"), ["robot:", "'hrp3'", "valid: hrp2"]),
    ("unknown_robot_body_in_pair", "shift_weight", _set("collision.pairs.self.0.0", "r_feet"),
     ["collision.pairs.self[0][0]", "'r_feet'", "r_foot"]),
    ("unknown_env_body", "shift_weight", _set("contacts.LF0.env", "ground"),
     ["contacts.LF0.env", "'ground'", "valid: floor"]),
    ("unknown_env_body_in_pair", "sit_on_chair", _set("collision.pairs.robot_environment.3.1", "tabletop"),
     ["collision.pairs.robot_environment[3][1]", "'tabletop'", "table_top"]),
    ("typo_key_in_phase", "shift_weight", _rename_key("phases.1", "duration", "durration"),
     ["phases[1].durration", "unknown key", "contacts, duration, fixed_duration"]),
    ("typo_top_level_key", "shift_weight", _rename_key("", "collision", "colision"),
     ["colision", "unknown key", "did you mean 'collision'?"]),
    ("wrong_type_duration", "shift_weight", _set("phases.0.duration", "one second"),
     ["phases[0].duration", "expected a number", "'one second'"]),
    ("wrong_type_integer", "shift_weight", _set("sip.intervals_per_phase", 2.5),
     ["sip.intervals_per_phase", "expected an integer", "2.5"]),
    ("wrong_type_contacts_not_list", "shift_weight", _set("phases.0.contacts", "LF0 RF0"),
     ["phases[0].contacts", "expected a list"]),
    ("negative_duration", "shift_weight", _set("phases.2.duration", -1.0), ["phases[2].duration", "> 0", "-1.0"]),
    ("duration_out_of_bounds", "shift_weight", _set("phases.2.duration", 4.0),
     ["phases[2].duration", "duration_bounds [0.3, 3]"]),
    ("phase_without_contacts", "shift_weight", _set("phases.1.contacts", []),
     ["phases[1].contacts", "at least one contact"]),
    ("unknown_contact_in_phase", "sit_on_chair", _set("phases.3.contacts.1", "RF9"),
     ["phases[3].contacts[1]", "'RF9'", "LF0, LF1"]),
    ("contact_in_non_consecutive_phases", "shift_weight", _set("phases.2.contacts", ["LF0", "RF0"]),
     ["phases[2].contacts[1]", "'RF0'", "released after phase 0", "new contact"]),
    ("consecutive_identical_phases", "shift_weight", _set("phases.1.contacts", ["RF0", "LF0"]),
     ["phases[1].contacts", "same contacts as phases[0]"]),
    ("same_surface_twice_in_a_phase", "shift_weight", _set("phases.2.contacts", ["LF0", "RF1", "RF0"]),
     ["phases[2].contacts[2]", "'r_sole'"]),
    ("unused_contact", "shift_weight",
     _set("contacts.LF9", {"surface": "l_sole", "env": "floor", "target": {"xyz": [0.3, 0.1, 0.0]}}),
     ["contacts.LF9", "used in no phase"]),
    ("bad_rpy_length", "shift_weight", _set("contacts.LF0.target.rpy", [0.0, 0.0]),
     ["contacts.LF0.target.rpy", "list of 3", "[0.0, 0.0]"]),
    ("bad_xyz_type", "shift_weight", _set("environment.floor.pose.xyz", [0.0, "zero", -0.05]),
     ["environment.floor.pose.xyz[1]", "expected a number", "'zero'"]),
    ("unknown_pose_component", "shift_weight",
     _set("contacts.LF0.fixed", ["x", "y", "z", "roll", "pitch", "yawn"]),
     ["contacts.LF0.fixed[5]", "'yawn'", "pitch, roll, x, y, yaw, z"]),
    ("planar_component_unconstrained", "shift_weight", _set("contacts.LF0.fixed", ["x", "y", "z"]),
     ["contacts.LF0", "roll, pitch, yaw", "neither fixed nor constant"]),
    ("fixed_and_constant_overlap", "sit_on_chair", _set("contacts.LW.constant", ["x", "y", "z"]),
     ["contacts.LW.constant", "both fixed and constant"]),
    ("point_type_on_planar_surface", "shift_weight", _set("contacts.LF0.type", "point"),
     ["contacts.LF0.type", "'l_sole' is a planar surface", "planar, edge"]),
    ("edge_point_of_other_surface", "shift_weight", _set("contacts.RF1.points", ["r_sole_p0", "l_sole_p1"]),
     ["contacts.RF1.points[1]", "'l_sole_p1'", "valid (points of 'r_sole'): r_sole_p0"]),
    ("adjacent_self_pair", "shift_weight", _append("collision.pairs.self", ["r_thigh", "r_shank"]),
     ["collision.pairs.self[4]", "adjacent", "r_shank-r_thigh"]),
    ("duplicate_self_pair", "shift_weight", _append("collision.pairs.self", ["l_foot", "r_foot"]),
     ["collision.pairs.self[4]", "duplicate pair [l_foot, r_foot]", "collision.pairs.self[0]"]),
    ("duplicate_env_pair", "sit_on_chair", _append("collision.pairs.robot_environment", ["r_foot", "floor"]),
     ["collision.pairs.robot_environment[38]", "duplicate pair"]),
    ("self_pair_with_itself", "shift_weight", _append("collision.pairs.self", ["head", "head"]),
     ["collision.pairs.self[4]", "with itself"]),
    ("unknown_shape", "shift_weight", _set("environment.floor.shape", "cone"),
     ["environment.floor.shape", "'cone'", "box, cylinder, sphere"]),
    ("size_on_cylinder", "sit_on_chair", _set("environment.chair_leg_fl.size", [0.1, 0.1, 0.1]),
     ["environment.chair_leg_fl.size", "not valid for shape 'cylinder'", "radius, length"]),
    ("size_on_sphere", "shift_weight", _set("environment.ball", dict(_BALL, size=[0.2, 0.2, 0.2])),
     ["environment.ball.size", "key 'size' is not valid for shape 'sphere'; sphere takes: radius"]),
    ("length_on_sphere", "sit_on_chair", _set("environment.chair_leg_fl.shape", "sphere"),
     ["environment.chair_leg_fl.length", "key 'length' is not valid for shape 'sphere'; sphere takes: radius"]),
    ("sphere_without_radius", "shift_weight", _set("environment.ball", {"shape": "sphere", "pose": _BALL["pose"]}),
     ["environment.ball", "missing required key 'radius' for shape 'sphere' (takes: radius)"]),
    ("sphere_zero_radius", "shift_weight", _set("environment.ball", dict(_BALL, radius=0.0)),
     ["environment.ball.radius", "expected a number > 0 [m]", "0.0"]),
    ("sphere_negative_radius", "shift_weight", _set("environment.ball", dict(_BALL, radius=-0.1)),
     ["environment.ball.radius", "expected a number > 0 [m]", "-0.1"]),
    ("sphere_radius_not_a_number", "shift_weight", _set("environment.ball", dict(_BALL, radius="big")),
     ["environment.ball.radius", "expected a number [m]", "'big'"]),
    ("planar_contact_on_a_sphere", "shift_weight",
     _edits(_set("environment.ball", _BALL), _set("contacts.LF0.env", "ball")),
     ["contacts.LF0.surface", "a planar contact ('l_sole') on sphere 'ball'", "must be a point contact"]),
    ("point_contact_on_a_sphere_without_fixed_xy", "sit_on_chair",
     _edits(_set("environment.ball", _BALL), _set("contacts.LW.env", "ball")),
     ["contacts.LW.fixed", "contact on sphere 'ball' needs x, y and z fixed (not fixed: x, y)", "box faces"]),
    ("unknown_env_body_in_pair_lists_the_ball", "shift_weight",
     _edits(_set("environment.ball", _BALL), _append("collision.pairs.robot_environment", ["r_hand", "bal"])),
     ["collision.pairs.robot_environment[1][1]", "'bal'", "ball", "did you mean 'ball'?"]),
    ("missing_required_key", "shift_weight", _delete("contacts.LF0.target"),
     ["contacts.LF0", "missing required key 'target'"]),
    ("unknown_joint", "shift_weight", _append("constant_joints", "NECK_JOINT0"),
     ["constant_joints[4]", "'NECK_JOINT0'", "HEAD_JOINT0"]),
    ("posture_outside_limits", "shift_weight", _set("initial_posture", {"RLEG_JOINT3": -0.5}),
     ["initial_posture.RLEG_JOINT3", "-0.5 rad is outside its limits"]),
    ("unknown_named_posture", "shift_weight", _set("initial_posture", "standing"),
     ["initial_posture", "'standing'", "half_sitting"]),
    ("bad_duration_bounds", "shift_weight", _set("duration_bounds", [3.0, 0.3]),
     ["duration_bounds", "0 < min < max"]),
    ("activation_below_margin", "shift_weight", _set("sip.activation_distance", 0.005),
     ["sip.activation_distance", "0.005 m must exceed collision.margin 0.01 m"]),
    ("negative_pair_margin", "shift_weight", _set("collision.pairs.robot_environment.0", ["r_foot", "floor", -0.01]),
     ["collision.pairs.robot_environment[0][2]", "expected a number >= 0 [m]", "-0.01"]),
    ("pair_margin_not_a_number", "shift_weight", _set("collision.pairs.self.0", ["r_foot", "l_foot", "wide"]),
     ["collision.pairs.self[0][2]", "expected a number [m]", "'wide'"]),
    ("pair_of_four_items", "shift_weight", _set("collision.pairs.self.0", ["r_foot", "l_foot", 0.02, 0.03]),
     ["collision.pairs.self[0]", "expected a list of 2 names", "or [robot collision body, robot collision body, "
      "margin [m]]"]),
    ("pair_margin_above_activation", "shift_weight",
     _set("collision.pairs.robot_environment.0", ["r_foot", "floor", 0.06]),
     ["sip.activation_distance", "0.05 m must exceed the margin of collision pair [r_foot, floor] 0.06 m"]),
    ("joint_bounds_unknown_joint", "shift_weight", _set("joint_bounds", {"KNEE": [0.2, None]}),
     ["joint_bounds.KNEE", "unknown key", "RLEG_JOINT3"]),
    ("joint_bounds_outside_the_robot_limits", "shift_weight", _set("joint_bounds", {"RLEG_JOINT3": [-0.5, None]}),
     ["joint_bounds.RLEG_JOINT3", "within the robot's limits [-0.03491, 2.618] rad", "[-0.5, None]"]),
    ("joint_bounds_reversed", "shift_weight", _set("joint_bounds", {"RLEG_JOINT3": [1.0, 0.5]}),
     ["joint_bounds.RLEG_JOINT3", "expected lower < upper", "[1.0, 0.5]"]),
    ("joint_bounds_exclude_the_initial_posture", "shift_weight", _set("joint_bounds", {"LLEG_JOINT3": [1.0, None]}),
     ["joint_bounds.LLEG_JOINT3", "initial posture has LLEG_JOINT3 = 0.8727 rad", "[1, 2.618] rad"]),
    ("joint_bounds_one_value", "shift_weight", _set("joint_bounds", {"RLEG_JOINT3": [0.2]}),
     ["joint_bounds.RLEG_JOINT3", "expected a list of 2 bounds [lower, upper] [rad]", "[0.2]"]),
    ("joint_bounds_not_a_number", "shift_weight", _set("joint_bounds", {"RLEG_JOINT3": ["low", None]}),
     ["joint_bounds.RLEG_JOINT3[0]", "expected a number [rad]", "'low'"]),
    ("joint_bounds_not_a_mapping", "shift_weight", _set("joint_bounds", [0.2, None]),
     ["joint_bounds", "expected a mapping"]),
    ("task_unknown_frame", "shift_weight", _set("tasks", {"reach": dict(_TASK, frame="r_wrst")}),
     ["tasks.reach.frame", "unknown robot frame 'r_wrst'", "r_wrist", "r_hand", "did you mean 'r_wrist'?"]),
    ("task_phase_out_of_range", "shift_weight", _set("tasks", {"reach": dict(_TASK, at={"phase": 3, "fraction": 1})}),
     ["tasks.reach.at.phase", "phase 3 out of range; phases are 0..2"]),
    ("task_negative_phase", "shift_weight", _set("tasks", {"reach": dict(_TASK, at={"phase": -1, "fraction": 1})}),
     ["tasks.reach.at.phase", "expected an integer >= 0"]),
    ("task_fraction_above_one", "shift_weight",
     _set("tasks", {"reach": dict(_TASK, at={"phase": 1, "fraction": 1.5})}),
     ["tasks.reach.at.fraction", "expected a fraction of the phase in [0, 1]", "1.5"]),
    ("task_position_of_two_numbers", "shift_weight", _set("tasks", {"reach": dict(_TASK, position=[0.1, 0.2])}),
     ["tasks.reach.position", "expected a list of 3 numbers [m]"]),
    ("task_position_not_numbers", "shift_weight",
     _set("tasks", {"reach": dict(_TASK, position=[0.1, "up", 0.2])}),
     ["tasks.reach.position[1]", "expected a number [m]", "'up'"]),
    ("task_zero_tolerance", "shift_weight", _set("tasks", {"reach": dict(_TASK, tolerance=0.0)}),
     ["tasks.reach.tolerance", "expected a number > 0 [m]"]),
    ("task_unknown_key", "shift_weight", _set("tasks", {"reach": dict(_TASK, orientation=[0, 0, 0])}),
     ["tasks.reach.orientation", "unknown key", "allowed keys here: frame, at, position, tolerance"]),
    ("task_at_unknown_key", "shift_weight",
     _set("tasks", {"reach": dict(_TASK, at={"phase": 1, "fraction": 1, "time": 0.5})}),
     ["tasks.reach.at.time", "unknown key", "allowed keys here: phase, fraction"]),
    ("task_missing_position", "shift_weight",
     _set("tasks", {"reach": {"frame": "r_wrist", "at": {"phase": 1, "fraction": 1}}}),
     ["tasks.reach", "missing required key 'position'"]),
    ("tasks_not_a_mapping", "shift_weight", _set("tasks", [_TASK]),
     ["tasks", "expected a mapping of task names to task definitions"]),
    ("bad_fixed_duration_type", "shift_weight", _set("phases.0.fixed_duration", "yes"),
     ["phases[0].fixed_duration", "expected true or false"]),
    ("fixed_duration_without_duration", "shift_weight", _set("phases.0.fixed_duration", True),
     ["phases[0].fixed_duration", "needs a duration"]),
]


def _assert_one_line_error(res: subprocess.CompletedProcess, needles: list[str]):
    assert res.returncode != 0
    assert res.stdout == ""
    lines = res.stderr.splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("mcsip check: error:"), res.stderr
    assert "Traceback" not in res.stderr
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"


@pytest.mark.parametrize("case,base,edit,needles", EDITED_CASES, ids=[c[0] for c in EDITED_CASES])
def test_malformed_scenario_gives_one_line_error(tmp_path, case, base, edit, needles):
    """Each malformed file (a valid one with one mistake) fails `mcsip check` with one line naming the field."""
    data = _raw(base)
    if case == "edge_point_of_other_surface":
        data["contacts"]["RF1"]["type"] = "edge"
    edit(data)
    path = tmp_path / f"{case}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    res = _run_check(str(path))
    _assert_one_line_error(res, [str(path)] + needles)


FILE_CASES = [
    ("syntax_error.yaml", ["syntax_error.yaml:9:", "YAML syntax error"]),
    ("empty.yaml", ["empty.yaml", "empty"]),
    ("duplicate_key.yaml", ["duplicate_key.yaml:9:", "duplicate mapping key 'duration'"]),
    ("not_a_mapping.yaml", ["not_a_mapping.yaml", "expected a mapping with keys name, robot"]),
    ("unknown_surface.yaml", ["unknown_surface.yaml:7: contacts.LF0.surface", "'l_foot'", "l_sole"]),
]


@pytest.mark.parametrize("fname,needles", FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_malformed_fixture_gives_one_line_error_with_line_number(fname, needles):
    """Fixtures of tests/bad_scenarios fail with the file and, where it applies, the line."""
    _assert_one_line_error(_run_check(str(BAD_DIR / fname)), needles)


def test_missing_file_gives_one_line_error():
    """A path that does not exist is reported, with the shipped scenarios."""
    _assert_one_line_error(_run_check("scenarios/no_such_file.yaml"),
                           ["'scenarios/no_such_file.yaml' not found", "shift_weight, shift_weight_bent_knees, sit_on_chair"])


def test_unknown_scenario_name_lists_the_available_ones():
    """A bare unknown name lists the scenarios of scenarios/."""
    _assert_one_line_error(_run_check("sit_on_chiar"), ["unknown scenario 'sit_on_chiar'", "shift_weight, shift_weight_bent_knees, sit_on_chair",
                                                        "did you mean 'sit_on_chair'?"])


def test_scenario_error_is_an_mcsip_error():
    """ScenarioError derives from the project root, so the CLI catches it."""
    with pytest.raises(McsipError):
        load_scenario("no_such_scenario")
