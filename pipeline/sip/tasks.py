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

J_p the frame origin's translation Jacobian (Pinocchio, LOCAL_WORLD_ALIGNED); these and the curvature are those of
:class:`pipeline.sip.frame_rows.FramePointRows` (M = I, c = p_t), as for the ``region`` rows
(:mod:`pipeline.sip.region`). A constraint family of :mod:`pipeline.sip.family`'s protocol.
"""
from __future__ import annotations

import numpy as np

from pipeline.sip.frame_rows import FramePointRows
from pipeline.sip.posture_chain import PostureChain

#: The rows' axes, in order.
AXES = ("x", "y", "z")


class PoseTasks(FramePointRows):
    """The ``task`` rows (module docstring) of ``tasks``: (task, j, tau, frame id) per pose task, the task a
    :class:`pipeline.scenario.schema.PoseTask`, (j, tau) its instant's interval and normalized time, the frame id in
    ``model`` (the robot's Pinocchio model); ``chain`` the problem's posture chain (its variables give the free
    DoFs); ``scale`` the rows' unit per metre (100: cm). Rows 3 i, 3 i + 1, 3 i + 2: task i's x, y, z."""

    name = "task"

    def __init__(self, tasks, model, chain: PostureChain, *, scale: float):
        self.tasks = list(tasks)
        super().__init__([(j, tau, fid, np.eye(3), task.position) for task, j, tau, fid in self.tasks], model,
                         chain, scale=scale)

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
