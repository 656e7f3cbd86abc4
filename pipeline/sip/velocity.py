"""The joint-velocity rows: |dq_i/dt| <= limit_i over the whole motion, for every actuated joint that is a variable.

By the convex hull property of B-splines, the velocity spline lies between its control points, so bounding them
bounds the velocity at every instant (Appendix B.3, eq. (.12)): for the clamped cubic spline with knots u(T)
(linear in the phase durations T) and control points P,

    R_r = w_r (P[r+1] - P[r]),   w_r = 3 / (u[r+4] - u[r+1]),   r = 0 .. n_ctrl - 2,

and the row is R_r,i / limit_i in [-1, 1] (limit [rad/s], the robot's). A constraint family of
:mod:`pipeline.sip.family`'s protocol.
"""
from __future__ import annotations

import numpy as np

from pipeline.sip.family import FamilyInput
from pipeline.trajectory.bspline import SplineLayout


class JointVelocity:
    """The ``velocity`` rows (module docstring).

    ``dofs`` (nd,) the velocity DoFs (Pinocchio v order) bounded, ``limits`` (nd,) their limits [rad/s],
    ``dof_names`` (nd,) their names; ``num_phases`` K and ``intervals_per_phase`` m fix the spline (n_ctrl =
    K m + 3 control points). Rows (r, i) in row-major order over (n_ctrl - 1, nd); row (r, i) depends on the
    control points r and r + 1 of DoF i and on the durations (through w_r)."""

    name = "velocity"

    def __init__(self, dofs: np.ndarray, limits: np.ndarray, dof_names, *, num_phases: int,
                 intervals_per_phase: int):
        self.dofs = np.asarray(dofs, dtype=int)
        self.limits = np.asarray(limits, dtype=float)
        self.dof_names = tuple(dof_names)
        if not (self.dofs.shape == self.limits.shape == (len(self.dof_names),)):
            raise ValueError("JointVelocity: dofs, limits and dof_names must have one entry per DoF")
        self.K, self.m = int(num_phases), int(intervals_per_phase)
        self.n_r = self.K * self.m + 2                                     # n_ctrl - 1 derivative control points
        # which durations each w_r depends on: the knots are linear in T, dknots_dT is a constant matrix
        du = SplineLayout(np.ones(self.K), self.m).dknots_dT              # (n_knots, K)
        r = np.arange(self.n_r)
        self._dden_nz = (du[r + 4] - du[r + 1]) != 0.0                    # (n_r, K)
        tt = np.einsum("rK,rL->KL", self._dden_nz, self._dden_nz) > 0
        a, b = np.triu_indices(self.K)
        keep = tt[a, b]
        self._tt = (a[keep], b[keep])

    def labels(self) -> tuple[str, ...]:
        return self.dof_names * self.n_r

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.n_r * self.dofs.size
        return -np.ones(n), np.ones(n)

    def describe(self, offset: int) -> dict:
        return {"control_point": offset // self.dofs.size}

    def _columns(self, variables):
        """x indices: of the control points (n_r + 1, nd) of the bounded DoFs and of the durations (K,)."""
        free = np.asarray(variables.free_dofs)
        pos = {int(d): i for i, d in enumerate(free)}
        try:
            col = np.array([pos[int(d)] for d in self.dofs], dtype=int)
        except KeyError as exc:
            raise ValueError(f"JointVelocity: DoF {exc.args[0]} is not a variable") from None
        return np.asarray(variables.ctrl)[:, col], np.asarray(variables.durations)

    def jacobian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        C, D = self._columns(variables)
        nd = self.dofs.size
        cs = np.concatenate([np.stack([C[:-1], C[1:]], axis=2),                          # (n_r, nd, 2)
                             np.broadcast_to(D, (self.n_r, nd, D.size))], axis=2)       # (n_r, nd, 2 + K)
        rows = np.broadcast_to(np.arange(self.n_r * nd).reshape(self.n_r, nd, 1), cs.shape)
        return rows.ravel(), cs.ravel()

    def evaluate(self, at: FamilyInput) -> tuple[np.ndarray, np.ndarray]:
        layout = SplineLayout(at.plan.durations, self.m)
        dctrl = layout.derivative_ctrl(at.plan.ctrl, order=1)
        R = dctrl.R[:, self.dofs] / self.limits                           # (n_r, nd)
        D = dctrl.dR_dP
        d0, d1 = D.diagonal(0), D.diagonal(1)                             # (n_r,) each
        dT = dctrl.dR_dT[:, self.dofs, :] / self.limits[None, :, None]    # (n_r, nd, K)
        jac = np.concatenate([np.broadcast_to((d0[:, None] / self.limits)[..., None], R.shape + (1,)),
                              np.broadcast_to((d1[:, None] / self.limits)[..., None], R.shape + (1,)),
                              dT], axis=2)
        return R.ravel(), jac.ravel()

    def hessian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        C, D = self._columns(variables)
        rows, cols = [], []
        for c_off in (1, 0):                                   # d2/dP[r+1] dT, then d2/dP[r] dT
            pidx = C[np.arange(self.n_r) + c_off]                                        # (n_r, nd)
            nz = np.broadcast_to(self._dden_nz[:, None, :], pidx.shape + (self.K,))
            rows.append(np.broadcast_to(pidx[..., None], nz.shape)[nz])
            cols.append(np.broadcast_to(D[None, None, :], nz.shape)[nz])
        rows.append(D[self._tt[0]])
        cols.append(D[self._tt[1]])
        return np.concatenate(rows), np.concatenate(cols)

    def hessian(self, at: FamilyInput, lam: np.ndarray) -> np.ndarray:
        """sum lam . d2 R / dx2: with den_r = u[r+4] - u[r+1] (linear in T, gradient dden_r), dw_r/dT =
        -3 dden_r / den_r^2, so d2 R_r / dP[r+1] dT = dw_r / limit = -d2 R_r / dP[r] dT, and d2 R_r / dT2 =
        (6 / den_r^3) dden_r dden_r^T (P[r+1] - P[r]) / limit."""
        layout = SplineLayout(at.plan.durations, self.m)
        u, du = layout.knots, layout.dknots_dT
        r = np.arange(self.n_r)
        den = u[r + 4] - u[r + 1]
        dden = du[r + 4] - du[r + 1]                                      # (n_r, K)
        lv = np.asarray(lam, dtype=float).reshape(self.n_r, -1) / self.limits[None, :]       # (n_r, nd)
        diff = at.plan.ctrl[1:, self.dofs] - at.plan.ctrl[:-1, self.dofs]                    # (n_r, nd)
        dw = -3.0 / den[:, None] ** 2 * dden                              # (n_r, K)
        vals = []
        for sgn in (1.0, -1.0):
            v = sgn * lv[:, :, None] * dw[:, None, :]                     # (n_r, nd, K)
            vals.append(v[np.broadcast_to(self._dden_nz[:, None, :], v.shape)])
        tt = np.einsum("r,rK,rL,r->KL", 6.0 / den ** 3, dden, dden, np.sum(lv * diff, axis=1))
        vals.append(tt[self._tt])
        return np.concatenate(vals)
