"""The chain rule from a function of the posture at one instant to the NLP variables.

The posture at normalized time tau of interval j is q = N(T) P: the 4 cubic B-spline basis values N (which depend
on the phase durations T through the knots) times the interval's 4 control points P[j..j+3]. A row s(q) there
(a distance, a frame coordinate) depends on those control points of the DoFs that move it and on the durations of
the interval's phase and its neighbours (the phases whose durations move its knots). :class:`PostureChain` maps
ds/dq and d2s/dq2 to x:

    ds/dx   = [N_c ds/dq_d  (c = 0..3, d supporting DoFs),  ds/dq . (P^T dN/dT)]
    d2s/dx2 = Z^T H_q Z + [mixed: ds/dq . d2q/dP dT] + [ds/dq . d2q/dT2],   Z = dq/dx,

with d2N/dT2 by central differences of the exact dN/dT (:meth:`PostureChain.basis_duration_hessian`).
"""
from __future__ import annotations

import numpy as np

from pipeline.trajectory.bspline import SplineLayout


def supporting_dofs(model, free_dofs: np.ndarray, joints) -> np.ndarray:
    """(nf,) bool over ``free_dofs``: the DoFs that move any of ``joints`` (Pinocchio joint ids of ``model``; 0, the
    universe, has none)."""
    from pipeline.model.dynamics import _support_mask

    sup = np.zeros(model.nv, dtype=bool)
    for j in joints:
        sup |= _support_mask(model, int(j)).astype(bool)
    return sup[np.asarray(free_dofs)]


class PostureChain:
    """The chain of the module docstring for one problem's variables (``variables``: its
    :class:`~pipeline.sip.problem.VariableLayout`), ``num_phases`` K phases of ``intervals_per_phase`` m intervals
    and a robot of ``nv`` velocity DoFs."""

    def __init__(self, variables, *, num_phases: int, intervals_per_phase: int, nv: int):
        self.vars = variables
        self.K, self.m, self.nv = int(num_phases), int(intervals_per_phase), int(nv)
        self._shifted_key: bytes | None = None
        self._shifted: dict = {}

    def local_durations(self, k: int) -> list[int]:
        """The phases whose durations move the basis in phase k's intervals: its own and its neighbours."""
        return [p for p in (k - 1, k, k + 1) if 0 <= p < self.K]

    @staticmethod
    def x_gradient(b, Pc, gq, dofs, tl) -> np.ndarray:
        """ds/dx of s(q(interval, tau)) from ds/dq ``gq`` (nv,): the 4 control points of ``dofs`` (control-point
        major), then the durations ``tl``; ``b`` the basis at (interval, tau), ``Pc`` its 4 control points."""
        return np.concatenate([np.outer(b.N[0, 0], gq[dofs]).ravel(), (gq @ (Pc.T @ b.dN_dT[0, 0]))[tl]])

    def point_hessian(self, plan, layout, j, tau, hessian_q, weight, gq, sup, *, at=None):
        """Hessian in x of ``weight * s(q(x))`` for a function s of the posture q = q(interval j, tau) = N(T) P:
        its curvature in q (``hessian_q(q)``, (nv, nv)) through dq/dx, the mixed control point / duration terms
        (dN/dT) and the basis' curvature in the durations, both through ``gq`` = ds/dq (nv,) (before ``weight``);
        ``sup``: the supporting DoFs (a mask over the free DoFs); ``at``: the basis there, one item of
        :meth:`bases_at` (computed here if None). Returns ``(idx, H, g)``: the x indices (supporting control
        points, then the neighbouring phases' durations), the dense block and ds/dx in that order."""
        free = self.vars.free_dofs
        tl = self.local_durations(j // self.m)
        dofs = free[sup[:free.size]]
        N, dN, d2N, Pc = at if at is not None else self.bases_at(plan, layout, j, np.array([tau]))[0]
        Hq = hessian_q(N @ Pc)
        nd = dofs.size
        g = np.concatenate([np.outer(N, gq[dofs]).ravel(), (gq @ (Pc.T @ dN))[tl]])
        # Z = dq/dx: N[c] on (dof, c nd + dof), then Pc^T dN/dT on the durations; Z^T Hq Z on that structure
        Hd = Hq[np.ix_(dofs, dofs)]
        Zt = Pc.T @ dN[:, tl]                                                 # (nv, nt)
        HZt = Hq[dofs] @ Zt                                                   # (nd, nt)
        L = 4 * nd + len(tl)
        H = np.empty((L, L))
        H[:4 * nd, :4 * nd] = weight * np.kron(np.outer(N, N), Hd)
        H[:4 * nd, 4 * nd:] = weight * (N[:, None, None] * HZt[None]).reshape(4 * nd, -1)
        H[4 * nd:, :4 * nd] = H[:4 * nd, 4 * nd:].T
        H[4 * nd:, 4 * nd:] = weight * (Zt.T @ Hq @ Zt)
        # q = N(T) P: grad_q s . d2q/dP dT (mixed) and . d2q/dT2 (the basis' curvature in the durations)
        M = weight * (dN[:, tl][:, None, :] * gq[dofs][None, :, None]).reshape(4 * nd, -1)
        H[:4 * nd, 4 * nd:] += M
        H[4 * nd:, :4 * nd] += M.T
        H[4 * nd:, 4 * nd:] += weight * np.einsum("cKL,cv,v->KL", d2N, Pc, gq)
        return self.point_hessian_indices(j, sup), H, g

    def bases_at(self, plan, layout, j: int, taus: np.ndarray) -> list:
        """Per normalized time of ``taus`` in interval j, what :meth:`point_hessian` needs there: the basis values
        N (4,), dN/dT (4, K), d2N/dT2 over the local durations (4, nt, nt) and the 4 control points (4, nv); one
        basis evaluation for all of them (the collision rows ask for hundreds per iterate)."""
        tl = self.local_durations(j // self.m)
        b = layout.basis(j, taus, 0)
        d2N = self.basis_duration_hessian(plan.durations, [j], tl, taus, 0)[0, 0]      # (n, 4, nt, nt)
        Pc = plan.ctrl[b.ctrl]
        return [(b.N[0, i], b.dN_dT[0, i], d2N[i], Pc) for i in range(len(taus))]

    def point_hessian_indices(self, j: int, sup) -> np.ndarray:
        """The x indices of :meth:`point_hessian`'s block for interval ``j`` and supporting DoFs ``sup``."""
        free = self.vars.free_dofs
        tl = self.local_durations(j // self.m)
        return np.concatenate([self.vars.ctrl[j:j + 4][:, sup[:free.size]].ravel(), self.vars.durations[tl]])

    def basis_duration_hessian(self, T, js, tl, taus, order: int, eps: float = 1e-6) -> np.ndarray:
        """d2 N / dT_a dT_b for a, b in ``tl`` of the intervals ``js`` at normalized times ``taus``, orders 0..order:
        (len(js), order + 1, len(taus), 4, nt, nt), by central differences of the exact dN_dT (step eps max(1,
        T_b)). The shifted layouts are built once per duration vector T (the Hessian of one x asks for them from
        every phase and collision entry)."""
        key = T.tobytes()
        if self._shifted_key != key:
            self._shifted_key, self._shifted = key, {}
        m = self.m
        out = np.zeros((len(js), order + 1, len(taus), 4, len(tl), len(tl)))
        for b_i, kb in enumerate(tl):
            if kb not in self._shifted:
                step = eps * max(1.0, T[kb])
                lo_T, hi_T = T.copy(), T.copy()
                lo_T[kb] -= step
                hi_T[kb] += step
                self._shifted[kb] = (SplineLayout(lo_T, m), SplineLayout(hi_T, m), step)
            lo, hi, step = self._shifted[kb]
            for jj, j in enumerate(js):
                d = (hi.basis(int(j), taus, order).dN_dT - lo.basis(int(j), taus, order).dN_dT) / (2.0 * step)
                out[jj, :, :, :, :, b_i] = d[..., tl]
        return 0.5 * (out + np.swapaxes(out, -1, -2))
