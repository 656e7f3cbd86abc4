"""Second derivatives of the phase kernel: the Hessian of a weighted sum of its outputs at one sample.

IPOPT's Newton step needs the Hessian of the Lagrangian. Its curvature comes from the sample-level functions of
:class:`pipeline.model.dynamics.DynamicsKernel` (torques, contact forces, contact residuals) of ``z = (q, v, a, beta)``:
the spline layer above them is linear in the control points (the duration terms are added in
:mod:`pipeline.sip.problem`). This module gives, per sample, the exact Hessian in z of a *linear* functional of those
outputs,

    l(z) = mu_tau . tau(z) + nu . Ff(z) + mu_res . residual(z),

``Ff`` the forces the friction rows are on (the kernel's ``friction_force``: the contact forces F with share
"beta", Gamma F / gamma_c with share "gamma", :mod:`pipeline.model.dynamics`; the last nc entries
of z are the share coefficients of :attr:`~pipeline.model.dynamics.DynamicsKernel.share`). The quadratic functions of
them (the friction rows, quadratic in Ff; the cost |tau|^2) are reduced to it by the chain rule in
:mod:`pipeline.sip.problem`: Hess phi(Ff(z)) = J_Ff^T (Hess phi) J_Ff + Hess (grad phi . Ff), with the first derivatives
from the kernel (differentiating them here instead makes the expression about three times larger,
docs/decisions.md).

Why CasADi here and not Pinocchio: the PyPI Pinocchio has no ``pinocchio.casadi``, its Python bindings expose no
second-order algorithm, and those of its C++ cover the RNEA alone, not the contact-force distribution of Appendix A
that every torque and friction row goes through. So the sample-level functions are written once more, in CasADi
SX, from the same Pinocchio model (joint placements, axes, inertias, frames) and the same
:class:`~pipeline.model.contact.PhaseContacts`, and CasADi differentiates them twice. The values, Jacobians and
therefore the NLP stay those of the Pinocchio kernel; this mirror only supplies curvature, and
``tests/test_second_order.py`` checks it against the kernel: values and first derivatives to round-off, Hessians
against finite differences of the kernel's exact Jacobians.

One approximation, on purpose: the orientation residual ``log3(R_t^T R)`` is taken as ``(1 + |w|^2 / 6) w`` with
``w = vee(R_t^T R - R^T R_t) / 2`` (= sin(theta) n): the series of log3 to third order, smooth at the identity
where the contacts are held (|theta| <= 5e-4 rad), where the exact log3 has a removable 0/0.

The residual rows are the kernel's, rates included (``contacts.residual_blocks``: the velocity blocks of the constant
components and, with ``PhaseContacts(fixed_rates=True)``, of the fixed ones).

Model: the ZYX-root robot (all joints 1-DoF revolute or prismatic, nq == nv). The recursive Newton-Euler runs in
the joints' own frames (Featherstone's form, :func:`_local_rnea`: constant inertias and motion subspaces, half
the second-derivative graph of a world-frame form). The frames, velocities and Jacobian columns the other rows
need are written at the world origin, [linear; angular] as in Pinocchio (:func:`_kinematics`): joint i's motion
subspace is ``S_i = [o_i x z_i; z_i]`` (revolute, world axis z_i through o_i) or ``[z_i; 0]`` (prismatic), and
``V_i = V_parent + S_i v_i``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

_AXES = {"RX": (0, True), "RY": (1, True), "RZ": (2, True), "PX": (0, False), "PY": (1, False), "PZ": (2, False)}


def _rot(axis: int, th):
    c, s = ca.cos(th), ca.sin(th)
    if axis == 0:
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if axis == 1:
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def _kinematics(model, q):
    """World placements (oR, op) of every joint frame after its motion and the motion subspaces S (at the world
    origin, [linear; angular]) of the ZYX-root model at the SX configuration q: lists indexed by joint."""
    nj = model.njoints
    oR, op, S = [None] * nj, [None] * nj, [None] * nj
    oR[0], op[0] = ca.SX.eye(3), ca.SX.zeros(3)
    for i in range(1, nj):
        jm = model.joints[i]
        kind = jm.shortname().removeprefix("JointModel")
        if kind not in _AXES or jm.nv != 1:
            raise ValueError(f"second-order terms need 1-DoF revolute/prismatic joints, got {kind} at joint {i}")
        ax, revolute = _AXES[kind]
        par, Mi, iv = model.parents[i], model.jointPlacements[i], jm.idx_v
        R = oR[par] @ ca.DM(Mi.rotation)
        p = op[par] + oR[par] @ ca.DM(Mi.translation)
        zi = R[:, ax]
        if revolute:
            R = R @ _rot(ax, q[iv])
            S[i] = ca.vertcat(ca.cross(p, zi), zi)
        else:
            p = p + zi * q[iv]
            S[i] = ca.vertcat(zi, ca.SX.zeros(3))
        oR[i], op[i] = R, p
    return oR, op, S


class PointHessian:
    """Second derivatives of a point fixed in a joint's frame, projected on a direction: the Hessian in q of
    ``n . p(q)`` with ``p = o_j(q) + R_j(q) r`` (r in joint j's frame): the fixed-point part of a distance's curvature
    (:meth:`pipeline.collision.distance.CollisionModel.core_hessian`) and the region rows'.

    Closed form over the joints s of j's support (root first), each with world axis z_s through o_s: the point's
    velocity column is u_s = z_s x (p - o_s) (revolute) or z_s (prismatic), and a revolute joint i turns every
    column below it, d u_k / d q_i = z_i x u_k for i at or above k (a prismatic one moves none), so

        H[i, k] = H[k, i] = n . (z_i x u_k) = (n x z_i) . u_k    (i at or above k; revolute i, else 0).

    Why not CasADi, as the kernel's mirror: one such Hessian is asked for per point and collision row, and a
    CasADi call costs more than this closed form (``tests/test_second_order.py`` checks it against CasADi's).
    """

    def __init__(self, model):
        import pinocchio as pin

        self.model, self._data = model, model.createData()
        self._jacobians = pin.computeJointJacobians
        self._key: bytes | None = None
        self._support: dict[int, np.ndarray] = {}
        self._flat: dict[int, np.ndarray] = {}       # flat (nv, nv) indices of the support's block
        self._upper: dict[int, np.ndarray] = {}      # its upper triangle (i at or above k)
        for j in range(1, model.njoints):
            joints = [int(s) for s in model.supports[j] if s > 0]
            if any(model.joints[s].shortname().removeprefix("JointModel") not in _AXES or model.joints[s].nv != 1
                   for s in joints):
                raise ValueError(f"point Hessians need 1-DoF revolute/prismatic joints on joint {j}'s support")
            iv = self._support[j] = np.array([model.joints[s].idx_v for s in joints])   # root first
            self._flat[j] = (iv[:, None] * model.nv + iv[None, :]).ravel()
            self._upper[j] = np.triu(np.ones((iv.size, iv.size), dtype=bool))

    def __call__(self, joint: int, q: np.ndarray, r: np.ndarray, n: np.ndarray) -> np.ndarray:
        """(nv, nv) Hessian of n . p at q for the point r of joint ``joint`` (0, the world: zero)."""
        H = np.zeros((self.model.nv, self.model.nv))
        if joint == 0:
            return H
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if key != self._key:                       # the same posture is asked for by both bodies of a pair
            self._jacobians(self.model, self._data, q)
            self._key = key
        iv = self._support[joint]
        # the world Jacobian's columns: [v_s; w_s] at the world origin, w_s = z_s (revolute) or 0 (prismatic),
        # so the point's column is u_s = v_s + w_s x p and n x z_s is n x w_s
        J = self._data.J[:, iv].T                                             # (L, 6)
        M_j = self._data.oMi[int(joint)]
        p = M_j.rotation @ np.asarray(r, dtype=float) + M_j.translation
        w = J[:, 3:]
        u = J[:, :3] + _cross(w, np.broadcast_to(p, w.shape))                 # (L, 3)
        A = _cross(np.broadcast_to(np.asarray(n, dtype=float), w.shape), w)   # (L, 3)
        P = A @ u.T                                                           # [i, k], valid for i at or above k
        H.flat[self._flat[joint]] = np.where(self._upper[joint], P, P.T).ravel()
        return H


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b of two (k, 3) arrays (np.cross's axis handling costs more than the product at this size)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _spd_solve(A, b):
    """A^-1 b for a symmetric positive definite (k x k) SX matrix by an unrolled Cholesky factorization: far
    smaller expressions (and second derivatives) than CasADi's generic symbolic ``solve`` (a QR)."""
    k = A.shape[0]
    L = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i + 1):
            s = A[i, j] - sum((L[i][t] * L[j][t] for t in range(j)), ca.SX(0))
            L[i][j] = ca.sqrt(s) if i == j else s / L[j][j]
    y = [None] * k
    for i in range(k):
        y[i] = (b[i] - sum((L[i][t] * y[t] for t in range(i)), ca.SX(0))) / L[i][i]
    x = [None] * k
    for i in reversed(range(k)):
        x[i] = (y[i] - sum((L[t][i] * x[t] for t in range(i + 1, k)), ca.SX(0))) / L[i][i]
    return ca.vertcat(*x)


def _vee_skew_part(R):
    return 0.5 * ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])


def _joint_transform(model, i: int, q):
    """Joint i's placement in its parent's frame after its motion, (R (3, 3), p (3,)) SX: a child frame point x
    is R x + p in the parent frame."""
    jm = model.joints[i]
    ax, revolute = _AXES[jm.shortname().removeprefix("JointModel")]
    Mi = model.jointPlacements[i]
    if revolute:
        return ca.DM(Mi.rotation) @ _rot(ax, q[jm.idx_v]), ca.DM(Mi.translation)
    return ca.DM(Mi.rotation), ca.DM(Mi.translation) + ca.DM(Mi.rotation)[:, ax] * q[jm.idx_v]


def _local_rnea(model, q, v, a):
    """Pinocchio's RNEA rnea(q, v, a) (nv,) as a CasADi SX graph in the joints' own frames (Featherstone's form):
    V_i = X_i V_parent + S_i v_i, A_i = X_i A_parent + S_i a_i + (V_i x S_i) v_i with A_0 = -g, f_i = I_i A_i +
    V_i x* I_i V_i, D_i = S_i . f_i and f_parent += X_i^* f_i, where X_i (R, p) is the joint's placement in its
    parent (:func:`_joint_transform`), S_i the constant unit subspace ([0; e_axis] revolute, [e_axis; 0]
    prismatic) and I_i the body's constant spatial inertia. Why here and not at the world origin: the inertias and
    subspaces stay constant, so the graph and its second derivatives are about half as large (the world-origin
    form rotates every inertia, R I R^T)."""
    nj = model.njoints
    V, A, f, X, S = [ca.SX.zeros(6)] * nj, [None] * nj, [None] * nj, [None] * nj, [None] * nj
    A[0] = ca.vertcat(-ca.DM(model.gravity.linear), ca.DM.zeros(3))
    for i in range(1, nj):
        jm = model.joints[i]
        ax, revolute = _AXES[jm.shortname().removeprefix("JointModel")]
        R, p = X[i] = _joint_transform(model, i, q)
        S[i] = ca.DM.zeros(6)
        S[i][(3 if revolute else 0) + ax] = 1.0
        par = model.parents[i]

        def motion(m, R=R, p=p):          # parent-frame spatial motion [lin; ang] -> this frame
            return ca.vertcat(R.T @ (m[:3] + ca.cross(m[3:], p)), R.T @ m[3:])

        V[i] = motion(V[par]) + S[i] * v[jm.idx_v]
        w_, u_ = V[i][3:], V[i][:3]
        VxS = ca.vertcat(ca.cross(w_, S[i][:3]) + ca.cross(u_, S[i][3:]), ca.cross(w_, S[i][3:]))
        A[i] = motion(A[par]) + S[i] * a[jm.idx_v] + VxS * v[jm.idx_v]
        I6 = ca.DM(model.inertias[i].matrix())
        h = I6 @ V[i]
        f[i] = I6 @ A[i] + ca.vertcat(ca.cross(w_, h[:3]), ca.cross(u_, h[:3]) + ca.cross(w_, h[3:]))
    D = [None] * model.nv
    for i in range(nj - 1, 0, -1):
        D[model.joints[i].idx_v] = ca.dot(S[i], f[i])
        par = model.parents[i]
        if par > 0:
            R, p = X[i]
            fl = R @ f[i][:3]
            f[par] = f[par] + ca.vertcat(fl, R @ f[i][3:] + ca.cross(p, fl))
    return ca.vertcat(*D)


def _rnea_graph(model, q, v, a):
    """Pinocchio's RNEA and the kinematics the other rows need, as CasADi SX graphs: ``(D, V, S, oR, op)`` with D
    (nv,) the generalized forces rnea(q, v, a) (:func:`_local_rnea`), and per joint, at the world origin (spatial
    vectors [linear; angular], world frame): V the spatial velocities (V_i = V_parent + S_i v_i), S the motion
    subspaces and oR, op the placements (:func:`_kinematics`)."""
    oR, op, S = _kinematics(model, q)
    V = [None] * model.njoints
    V[0] = ca.SX.zeros(6)
    for i in range(1, model.njoints):
        V[i] = V[model.parents[i]] + S[i] * v[model.joints[i].idx_v]
    return _local_rnea(model, q, v, a), V, S, oR, op


def _residual_graph(contacts, pf, Rf, V, jf, npt: int):
    """The contact residual rows (in the order of ``contacts.residual_blocks``: positions, orientations, linear and
    angular rates of the surface frames) as a CasADi SX graph, from the frames' positions ``pf`` and rotations
    ``Rf`` (points first, then the ``npt``-th on: surface frames), the joints' spatial velocities ``V`` and each
    frame's joint ``jf``. Returns (rows (nr,), nr)."""
    nr = sum(b[0].size for b in contacts.residual_blocks)
    res = [None] * nr
    for blk, (rows, cis, comps) in enumerate(contacts.residual_blocks):
        for row, ci, comp in zip(rows, cis, comps):
            ci, comp = int(ci), int(comp)
            RtT = ca.DM(contacts.target_rotation_T[ci])
            s = npt + ci
            if blk == 0:
                e = RtT @ (pf[s] - ca.DM(contacts.target_position[ci]))
            elif blk == 1:
                wv = _vee_skew_part(RtT @ Rf[s])
                e = (1.0 + ca.dot(wv, wv) / 6.0) * wv
            elif blk == 2:
                Vj = V[jf[s]]
                e = RtT @ (Vj[:3] + ca.cross(Vj[3:], pf[s]))
            else:
                e = RtT @ V[jf[s]][3:]
            res[int(row)] = e[comp]
    res = ca.vertcat(*res) if nr else ca.SX(0, 1)
    return res, nr


def _frame_graph(model, contacts, oR: list, op: list) -> tuple[list, list, list[int]]:
    """The kernel's frames (the contact points, then the contacts' surface frames) from the joints' world
    placements ``oR``, ``op`` (SX, per joint): their world positions pf (3,) and rotations Rf (3, 3), SX, and
    their parent joints jf."""
    names = [pt for ct in contacts.contacts for pt in ct.points] + [ct.frame for ct in contacts.contacts]
    pf, Rf, jf = [], [], []
    for nm in names:
        fr = model.frames[model.getFrameId(nm)]
        j = int(fr.parentJoint)
        pf.append(op[j] + oR[j] @ ca.DM(fr.placement.translation))
        Rf.append(oR[j] @ ca.DM(fr.placement.rotation))
        jf.append(j)
    return pf, Rf, jf


def _force_graph(contacts, share: str, q, w, beta, pf: list, npt: int) -> tuple[list, list]:
    """The contact forces of Appendix A as a CasADi SX graph, as :meth:`DynamicsKernel.evaluate` computes them:
    F_k = gamma_c W0_k^-1 G_k^T lambda, Psi lambda = w, Psi = sum_k gamma_c G_k W0_k^-1 G_k^T, G_k = [I; [r_k]x],
    r_k = pf[k] - q[0:3], for the required wrench ``w`` (6,) about the root origin and the share coefficients
    ``beta`` (nc,) (``share`` "beta": gamma = 1 / beta; "gamma": gamma = beta). Returns (F, Ff) per point (3,):
    the forces [N] and those the friction rows are on (F, or Gamma F / gamma_c with share "gamma")."""
    pc = contacts.point_contact
    gam = 1.0 / beta if share == "beta" else beta         # contact weights gamma (nc,)
    Gs = []
    Psi = ca.SX.zeros(6, 6)
    for k in range(npt):
        r = pf[k] - q[0:3]
        G = ca.vertcat(ca.SX.eye(3), ca.skew(r))
        Psi += gam[int(pc[k])] * (G @ ca.DM(contacts.weight_inv[pc[k]]) @ G.T)
        Gs.append(G)
    lam = _spd_solve(Psi, w)
    Ft = [ca.DM(contacts.weight_inv[pc[k]]) @ Gs[k].T @ lam for k in range(npt)]   # per unit weight
    F = [gam[int(pc[k])] * Ft[k] for k in range(npt)]
    Gam = ca.sum1(gam)
    Ff = [Gam * f for f in Ft] if share == "gamma" else F   # what the friction rows are on
    return F, Ff


def _torque_graph(model, D, S: list, pf: list, jf: list[int], F: list, vi) -> ca.SX:
    """The actuated joints' torques (SoT order: the DoFs ``vi``) as a CasADi SX graph: D - sum_k J_k^T F_k over
    the contact points, J_k^T F_k = S_a . [F_k; p_k x F_k] for every DoF a supporting point k's body (``S`` the
    joints' motion subspaces, ``pf``, ``jf`` the points' positions and joints). The wrenches [F; p x F] (world
    origin) are summed per joint and up the tree first, as the RNEA's backward pass does: one product per
    supporting DoF instead of one per DoF and point."""
    phi: list = [None] * model.njoints
    for k in range(len(F)):
        w = ca.vertcat(F[k], ca.cross(pf[k], F[k]))
        phi[jf[k]] = w if phi[jf[k]] is None else phi[jf[k]] + w
    ext = [ca.SX(0)] * model.nv
    for i in range(model.njoints - 1, 0, -1):
        if phi[i] is None:
            continue
        ext[model.joints[i].idx_v] = ca.dot(S[i], phi[i])
        par = model.parents[i]
        if par > 0:
            phi[par] = phi[i] if phi[par] is None else phi[par] + phi[i]
    tau_full = D - ca.vertcat(*ext)
    return tau_full[[int(i) for i in vi]]


def _friction_graph(contacts, Ff: list) -> ca.SX:
    """The friction rows of the contact points as a CasADi SX graph, on the forces ``Ff`` (world frame) in each
    environment body's frame: the cone (-Fn, |Ft|^2 - (mu Fn)^2) or the 4-face pyramid inscribed in it, the
    values of :func:`pipeline.model.contact.friction_values`."""
    pc = contacts.point_contact
    fric = []
    for k in range(len(Ff)):
        Fl = ca.DM(contacts.env_rotation[pc[k]]).T @ Ff[k]
        mu = float(contacts.friction[pc[k]])
        if contacts.friction_form == "cone":
            fric += [-Fl[2], Fl[0] ** 2 + Fl[1] ** 2 - (mu * Fl[2]) ** 2]
        else:
            mp = mu / np.sqrt(2.0)
            fric += [Fl[0] - mp * Fl[2], -Fl[0] - mp * Fl[2], Fl[1] - mp * Fl[2], -Fl[1] - mp * Fl[2]]
    return ca.vertcat(*fric)


class SampleHessian:
    """Per-sample Hessian of the phase kernel's weighted outputs (see the module docstring).

    ``kernel``: the phase's :class:`~pipeline.model.dynamics.DynamicsKernel`. Per sample: ``z`` = (q, v, a, p),
    (3 nv + nc,), p the share coefficients; weights ``mu_tau`` (30,) on the torques (SoT order), ``nu`` (3 np,) on
    the friction forces Ff (world frame; the kernel's ``friction_force``),
    ``mu_res`` on the contact residuals (the kernel's row orders). :attr:`values` (z -> tau, F, friction,
    residual) is the mirror itself, for the tests.
    """

    def __init__(self, kernel):
        model = kernel.model
        contacts = kernel.contacts
        nv, nc, npt = model.nv, kernel.nc, kernel.n_points
        self.nv, self.nc, self.nz = nv, nc, 3 * nv + nc
        z = ca.SX.sym("z", self.nz)
        q, v, a, beta = z[:nv], z[nv:2 * nv], z[2 * nv:3 * nv], z[3 * nv:]
        # ---- kinematics (world origin) and RNEA (joint frames)
        D, V, S, oR, op = _rnea_graph(model, q, v, a)
        # ---- frames: contact points, then surface frames
        pf, Rf, jf = _frame_graph(model, contacts, oR, op)
        # ---- forces (Appendix A), as DynamicsKernel.evaluate
        Ei = self._euler_rate_inverse(q[3], q[4])
        w = ca.vertcat(D[0:3], Ei.T @ D[3:6])
        F, Ff = _force_graph(contacts, kernel.share, q, w, beta, pf, npt)
        # ---- torques and friction
        tau = _torque_graph(model, D, S, pf, jf, F, kernel.vi)
        fric = _friction_graph(contacts, Ff)
        # ---- contact residuals, rows as contacts.residual_blocks
        res, nr = _residual_graph(contacts, pf, Rf, V, jf, npt)
        self.n_fric, self.n_res, self.n_force = fric.numel(), res.numel(), 3 * npt
        Fv, Ffv = ca.vertcat(*F), ca.vertcat(*Ff)
        mt = ca.SX.sym("mu_tau", tau.numel())
        nu = ca.SX.sym("nu_force", self.n_force)
        mr = ca.SX.sym("mu_res", self.n_res)
        ell = ca.dot(mt, tau) + ca.dot(nu, Ffv) + (ca.dot(mr, res) if nr else 0)
        self.values = ca.Function("kernel_values", [z], [tau, Fv, fric, res, Ffv], ["z"],
                                  ["tau", "force", "friction", "residual", "friction_force"])
        self.hessian_fn = ca.Function("linear_functional_hessian", [z, mt, nu, mr], [ca.hessian(ell, z)[0]])
        self._mapped: dict[int, ca.Function] = {}

    @staticmethod
    def _euler_rate_inverse(yaw, pitch):
        cy, sy, cp, tp = ca.cos(yaw), ca.sin(yaw), ca.cos(pitch), ca.tan(pitch)
        return ca.vertcat(ca.horzcat(cy * tp, sy * tp, 1), ca.horzcat(-sy, cy, 0), ca.horzcat(cy / cp, sy / cp, 0))

    def hessian(self, z: np.ndarray, mu_tau: np.ndarray, nu_force: np.ndarray, mu_res: np.ndarray) -> np.ndarray:
        """Hessians in z of ``mu_tau . tau + nu_force . Ff + mu_res . residual`` at n samples: ``z`` (n, nz),
        ``mu_tau`` (n, 30), ``nu_force`` (n, 3 np) (on the friction forces Ff, world frame, the kernel's point
        order), ``mu_res`` (n, nr);
        returns (n, nz, nz). Evaluated on two threads."""
        n = z.shape[0]
        ev = self._mapped.get(n)
        if ev is None:
            ev = self._mapped[n] = _BufferedCall(self.hessian_fn.map(n, "thread", 2))
        vals = ev(z, mu_tau, nu_force, mu_res)
        H = np.zeros((n, self.nz, self.nz))
        H[ev.col // self.nz, ev.row, ev.col % self.nz] = vals
        return H


class _BufferedCall:
    """A CasADi function evaluated in place on numpy buffers (``Function.buffer``): no DM conversions, which cost
    as much as a quarter of the evaluation for these outputs. Inputs are dense; the output's nonzeros come back in
    its sparsity order, with their (row, col) in :attr:`row`, :attr:`col`."""

    def __init__(self, fn: ca.Function):
        self._buf, self._eval = fn.buffer()
        self._args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._res = np.zeros(fn.nnz_out(0))
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self._res))
        self.row, self.col = (np.asarray(v, dtype=int) for v in fn.sparsity_out(0).get_triplet())

    def __call__(self, *arrays) -> np.ndarray:
        for a, x in zip(self._args, arrays):
            a[:] = np.ascontiguousarray(x, dtype=float).ravel()      # (n, k) row-major = (k, n) column-major
        self._eval()
        return self._res.copy()
