"""Rows that are a fixed linear map of a robot frame's position at an instant: the shared machinery of the
``region`` rows (:mod:`pipeline.sip.region`) and the ``task`` rows (:mod:`pipeline.sip.tasks`).

Each item (j, tau, frame id, M, c) gives k rows ``scale (M p - c)``: p (3,) [m] the world position of the frame's
origin at normalized time tau of spline interval j, M (k, 3) a constant matrix, c (k,) a constant [m]. With
q = N(T) P on interval j (4 control points, the durations T through the knots):

    d rows / dP_c = scale N_c(T) M J_p(q),   d rows / dT = scale M J_p(q) P_j^T dN/dT,

J_p the frame origin's translation Jacobian (Pinocchio, LOCAL_WORLD_ALIGNED; 1-DoF root joints, v = dq/dt). At fixed
(j, tau) the instant moves with the durations as the spline's duration derivatives say. The curvature of
sum_i lam_i row_i is that of the point direction (scale lam^T M) . p: Pinocchio's kinematic Hessian
(:class:`pipeline.sip.second_order.PointHessian`) chained by :class:`pipeline.sip.posture_chain.PostureChain`.
The Jacobian pattern of an item: its interval's 4 control points (every free DoF, control-point major), then
every duration; the Hessian's: the chain's point pattern of the interval (:meth:`PostureChain.point_hessian_indices`).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from pipeline.sip.family import FamilyInput
from pipeline.sip.posture_chain import PostureChain
from pipeline.trajectory.bspline import SplineLayout


class FramePointRows:
    """The rows of ``items``, a list of (j, tau, frame id, M (k, 3), c (k,)) (module docstring), in order; ``model``
    the robot's Pinocchio model, ``chain`` the problem's posture chain (its variables give the free DoFs), ``scale``
    the rows' unit per metre. Subclasses give the protocol's ``name``, ``labels``, ``bounds`` and ``describe``."""

    def __init__(self, items, model, chain: PostureChain, *, scale: float):
        self.items = [(int(j), float(tau), int(fid), np.atleast_2d(np.asarray(M, dtype=float)),
                       np.asarray(c, dtype=float)) for j, tau, fid, M, c in items]
        self.model, self.chain, self.scale = model, chain, float(scale)
        self._data = model.createData()
        self._point_hessian = None
        self._all = np.ones(chain.vars.free_dofs.size, dtype=bool)       # every free DoF may move a frame point
        self._first = np.cumsum([0] + [M.shape[0] for _, _, _, M, _ in self.items])   # each item's first row

    def _columns(self, variables, j: int) -> np.ndarray:
        return np.concatenate([np.asarray(variables.ctrl)[j:j + 4].ravel(), np.asarray(variables.durations)])

    def jacobian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = [np.zeros(0, dtype=int)], [np.zeros(0, dtype=int)]
        for i, (j, _, _, M, _) in enumerate(self.items):
            cs = self._columns(variables, j)
            for a in range(M.shape[0]):
                rows.append(np.full(cs.size, self._first[i] + a))
                cols.append(cs)
        return np.concatenate(rows), np.concatenate(cols)

    def _frame_jacobian(self, q, fid) -> np.ndarray:
        """The frame origin's translation Jacobian in q, (3, nv); leaves the frame placements of ``q`` in the data."""
        pin.computeJointJacobians(self.model, self._data, q)
        pin.updateFramePlacements(self.model, self._data)
        return pin.getFrameJacobian(self.model, self._data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]

    def rows(self, P, layout) -> tuple[np.ndarray, np.ndarray]:
        """The rows (scaled) and their Jacobian values, (r,) and (r, 4 nf + K) in the order of the pattern, for
        control points ``P`` (n_ctrl, nv) on ``layout``."""
        free, K = self.chain.vars.free_dofs, self.chain.K
        val = np.empty(int(self._first[-1]))
        jac = np.empty((val.size, 4 * free.size + K))
        for i, (j, tau, fid, M, c) in enumerate(self.items):
            b = layout.basis(j, np.array([tau]), 0)
            Pc = P[b.ctrl]                                                 # (4, nv)
            A = M @ self._frame_jacobian(b.N[0, 0] @ Pc, fid)              # (k, nv)
            r = slice(self._first[i], self._first[i + 1])
            val[r] = M @ self._data.oMf[fid].translation - c
            jac[r, : 4 * free.size] = (b.N[0, 0][None, :, None] * A[:, None, free]).reshape(M.shape[0], -1)
            jac[r, 4 * free.size:] = A @ (Pc.T @ b.dN_dT[0, 0])                   # (k, K)
        return val * self.scale, jac * self.scale

    def evaluate(self, at: FamilyInput) -> tuple[np.ndarray, np.ndarray]:
        val, jac = self.rows(at.plan.ctrl, SplineLayout(at.plan.durations, self.chain.m))
        return val, jac.ravel()

    def hessian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = [np.zeros(0, dtype=int)], [np.zeros(0, dtype=int)]
        for j, _, _, _, _ in self.items:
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
        """sum_i lam_i d2 row_i / dx2 at the pattern's entries: per item, the curvature of (scale lam^T M) . p
        through the posture chain (exact; c is a constant)."""
        from pipeline.sip.second_order import PointHessian

        if self._point_hessian is None:
            self._point_hessian = PointHessian(self.model)
        plan = at.plan
        layout = SplineLayout(plan.durations, self.chain.m)
        lam_r = np.asarray(lam, dtype=float) * self.scale
        out = []
        for i, (j, tau, fid, M, _) in enumerate(self.items):
            lr = lam_r[self._first[i]: self._first[i + 1]]
            n_idx = self.chain.point_hessian_indices(j, self._all).size
            if not np.any(lr):
                out.append(np.zeros(n_idx * (n_idx + 1) // 2))
                continue
            b = layout.basis(j, np.array([tau]), 0)
            A = M @ self._frame_jacobian(b.N[0, 0] @ plan.ctrl[b.ctrl], fid)
            direction = lr @ M                                             # (3,) the rows' weighted directions
            _, H, _ = self.chain.point_hessian(plan, layout, j, tau,
                                               lambda q: self._frame_point_hessian(q, fid, direction), 1.0,
                                               lr @ A, self._all)
            a, b_ = np.triu_indices(n_idx)
            out.append(H[a, b_])
        return np.concatenate(out) if out else np.zeros(0)
