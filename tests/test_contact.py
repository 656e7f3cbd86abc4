"""Tests of pipeline.model.contact: contact set, friction constraints, SO(3) helpers and kinematic residuals."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from fd import assert_jacobian_close, central_difference
from pipeline.model.contact import (
    POSE_COMPONENTS,
    ContactModel,
    PhaseContacts,
    contact_residuals,
    friction_values,
    jlog3,
    log3,
    skew,
)
from pipeline.errors import InfeasibleError, ModelError
from pipeline.model.robot import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot("hrp2")


@pytest.fixture
def rng():
    return np.random.default_rng(20130502)


def random_rotation(rng, angle=None):
    w = rng.normal(size=3)
    w /= np.linalg.norm(w)
    return pin.exp3(w * (rng.uniform(0, 3.0) if angle is None else angle))


# ------------------------------------------------------------------ SO(3)
def test_skew_is_the_cross_product(rng):
    """skew(a) b = a x b, batched."""
    a, b = rng.normal(size=(2, 5, 3))
    np.testing.assert_allclose((skew(a) @ b[..., None])[..., 0], np.cross(a, b), atol=1e-15)


def right_jacobian(e):
    """Right Jacobian of exp3 at e, with series coefficients below 1e-2 rad (accurate to round-off)."""
    th = np.linalg.norm(e)
    if th < 1e-2:
        a, b = 0.5 - th ** 2 / 24 + th ** 4 / 720, 1 / 6 - th ** 2 / 120 + th ** 4 / 5040
    else:
        a, b = (1 - np.cos(th)) / th ** 2, (th - np.sin(th)) / th ** 3
    K = skew(e)
    return np.eye(3) - a * K + b * K @ K


@pytest.mark.parametrize("angle", [None, 1e-3, 1e-5, 1e-9, 0.0])
def test_log3_and_jlog3_are_exact_on_both_branches(rng, angle):
    """log3 equals Pinocchio's; jlog3 inverts the right Jacobian of exp3 to round-off (series below 1e-4 rad),
    and agrees with Pinocchio's Jlog3 (itself only ~1e-10 accurate near 1e-3 rad)."""
    R = np.array([random_rotation(rng, angle) for _ in range(6)])
    e = log3(R)
    for k in range(6):
        np.testing.assert_allclose(e[k], pin.log3(R[k]), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(jlog3(e)[k] @ right_jacobian(e[k]), np.eye(3), rtol=0, atol=1e-13)
        np.testing.assert_allclose(jlog3(e)[k], pin.Jlog3(R[k]), rtol=0, atol=1e-9)


# ------------------------------------------------------------------ contact set
def test_contact_defaults_come_from_the_robot_surfaces(robot):
    """A planar surface has its 4 corner points, a wrist one point; env frame defaults to the target frame."""
    R = pin.rpy.rpyToMatrix(0.1, -0.2, 0.3)
    sole = ContactModel.create(robot, "RF", "r_sole", target_rotation=R)
    assert sole.kind == "planar" and sole.points == tuple(f"r_sole_p{i}" for i in range(4))
    assert sole.point_ids == tuple(robot.frame_id(p) for p in sole.points)
    assert sole.frame_id == robot.frame_id("r_sole")
    np.testing.assert_array_equal(sole.env_rotation, R)
    assert sole.fixed.all() and not sole.constant.any() and sole.alpha == 1000.0
    wrist = ContactModel.create(robot, "RH", "r_wrist", fixed=("z",), constant=("x", "y"))
    assert wrist.kind == "point" and wrist.points == ("r_wrist",)
    assert wrist.residual_names() == ["RH.z", "RH.dx", "RH.dy"]
    edge = ContactModel.create(robot, "LE", "l_sole", points=("l_sole_p0", "l_sole_p1"))
    assert edge.kind == "edge" and edge.n_points == 2


@pytest.mark.parametrize("kwargs, match", [
    (dict(surface="r_hand"), "unknown contact surface 'r_hand'; valid: l_sole, l_wrist, r_sole, r_wrist, seat"),
    (dict(points=("l_sole_p0",)), "unknown contact point"),
    (dict(fixed=("x", "yawn")), "unknown fixed pose component 'yawn'"),
    (dict(fixed=("x", "y", "z"), constant=("z",)), "both fixed and constant"),
    (dict(target_rotation=np.diag([1.0, 1.0, -1.0])), "not a rotation"),
    (dict(friction=0.0), "friction coefficient must be > 0"),
    (dict(alpha=-1.0), "alpha must be > 0"),
])
def test_invalid_contacts_raise_model_error_naming_the_problem(robot, kwargs, match):
    """Unknown names list the valid ones; inconsistent settings say what is wrong."""
    kw = dict(surface="r_sole") | kwargs
    with pytest.raises(ModelError, match=match):
        ContactModel.create(robot, "C", **kw)


def test_contact_from_a_scenario_contact(robot):
    """from_scenario reads the scenario's target pose, components, friction, alpha and points."""
    R = pin.rpy.rpyToMatrix(0.0, 0.0, 0.4)
    target = SimpleNamespace(translation=lambda: np.array([0.1, 0.2, 0.0]), rotation=lambda: R)
    sc = SimpleNamespace(name="LH", surface="l_wrist", target=target, fixed=("z",), constant=("x", "y"),
                         friction=0.5, alpha=500.0, points=("l_wrist",))
    c = ContactModel.from_scenario(robot, sc)
    assert (c.name, c.surface, c.friction, c.alpha, c.points) == ("LH", "l_wrist", 0.5, 500.0, ("l_wrist",))
    np.testing.assert_array_equal(c.target_position, [0.1, 0.2, 0.0])
    np.testing.assert_array_equal(c.fixed, [False, False, True, False, False, False])


def test_phase_contacts_stack_points_weights_and_names(robot):
    """Stacking order, weight matrices R_e diag(1/alpha, 1/alpha, 1) R_e^T, names; invalid sets raise."""
    R = pin.rpy.rpyToMatrix(0.3, 0.0, 0.0)
    cs = [ContactModel.create(robot, "RF", "r_sole", alpha=100.0),
          ContactModel.create(robot, "RH", "r_wrist", fixed=("z",), constant=("x", "y"), env_rotation=R)]
    pc = PhaseContacts(cs)
    assert pc.n_points == 5 and pc.point_contact.tolist() == [0, 0, 0, 0, 1]
    np.testing.assert_allclose(pc.weight_inv[0], np.diag([0.01, 0.01, 1.0]))
    np.testing.assert_allclose(pc.weight_inv[1], R @ np.diag([1e-3, 1e-3, 1.0]) @ R.T)
    assert pc.force_names()[:3] == ["RF.r_sole_p0.fx", "RF.r_sole_p0.fy", "RF.r_sole_p0.fz"]
    assert pc.friction_names()[-2:] == ["RH.r_wrist.normal", "RH.r_wrist.cone"]
    assert pc.residual_names() == [f"RF.{c}" for c in POSE_COMPONENTS] + ["RH.z", "RH.dx", "RH.dy"]
    assert len(PhaseContacts(cs, friction_form="pyramid").friction_names()) == 20
    with pytest.raises(ModelError, match="friction form 'cones'; valid: cone, pyramid"):
        PhaseContacts(cs, friction_form="cones")
    with pytest.raises(ModelError, match="duplicate"):
        PhaseContacts([cs[0], cs[0]])
    with pytest.raises(InfeasibleError, match="wrench"):
        PhaseContacts([cs[1], ContactModel.create(robot, "LH", "l_wrist")])


# ------------------------------------------------------------------ friction
def _one_point_set(robot, Re, mu, form):
    return PhaseContacts([ContactModel.create(robot, "RF", "r_sole", env_rotation=Re, friction=mu,
                                              points=("r_sole_p0", "r_sole_p1", "r_sole_p2"))], friction_form=form)


def test_cone_values_in_the_environment_frame(robot, rng):
    """g1 = -Fn, g2 = |Ft|^2 - mu^2 Fn^2 with the components in the frame R_e (z = surface normal)."""
    Re = random_rotation(rng)
    pc = _one_point_set(robot, Re, 0.5, "cone")
    Fl = np.array([[3.0, -4.0, 20.0], [3.0, 4.0, 8.0], [0.0, 0.0, -1.0]])      # inside, outside, pulling
    g, _ = friction_values(pc, (Re @ Fl.T).T[None])
    np.testing.assert_allclose(g[0], [[-20.0, 25.0 - 100.0], [-8.0, 25.0 - 16.0], [1.0, -0.25]], atol=1e-12)


def test_pyramid_is_inscribed_in_the_cone_and_implies_contact(robot, rng):
    """Forces inside the 4-face pyramid are inside the cone with Fn >= 0; its faces touch the cone."""
    Re = random_rotation(rng)
    cone, pyr = _one_point_set(robot, Re, 0.8, "cone"), _one_point_set(robot, Re, 0.8, "pyramid")
    F = rng.normal(size=(2000, 3, 3)) * [1.0, 1.0, 0.5] + [0.0, 0.0, 1.0]
    Fw = F @ Re.T
    gp, _ = friction_values(pyr, Fw)
    gc, _ = friction_values(cone, Fw)
    inside = np.all(gp <= 0, axis=-1)
    assert inside.sum() > 100 and np.all(gc[inside] <= 1e-12)
    on_face = np.array([[0.8 / np.sqrt(2), 0.0, 1.0]] * 3)                  # local, on the +x face
    g, _ = friction_values(pyr, (on_face @ Re.T)[None])
    assert np.all(np.abs(g[0, :, 0]) < 1e-12)


@pytest.mark.parametrize("form", ["cone", "pyramid"])
def test_friction_jacobian_matches_finite_differences(robot, rng, form):
    """d g / d F (world) of both forms equals central differences."""
    Re = random_rotation(rng)
    pc = _one_point_set(robot, Re, 0.6, form)
    F = rng.normal(size=(1, 3, 3)) * 30.0
    g, dg = friction_values(pc, F)
    Jfd = central_difference(lambda x: friction_values(pc, x.reshape(F.shape))[0], F, 1e-4)   # (1, 3, k, 9)
    Ja = np.zeros_like(Jfd)
    for k in range(3):
        Ja[0, k, :, 3 * k:3 * k + 3] = dg[0, k]
    assert_jacobian_close(Ja, Jfd, 1e-7, 1e-6, name=f"{form} dg/dF")


# ------------------------------------------------------------------ residuals
def test_residuals_are_expressed_in_the_target_frame(robot, rng):
    """Position error R_t^T (p - p_t), rotation log3(R_t^T R), velocities R_t^T pdot and R_t^T omega."""
    Rt, pt = random_rotation(rng), rng.normal(size=3)
    c = ContactModel.create(robot, "LF", "l_sole", target_position=pt, target_rotation=Rt,
                            fixed=("x", "y", "z", "roll", "pitch"), constant=("yaw",))
    w = ContactModel.create(robot, "RH", "r_wrist", fixed=("z",), constant=("x", "y"), target_rotation=Rt)
    pc = PhaseContacts([c, w])
    p = np.array([[pt + Rt @ [0.1, -0.2, 0.03], Rt @ [0.0, 0.0, 0.5]]])            # (1, 2, 3)
    R = np.array([[Rt @ pin.exp3(np.array([0.01, 0.0, 0.2])), Rt]])
    nv = 4
    Jlin = rng.normal(size=(1, 2, 3, nv))
    Jang = rng.normal(size=(1, 2, 3, nv))
    v = rng.normal(size=(1, nv))
    zeros = np.zeros((1, 2, 3, nv))
    val, jac = contact_residuals(pc, p, R, Jlin, Jang, v, zeros, zeros)
    omega = Rt.T @ Jang[0, 0] @ v[0]
    pdot = Rt.T @ Jlin[0, 1] @ v[0]
    np.testing.assert_allclose(val[0], [0.1, -0.2, 0.03, 0.01, 0.0, omega[2], 0.5, pdot[0], pdot[1]], atol=1e-12)
    np.testing.assert_allclose(jac[0, 0, :nv], (Rt.T @ Jlin[0, 0])[0])            # d x / dq
    np.testing.assert_allclose(jac[0, 5, nv:], (Rt.T @ Jang[0, 0])[2])            # d omega_z / dv
    assert np.all(jac[0, :5, nv:] == 0.0)                                          # fixed rows: no v
