"""Inverse dynamics with analytic contact forces (Lengagne et al. 2013, Sections 3.2--3.4, Appendix A),
vectorized over samples, with exact Jacobians, and the interval layer that chains them to the spline
parameters.

Model: the ZYX-root robot of :func:`pipeline.model.robot.load_robot` (root = six 1-DoF joints PX, PY, PZ, RZ, RY,
RX; nq == nv, v = dq/dt). Dynamics

    M(q) a + h(q, v) = S^T tau + sum_i J_i(q)^T F_i,

with F_i the force the ENVIRONMENT applies at contact point i (world frame, [N]) and J_i its
LOCAL_WORLD_ALIGNED linear Jacobian. With the RNEA ``D = rnea(q, v, a)``: base rows ``D[:6] = J2^T F``,
torques ``tau = D[6:] - J1^T F`` (reported in Stack-of-Tasks order).

Forces (Appendix A, eq. .6--.9). Reference point = root origin ``p0 = q[0:3]``. For the ZYX root,
``J2_i^T F_i = [F_i ; E^T (r_i x F_i)]`` with ``r_i = p_i - p0`` and ``E(yaw, pitch, roll)`` the map from Euler
rates to world angular velocity, so the required wrench is ``w = [D[0:3] ; E^-T D[3:6]]`` (world force and
moment about p0) and ``G_i = [I ; [r_i]x]``. The forces minimizing ``1/2 sum F_i^T W_i F_i`` subject to
``sum G_i F_i = w``, ``W_i^-1 = gamma_c W0_i^-1``, ``W0_i^-1 = R_e diag(1/alpha, 1/alpha, 1) R_e^T`` are

    lambda = Psi^-1 w,  Psi = sum_i gamma_c G_i W0_i^-1 G_i^T (6x6),  F_i = gamma_c Ft_i,  Ft_i = W0_i^-1 G_i^T lambda.

The solution does not depend on the reference point; ``D[:6] = J2^T F`` holds to round-off. ``gamma_c`` >= 0 is
contact c's share weight, from the kernel's inputs p by :attr:`DynamicsKernel.share`
(:func:`pipeline.model.contact.share_weights`): ``"beta"``, the paper's ``gamma = 1 / beta`` with beta > 0; ``"gamma"``,
``gamma = p`` >= 0, where ``gamma_c = 0`` gives contact c exactly no load while the others carry the wrench (Psi
stays invertible if they can). ``Ft`` (the force per unit weight) stays defined there: with share ``"gamma"``
the friction rows are on ``Gamma Ft`` (``Gamma = sum_c gamma_c``, the phase's total weight at that instant), the
force the contact would take with the whole weight, along the direction it takes its load up with: the same
cone as F (homogeneous), and the minimum normal force becomes ``F_n >= f_min gamma_c / Gamma`` (f_min times the
contact's share), so a contact created with no load is not a degenerate cone, and the rows do not depend on the
weights' common scale (with ``Ft`` alone they would: the weights would drift down to relax them).

Derivatives (no finite differences, no AD):

- ``D`` and its q/v/a Jacobians from ``pin.computeRNEADerivatives`` (which also fills ``data.J`` in the
  WORLD frame and ``data.oMi``); every frame Jacobian is built from ``data.J`` in numpy:
  ``J_p = support_mask * (V0 - [p]x Z)`` with ``(V0, Z)`` the linear/angular rows of ``data.J``.
- ``F``: implicit differentiation of the KKT system through ``Psi^-1``, ``G(q)`` (``dr_i/dq = J_i`` without
  the root translation columns), ``E(q)`` (analytic in yaw and pitch) and ``W(gamma)``: ``d Psi / d gamma_c
  lambda = sum_{i in c} G_i Ft_i``, ``d F_i / d gamma_c = gamma_c d Ft_i / d gamma_c + Ft_i`` (no division by
  gamma), then times ``d gamma / d p``.
- ``d(J^T F)/dq`` at fixed world F (the torque's kinematic term) in closed form from the joint axes: with
  ``z_b`` the world axis of DoF b (zero for translations) and ``Q[:, a] = sum_i J_i[:, a] x F_i``,
  ``T[a, b] = z_b . Q[:, a]`` if b is an ancestor of (or equal to) a, ``T[b, a]`` if a is a strict ancestor
  of b, 0 otherwise (``d J[:, a] / dq_b = z_b x J[:, a]`` resp. ``z_a x J[:, b]``). T is the contraction of
  the kinematic Hessian with F, exact; the same identities give the q-derivatives of frame velocities.

Shapes: ``n`` samples, ``nv`` DoFs (Pinocchio v order), ``nc`` contacts, ``np`` contact points; the
sample-level Jacobian columns are stacked ``[q (nv) | v (nv) | a (nv) | beta (nc)]`` ("beta" = the share
coefficients p, whichever the parametrization).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin

from pipeline.model.contact import SHARES, PhaseContacts, contact_residuals, friction_values, share_weights, skew
from pipeline.errors import InfeasibleError, unknown_name_message

if TYPE_CHECKING:
    from pipeline.model.robot import RobotModel


#: Families of :class:`IntervalEval`, in its field order.
INTERVAL_FAMILIES = ("torque", "force", "friction", "contact", "jerk", "cost_torque", "cost_jerk")


# ------------------------------------------------------------------ outputs
class SampleFamily(NamedTuple):
    """One constraint family at n samples with its Jacobians.

    ``value``: shape (n, m); ``jac``: shape (n, m, 3 nv + nc), columns ``[q | v | a | beta]``;
    ``rows``: the m row names; the properties slice ``jac``.
    """

    name: str
    rows: tuple[str, ...]
    value: np.ndarray
    jac: np.ndarray
    nv: int

    @property
    def dq(self) -> np.ndarray:
        """Jacobian with respect to q, shape (n, m, nv)."""
        return self.jac[..., : self.nv]

    @property
    def dv(self) -> np.ndarray:
        """Jacobian with respect to v, shape (n, m, nv)."""
        return self.jac[..., self.nv : 2 * self.nv]

    @property
    def da(self) -> np.ndarray:
        """Jacobian with respect to a, shape (n, m, nv)."""
        return self.jac[..., 2 * self.nv : 3 * self.nv]

    @property
    def dbeta(self) -> np.ndarray:
        """Jacobian with respect to the contacts' beta, shape (n, m, nc)."""
        return self.jac[..., 3 * self.nv :]


class SampleEval(NamedTuple):
    """Kernel output at n samples.

    ``torque``: joint torques, SoT order [N.m], m = 30. ``force``: contact forces, world frame, rows
    ``<contact>.<point>.f<x|y|z>`` [N], m = 3 np. ``friction``: friction constraints (<= 0), see
    :mod:`pipeline.model.contact`, on ``friction_force``: ``force`` itself (share "beta") or ``Gamma F / gamma_c``
    (share "gamma", see the module docstring). ``contact``: kinematic residuals (= 0).
    ``forces``: ``force.value`` as (n, np, 3) [N]. ``base_residual``: ``D[:6] - J2^T F`` (n, 6), zero to
    round-off.
    """

    torque: SampleFamily
    force: SampleFamily
    friction: SampleFamily
    contact: SampleFamily
    forces: np.ndarray
    base_residual: np.ndarray
    friction_force: SampleFamily | None = None

    def _with_friction_force(self) -> "SampleEval":
        return self if self.friction_force is not None else self._replace(friction_force=self.force)


class IntervalFamily(NamedTuple):
    """One family at the samples of one or more intervals, with Jacobians to the optimization parameters.

    ``value``: (n, m). ``d_ctrl``: with respect to the 4 active control points of every DoF,
    ``d value[s, r] / d P[ctrl[s, c], i] = d_ctrl[s, r, c, i]``, shape (n, m, 4, nv). ``d_beta``: with respect
    to the phase's beta coefficients (value at phase start, at phase end) of each contact, (n, m, nc, 2).
    ``d_T``: with respect to every phase duration [per s], (n, m, n_phases).
    """

    name: str
    rows: tuple[str, ...]
    value: np.ndarray
    d_ctrl: np.ndarray
    d_beta: np.ndarray
    d_T: np.ndarray


class IntervalEval(NamedTuple):
    """Families at the samples of intervals of one phase (n = n_intervals * ns samples, interval-major).

    ``torque``, ``force``, ``friction``, ``contact``: as in :class:`SampleEval`. ``jerk``: third derivative
    of the actuated joints, SoT order [rad/s^3]. ``cost_torque``, ``cost_jerk``: integrands of eq. 6.1,
    ``sum tau^2`` [N^2 m^2] and ``sum jerk^2`` over the actuated joints [rad^2/s^6], m = 1 (the integral over
    interval j is ``h_j sum_g w_g f(tau_g)`` with :func:`pipeline.trajectory.bspline.gauss_legendre`; ``h_j = T_k / m``
    brings its own duration derivative).
    Families not requested are None. ``interval`` (n,), ``tau`` (n,) normalized time, ``ctrl`` (n, 4)
    active control points, ``beta`` (n, nc), ``sample``: the underlying :class:`SampleEval`.
    """

    torque: IntervalFamily | None
    force: IntervalFamily | None
    friction: IntervalFamily | None
    contact: IntervalFamily | None
    jerk: IntervalFamily | None
    cost_torque: IntervalFamily | None
    cost_jerk: IntervalFamily | None
    interval: np.ndarray
    tau: np.ndarray
    ctrl: np.ndarray
    beta: np.ndarray
    sample: SampleEval


# ------------------------------------------------------------------ helpers
def _cross_cols(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise cross products of (..., 3, k) arrays (broadcasting)."""
    a0, a1, a2 = a[..., 0, :], a[..., 1, :], a[..., 2, :]
    b0, b1, b2 = b[..., 0, :], b[..., 1, :], b[..., 2, :]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-2)


def euler_rate_matrix(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """E (n, 3, 3) with omega_world = E (yaw, pitch, roll)-rates, and dE/dyaw, dE/dpitch (dE/droll = 0).

    Columns of E: world z, Rz(yaw) y, Rz(yaw) Ry(pitch) x (``angles`` (n, 3) = yaw, pitch, roll [rad]).
    """
    y, p = angles[:, 0], angles[:, 1]
    cy, sy, cp, sp = np.cos(y), np.sin(y), np.cos(p), np.sin(p)
    n = angles.shape[0]
    E, dEy, dEp = np.zeros((n, 3, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3, 3))
    E[:, 2, 0] = 1.0
    E[:, 0, 1], E[:, 1, 1] = -sy, cy
    E[:, 0, 2], E[:, 1, 2], E[:, 2, 2] = cy * cp, sy * cp, -sp
    dEy[:, 0, 1], dEy[:, 1, 1] = -cy, -sy
    dEy[:, 0, 2], dEy[:, 1, 2] = -sy * cp, cy * cp
    dEp[:, 0, 2], dEp[:, 1, 2], dEp[:, 2, 2] = -cy * sp, -sy * sp, -cp
    return E, dEy, dEp


def euler_rate_matrix_inverse(angles: np.ndarray) -> np.ndarray:
    """E^-1 (n, 3, 3) in closed form (Euler rates from world angular velocity); singular at cos(pitch) = 0."""
    y, p = angles[:, 0], angles[:, 1]
    cy, sy, cp = np.cos(y), np.sin(y), np.cos(p)
    tp = np.tan(p)
    Ei = np.zeros((angles.shape[0], 3, 3))
    Ei[:, 0, 0], Ei[:, 0, 1], Ei[:, 0, 2] = cy * tp, sy * tp, 1.0
    Ei[:, 1, 0], Ei[:, 1, 1] = -sy, cy
    Ei[:, 2, 0], Ei[:, 2, 1] = cy / cp, sy / cp
    return Ei


def _dof_ancestors(model: pin.Model) -> np.ndarray:
    """A (nv, nv): A[a, b] = 1 if DoF b is an ancestor of, or equal to, DoF a (chain order inside a joint)."""
    nv = model.nv
    A = np.zeros((nv, nv))
    for j in range(1, model.njoints):
        ja = model.joints[j]
        for k in range(ja.nv):
            a = ja.idx_v + k
            for s in model.supports[j]:
                if s == 0:
                    continue
                js = model.joints[s]
                top = js.idx_v + (k + 1 if s == j else js.nv)
                A[a, js.idx_v : top] = 1.0
    return A


def _support_mask(model: pin.Model, joint: int) -> np.ndarray:
    m = np.zeros(model.nv)
    for s in model.supports[joint]:
        if s:
            js = model.joints[s]
            m[js.idx_v : js.idx_v + js.nv] = 1.0
    return m


class DynamicsKernel:
    """Torques, contact forces, friction and contact residuals of one phase, with exact Jacobians.

    ``robot``: a ZYX-root :class:`~pipeline.model.robot.RobotModel`; ``contacts``: the phase's
    :class:`~pipeline.model.contact.PhaseContacts`. Holds its own Pinocchio data (not thread-safe).
    """

    def __init__(self, robot: RobotModel, contacts: PhaseContacts, *, share: str = "beta"):
        if robot.root != "zyx":
            raise ValueError(f"DynamicsKernel needs the 'zyx' root model, got {robot.root!r}")
        if share not in SHARES:
            raise ValueError(unknown_name_message("load share parametrization", share, SHARES))
        self.share = share
        self.robot = robot
        self.contacts = contacts
        self.model = robot.model
        self.data = self.model.createData()
        self.nv = nv = robot.model.nv
        self.nc = contacts.n_contacts
        self.n_points = contacts.n_points
        self.vi = np.asarray(robot.v_index)                       # (30,) SoT -> v
        A = _dof_ancestors(self.model)
        self._A = A
        self._A_strict = A - np.eye(nv)
        self._A_vi = A[self.vi]                                   # (30, nv)
        self._AsT_vi = self._A_strict.T[self.vi]                  # (30, nv)
        self._sel = np.eye(nv)[self.vi]                           # (30, nv) actuated-joint selector
        # Frames: the contact points (np) then the surface frames (nc).
        names = [p for c in contacts.contacts for p in c.points] + [c.frame for c in contacts.contacts]
        fids = [self.model.getFrameId(nm) for nm in names]
        frames = [self.model.frames[f] for f in fids]
        parents = [int(f.parentJoint) for f in frames]
        self._joints = sorted(set(parents))
        self._fj = np.array([self._joints.index(j) for j in parents])
        self._t_loc = np.array([f.placement.translation for f in frames])       # (nF, 3)
        self._R_loc = np.array([f.placement.rotation for f in frames[self.n_points:]])  # (nc, 3, 3)
        self._mask = np.array([_support_mask(self.model, j) for j in parents])   # (nF, nv)
        self._need_rates = bool(any(c.rate_mask(contacts.fixed_rates, contacts.hold_constants).any()
                                    for c in contacts.contacts))
        pc = contacts.point_contact
        self._pc = pc
        self._Winv = contacts.weight_inv[pc]                      # (np, 3, 3) W0^-1: W^-1 = gamma W0^-1
        ind = np.zeros((3 * self.n_points, self.nc))
        ind[np.arange(3 * self.n_points), np.repeat(pc, 3)] = 1.0
        self._ind = ind                                           # (3 np, nc) point rows -> contact
        self._I3 = np.tile(np.eye(3), (1, self.n_points))               # (3, 3 np)
        self.torque_rows = tuple(robot.joint_names)
        self.force_rows = tuple(contacts.force_names())
        self.friction_rows = tuple(contacts.friction_names())
        self.contact_rows = tuple(contacts.residual_names())

    @property
    def ncol(self) -> int:
        """Number of sample-level Jacobian columns, 3 nv + nc."""
        return 3 * self.nv + self.nc

    # -------------------------------------------------------------- Pinocchio pass
    def _pinocchio(self, q, v, a):
        """RNEA and its derivatives per sample (the only loop over samples), gathered as the kernel needs them.

        Returns ``D`` (n, nv); ``dD_base`` (n, 6, 3 nv): d D[:6] / d(q, v, a); ``dtau`` (n, 30, 3 nv + nc):
        d D[vi] / d(q, v, a) in SoT order with zero beta columns (the torque Jacobian is built in it);
        ``Jw`` (n, 6, nv): ``data.J`` (WORLD); ``H`` (n, n_joints, 4, 4): placements of the frames' parent
        joints. ``data.M`` is the full symmetric mass matrix after ``computeRNEADerivatives`` (Pinocchio 3+;
        tested in tests/test_dynamics.py).
        """
        n, nv, vi = q.shape[0], self.nv, self.vi
        model, data = self.model, self.data
        D = np.empty((n, nv))
        dD_base = np.empty((n, 6, 3 * nv))
        dtau = np.empty((n, vi.size, self.ncol))
        dtau[:, :, 3 * nv :] = 0.0
        Jw = np.empty((n, 6, nv))
        H = np.empty((n, len(self._joints), 4, 4))
        joints = self._joints
        rnead = pin.computeRNEADerivatives
        for s in range(n):
            rnead(model, data, q[s], v[s], a[s])
            D[s] = data.tau
            dq, dv, M = data.dtau_dq, data.dtau_dv, data.M
            dD_base[s, :, :nv] = dq[:6]
            dD_base[s, :, nv : 2 * nv] = dv[:6]
            dD_base[s, :, 2 * nv :] = M[:6]
            dtau[s, :, :nv] = dq[vi]
            dtau[s, :, nv : 2 * nv] = dv[vi]
            dtau[s, :, 2 * nv : 3 * nv] = M[vi]
            Jw[s] = data.J
            oMi = data.oMi
            for i, j in enumerate(joints):
                H[s, i] = oMi[j].homogeneous
        return D, dD_base, dtau, Jw, H

    # -------------------------------------------------------------- sample level
    def _force_distribution(self, q, p, Jp, gam, dgam, w, dw):
        """The contact forces of Appendix A (eq. .6-.9) and their Jacobians, at n samples: each point force
        F_i = gamma_c W0_i^-1 G_i^T lambda with Psi lambda = w, Psi = sum_i gamma_c G_i W0_i^-1 G_i^T, so that the
        forces balance the required wrench w (n, 6) about the root origin; G_i = [I; [r_i]x], r_i = p_i - q[0:3].

        ``q`` (n, nv) the postures, ``p`` (n, np, 3) the contact points (world), ``Jp`` (n, np, 3, nv) their
        translation Jacobians, ``gam`` / ``dgam`` (n, nc) the contacts' weights gamma and d gamma / d p (the share
        coefficients), ``w`` (n, 6) and ``dw`` (n, 6, ncol) the wrench and its Jacobian (``dw`` is used as
        scratch). Returns ``(F, dF, Ft, dFt, S)``: F (n, 3 np) and dF (n, 3 np, ncol) the forces [N], Ft = F /
        gamma and dFt (its share columns in p), S (n, 3, nv) = sum_i F_i x dr_i/dq (the torques' q-derivative of
        the forces' moment at fixed world forces)."""
        n, nv, npt = q.shape[0], self.nv, self.n_points
        r = p - q[:, None, 0:3]                                       # (n, np, 3)
        skr = skew(r)                                                 # (n, np, 3, 3)
        G = np.empty((n, 6, 3 * npt))
        G[:, 0:3] = self._I3
        G[:, 3:6] = skr.transpose(0, 2, 1, 3).reshape(n, 3, 3 * npt)
        g3 = np.repeat(gam[:, self._pc], 3, axis=1)                   # (n, 3 np) gamma of each force component
        G4 = G.reshape(n, 6, npt, 3).transpose(0, 2, 1, 3)            # (n, np, 6, 3)
        GA0 = (G4 @ self._Winv[None]).transpose(0, 2, 1, 3).reshape(n, 6, 3 * npt)   # (n, 6, 3 np) G W0^-1
        Psi = (GA0 * g3[:, None, :]) @ np.swapaxes(G, 1, 2)           # (n, 6, 6) sum gamma G W0^-1 G^T
        # One solve gives lambda and K0^T = Psi^-1 G W0^-1: Ft = K0 w (eq. 3.8 per unit gamma) and
        # dFt = K0 (dw - dPsi lambda) + ..., fewer right-hand sides than dlambda.
        try:
            sol = np.linalg.solve(Psi, np.concatenate((w[..., None], GA0), axis=2))   # (n, 6, 1 + 3 np)
        except np.linalg.LinAlgError as exc:
            raise InfeasibleError(f"singular contact wrench matrix Psi for contacts "
                                  f"{[c.name for c in self.contacts.contacts]}: {exc}") from None
        lam = sol[:, :, 0]                                            # (n, 6)
        K0 = np.swapaxes(sol[:, :, 1:], 1, 2)                         # (n, 3 np, 6)
        Ft_flat = np.einsum("nij,ni->nj", GA0, lam)                   # (n, 3 np) = W0^-1 G^T lambda
        F_flat = g3 * Ft_flat
        F = F_flat.reshape(n, npt, 3)

        # ---- force Jacobians: d(Psi lambda) = dw, Ft = W0^-1 G^T lambda, F = gamma Ft
        Rq = Jp.copy()
        Rq[..., 0:3] = 0.0                                            # dr/dq (n, np, 3, nv)
        Rq_flat = Rq.reshape(n, 3 * npt, nv)
        Y0 = (self._Winv[None] @ skew(lam[:, None, 3:6])) @ Rq        # (n, np, 3, nv) W0^-1 [lam_m]x dr
        Y0_flat = Y0.reshape(n, 3 * npt, nv)
        skF_flat = skew(F).transpose(0, 2, 1, 3).reshape(n, 3, 3 * npt)
        S = skF_flat @ Rq_flat                                        # (n, 3, nv) sum F x dr
        rhs = dw
        rhs[:, :, :nv] -= G @ (g3[..., None] * Y0_flat)
        rhs[:, 3:6, :nv] += S
        rhs[:, :, 3 * nv :] -= (G * Ft_flat[:, None, :]) @ self._ind  # d Psi / d gamma_c lambda = sum_c G Ft
        dFt = K0 @ rhs                                                # (n, 3 np, ncol) W0^-1 G^T dlambda
        dFt[:, :, :nv] += Y0_flat
        dF = g3[..., None] * dFt
        dF[:, :, 3 * nv :] += Ft_flat[:, :, None] * self._ind[None]
        dFt[:, :, 3 * nv :] *= dgam[:, None, :]                       # gamma columns -> p columns
        dF[:, :, 3 * nv :] *= dgam[:, None, :]

        return F_flat, dF, Ft_flat, dFt, S

    def _frame_kinematics(self, H: np.ndarray, Jw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The kernel's frames (the contact points, then the surface frames; nF of them) at n samples, from the
        placements ``H`` (n, n_joints, 4, 4) of their parent joints and ``Jw`` (n, 6, nv), ``data.J`` (WORLD):
        ``p`` (n, nF, 3) their world positions [m], ``Rj`` (n, nF, 3, 3) their parent joints' rotations and
        ``Jlin`` (n, nF, 3, nv) their translation Jacobians, support mask * (V0 - [p]x Z) (module docstring)."""
        Hf = H[:, self._fj]                                           # (n, nF, 4, 4) parent joint placements
        Rj = Hf[..., :3, :3]                                          # (n, nF, 3, 3)
        p = Hf[..., :3, 3] + np.einsum("nfij,fj->nfi", Rj, self._t_loc)   # (n, nF, 3)
        V0, Z = Jw[:, None, 0:3, :], Jw[:, None, 3:6, :]
        Jlin = skew(p) @ Z                                            # (n, nF, 3, nv) = mask (V0 - [p]x Z)
        np.subtract(V0, Jlin, out=Jlin)
        Jlin *= self._mask[None, :, None, :]
        return p, Rj, Jlin

    def _required_wrench(self, q: np.ndarray, D: np.ndarray, dD: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The wrench the contact forces must supply about the root origin p0 = q[0:3], w = [D[0:3]; E^-T D[3:6]]
        (n, 6) (world force [N], moment [N m]; E the Euler rate matrix), and its Jacobian dw (n, 6, ncol), zero
        share columns, from ``dD`` (n, 6, 3 nv) = d D[:6] / d(q, v, a): E^T du = dm - dE^T u."""
        n, nv, ncol = q.shape[0], self.nv, self.ncol
        E, dEy, dEp = euler_rate_matrix(q[:, 3:6])
        EiT = np.swapaxes(euler_rate_matrix_inverse(q[:, 3:6]), 1, 2)   # (n, 3, 3) E^-T, closed form
        u = np.einsum("nij,nj->ni", EiT, D[:, 3:6])                   # (n, 3) moment about p0, world
        w = np.concatenate((D[:, 0:3], u), axis=1)                    # (n, 6)
        dw = np.empty((n, 6, ncol))
        dw[:, 0:3, : 3 * nv] = dD[:, 0:3]
        dw[:, :, 3 * nv :] = 0.0
        rhs_u = dD[:, 3:6].copy()                                     # (n, 3, 3 nv)  E^T du = dm - dE^T u
        rhs_u[:, :, 3] -= np.einsum("nji,nj->ni", dEy, u)
        rhs_u[:, :, 4] -= np.einsum("nji,nj->ni", dEp, u)
        dw[:, 3:6, : 3 * nv] = EiT @ rhs_u
        return w, dw

    def _torques(self, D: np.ndarray, dtau: np.ndarray, Jw: np.ndarray, Jp_flat: np.ndarray, F_flat: np.ndarray,
                 dF: np.ndarray, S: np.ndarray) -> np.ndarray:
        """tau = D - J^T F (n, nv) [N m, N] with the contact forces ``F_flat`` (n, 3 np) (``Jp_flat`` (n, 3 np, nv)
        their points' Jacobians): the joint torques at vi, the base residual in the first 6. Completes in place
        the actuated torques' Jacobian ``dtau`` (n, 30, ncol), which holds d D[vi] (:meth:`_pinocchio`): the
        term -J[vi]^T dF, and at fixed world F the q-derivative -(d(J^T F)/dq)[vi] in closed form from the joint axes
        (the module docstring's T; ``S`` (n, 3, nv) = sum_i F_i x dr_i/dq, ``Jw`` (n, 6, nv) ``data.J``)."""
        vi, nv = self.vi, self.nv
        tau_full = D - np.einsum("nki,nk->ni", Jp_flat, F_flat)      # (n, nv)
        Zs = Jw[:, 3:6, :]                                            # (n, 3, nv)
        # -(d(J^T F)/dq)[vi]: QZ[a, b] = S[:, a] . z_b = -(Q^T Z)[a, b], rows a in vi, and its transpose.
        S_vi, Z_vi = S[:, :, vi], Zs[:, :, vi]                        # (n, 3, 30)
        T_act = (self._A_vi * (np.swapaxes(S_vi, 1, 2) @ Zs)
                 + self._AsT_vi * (np.swapaxes(Z_vi, 1, 2) @ S))      # (n, 30, nv)
        dtau -= np.swapaxes(Jp_flat[:, :, vi], 1, 2) @ dF             # (n, 30, ncol), dD[vi] from _pinocchio
        dtau[:, :, :nv] += T_act
        return tau_full

    def _friction_rows(self, F: np.ndarray, dF: np.ndarray, Ft_flat: np.ndarray, dFt: np.ndarray, gam: np.ndarray,
                       dgam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The friction rows (:func:`~pipeline.model.contact.friction_values`) on the forces Ff they bound: F (n, np,
        3) itself (share "beta"), or Gamma Ft (share "gamma": defined at zero load, see the module docstring),
        Gamma = sum_c gamma_c, d(Gamma Ft) = Gamma dFt + Ft dGamma, dGamma / dgamma_c = 1. Returns (Ff (n, np, 3),
        dFf (n, 3 np, ncol), the rows (n, np kf), their Jacobian (n, np kf, ncol)), kf rows per point."""
        n, nv, npt, ncol = F.shape[0], self.nv, self.n_points, self.ncol
        if self.share == "gamma":
            Gam = gam.sum(axis=1)                                     # (n,)
            dFf = Gam[:, None, None] * dFt
            dFf[:, :, 3 * nv :] += Ft_flat[:, :, None] * dgam[:, None, :]
            Ff = (Gam[:, None] * Ft_flat).reshape(n, npt, 3)
        else:
            Ff, dFf = F, dF
        g, dg_dF = friction_values(self.contacts, Ff)                 # (n, np, k), (n, np, k, 3)
        kf = g.shape[-1]
        dfric = (dg_dF @ dFf.reshape(n, npt, 3, ncol)).reshape(n, npt * kf, ncol)
        return Ff, dFf, g.reshape(n, npt * kf), dfric

    def _surface_residuals(self, p: np.ndarray, Rj: np.ndarray, Jlin: np.ndarray, Jw: np.ndarray,
                           v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The contact residuals of the surface frames (:func:`~pipeline.model.contact.contact_residuals`) and their
        Jacobian (n, nr, ncol), from the frames' positions ``p``, parent rotations ``Rj`` and translation
        Jacobians ``Jlin`` (:meth:`_frame_kinematics`), ``Jw`` (n, 6, nv) ``data.J`` and the velocities ``v``
        (n, nv); with rate rows, the q-derivatives of the frames' linear and angular velocities (the module
        docstring's identities)."""
        npt = self.n_points
        Z, Zs = Jw[:, None, 3:6, :], Jw[:, 3:6, :]
        Js = Jlin[:, npt:]                                            # (n, nc, 3, nv)
        Jang = self._mask[None, npt:, None, :] * Z                    # (n, nc, 3, nv)
        Rs = Rj[:, npt:] @ self._R_loc                                # (n, nc, 3, 3)
        dpdot = domega = None
        if self._need_rates:
            vb = v[:, None, None, :]
            U = (Js * vb) @ self._A                                   # (n, nc, 3, nv)
            W = (Zs * v[:, None, :]) @ self._A_strict.T               # (n, 3, nv) parent angular velocity
            dpdot = _cross_cols(Z, U) + _cross_cols(W[:, None], Js)
            domega = _cross_cols(Z, (Jang * vb) @ self._A)
        return contact_residuals(self.contacts, p[:, npt:], Rs, Js, Jang, v, dpdot, domega, n_cols=self.ncol)

    def evaluate(self, q, v, a, beta) -> SampleEval:
        """All families at n samples: ``q``, ``v``, ``a`` (n, nv) [rad, rad/s, rad/s^2; Pinocchio order],
        ``beta`` (n, nc): the contacts' share coefficients p (:attr:`share`: beta > 0, or gamma >= 0); the
        Jacobians' last nc columns are with respect to them. 1-D inputs are one sample. See :class:`SampleEval`."""
        q, v, a = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, v, a))
        beta = np.atleast_2d(np.asarray(beta, dtype=float))
        n, nv, nc, npt = q.shape[0], self.nv, self.nc, self.n_points
        if q.shape[1] != nv or v.shape != q.shape or a.shape != q.shape or beta.shape != (n, nc):
            raise ValueError(f"expected q, v, a of shape ({n}, {nv}) and beta ({n}, {nc}); got "
                             f"{q.shape}, {v.shape}, {a.shape}, {beta.shape}")
        gam, dgam = share_weights(beta, self.share)                   # (n, nc) gamma and d gamma / d p
        D, dD, dtau, Jw, H = self._pinocchio(q, v, a)
        # ---- frame kinematics from data.J (WORLD) and the parent joints' placements
        p, Rj, Jlin = self._frame_kinematics(H, Jw)
        Jp = Jlin[:, :npt]                                            # (n, np, 3, nv)
        Jp_flat = Jp.reshape(n, 3 * npt, nv)
        # ---- forces (Appendix A) balancing the required wrench about the root origin
        w, dw = self._required_wrench(q, D, dD)
        F_flat, dF, Ft_flat, dFt, S = self._force_distribution(q, p[:, :npt], Jp, gam, dgam, w, dw)
        F = F_flat.reshape(n, npt, 3)
        # ---- torques: tau = D - J^T F, d/dq adds -d(J^T F)/dq at fixed world F
        tau_full = self._torques(D, dtau, Jw, Jp_flat, F_flat, dF, S)
        # ---- friction, on F (share "beta") or on Gamma Ft (share "gamma"); contact residuals of the surface frames
        Ff, dFf, fric, dfric = self._friction_rows(F, dF, Ft_flat, dFt, gam, dgam)
        cval, cjac = self._surface_residuals(p, Rj, Jlin, Jw, v)

        return SampleEval(
            torque=SampleFamily("torque", self.torque_rows, tau_full[:, self.vi], dtau, nv),
            force=SampleFamily("force", self.force_rows, F_flat, dF, nv),
            friction=SampleFamily("friction", self.friction_rows, fric, dfric, nv),
            contact=SampleFamily("contact", self.contact_rows, cval, cjac, nv),
            forces=F,
            base_residual=tau_full[:, :6],
            friction_force=(SampleFamily("friction_force", self.force_rows, Ff.reshape(n, 3 * npt), dFf, nv)
                            if self.share == "gamma" else None),
        )._with_friction_force()

    # -------------------------------------------------------------- interval level
    def evaluate_intervals(self, layout, P, beta_coef, intervals, tau, *, families=None) -> IntervalEval:
        """Families at normalized times ``tau`` (ns,) of each interval in ``intervals`` (one phase).

        ``layout``: :class:`~pipeline.trajectory.bspline.SplineLayout`; ``P``: control points (n_ctrl, nv), columns in
        Pinocchio v order; ``beta_coef``: (nc, 2) beta of each contact at the phase start and end (beta is
        linear in time over the phase, so at fixed (j, tau) it does not depend on the durations).
        ``families``: names (of :data:`INTERVAL_FAMILIES`) to chain to the parameters, default all; the
        others are None (the sample-level ones stay in ``sample``). Samples are ordered interval-major:
        n = len(intervals) * ns. See :class:`IntervalEval`.
        """
        wanted = INTERVAL_FAMILIES if families is None else tuple(families)
        for f in wanted:
            if f not in INTERVAL_FAMILIES:
                raise ValueError(unknown_name_message("family", f, INTERVAL_FAMILIES))
        js = np.atleast_1d(np.asarray(intervals, dtype=int))
        phases = {layout.phase_of_interval(int(j)) for j in js}
        if len(phases) != 1:
            raise ValueError(f"intervals {js.tolist()} span phases {sorted(phases)}; give one phase's intervals")
        P = np.asarray(P, dtype=float)
        if P.shape != (layout.n_ctrl, self.nv):
            raise ValueError(f"control points must have shape ({layout.n_ctrl}, {self.nv}), got {P.shape}")
        bc = np.asarray(beta_coef, dtype=float)
        if bc.shape != (self.nc, 2):
            raise ValueError(f"beta_coef must have shape ({self.nc}, 2), got {bc.shape}")
        tau = np.atleast_1d(np.asarray(tau, dtype=float))
        ns, nv, K = tau.size, self.nv, layout.n_phases
        bases = [layout.basis(int(j), tau, 3) for j in js]
        N = np.concatenate([b.N for b in bases], axis=1)              # (4, n, 4) [s^-r]
        dN = np.concatenate([b.dN_dT for b in bases], axis=1)         # (4, n, 4, K)
        ctrl = np.repeat(np.array([b.ctrl for b in bases]), ns, axis=0)  # (n, 4)
        Pa = P[ctrl]                                                  # (n, 4, nv)
        X = np.einsum("rsc,sci->rsi", N, Pa)                          # (4, n, nv) q, v, a, jerk
        dX = np.swapaxes(Pa, 1, 2)[None] @ dN                         # (4, n, nv, K)
        m = layout.intervals_per_phase
        sig = ((np.repeat(js, ns) % m) + np.tile(tau, js.size)) / m   # (n,) normalized phase time
        lin = np.stack((1.0 - sig, sig), axis=-1)                     # (n, 2) d beta / d coef
        beta = lin @ bc.T                                             # (n, nc)
        ev = self.evaluate(X[0], X[1], X[2], beta)

        NT = np.swapaxes(N[:3], 0, 1).transpose(0, 2, 1)[:, None]  # (n, 1, 4, 3) d(q, v, a)/dP, transposed
        dXf = np.swapaxes(dX[:3], 0, 1).reshape(-1, 3 * nv, K)       # (n, 3 nv, K) d(q, v, a)/dT

        def chain(name, rows, value, jac) -> IntervalFamily:
            nn, mm = jac.shape[:2]
            d_ctrl = NT @ jac[..., : 3 * nv].reshape(nn, mm, 3, nv)  # (n, m, 4, nv)
            d_T = jac[..., : 3 * nv] @ dXf                            # (n, m, K)
            d_beta = jac[..., 3 * nv :, None] * lin[:, None, None, :]  # (n, m, nc, 2)
            return IntervalFamily(name, rows, value, d_ctrl, d_beta, d_T)

        fam = dict.fromkeys(INTERVAL_FAMILIES)
        for f in (ev.torque, ev.force, ev.friction, ev.contact):
            if f.name in wanted:
                fam[f.name] = chain(f.name, f.rows, f.value, f.jac)
        t = ev.torque.value
        if "cost_torque" in wanted:
            fam["cost_torque"] = chain("cost_torque", ("sum_tau2",), np.sum(t * t, axis=1)[:, None],
                                       2.0 * (t[:, None, :] @ ev.torque.jac))
        n = X.shape[1]
        vi = self.vi
        jerk = X[3][:, vi]                                            # (n, 30)
        dJ_dT = dX[3][:, vi]                                          # (n, 30, K)
        if "jerk" in wanted:
            jd_ctrl = N[3][:, None, :, None] * self._sel[None, :, None, :]  # (n, 30, 4, nv) d jerk_r/d P[c, vi[r]]
            fam["jerk"] = IntervalFamily("jerk", self.torque_rows, jerk, jd_ctrl,
                                         np.zeros((n, vi.size, self.nc, 2)), dJ_dT)
        if "cost_jerk" in wanted:
            cj_ctrl = (2.0 * N[3])[:, None, :, None] * (jerk @ self._sel)[:, None, None, :]   # (n, 1, 4, nv)
            fam["cost_jerk"] = IntervalFamily("cost_jerk", ("sum_jerk2",), np.sum(jerk * jerk, axis=1)[:, None],
                                              cj_ctrl, np.zeros((n, 1, self.nc, 2)),
                                              2.0 * (jerk[:, None, :] @ dJ_dT))
        return IntervalEval(**fam, interval=np.repeat(js, ns), tau=np.tile(tau, js.size), ctrl=ctrl, beta=beta,
                            sample=ev)

    def evaluate_interval(self, layout, P, beta_coef, j: int, tau, *, families=None) -> IntervalEval:
        """:meth:`evaluate_intervals` on the single interval ``j``: n = ns."""
        return self.evaluate_intervals(layout, P, beta_coef, [j], tau, families=families)
