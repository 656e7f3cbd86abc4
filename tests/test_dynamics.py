"""Tests of pipeline.model.dynamics: contact forces (Appendix A), torques and every Jacobian of the kernel.

Independent references: Pinocchio's RNEA and frame Jacobians on the composite-root model of
pipeline.model.robot, MuJoCo's mj_inverse, statics, and central finite differences (tests/fd.py).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from fd import assert_jacobian_close, central_difference
from pipeline import GRAVITY
from pipeline.trajectory.bspline import SplineLayout
from pipeline.model.contact import POSE_COMPONENTS, ContactModel, PhaseContacts
from pipeline.model.dynamics import DynamicsKernel, euler_rate_matrix, euler_rate_matrix_inverse
from pipeline.errors import InfeasibleError
from pipeline.model.robot import load_robot
from robots.mjcf import mjcf_string

FAMILIES = ("torque", "force", "friction", "contact")
INTERVAL_FAMILIES = FAMILIES + ("jerk", "cost_torque", "cost_jerk")


@pytest.fixture(scope="module")
def robot():
    return load_robot("hrp2")


@pytest.fixture
def rng():
    return np.random.default_rng(20130501)


def random_state(rng, robot):
    """Random in-limit joints, random base pose (any yaw, |pitch|, |roll| < 0.5), random v and a."""
    q = robot.half_sitting()
    q[robot.q_index] = rng.uniform(robot.lower, robot.upper)
    q[:3] = rng.uniform(-0.5, 0.5, 3)
    q[3] = rng.uniform(-np.pi, np.pi)
    q[4:6] = rng.uniform(-0.5, 0.5, 2)
    return q, rng.normal(size=robot.nv), rng.normal(size=robot.nv)


def near_targets(rng, robot, q, specs, *, offset=0.01):
    """Contacts whose targets are the surfaces' poses at q, moved by ~offset [m, rad] (random env frames)."""
    pin.framesForwardKinematics(robot.model, robot.data, q)
    contacts = []
    for name, surface, fixed, constant in specs:
        M = robot.data.oMf[robot.frame_id(surface)]
        contacts.append(ContactModel.create(
            robot, name, surface, target_position=M.translation + offset * rng.normal(size=3),
            target_rotation=M.rotation @ pin.exp3(5 * offset * rng.normal(size=3)), fixed=fixed, constant=constant,
            friction=rng.uniform(0.4, 1.0), env_rotation=pin.exp3(0.3 * rng.normal(size=3))))
    return contacts


# Both soles (one with a constant yaw) and a wrist point contact (z fixed, x and y constant).
MIXED = (("RF", "r_sole", POSE_COMPONENTS, ()),
         ("LF", "l_sole", ("x", "y", "z", "roll", "pitch"), ("yaw",)),
         ("RH", "r_wrist", ("z",), ("x", "y")))


def kernel_at(rng, robot, specs=MIXED, friction_form="cone"):
    q, v, a = random_state(rng, robot)
    contacts = PhaseContacts(near_targets(rng, robot, q, specs), friction_form=friction_form)
    return DynamicsKernel(robot, contacts), q, v, a


def sum_JT_F(robot, q, kernel, F):
    """sum_i J_i(q)^T F_i on the composite-root model (Pinocchio frame Jacobians), shape (nv,)."""
    pin.computeJointJacobians(robot.model, robot.data, q)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    names = [p for c in kernel.contacts.contacts for p in c.points]
    out = np.zeros(robot.nv)
    for name, f in zip(names, F):
        J = pin.getFrameJacobian(robot.model, robot.data, robot.frame_id(name), pin.LOCAL_WORLD_ALIGNED)
        out += J[:3].T @ f
    return out


# ------------------------------------------------------------------ model
def test_zyx_root_has_the_composite_dynamics_and_exact_rnea_derivatives(robot, rng):
    """The PX..RX chain root has the RNEA of a Translation + SphericalZYX composite root (same q, v), and,
    unlike the composite, exact Pinocchio RNEA derivatives."""
    from pipeline.model.robot import _urdf

    comp = pin.JointModelComposite()
    comp.addJoint(pin.JointModelTranslation())
    comp.addJoint(pin.JointModelSphericalZYX())
    composite = pin.buildModelFromXML(_urdf("hrp2"), comp)
    composite.gravity.linear = robot.model.gravity.linear
    model = robot.model
    data = model.createData()
    q, v, a = random_state(rng, robot)
    np.testing.assert_allclose(pin.rnea(model, data, q, v, a), pin.rnea(composite, composite.createData(), q, v, a),
                               atol=1e-9)
    pin.computeRNEADerivatives(model, data, q, v, a)
    np.testing.assert_array_equal(data.M, data.M.T)                # full symmetric M: the kernel reads its rows
    J = np.hstack((data.dtau_dq, data.dtau_dv, data.M))
    d2 = model.createData()
    nv = model.nv
    Jfd = central_difference(lambda x: pin.rnea(model, d2, x[:nv], x[nv:2 * nv], x[2 * nv:]).copy(),
                             np.concatenate((q, v, a)))
    assert_jacobian_close(J, Jfd, 1e-5, 1e-7, name="rnea derivatives")


def test_euler_rate_matrix_matches_pinocchio_and_its_inverse(robot, rng):
    """E maps ZYX rates to world angular velocity (Pinocchio's root Jacobian), E^-1 E = I, dE/dangle by FD."""
    q, _, _ = random_state(rng, robot)
    pin.computeJointJacobians(robot.model, robot.data, q)
    E, dEy, dEp = euler_rate_matrix(q[None, 3:6])
    np.testing.assert_allclose(E[0], robot.data.J[3:6, 3:6], atol=1e-12)
    np.testing.assert_allclose(euler_rate_matrix_inverse(q[None, 3:6])[0] @ E[0], np.eye(3), atol=1e-12)
    Jfd = central_difference(lambda th: euler_rate_matrix(th[None])[0][0], q[3:6])
    assert_jacobian_close(np.stack((dEy[0], dEp[0], np.zeros((3, 3))), -1), Jfd, 1e-7, 1e-9, name="dE")


# ------------------------------------------------------------------ forces and torques
def test_forces_balance_the_base_dynamics(robot, rng):
    """D2 = J2^T F to 1e-9 (composite-model RNEA and frame Jacobians), for random moving states and betas."""
    for _ in range(3):
        kernel, q, v, a = kernel_at(rng, robot)
        ev = kernel.evaluate(q, v, a, rng.uniform(0.2, 5.0, kernel.nc))
        D = pin.rnea(robot.model, robot.data, q, v, a)
        JTF = sum_JT_F(robot, q, kernel, ev.forces[0])
        scale = max(1.0, np.abs(D[:6]).max())
        assert np.abs(D[:6] - JTF[:6]).max() < 1e-9 * scale
        assert np.abs(ev.base_residual).max() < 1e-9 * scale


def test_torques_are_rnea_minus_contact_jacobian_transpose_forces(robot, rng):
    """tau = D1 - J1^T F in SoT order, against the composite-root model."""
    kernel, q, v, a = kernel_at(rng, robot)
    ev = kernel.evaluate(q, v, a, np.ones(kernel.nc))
    tau = pin.rnea(robot.model, robot.data, q, v, a) - sum_JT_F(robot, q, kernel, ev.forces[0])
    np.testing.assert_allclose(ev.torque.value[0], tau[robot.v_index], rtol=0, atol=1e-9)


def test_forces_minimize_the_weighted_norm(robot, rng):
    """F is the minimum of sum beta (alpha |Ft|^2 + Fn^2) among the forces that balance D2 (KKT by projection)."""
    kernel, q, v, a = kernel_at(rng, robot)
    beta = rng.uniform(0.5, 2.0, kernel.nc)
    F = kernel.evaluate(q, v, a, beta).forces[0].ravel()
    pin.computeJointJacobians(robot.model, robot.data, q)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    lwa = pin.LOCAL_WORLD_ALIGNED
    J2T = np.hstack([pin.getFrameJacobian(robot.model, robot.data, robot.frame_id(p), lwa)[:3, :6].T
                     for c in kernel.contacts.contacts for p in c.points])                # (6, 3 np)
    W = np.zeros((F.size, F.size))                                                    # blockdiag(W_i)
    for k, c in enumerate(kernel.contacts.point_contact):
        Re, alpha = kernel.contacts.env_rotation[c], kernel.contacts.contacts[c].alpha
        W[3 * k:3 * k + 3, 3 * k:3 * k + 3] = beta[c] * Re @ np.diag([alpha, alpha, 1.0]) @ Re.T
    null = np.linalg.svd(J2T)[2][6:].T                                                # (3 np, 3 np - 6)
    grad = W @ F
    assert np.abs(null.T @ grad).max() < 1e-9 * np.abs(grad).max()


def _standing_kernel(robot, q):
    pin.framesForwardKinematics(robot.model, robot.data, q)
    contacts = [ContactModel.create(robot, s, s, target_position=robot.data.oMf[robot.frame_id(s)].translation,
                                    target_rotation=robot.data.oMf[robot.frame_id(s)].rotation)
                for s in ("r_sole", "l_sole")]
    return DynamicsKernel(robot, PhaseContacts(contacts))


@pytest.mark.parametrize("lean", [0.0, 0.06, -0.1])
def test_standing_forces_follow_statics(robot, lean):
    """Standing still on both soles: vertical forces sum to m g, no tangential force, zero moment about the CoM;
    with alpha >> 1 the min-norm solution is a planar (affine) pressure field, which fixes the foot split."""
    q = robot.half_sitting()
    for name, d in (("RLEG_JOINT1", lean), ("LLEG_JOINT1", lean), ("RLEG_JOINT5", -lean), ("LLEG_JOINT5", -lean)):
        q[robot.q_index[robot.joint_index(name)]] += d      # parallel legs: soles stay flat, CoM moves sideways
    kernel = _standing_kernel(robot, q)
    z = np.zeros(robot.nv)
    F = kernel.evaluate(q, z, z, np.ones(2)).forces[0]                          # (8, 3)
    pts = np.array([robot.data.oMf[robot.frame_id(p)].translation
                    for c in kernel.contacts.contacts for p in c.points])
    c = pin.centerOfMass(robot.model, robot.data, q)
    mg = robot.total_mass * GRAVITY
    assert np.ptp(pts[:, 2]) < 1e-12                                           # flat, same height
    assert abs(F[:, 2].sum() - mg) < 1e-9 * mg
    assert np.abs(F[:, :2]).max() < 1e-9 * mg
    np.testing.assert_allclose(np.cross(pts - c, F).sum(axis=0), 0.0, atol=1e-9 * mg)
    # Pressure f_k = l0 + l1 x_k + l2 y_k with sum f = m g, sum x f = m g x_c, sum y f = m g y_c.
    A = np.c_[np.ones(8), pts[:, 0], pts[:, 1]]
    fz = A @ np.linalg.solve(A.T @ A, mg * np.array([1.0, c[0], c[1]]))
    np.testing.assert_allclose(F[:, 2], fz, rtol=0, atol=1e-9 * mg)
    right, left = F[:4, 2].sum(), F[4:, 2].sum()
    yr, yl = pts[:4, 1].mean(), pts[4:, 1].mean()
    lever_right = mg * (yl - c[1]) / (yl - yr)                                  # two-point lever rule
    if lean == 0.0:
        assert abs(right - left) < 1e-6 * mg and abs(c[1] - 0.5 * (yr + yl)) < 1e-3
    else:   # the foot under the CoM carries more, less than the lever rule says (the soles carry moments)
        assert (right - left) * (0.5 * (yr + yl) - c[1]) > 0
        assert 0 < (right - mg / 2) / (lever_right - mg / 2) < 1


def test_torques_match_mujoco_inverse_dynamics(robot, rng):
    """Joint torques equal mj_inverse minus the generalized contact forces (mj_applyFT at the same sites)."""
    mj = mujoco.MjModel.from_xml_string(mjcf_string(robot.spec, rigid_ankles=True, armature=0.0))
    off = mujoco.mjtDisableBit
    mj.opt.disableflags |= int(off.mjDSBL_CONSTRAINT) | int(off.mjDSBL_SPRING) | int(off.mjDSBL_DAMPER) | int(
        off.mjDSBL_ACTUATION)
    md = mujoco.MjData(mj)
    for _ in range(2):
        kernel, q, v, a = kernel_at(rng, robot)
        ev = kernel.evaluate(q, v, a, rng.uniform(0.5, 2.0, kernel.nc))
        # ZYX root -> free joint: body-frame angular velocity R^T E dth, its derivative R^T (E ddth + Edot dth).
        E, dEy, dEp = (x[0] for x in euler_rate_matrix(q[None, 3:6]))
        R = pin.rpy.rpyToMatrix(q[5], q[4], q[3])
        quat = pin.Quaternion(R)
        md.qpos[:7] = [*q[:3], quat.w, quat.x, quat.y, quat.z]
        md.qvel[:3], md.qvel[3:6] = v[:3], R.T @ E @ v[3:6]
        md.qacc[:3], md.qacc[3:6] = a[:3], R.T @ (E @ a[3:6] + (dEy * v[3] + dEp * v[4]) @ v[3:6])
        dof = np.array([mj.joint(n).dofadr[0] for n in robot.joint_names])
        md.qpos[[mj.joint(n).qposadr[0] for n in robot.joint_names]] = q[robot.q_index]
        md.qvel[dof], md.qacc[dof] = v[robot.v_index], a[robot.v_index]
        mujoco.mj_inverse(mj, md)
        ext = np.zeros(mj.nv)
        names = [p for c in kernel.contacts.contacts for p in c.points]
        for name, f in zip(names, ev.forces[0]):
            site = mj.site(name).id
            mujoco.mj_applyFT(mj, md, f, np.zeros(3), md.site_xpos[site].copy(), mj.site_bodyid[site], ext)
        tau_mj = md.qfrc_inverse - ext
        assert np.abs(tau_mj[dof] - ev.torque.value[0]).max() < 1e-6
        assert np.abs(tau_mj[:6]).max() < 1e-6                                   # MuJoCo sees the base balanced


# ------------------------------------------------------------------ sample-level Jacobians
def _sample_fd(kernel, q, v, a, beta):
    nv = kernel.nv

    def f(x):
        ev = kernel.evaluate(x[:nv], x[nv:2 * nv], x[2 * nv:3 * nv], x[3 * nv:])
        return np.concatenate([getattr(ev, fam).value[0] for fam in FAMILIES])

    return central_difference(f, np.concatenate((q, v, a, beta)))


@pytest.mark.parametrize("friction_form", ["cone", "pyramid"])
def test_sample_jacobians_match_finite_differences(robot, rng, friction_form):
    """d/dq, d/dv, d/da, d/dbeta of torques, forces, friction and contact residuals equal central differences."""
    for trial in range(2):
        kernel, q, v, a = kernel_at(rng, robot, friction_form=friction_form)
        beta = rng.uniform(0.3, 3.0, kernel.nc)
        ev = kernel.evaluate(q, v, a, beta)
        Jfd = _sample_fd(kernel, q, v, a, beta)
        row = 0
        for fam in FAMILIES:
            F = getattr(ev, fam)
            m = F.value.shape[1]
            block = Jfd[row:row + m]
            row += m
            nv = kernel.nv
            for part, Ja, sl in (("q", F.dq, slice(0, nv)), ("v", F.dv, slice(nv, 2 * nv)),
                                 ("a", F.da, slice(2 * nv, 3 * nv)), ("beta", F.dbeta, slice(3 * nv, None))):
                assert_jacobian_close(Ja[0], block[:, sl], 1e-5, 1e-8, name=f"{fam} d/d{part} (trial {trial})")


def test_gamma_share_matches_beta_share_and_its_jacobians_finite_differences(robot, rng):
    """share "gamma" (W^-1 = gamma W0^-1) gives the forces of share "beta" with beta = 1 / gamma; its Jacobians,
    the gamma columns and the friction force Gamma F / gamma_c included, equal central differences, down to a
    contact at gamma = 1e-4; the friction rows do not change when every gamma is scaled; at gamma = 0 that contact
    carries exactly nothing and its friction rows stay defined."""
    kernel, q, v, a = kernel_at(rng, robot)
    gk = DynamicsKernel(robot, kernel.contacts, share="gamma")
    gam = np.array([1.3, 0.7, 1e-4])
    ev_b, ev_g = kernel.evaluate(q, v, a, 1.0 / gam), gk.evaluate(q, v, a, gam)
    for fam in FAMILIES:
        np.testing.assert_allclose(getattr(ev_g, fam).value if fam != "friction" else ev_g.force.value,
                                   getattr(ev_b, fam).value if fam != "friction" else ev_b.force.value,
                                   rtol=1e-9, atol=1e-9)
    nv = gk.nv

    def f(x):
        ev = gk.evaluate(x[:nv], x[nv:2 * nv], x[2 * nv:3 * nv], x[3 * nv:])
        return np.concatenate([ev.force.value[0], ev.torque.value[0], ev.friction.value[0],
                               ev.friction_force.value[0]])

    Jfd = central_difference(f, np.concatenate((q, v, a, gam)), eps=1e-7)
    J = np.concatenate([ev_g.force.jac[0], ev_g.torque.jac[0], ev_g.friction.jac[0], ev_g.friction_force.jac[0]])
    assert_jacobian_close(J, Jfd, 1e-5, 1e-7, name="gamma share")
    Ff = ev_g.friction_force.value[0].reshape(-1, 3)                  # Gamma F / gamma_c, Gamma = sum gamma
    np.testing.assert_allclose(ev_g.forces[0], gam[kernel.contacts.point_contact][:, None] * Ff / gam.sum(),
                               rtol=1e-12, atol=1e-12)
    scaled = gk.evaluate(q, v, a, 7.0 * gam)                           # the rows do not depend on the common scale
    np.testing.assert_allclose(scaled.friction.value, ev_g.friction.value, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(scaled.forces, ev_g.forces, rtol=1e-9, atol=1e-9)
    zero = gk.evaluate(q, v, a, np.array([1.3, 0.7, 0.0]))
    wrist = kernel.contacts.point_contact == 2
    assert np.all(zero.forces[0][wrist] == 0.0)
    assert np.all(np.isfinite(zero.friction.jac)) and np.abs(zero.friction_force.value[0].reshape(-1, 3)[wrist]).max() > 0
    with pytest.raises(InfeasibleError, match="gamma must be >= 0"):
        gk.evaluate(q, v, a, np.array([1.0, 1.0, -1e-3]))


def test_jacobians_at_the_target_pose_use_the_small_angle_branch(robot, rng):
    """With every surface exactly at its target the fixed residuals vanish and the Jacobians stay exact."""
    q, v, a = random_state(rng, robot)
    contacts = near_targets(rng, robot, q, MIXED, offset=0.0)
    kernel = DynamicsKernel(robot, PhaseContacts(contacts))
    ev = kernel.evaluate(q, v, a, np.ones(3))
    fixed_rows = [i for i, r in enumerate(ev.contact.rows) if ".d" not in r]
    assert np.abs(ev.contact.value[0, fixed_rows]).max() < 1e-12
    Jfd = central_difference(lambda x: kernel.evaluate(x, v, a, np.ones(3)).contact.value[0], q)
    assert_jacobian_close(ev.contact.dq[0], Jfd, 1e-6, 1e-9, name="contact d/dq at target")


def test_batched_samples_equal_single_samples(robot, rng):
    """Evaluating n samples at once gives the same values and Jacobians as one by one."""
    kernel, q, v, a = kernel_at(rng, robot)
    Q = q + 0.05 * rng.normal(size=(3, robot.nv))
    V, A = rng.normal(size=(2, 3, robot.nv))
    B = rng.uniform(0.5, 2.0, (3, kernel.nc))
    ev = kernel.evaluate(Q, V, A, B)
    for s in range(3):
        one = kernel.evaluate(Q[s], V[s], A[s], B[s])
        for fam in FAMILIES:
            np.testing.assert_allclose(getattr(ev, fam).jac[s], getattr(one, fam).jac[0], rtol=1e-12, atol=1e-9)


def test_invalid_inputs_raise(robot, rng):
    """beta <= 0 and a contact set that cannot carry a wrench raise InfeasibleError; bad shapes ValueError."""
    kernel, q, v, a = kernel_at(rng, robot)
    with pytest.raises(InfeasibleError, match="beta"):
        kernel.evaluate(q, v, a, [1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="shape"):
        kernel.evaluate(q, v, a, [1.0, 1.0])
    wrist = ContactModel.create(robot, "RH", "r_wrist", fixed=("z",))
    with pytest.raises(InfeasibleError, match="wrench"):
        PhaseContacts([wrist])
    with pytest.raises(ValueError, match="zyx"):
        DynamicsKernel(load_robot("hrp2", root="freeflyer"), PhaseContacts([wrist] + [
            ContactModel.create(robot, "RF", "r_sole")]))


# ------------------------------------------------------------------ interval level
@pytest.fixture(scope="module")
def interval_case(robot):
    rng = np.random.default_rng(7)
    q, _, _ = random_state(rng, robot)
    q[4:6] *= 0.3
    kernel = DynamicsKernel(robot, PhaseContacts(near_targets(rng, robot, q, MIXED)))
    T = np.array([0.8, 1.3, 0.9])
    layout = SplineLayout(T, 3)
    P = q[None] + 0.1 * rng.normal(size=(layout.n_ctrl, robot.nv))
    bc = rng.uniform(0.5, 2.0, (kernel.nc, 2))
    tau = np.array([0.07, 0.5, 0.93])
    return kernel, layout, P, bc, tau, [3, 4, 5]       # phase 1


@pytest.mark.parametrize("family", INTERVAL_FAMILIES)
def test_interval_jacobians_match_finite_differences(interval_case, family):
    """d/d(control points), d/d(beta coefficients), d/d(durations) of every family equal central differences."""
    kernel, layout, P, bc, tau, js = interval_case
    fam = getattr(kernel.evaluate_intervals(layout, P, bc, js, tau), family)
    n, m = fam.value.shape
    ev = kernel.evaluate_intervals(layout, P, bc, js, tau)

    def value(P_=P, bc_=bc, layout_=layout):
        return getattr(kernel.evaluate_intervals(layout_, P_, bc_, js, tau), family).value

    Jfd = central_difference(lambda x: value(P_=x.reshape(P.shape)), P.ravel()).reshape(n, m, *P.shape)
    Ja = np.zeros_like(Jfd)
    for s in range(n):
        Ja[s][:, ev.ctrl[s], :] = fam.d_ctrl[s]
    assert_jacobian_close(Ja, Jfd, 1e-5, 1e-8, name=f"{family} d/dP")
    Jfd = central_difference(lambda x: value(bc_=x.reshape(bc.shape)), bc.ravel())
    assert_jacobian_close(fam.d_beta.reshape(n, m, -1), Jfd, 1e-5, 1e-8, name=f"{family} d/dbeta_coef")
    Jfd = central_difference(lambda x: value(layout_=layout.with_durations(x)), layout.durations)
    assert_jacobian_close(fam.d_T, Jfd, 1e-5, 1e-8, name=f"{family} d/dT")


def test_interval_samples_follow_the_spline_and_beta_is_linear_over_the_phase(interval_case):
    """Sample-level inputs are the spline's q, v, a; beta interpolates the phase's coefficients; costs are sums."""
    kernel, layout, P, bc, tau, js = interval_case
    ev = kernel.evaluate_intervals(layout, P, bc, js, tau)
    m = layout.intervals_per_phase
    sigma = (np.repeat(js, tau.size) % m + np.tile(tau, len(js))) / m
    np.testing.assert_allclose(ev.beta, np.outer(1 - sigma, bc[:, 0]) + np.outer(sigma, bc[:, 1]), atol=1e-14)
    t = layout.interval_start[js[0]] + tau * layout.interval_length[js[0]]
    X = layout.evaluate(P, t, 3)
    ref = kernel.evaluate(X[0], X[1], X[2], ev.beta[: tau.size])
    np.testing.assert_allclose(ev.torque.value[: tau.size], ref.torque.value, atol=1e-9)
    np.testing.assert_allclose(ev.jerk.value[: tau.size], X[3][:, kernel.vi], atol=1e-9)
    np.testing.assert_allclose(ev.cost_torque.value[:, 0], (ev.torque.value ** 2).sum(axis=1))
    np.testing.assert_allclose(ev.cost_jerk.value[:, 0], (ev.jerk.value ** 2).sum(axis=1))
    with pytest.raises(ValueError, match="phases"):
        kernel.evaluate_intervals(layout, P, bc, [2, 3], tau)
