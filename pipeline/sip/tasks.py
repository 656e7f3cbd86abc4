"""The ``task`` rows: a robot frame reaches a target position at an instant (the scenario's pose ``tasks``).

For each :class:`pipeline.scenario.schema.PoseTask` (frame, phase k, fraction f, target p_t, tolerance e), three
rows: the x, y, z of p - p_t, p the world position of the frame's origin at t = sum(T[:k]) + f T_k, each within
+- e; scaled by ``scale`` (the problem passes :data:`pipeline.sip.dynamics_rows.CONTACT_SCALE`: cm, as the contact
rows, so that IPOPT's 1e-5 on a row is 0.1 um). The instant is (interval j, tau) of :meth:`PoseTask.interval`:
j = k m + min(floor(f m), m - 1), tau = f m - (j - k m); both stay fixed as the durations change, since phase
k's intervals are T_k / m long and start at sum(T[:k]) + i T_k / m: the spline's duration derivatives at fixed
(j, tau) (:class:`pipeline.trajectory.bspline.SplineLayout`) are those of the moving instant. So p = p(q), q = N(T) P:
the rows depend on the 4 control points of interval j (every free DoF: the base moves every frame) and, through
the knots, on the durations:

    dp/dP_c = N_c(T) J_p(q),   dp/dT = J_p(q) P_j^T dN/dT,

J_p the frame origin's translation Jacobian (Pinocchio, LOCAL_WORLD_ALIGNED). Their curvature is the frame
point's (Pinocchio's kinematic Hessian, :class:`pipeline.sip.second_order.PointHessian`) chained by
:class:`pipeline.sip.posture_chain.PostureChain`, exactly as the ``region`` rows' (:mod:`pipeline.sip.region`).
A constraint family of :mod:`pipeline.sip.family`'s protocol.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from pipeline.sip.family import FamilyInput
from pipeline.sip.posture_chain import PostureChain
from pipeline.trajectory.bspline import SplineLayout

#: The rows' axes, in order.
AXES = ("x", "y", "z")


class PoseTasks:
    """The ``task`` rows (module docstring) of ``tasks``: (task, j, tau, frame id) per pose task, the task a
    :class:`pipeline.scenario.schema.PoseTask`, (j, tau) its instant's interval and normalized time, the frame id in
    ``model`` (the robot's Pinocchio model); ``chain`` the problem's posture chain (its variables give the free
    DoFs); ``scale`` the rows' unit per metre (100: cm). Rows 3 i, 3 i + 1, 3 i + 2: task i's x, y, z."""

    name = "task"

    def __init__(self, tasks, model, chain: PostureChain, *, scale: float):
        self.tasks = list(tasks)
        self.model, self.chain, self.scale = model, chain, float(scale)
        self._data = model.createData()
        self._point_hessian = None
        self._all = np.ones(chain.vars.free_dofs.size, dtype=bool)       # every free DoF moves a frame point

    def labels(self) -> tuple[str, ...]:
        return tuple(f"{t.name}.{a}" for t, _, _, _ in self.tasks for a in AXES)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """+- tolerance [m] times ``scale``, (3 nt,) each."""
        if not self.tasks:
            return np.zeros(0), np.zeros(0)
        tol = np.repeat([t.tolerance for t, _, _, _ in self.tasks], 3) * self.scale
        return -tol, tol

    def describe(self, offset: int) -> dict:
        j = self.tasks[offset // 3][1]
        return {"interval": j, "phase": j // self.chain.m}

    def _columns(self, variables, j: int) -> np.ndarray:
        return np.concatenate([np.asarray(variables.ctrl)[j:j + 4].ravel(), np.asarray(variables.durations)])

    def jacobian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        """Per row: the 4 control points of its interval (every free DoF, control-point major), then every
        duration."""
        rows, cols = [np.zeros(0, dtype=int)], [np.zeros(0, dtype=int)]
        for i, (_, j, _, _) in enumerate(self.tasks):
            cs = self._columns(variables, j)
            for a in range(3):
                rows.append(np.full(cs.size, 3 * i + a))
                cols.append(cs)
        return np.concatenate(rows), np.concatenate(cols)

    def _frame_jacobian(self, q, fid) -> np.ndarray:
        """The frame origin's translation Jacobian in q, (3, nv) (1-DoF root joints: v = dq/dt); leaves the frame
        placements of ``q`` in the data."""
        pin.computeJointJacobians(self.model, self._data, q)
        pin.updateFramePlacements(self.model, self._data)
        return pin.getFrameJacobian(self.model, self._data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]

    def rows(self, P, layout) -> tuple[np.ndarray, np.ndarray]:
        """The rows (scaled) and their Jacobian values, (3 nt,) and (3 nt, 4 nf + K) in the order of the pattern,
        for control points ``P`` (n_ctrl, nv) on ``layout``."""
        free, K = self.chain.vars.free_dofs, self.chain.K
        val = np.empty(3 * len(self.tasks))
        jac = np.empty((val.size, 4 * free.size + K))
        for i, (task, j, tau, fid) in enumerate(self.tasks):
            b = layout.basis(j, np.array([tau]), 0)
            Pc = P[b.ctrl]                                                 # (4, nv)
            A = self._frame_jacobian(b.N[0, 0] @ Pc, fid)                  # (3, nv)
            r = slice(3 * i, 3 * i + 3)
            val[r] = self._data.oMf[fid].translation - np.asarray(task.position, dtype=float)
            jac[r, : 4 * free.size] = (b.N[0, 0][None, :, None] * A[:, None, free]).reshape(3, -1)
            jac[r, 4 * free.size:] = A @ (Pc.T @ b.dN_dT[0, 0])                   # (3, K)
        return val * self.scale, jac * self.scale

    def evaluate(self, at: FamilyInput) -> tuple[np.ndarray, np.ndarray]:
        val, jac = self.rows(at.plan.ctrl, SplineLayout(at.plan.durations, self.chain.m))
        return val, jac.ravel()

    def hessian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        """Per task: the upper triangle of its interval's control points (every free DoF) and its phase's and
        neighbours' durations (:meth:`PostureChain.point_hessian_indices`)."""
        rows, cols = [np.zeros(0, dtype=int)], [np.zeros(0, dtype=int)]
        for _, j, _, _ in self.tasks:
            idx = self.chain.point_hessian_indices(j, self._all)
            a, b = np.triu_indices(idx.size)
            rows.append(idx[a])
            cols.append(idx[b])
        return np.concatenate(rows), np.concatenate(cols)

    def _frame_point_hessian(self, q, fid, direction) -> np.ndarray:
        """Hessian in q (nv, nv) of ``direction . p`` for the origin p of frame ``fid``."""
        pin.framesForwardKinematics(self.model, self._data, q)
        joint = int(self.model.frames[fid].parentJoint)
        return self._point_hessian(joint, q, self._data.oMi[joint].actInv(self._data.oMf[fid].translation),
                                   direction)

    def hessian(self, at: FamilyInput, lam: np.ndarray) -> np.ndarray:
        """sum_i lam_i d2 row_i / dx2: per task, with l = scale (lam_x, lam_y, lam_z), the curvature of l . p
        through the posture chain (exact; the target is a constant)."""
        from pipeline.sip.second_order import PointHessian

        if self._point_hessian is None:
            self._point_hessian = PointHessian(self.model)
        plan = at.plan
        layout = SplineLayout(plan.durations, self.chain.m)
        lam_r = np.asarray(lam, dtype=float) * self.scale
        out = []
        for i, (_, j, tau, fid) in enumerate(self.tasks):
            lr = lam_r[3 * i: 3 * i + 3]
            n_idx = self.chain.point_hessian_indices(j, self._all).size
            if not np.any(lr):
                out.append(np.zeros(n_idx * (n_idx + 1) // 2))
                continue
            b = layout.basis(j, np.array([tau]), 0)
            A = self._frame_jacobian(b.N[0, 0] @ plan.ctrl[b.ctrl], fid)
            _, H, _ = self.chain.point_hessian(plan, layout, j, tau,
                                               lambda q: self._frame_point_hessian(q, fid, lr), 1.0,
                                               lr @ A, self._all)
            a, b_ = np.triu_indices(n_idx)
            out.append(H[a, b_])
        return np.concatenate(out) if out else np.zeros(0)
