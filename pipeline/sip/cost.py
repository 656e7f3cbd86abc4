"""The cost of the motion (paper eq. 6.1), with its gradient and curvature:

    C = a ∫ Σ tau² dt + b ∫ Σ jerk² dt + c T

(a, b, c: the scenario's :class:`pipeline.scenario.schema.CostWeights`; tau [N.m] the actuated joint torques, jerk
[rad/s³] their third derivatives, T [s] the total duration). The integrands at the Lobatto nodes of each interval
come from the dynamics kernel (:mod:`pipeline.model.dynamics`, families ``cost_torque`` and ``cost_jerk``, their
derivatives in the control points, the shares and the durations); each interval's integral is the quadrature
h Σ_i w_i S(tau_i), h = T_k / m the interval length, w the weights of the interpolating polynomial on the nodes
(exact for it; the jerk of a cubic spline is constant on an interval, so its integral is exact).

Curvature, per interval of phase k (``sigma`` the objective's factor in the Lagrangian):

- the torque term 2 sigma a h w_i (J_tau^T J_tau + tau . Hess tau) at each node: the Gauss-Newton part here
  (:meth:`MotionCost.torque_node_terms`), the second through the torque's node weights, which the problem passes
  to the kernel's second derivatives (:mod:`pipeline.sip.second_order`); ``curvature="gauss-newton"`` leaves that
  second part out (it is indefinite where the torques are large);
- the h = T_k / m factor's cross terms (1/m) dS/dx with T_k, both ways;
- the jerk term b h |jerk|², jerk = N'''(T) P constant on the interval: Gauss-Newton 2 b h J^T J plus the basis'
  curvature in the durations (mixed and second) weighted by the gradient 2 b h jerk.
"""
from __future__ import annotations

import numpy as np

COST_CURVATURES = ("exact", "gauss-newton")


class MotionCost:
    """Eq. 6.1 over the problem's variables (``variables``: its :class:`~pipeline.sip.problem.VariableLayout`):
    ``weights`` the scenario's cost weights (``torque`` a, ``jerk`` b, ``duration`` c), ``w_quad`` (nq,) the
    quadrature weights of the nq Lobatto nodes on [0, 1], ``intervals_per_phase`` m, ``chain`` the problem's
    :class:`~pipeline.sip.posture_chain.PostureChain` (its local durations), ``curvature`` in
    :data:`COST_CURVATURES`."""

    def __init__(self, weights, w_quad: np.ndarray, *, intervals_per_phase: int, variables, chain,
                 curvature: str = "exact"):
        self.a, self.b, self.c = weights.torque, weights.jerk, weights.duration
        self.w_quad = np.asarray(w_quad, dtype=float)
        self.m = int(intervals_per_phase)
        self.vars, self.chain = variables, chain
        self.curvature = curvature

    # ------------------------------------------------------------------ value and gradient
    def add_phase(self, k: int, ev, h_k: float, f: float, grad: np.ndarray, terms: dict) -> float:
        """Phase k's integrals from its kernel evaluation ``ev`` (h_k = T_k / m [s]): added to ``f`` (returned),
        ``grad`` (n,) and ``terms`` ("torque", "jerk"); d/dT_k includes the h factor's S / m."""
        V, m, nq, free = self.vars, self.m, self.w_quad.size, self.vars.free_dofs
        js = np.arange(k * m, (k + 1) * m)
        w = self.w_quad
        for fam_name, weight in (("cost_torque", self.a), ("cost_jerk", self.b)):
            fa = getattr(ev, fam_name)
            val = fa.value[:, 0].reshape(m, nq)                       # (m, nq)
            wk = weight * h_k * w                                     # (nq,)
            f += float(np.sum(val * wk))
            terms[fam_name.removeprefix("cost_")] += float(np.sum(val * wk))
            dc = fa.d_ctrl[:, 0][..., free].reshape(m, nq, 4, -1)     # (m, nq, 4, nf)
            gc = np.einsum("q,mqcx->mcx", wk, dc)                     # (m, 4, nf)
            idx = V.ctrl[js[:, None] + np.arange(4)]                  # (m, 4, nf)
            np.add.at(grad, idx.ravel(), gc.ravel())
            if fa.d_beta.size:
                grad[V.beta[k].ravel()] += np.einsum("q,mqx->x", wk, fa.d_beta[:, 0].reshape(m, nq, -1))
            grad[V.durations] += np.einsum("q,mqx->x", wk, fa.d_T[:, 0].reshape(m, nq, -1))
            grad[V.durations[k]] += weight * float(np.sum(val * w)) / m
        return f

    def add_duration(self, durations: np.ndarray, f: float, grad: np.ndarray, terms: dict) -> float:
        """The c T term: added to ``f`` (returned), ``grad`` and ``terms["duration"]``."""
        f += self.c * float(np.sum(durations))
        grad[self.vars.durations] += self.c
        terms["duration"] = self.c * float(np.sum(durations))
        return f

    # ------------------------------------------------------------------ curvature
    def gauss_newton_block(self, k: int, ev, h_k: float) -> np.ndarray:
        """Phase k's Gauss-Newton model, 2 a h w J_tau^T J_tau + 2 b h J_jerk^T J_jerk per interval, over the
        torque-block columns (ctrl j..j+3 x free, beta_k, local durations): the upper triangles, concatenated
        ((m * C(C+1)/2,))."""
        m, nq, free = self.m, self.w_quad.size, self.vars.free_dofs
        tlocal = self.chain.local_durations(k)
        tq = ev.torque
        r30 = tq.value.shape[1]
        Jt = np.concatenate([tq.d_ctrl[..., free].reshape(m, nq, r30, -1), tq.d_beta.reshape(m, nq, r30, -1),
                             tq.d_T[..., tlocal].reshape(m, nq, r30, -1)], axis=3)       # (m, nq, 30, C)
        G = (2.0 * self.a * h_k) * np.einsum("q,mqrc,mqrd->mcd", self.w_quad, Jt, Jt)
        jk = ev.jerk
        Jj = np.concatenate([jk.d_ctrl[..., free].reshape(m, nq, r30, -1)[:, 0],
                             np.zeros((m, r30, Jt.shape[3] - 4 * free.size - len(tlocal))),
                             jk.d_T[..., tlocal].reshape(m, nq, r30, -1)[:, 0]], axis=2)   # (m, 30, C)
        G += (2.0 * self.b * h_k) * np.einsum("mrc,mrd->mcd", Jj, Jj)
        iu = np.triu_indices(G.shape[1])
        return G[:, iu[0], iu[1]].ravel()

    def torque_node_terms(self, sigma: float, h_k: float, tau: np.ndarray, Jt: np.ndarray):
        """The torque term at phase k's m nq nodes (sample order), in the kernel's sample variables z:
        ``(weights, gauss_newton)``, weights (n, nt) = 2 sigma a h w tau (its gradient's weights on tau; with
        ``curvature`` "exact" also the weights of tau . Hess tau, through the kernel's second derivatives) and
        gauss_newton (n, nz, nz) = 2 sigma a h w J^T J. ``tau`` (n, nt) the torques, ``Jt`` (n, nt, nz) their
        Jacobian in z."""
        wcost = np.tile(sigma * self.a * h_k * self.w_quad, self.m)               # (n,) weight of |tau|^2
        return 2.0 * wcost[:, None] * tau, 2.0 * wcost[:, None, None] * (np.swapaxes(Jt, 1, 2) @ Jt)

    def add_interval_curvature(self, H: np.ndarray, ev, sl: slice, sigma: float, k: int, h_k: float, *,
                               nf: int, nc: int, tl: list, nv: int, actuated: np.ndarray, Pa: np.ndarray, b3,
                               d2N_jerk: np.ndarray) -> None:
        """Add to interval H (C, C) (columns: 4 nf control points, 2 nc shares, the local durations ``tl``) the
        h factor's cross terms and the jerk term (module docstring). ``sl`` the interval's nodes in ``ev``,
        ``actuated`` (nt,) the v indices of the actuated joints, ``Pa`` (4, nv) its control points, ``b3`` its
        basis at tau = 0.5 (third derivative), ``d2N_jerk`` (4, nt, nt) that derivative's curvature in the local
        durations."""
        m, free = self.m, self.vars.free_dofs
        t_own = 4 * nf + 2 * nc + tl.index(k)
        # cost = h_k S(x): the h factor's cross terms (1/m) dS/dx, both ways
        dS = np.zeros(H.shape[0])
        for fam_name, weight in (("cost_torque", self.a), ("cost_jerk", self.b)):
            fa = getattr(ev, fam_name)
            wk = sigma * weight * self.w_quad                             # (nq,)
            dS[:4 * nf] += np.einsum("i,icx->cx", wk, fa.d_ctrl[sl, 0][..., free]).ravel()
            if fa.d_beta.size:
                dS[4 * nf: 4 * nf + 2 * nc] += np.einsum("i,ix->x", wk, fa.d_beta[sl, 0].reshape(self.w_quad.size, -1))
            dS[4 * nf + 2 * nc:] += np.einsum("i,iK->K", wk, fa.d_T[sl, 0][:, tl])
        H[t_own, :] += dS / m
        H[:, t_own] += dS / m
        # jerk cost b h |jerk|^2, jerk = N3(T) P (constant over the interval): Gauss-Newton, plus the basis
        # curvature in the durations (mixed and second) weighted by the gradient 2 b h jerk
        jk = ev.jerk
        nj = actuated.size
        Jj = np.zeros((nj, H.shape[0]))
        Jj[:, :4 * nf] = jk.d_ctrl[sl][0][..., free].reshape(nj, -1)
        Jj[:, 4 * nf + 2 * nc:] = jk.d_T[sl][0][:, tl]
        H += (2.0 * sigma * self.b * h_k) * (Jj.T @ Jj)
        gj = np.zeros(nv)
        gj[actuated] = 2.0 * sigma * self.b * h_k * jk.value[sl][0]
        Mj = np.einsum("f,cK->cfK", gj[free], b3.dN_dT[3, 0][:, tl])
        H[:4 * nf, 4 * nf + 2 * nc:] += Mj.reshape(4 * nf, -1)
        H[4 * nf + 2 * nc:, :4 * nf] += Mj.reshape(4 * nf, -1).T
        H[4 * nf + 2 * nc:, 4 * nf + 2 * nc:] += np.einsum("v,cKL,cv->KL", gj, d2N_jerk, Pa)
