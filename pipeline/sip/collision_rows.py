"""The collision rows of the SIP (§5.3): two constraint families on the signed distances of the checked pairs.

- ``collision`` (:class:`CollisionMinima`): per (interval, pair) entry, the minimum over the interval of the
  pair's signed distance (golden-section search on the FCL distance, :mod:`pipeline.collision.distance`) >= the
  pair's margin (:meth:`pipeline.scenario.schema.CollisionSettings.pair_margin`). In the lift-off and touch-down
  intervals of a pair whose body touches that environment body at the boundary (``transition`` entries), >= a
  bound of about 0 (the distance is about 0 at the boundary, where the contact rows hold the surface on the body).
- ``collision_knot`` (:class:`CollisionKnots`): the same distances at the interval ends (knots) of the
  non-transition entries, >= margin + a clearance. Why: the interval minimum is not differentiable where its
  argmin jumps, and at an optimum it typically does (a swing foot that must clear the floor over its middle
  interval has its minimum at both ends: a hump), and Newton's method cycles on that kink. With the ends as smooth
  rows of their own asking a little more, the interval row is inactive wherever its minimum is at an end (it then
  equals a knot row, which is above the margin by the clearance) and active only for a true interior minimum,
  where it is smooth. The time-grid transcription's collision rows are knot rows alone (named ``collision``).

Every row is the saturation (:func:`saturate`) of its distance d [m]: equal to d wherever a row can be active,
constant beyond the activation distance A (entries whose coarse minimum is beyond A are not refined and read as
that constant: no jump when an entry switches), scaled by ``scale`` (1/dm).

Curvature (the exact Hessian), per row at its argmin tau* (the knot's tau for a knot row)::

    Hess row = sat'(d) [Z^T H_q Z + (dN/dT terms) - g_tau g_tau^T / d_tautau] + sat''(d) g g^T

with H_q the distance's Hessian in q at fixed tau (:meth:`pipeline.collision.distance.CollisionModel.core_hessian`:
exact wherever the witness features do not change), Z = dq/dx and the basis terms through
:class:`pipeline.sip.posture_chain.PostureChain`, and g = dd/dx. The middle term is the motion of an interior argmin
(implicit function theorem on dd/dtau = 0: the minimum of a family is less curved than its members): g_tau =
dg/dtau and d_tautau by central differences in tau of the distance and its Danskin gradient (:data:`ARGMIN_STEP`),
d_tautau floored at :data:`ARGMIN_MIN_CURVATURE`; no term for an argmin at an interval end (it does not move) nor at
a kink in tau (:data:`ARGMIN_SMOOTHNESS`). Rows whose weight is below :data:`CURVATURE_REL_THRESHOLD` times the
family's largest are skipped. The curvature is given as entries (``hessian_entries``) inside the declared envelope
(each entry interval's columns): the rows near activity are few.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pipeline.sip.family import FamilyInput
from pipeline.sip.posture_chain import PostureChain
from pipeline.trajectory.bspline import SplineLayout

ARGMIN_STEP = 2e-3         # normalized-time step of the argmin curvature's central differences
ARGMIN_MIN_CURVATURE = 1e-6  # [m] floor of d2 d/dtau2 in the argmin term (a flat minimum: an ill-posed argmin)
ARGMIN_SMOOTHNESS = 0.2    # relative gap of d2 d/dtau2 at steps h and 2h above which a minimum is a kink in tau
CURVATURE_REL_THRESHOLD = 1e-6   # rows weighing less than this times the family's largest add no curvature


def saturate(d: np.ndarray, activation: float, blend: float):
    """The collision row of a (soft) minimum d [m], and its first and second derivatives in d.

    Entries whose coarse minimum is beyond the activation distance A are not refined and read as a constant.
    Switching an entry between "constant" and "its minimum" must not make the row jump nor its gradient (at large
    barrier parameters the barrier of even a far-from-active row then jumps, and Newton's method stalls). So the row
    is the saturation of d, with e = ``blend``,

        sat(d) = d                                for d <= A - e,
                 A - e/2 - u^2/(2e), u = A - d,   for A - e < d < A,
                 A - e/2                          for d >= A:

    continuously differentiable with a Lipschitz gradient, sat(d) <= d everywhere (conservative), equal to d
    wherever a row can be active (A - e > margin). Entries are refined a band beyond A, so an entry switches where
    its refined minimum is already beyond A (the coarse minimum exceeds the refined one by far less than the band),
    where sat is constant: no jump at all. Returns (sat, sat', sat''), each shaped as d."""
    A, e = activation, blend
    u = A - d
    mid = (u > 0.0) & (u < e)
    val = np.where(u >= e, d, np.where(mid, A - u * u / (2.0 * e) - 0.5 * e, A - 0.5 * e))
    d1 = np.where(u >= e, 1.0, np.where(mid, u / e, 0.0))
    d2 = np.where(mid, -1.0 / e, 0.0)
    return val, d1, d2


class CurvatureItem(NamedTuple):
    """One collision or collision_knot row's curvature input: its multiplier (scaled to metres), interval and tau
    (the argmin, or the knot's end), primitive pair, witnesses and normal (world), distance d [m], dd/dq (nv,),
    supporting-DoF mask over the row's Jacobian columns, and the pair of an interval minimum (-1 for a knot: its tau
    does not move)."""

    lam: float
    interval: int
    tau: float
    prim: int
    witness_a: np.ndarray
    witness_b: np.ndarray
    normal: np.ndarray
    d: float
    gq: np.ndarray
    mask: np.ndarray
    pair: int


class KnotDistances(NamedTuple):
    """The pair distances at the knots of :class:`CollisionKnots`, at one iterate."""

    value: np.ndarray            # (nk,) [m]
    grad_q: np.ndarray           # (nk, nv) dd/dq
    grad_ctrl: np.ndarray        # (nk, 4, nv) dd/dP of the knot interval's 4 control points
    grad_durations: np.ndarray   # (nk, K) dd/dT
    witness: dict                # "pa", "pb", "n" (nk, 3) witnesses and normal (world), "prim" (nk,) primitive pair


class _CollisionFamily:
    """What the two collision families share: the collision model, the posture chain, the saturation, the
    supporting-DoF masks and the curvature of a list of rows."""

    def __init__(self, collision, chain: PostureChain, *, interval, pair, lower, activation: float, blend: float,
                 scale: float, pair_support: np.ndarray, model):
        self.collision, self.chain, self.model = collision, chain, model
        self.interval = np.asarray(interval, dtype=int)          # (r,) each row's interval
        self.pair = np.asarray(pair, dtype=int)                  # (r,) each row's pair
        self.lower = np.asarray(lower, dtype=float)              # (r,) [m] each row's lower bound
        self.activation, self.blend, self.scale = float(activation), float(blend), float(scale)
        self.constant = self.activation - 0.5 * self.blend        # the row of an entry beyond the activation distance
        self.pair_support = np.asarray(pair_support, dtype=bool)  # (n_pairs, nf) free DoFs moving either body
        self._mask = self.mask(self.pair)
        self._point_hessian = None

    def saturate(self, d):
        return saturate(d, self.activation, self.blend)

    def mask(self, pairs: np.ndarray) -> np.ndarray:
        """(n, 4 nf + K) Jacobian pattern of rows on ``pairs``: the supporting DoFs' 4 control points, every
        duration."""
        m = self.pair_support[np.asarray(pairs, dtype=int)]
        return np.concatenate([np.tile(m, (1, 4)), np.ones((m.shape[0], self.chain.K), dtype=bool)], axis=1)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.lower * self.scale, np.full(self.pair.size, np.inf)

    def jacobian_structure(self, variables):
        return self._pattern(variables, self.interval, self._mask)

    def hessian_structure(self, variables):
        return self._envelope(self.interval)

    def _pattern(self, variables, intervals: np.ndarray, mask: np.ndarray):
        """(rows, cols) of rows on ``intervals`` (n,) with pattern ``mask`` (n, 4 nf + K)."""
        V, j = variables, np.asarray(intervals, dtype=int)
        nf = V.free_dofs.size
        ce = np.concatenate([V.ctrl[j[:, None] + np.arange(4)].reshape(j.size, 4 * nf),
                             np.broadcast_to(V.durations, (j.size, self.chain.K))], axis=1)
        return np.broadcast_to(np.arange(j.size)[:, None], ce.shape)[mask], ce[mask]

    def _envelope(self, intervals) -> tuple[np.ndarray, np.ndarray]:
        """Upper triangles of each distinct interval's block (its 4 control points of every free DoF and the
        local durations): where the rows' curvature entries may fall."""
        everything = np.ones(self.chain.vars.free_dofs.size, dtype=bool)
        rows, cols = [np.zeros(0, dtype=int)], [np.zeros(0, dtype=int)]
        for j in np.unique(np.asarray(intervals, dtype=int)):
            idx = self.chain.point_hessian_indices(int(j), everything)
            a, b = np.triu_indices(idx.size)
            rows.append(idx[a])
            cols.append(idx[b])
        return np.concatenate(rows), np.concatenate(cols)

    def state(self, at: FamilyInput):
        """The distances at ``at`` (computed once per iterate, kept in ``at.scratch``)."""
        if self.name not in at.scratch:
            at.scratch[self.name] = self._compute(at)
        return at.scratch[self.name]

    def _compute(self, at: FamilyInput):
        raise NotImplementedError

    def curvature(self, plan, layout, items: list[CurvatureItem]):
        """Hessian entries (rows, cols, values; upper triangle) of sum lam row over ``items`` (module docstring)."""
        from pipeline.sip.second_order import PointHessian

        empty = (np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0))
        if not items:
            return empty
        if self._point_hessian is None:
            self._point_hessian = PointHessian(self.model)
        _, d1, d2 = self.saturate(np.array([it.d for it in items]))
        lam_all = np.array([it.lam for it in items])
        w1, w2 = lam_all * d1, lam_all * d2
        big = (np.abs(w1) + np.abs(w2)) > CURVATURE_REL_THRESHOLD * max(1e-30, float(np.max(np.abs(w1) + np.abs(w2))))
        sel = np.flatnonzero(big)
        h = ARGMIN_STEP
        moving = [i for i in sel if items[i].pair >= 0 and 2 * h <= items[i].tau <= 1.0 - 2 * h and w1[i] != 0.0]
        g_tau, d_tt = self._argmin_derivatives(plan, layout, [items[i] for i in moving], h)
        argmin = dict(zip(moving, zip(g_tau, d_tt)))
        core = self.collision.core_hessian
        at = {}                                          # the bases at the items' times, one evaluation per interval
        for j in np.unique([items[i].interval for i in sel]):
            mine = [i for i in sel if items[i].interval == j]
            at.update(zip(mine, self.chain.bases_at(plan, layout, int(j), np.array([items[i].tau for i in mine]))))
        rows, cols, vals = [], [], []
        for i in sel:
            it = items[i]
            idx, H, g = self.chain.point_hessian(
                plan, layout, it.interval, it.tau,
                lambda q: core(q, it.prim, it.witness_a, it.witness_b, it.normal, self._point_hessian), w1[i],
                it.gq, it.mask, at=at[i])
            H += w2[i] * np.outer(g, g)
            if i in argmin and argmin[i][0] is not None:
                gt, dtt = argmin[i]
                H -= w1[i] * np.outer(gt, gt) / max(dtt, ARGMIN_MIN_CURVATURE)
            a_, b_ = np.triu_indices(idx.size)
            rows.append(idx[a_])
            cols.append(idx[b_])
            vals.append(H[a_, b_])
        if not rows:
            return empty
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)

    def _argmin_derivatives(self, plan, layout, items, h):
        """For interval-minimum items: d g/dtau in the items' x order and d2 d/dtau2 at tau*, by central
        differences of width ``h`` (normalized time) of the distance and its Danskin gradient. A minimum at a kink
        in tau (a witness changing features there: the distance's second differences at h and 2 h differ, twice as
        large at h for a V) gets ``None``: its argmin stays at the kink (no term). Returns (list of (L,) arrays or
        None, (len(items),) array)."""
        if not items:
            return [], np.zeros(0)
        free = self.chain.vars.free_dofs
        pairs = np.repeat([it.pair for it in items], 2)

        def at(offset):                                   # bases and postures at tau* - offset, tau* + offset
            bases = [layout.basis(it.interval, np.array([it.tau + sgn * offset]), 0) for it in items for sgn in (-1, 1)]
            return bases, np.array([b.N[0, 0] @ plan.ctrl[b.ctrl] for b in bases])

        _, q2 = at(2 * h)
        v2, _ = self.collision.distance_gradients(q2, pairs, gradients=False)   # only for the kink test
        bases, q1 = at(h)
        v1, gq = self.collision.distance_gradients(q1, pairs)
        g_tau, d_tt = [], np.empty(len(items))
        for m, it in enumerate(items):
            d_tt[m] = (v1[2 * m] - 2.0 * it.d + v1[2 * m + 1]) / (h * h)
            d_tt2 = (v2[2 * m] - 2.0 * it.d + v2[2 * m + 1]) / (4.0 * h * h)
            if not abs(d_tt[m] - d_tt2) <= ARGMIN_SMOOTHNESS * max(abs(d_tt2), ARGMIN_MIN_CURVATURE):
                g_tau.append(None)
                continue
            tl = self.chain.local_durations(it.interval // self.chain.m)
            dofs = free[it.mask[:free.size]]
            gs = [self.chain.x_gradient(bases[s], plan.ctrl[bases[s].ctrl], gq[s], dofs, tl)
                  for s in (2 * m, 2 * m + 1)]
            g_tau.append((gs[1] - gs[0]) / (2.0 * h))
        return g_tau, d_tt


class CollisionMinima(_CollisionFamily):
    """The ``collision`` rows (module docstring): one per entry (``interval``, ``pair``, ``transition``: (ne,)
    each, fixed when the problem is built), >= ``lower`` (ne,) [m] (the pair's margin, or the transition bound)."""

    name = "collision"

    def __init__(self, collision, chain, *, interval, pair, transition, lower, activation, blend, scale,
                 pair_support, model):
        super().__init__(collision, chain, interval=interval, pair=pair, lower=lower, activation=activation,
                         blend=blend, scale=scale, pair_support=pair_support, model=model)
        self.transition = np.asarray(transition, dtype=bool)

    def labels(self) -> tuple[str, ...]:
        return tuple(self.collision.names[int(p)] for p in self.pair)

    def describe(self, offset: int) -> dict:
        j = int(self.interval[offset])
        return {"name": self.collision.names[int(self.pair[offset])], "interval": j, "phase": j // self.chain.m,
                "transition": bool(self.transition[offset])}

    def _compute(self, at: FamilyInput):
        """The interval minima (:meth:`pipeline.collision.distance.CollisionModel.interval_minima`) at ``at``."""
        layout = SplineLayout(at.plan.durations, self.chain.m)
        mins = self.collision.interval_minima(at.plan.ctrl, layout, gradients=True)
        if not (np.array_equal(mins.interval, self.interval) and np.array_equal(mins.pair, self.pair)):
            raise RuntimeError("collision entries changed between evaluations")
        return mins

    def evaluate(self, at: FamilyInput):
        # every row is a C1 function of x consistent with its derivative away from the kinks of the interval
        # minimum: saturated to a constant beyond the activation distance (an unrefined entry's coarse minimum
        # moves with x but has no gradient: reporting it would show the line search changes the Jacobian does not)
        mins, free = self.state(at), self.chain.vars.free_dofs
        sat, dsat, _ = self.saturate(mins.value)
        gv = np.where(mins.active, sat, self.constant)
        dsat = np.where(mins.active, dsat, 0.0)
        gc, gT = mins.grad_ctrl[..., free] * dsat[:, None, None], mins.grad_durations * dsat[:, None]
        jac = np.concatenate([gc.reshape(gv.size, -1), gT], axis=1)[self._mask]
        return gv * self.scale, jac * self.scale

    def hessian_entries(self, at: FamilyInput, lam: np.ndarray):
        mins = self.state(at)
        lam_c = np.asarray(lam, dtype=float) * self.scale
        items = [CurvatureItem(lam_c[e], int(mins.interval[e]), float(mins.tau[e]), int(mins.prim[e]),
                               mins.witness_a[e], mins.witness_b[e], mins.normal[e], float(mins.value[e]),
                               mins.grad_ctrl[e].sum(axis=0), self._mask[e], int(mins.pair[e]))
                 for e in np.flatnonzero(mins.active & (lam_c != 0.0))]
        return self.curvature(at.plan, SplineLayout(at.plan.durations, self.chain.m), items)


class CollisionKnots(_CollisionFamily):
    """The ``collision_knot`` rows (module docstring; the grid's ``collision`` rows): one per knot (``interval``,
    ``tau`` in {0, 1}: its start or end, ``pair``; (nk,) each), >= ``lower`` (nk,) [m]. Each knot configuration is
    placed once (the distances of all pairs there)."""

    def __init__(self, collision, chain, *, interval, tau, pair, lower, activation, blend, scale, pair_support,
                 model, name: str = "collision_knot"):
        super().__init__(collision, chain, interval=interval, pair=pair, lower=lower, activation=activation,
                         blend=blend, scale=scale, pair_support=pair_support, model=model)
        self.name = name
        self.tau = np.asarray(tau, dtype=float)

    def labels(self) -> tuple[str, ...]:
        return tuple(f"{self.collision.names[int(p)]}@knot" for p in self.pair)

    def describe(self, offset: int) -> dict:
        j = int(self.interval[offset])
        return {"name": f"{self.collision.names[int(self.pair[offset])]}@knot", "interval": j,
                "phase": j // self.chain.m, "end": int(self.tau[offset])}

    def _compute(self, at: FamilyInput) -> "KnotDistances":
        P = at.plan.ctrl
        layout = SplineLayout(at.plan.durations, self.chain.m)
        nk, nv, K = self.interval.size, P.shape[1], self.chain.K
        val = np.empty(nk)
        gc = np.zeros((nk, 4, nv))
        gT = np.zeros((nk, K))
        wit = {"pa": np.zeros((nk, 3)), "pb": np.zeros((nk, 3)), "n": np.zeros((nk, 3)),
               "prim": np.zeros(nk, dtype=int)}
        gq = np.zeros((nk, nv))
        key = self.interval * 2 + self.tau.astype(int)
        for kk in np.unique(key):
            sel = np.flatnonzero(key == kk)
            j, tau = int(kk // 2), float(kk % 2)
            b = layout.basis(j, np.array([tau]), 0)
            q = b.N[0, 0] @ P[b.ctrl]
            pd = self.collision.pair_distances(q, gradients=True)
            pairs = self.pair[sel]
            G = pd.gradient[pairs]                                         # (s, nv)
            for name, arr in (("pa", pd.witness_a), ("pb", pd.witness_b), ("n", pd.normal), ("prim", pd.prim)):
                wit[name][sel] = arr[pairs]
            gq[sel] = G
            val[sel] = pd.value[pairs]
            gc[sel] = b.N[0, 0][None, :, None] * G[:, None, :]
            gT[sel] = G @ (P[b.ctrl].T @ b.dN_dT[0, 0])
        return KnotDistances(val, gq, gc, gT, wit)

    def evaluate(self, at: FamilyInput):
        kd, free = self.state(at), self.chain.vars.free_dofs
        sat, dsat, _ = self.saturate(kd.value)
        gc, gT = kd.grad_ctrl * dsat[:, None, None], kd.grad_durations * dsat[:, None]
        jac = np.concatenate([gc[..., free].reshape(sat.size, -1), gT], axis=1)[self._mask]
        return sat * self.scale, jac * self.scale

    def hessian_entries(self, at: FamilyInput, lam: np.ndarray):
        kd = self.state(at)
        kw = kd.witness
        lam_k = np.asarray(lam, dtype=float) * self.scale
        items = [CurvatureItem(lam_k[i], int(self.interval[i]), float(self.tau[i]), int(kw["prim"][i]), kw["pa"][i],
                               kw["pb"][i], kw["n"][i], float(kd.value[i]), kd.grad_q[i], self._mask[i], -1)
                 for i in np.flatnonzero(lam_k != 0.0)]
        return self.curvature(at.plan, SplineLayout(at.plan.durations, self.chain.m), items)
