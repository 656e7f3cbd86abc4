"""The ``region`` rows: a contact given only as "somewhere on this surface" lands inside it.

For a contact whose target leaves its in-plane position free (:mod:`pipeline.scenario.region`), the rows are the
in-plane coordinates (u, v) = A^T (p - c) of its surface frame's origin p where the contact is created (the start
of its first phase, tau = 0 of interval j0), within the region's half extents less ``REGION_MARGIN``; scaled by
``scale`` (the collision rows' 1/dm). p = p(q), q = N(T) P: the rows depend on the 4 control points of interval j0
and, through the knots, on the durations. Their curvature is that of the frame point (Pinocchio's kinematic
Hessian, :class:`pipeline.sip.second_order.PointHessian`) chained by :class:`pipeline.sip.posture_chain.PostureChain`.
A constraint family of :mod:`pipeline.sip.family`'s protocol.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from pipeline.scenario.region import REGION_MARGIN
from pipeline.sip.family import FamilyInput
from pipeline.sip.posture_chain import PostureChain
from pipeline.trajectory.bspline import SplineLayout


class ContactRegions:
    """The ``region`` rows (module docstring) of ``regions``: (region, j0, frame id) per contact, the region a
    :class:`pipeline.scenario.region.ContactRegion`, j0 the interval where the contact is created, the frame its
    surface's; ``model`` the robot's Pinocchio model, ``chain`` the problem's posture chain (its variables give
    the free DoFs). Rows 2 i, 2 i + 1: region i's (u, v)."""

    name = "region"

    def __init__(self, regions, model, chain: PostureChain, *, scale: float):
        self.regions = list(regions)
        self.model, self.chain, self.scale = model, chain, float(scale)
        self._data = model.createData()
        self._point_hessian = None
        self._all = np.ones(chain.vars.free_dofs.size, dtype=bool)       # every free DoF may move a frame point

    def labels(self) -> tuple[str, ...]:
        return tuple(f"{r.contact}.{a}" for r, _, _ in self.regions for a in ("u", "v"))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.regions:
            return np.zeros(0), np.zeros(0)
        half = np.concatenate([r.half - REGION_MARGIN for r, _, _ in self.regions]) * self.scale
        return -half, half

    def describe(self, offset: int) -> dict:
        j0 = self.regions[offset // 2][1]
        return {"interval": j0, "phase": j0 // self.chain.m}

    def _columns(self, variables, j0: int) -> np.ndarray:
        return np.concatenate([np.asarray(variables.ctrl)[j0:j0 + 4].ravel(), np.asarray(variables.durations)])

    def jacobian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = [np.zeros(0, dtype=int)], [np.zeros(0, dtype=int)]
        for i, (_, j0, _) in enumerate(self.regions):
            cs = self._columns(variables, j0)
            for a in range(2):
                rows.append(np.full(cs.size, 2 * i + a))
                cols.append(cs)
        return np.concatenate(rows), np.concatenate(cols)

    def _frame_jacobian(self, q, reg, fid) -> np.ndarray:
        """A = the region's axes (2, 3) times the frame origin's translation Jacobian in q, (2, nv) (1-DoF root
        joints: v = dq/dt); leaves the frame placements of ``q`` in the data."""
        pin.computeJointJacobians(self.model, self._data, q)
        pin.updateFramePlacements(self.model, self._data)
        return reg.axes @ pin.getFrameJacobian(self.model, self._data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]

    def rows(self, P, layout) -> tuple[np.ndarray, np.ndarray]:
        """The rows (scaled) and their Jacobian values, (2 nr,) and (2 nr, 4 nf + K) in the order of the pattern,
        for control points ``P`` (n_ctrl, nq) on ``layout``."""
        free, K = self.chain.vars.free_dofs, self.chain.K
        val = np.empty(2 * len(self.regions))
        jac = np.empty((val.size, 4 * free.size + K))
        for i, (reg, j0, fid) in enumerate(self.regions):
            b = layout.basis(j0, np.array([0.0]), 0)
            Pc = P[b.ctrl]                                                 # (4, nv)
            A = self._frame_jacobian(b.N[0, 0] @ Pc, reg, fid)             # (2, nv)
            val[2 * i: 2 * i + 2] = reg.coordinates(self._data.oMf[fid].translation)
            jac[2 * i: 2 * i + 2, : 4 * free.size] = (b.N[0, 0][None, :, None] * A[:, None, free]).reshape(2, -1)
            jac[2 * i: 2 * i + 2, 4 * free.size:] = A @ (Pc.T @ b.dN_dT[0, 0])       # (2, K)
        return val * self.scale, jac * self.scale

    def evaluate(self, at: FamilyInput) -> tuple[np.ndarray, np.ndarray]:
        val, jac = self.rows(at.plan.ctrl, SplineLayout(at.plan.durations, self.chain.m))
        return val, jac.ravel()

    def hessian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = [np.zeros(0, dtype=int)], [np.zeros(0, dtype=int)]
        for _, j0, _ in self.regions:
            idx = self.chain.point_hessian_indices(j0, self._all)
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
        """sum_i lam_i d2 row_i / dx2: per region, with l = scale (lam_u, lam_v), the curvature of (l . axes) . p
        through the posture chain (exact)."""
        from pipeline.sip.second_order import PointHessian

        if self._point_hessian is None:
            self._point_hessian = PointHessian(self.model)
        plan = at.plan
        layout = SplineLayout(plan.durations, self.chain.m)
        lam_r = np.asarray(lam, dtype=float) * self.scale
        out = []
        for i, (reg, j0, fid) in enumerate(self.regions):
            lr = lam_r[2 * i: 2 * i + 2]
            n_idx = self.chain.point_hessian_indices(j0, self._all).size
            if not np.any(lr):
                out.append(np.zeros(n_idx * (n_idx + 1) // 2))
                continue
            b = layout.basis(j0, np.array([0.0]), 0)
            A = self._frame_jacobian(b.N[0, 0] @ plan.ctrl[b.ctrl], reg, fid)
            direction = lr @ reg.axes                                  # the rows' weighted in-plane axes
            _, H, _ = self.chain.point_hessian(plan, layout, j0, 0.0,
                                               lambda q: self._frame_point_hessian(q, fid, direction), 1.0,
                                               lr @ A, self._all)
            a, b_ = np.triu_indices(n_idx)
            out.append(H[a, b_])
        return np.concatenate(out) if out else np.zeros(0)
