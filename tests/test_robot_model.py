"""The HRP-2 model: figures of FACTS.md, and the URDF (Pinocchio) and MJCF (MuJoCo) against each other."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from pipeline.model.robot import load_robot
from robots import build_robot_files, robot_info, robot_spec
from robots.mjcf import bush_joint_names, mjcf_string

SPEC = robot_spec("hrp2")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    out = tmp_path_factory.mktemp("hrp2")
    urdf, xml = build_robot_files("hrp2", out)
    return urdf, xml


def mj_model(rigid_ankles: bool, armature: float | None = None) -> mujoco.MjModel:
    kw = {} if armature is None else {"armature": armature}
    return mujoco.MjModel.from_xml_string(mjcf_string(SPEC, rigid_ankles=rigid_ankles, **kw))


def mj_with_floor(rigid_ankles: bool) -> mujoco.MjModel:
    s = mujoco.MjSpec.from_string(mjcf_string(SPEC, rigid_ankles=rigid_ankles))
    s.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1], contype=0, conaffinity=1)
    return s.compile()


def random_configuration(rng, robot):
    """Random in-limit joints and a random base pose; returns (pinocchio free-flyer q, joint dict)."""
    joints = rng.uniform(robot.lower, robot.upper)
    xyz = rng.uniform(-1, 1, 3)
    rpy = rng.uniform(-np.pi, np.pi, 3) * np.array([1, 0.45, 1])
    return robot.configuration(joints, base_xyz=xyz, base_rpy=rpy), joints


def test_written_files_load_in_both_engines(files):
    """`mcsip model` output: the URDF loads in Pinocchio and the MJCF in MuJoCo, with 30 actuated joints."""
    urdf, xml = files
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    assert model.njoints - 2 == 30 and model.nq == 7 + 30
    m = mujoco.MjModel.from_xml_path(str(xml))
    assert m.nu == 30
    assert m.njnt == 1 + 30 + 6          # free joint, actuated, flexible bush (3 per foot)
    assert m.nq == 7 + 30 + 6
    assert mj_model(rigid_ankles=True).njnt == 1 + 30


def test_total_mass_in_published_range():
    """Total mass within [56.5, 58.5] kg in both files (S9: 56.87, K04: 58)."""
    robot = load_robot(root="freeflyer")
    for mass in (robot.total_mass, float(mj_model(False).body_mass.sum()), float(mj_model(True).body_mass.sum())):
        assert 56.5 <= mass <= 58.5
    assert robot.total_mass == pytest.approx(float(mj_model(False).body_mass.sum()), abs=1e-9)


def test_half_sitting_waist_height():
    """Half-sitting with flat soles on the floor puts the waist at 0.6487 m (S4/S5) within 1 mm."""
    robot = load_robot(root="freeflyer")
    q = robot.half_sitting()
    assert q[2] == pytest.approx(0.648702, abs=1e-3)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    for side in "rl":
        R = robot.data.oMf[robot.frame_id(f"{side}_sole")].rotation
        assert np.allclose(R, np.eye(3), atol=1e-12)


def test_standing_height_matches_published():
    """With straight legs, the top of the head is 1.539 m above the soles (K04) within 1 cm."""
    robot = load_robot(root="freeflyer")
    q = robot.configuration(np.zeros(30))
    pin.framesForwardKinematics(robot.model, robot.data, q)
    sole = robot.data.oMf[robot.frame_id("r_sole")].translation[2]
    head = next(c for c in SPEC.capsules if c.body == "head")
    top_local = np.array(head.p_to) + [0, 0, head.radius]
    top = robot.data.oMf[robot.model.getFrameId(head.link)].act(top_local)[2]
    assert top - sole == pytest.approx(1.539, abs=0.01)


def test_placements_agree_between_pinocchio_and_mujoco():
    """Every link and every named frame has the same world placement in both models (20 random configs)."""
    rng = np.random.default_rng(0)
    robot = load_robot(root="freeflyer")
    model, data = robot.model, robot.data
    for rigid in (True, False):
        m = mj_model(rigid)
        d = mujoco.MjData(m)
        for _ in range(20):
            q, joints = random_configuration(rng, robot)
            d.qpos[:] = 0
            d.qpos[:3] = q[:3]
            x, y, z, w = q[3:7]
            d.qpos[3:7] = [w, x, y, z]
            for name, val in zip(robot.joint_names, joints):
                d.qpos[m.joint(name).qposadr[0]] = val
            mujoco.mj_kinematics(m, d)
            pin.framesForwardKinematics(model, data, q)
            for link in SPEC.link_names:
                oMf = data.oMf[model.getFrameId(link)]
                b = m.body(link).id
                assert np.abs(d.xpos[b] - oMf.translation).max() < 1e-9, link
                assert np.abs(d.xmat[b].reshape(3, 3) - oMf.rotation).max() < 1e-9, link
            for frame in robot_info("hrp2").frames:
                s = m.site(frame).id
                assert np.abs(d.site_xpos[s] - data.oMf[model.getFrameId(frame)].translation).max() < 1e-9, frame


def test_mass_and_com_agree_between_pinocchio_and_mujoco():
    """Total mass and whole-body CoM agree (1e-9) at random configurations."""
    rng = np.random.default_rng(1)
    robot = load_robot(root="freeflyer")
    m = mj_model(True)
    d = mujoco.MjData(m)
    for _ in range(5):
        q, joints = random_configuration(rng, robot)
        d.qpos[:3] = q[:3]
        d.qpos[3:7] = [q[6], q[3], q[4], q[5]]
        for name, val in zip(robot.joint_names, joints):
            d.qpos[m.joint(name).qposadr[0]] = val
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        com_pin = pin.centerOfMass(robot.model, robot.data, q)
        assert np.abs(d.subtree_com[m.body("BODY").id] - com_pin).max() < 1e-9


def test_whole_body_inertia_near_published():
    """Half-sitting CoM is near S8's (0.00965, 0, 0.808) and the inertia about it within 30 % of S8's diag."""
    robot = load_robot(root="freeflyer")
    q = robot.half_sitting()
    com = pin.centerOfMass(robot.model, robot.data, q)
    assert np.abs(com - [0.00965, 0.0, 0.808]).max() < 0.01
    pin.ccrba(robot.model, robot.data, q, np.zeros(robot.nv))
    diag = np.diag(robot.data.Ig.inertia)
    published = np.array([8.158, 6.948, 1.734])
    assert np.all(np.abs(diag - published) <= 0.30 * published), diag


def test_zyx_root_matches_freeflyer():
    """The planner's translation + ZYX root gives the same placements as the free-flyer model."""
    rng = np.random.default_rng(2)
    zyx, ff = load_robot(root="zyx"), load_robot(root="freeflyer")
    assert zyx.nq == zyx.nv == 36
    for _ in range(5):
        joints = rng.uniform(zyx.lower, zyx.upper)
        q = zyx.configuration(joints, base_xyz=rng.normal(size=3), base_rpy=rng.uniform(-1, 1, 3))
        q_ff = zyx.to_freeflyer(q)
        pin.framesForwardKinematics(zyx.model, zyx.data, q)
        pin.framesForwardKinematics(ff.model, ff.data, q_ff)
        for frame in ("r_sole_p0", "l_wrist", "seat", "HEAD_LINK1"):
            a, b = zyx.data.oMf[zyx.frame_id(frame)], ff.data.oMf[ff.frame_id(frame)]
            assert np.abs(a.homogeneous - b.homogeneous).max() < 1e-12


def test_left_side_mirrors_right():
    """Left limbs mirror the right ones: offsets y -> -y, roll and yaw limits negated and swapped."""
    for r in SPEC.joints:
        if not r.name.startswith(("RLEG", "RARM")):
            continue
        left = SPEC.joint("L" + r.name[1:])
        assert left.xyz == (r.xyz[0], -r.xyz[1], r.xyz[2])
        if r.axis in "xz":
            assert (left.lower, left.upper) == (-r.upper, -r.lower)
        else:
            assert (left.lower, left.upper) == (r.lower, r.upper)
    assert SPEC.joint("LLEG_JOINT0").lower == pytest.approx(np.radians(-30))   # FACTS: left hip yaw -30/+45


def test_unknown_frame_lists_valid_names():
    """Asking for an unknown frame raises a ModelError that lists the named frames."""
    from pipeline.errors import ModelError

    robot = load_robot()
    with pytest.raises(ModelError, match="unknown frame 'l_wrsit'; valid: .*l_wrist"):
        robot.frame_id("l_wrsit")


@pytest.mark.parametrize("rigid", [True, False], ids=["rigid", "flexible"])
def test_standing_under_joint_pd_for_5_s(rigid):
    """In MuJoCo, half-sitting under joint PD stays up for 5 s with rigid and with flexible ankles."""
    m = mj_with_floor(rigid)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("half_sitting").id)
    z0 = d.qpos[2]
    heights, tilts = [], []
    while d.time < 5.0:
        mujoco.mj_step(m, d)
        heights.append(d.qpos[2])
        tilts.append(2 * np.degrees(np.arccos(min(1.0, abs(d.qpos[3])))))
    assert np.all(np.isfinite(d.qpos))
    assert min(heights) > z0 - 0.02          # the bushes sink ~7 mm under the weight, no fall
    assert max(tilts) < 3.0
    if not rigid:
        bush = [d.qpos[m.joint(n).qposadr[0]] for s in "rl" for n in bush_joint_names(s)]
        assert bush[0] > 1e-3 and bush[3] > 1e-3   # compressed (plate pushed up towards the ankle) under about half the weight each
