"""The rows of the dynamics kernel and the cost they share it with: per phase, per interval of the spline.

The kernel (:class:`pipeline.model.dynamics.DynamicsKernel`, one per phase and its contact set) gives, at the
Lobatto nodes of an interval, the joint torques, the contact forces of Appendix A with their friction functions,
the contact residuals and the integrands of the cost (:mod:`pipeline.sip.cost`), with their derivatives in the
control points, the share coefficients and the durations. :class:`DynamicsRows` turns them into rows
(:mod:`pipeline.sip.interval_bounds`: the interpolating polynomial's Bernstein, or monomial, coefficients), their
Jacobian blocks (:class:`_Block`, dense per interval) and the exact Hessian of the Lagrangian's kernel part (the
kernel's second derivatives from its CasADi mirror, :mod:`pipeline.sip.second_order`, chained through the spline):

- ``torque``, ``friction`` (continuous inequalities, §5.2.2): on each interval, the constraint is evaluated at
  the n + 1 Chebyshev-Lobatto nodes and its interpolating polynomial's Bernstein coefficients
  (:mod:`pipeline.sip.interval_bounds`) are bounded: torque within ±limit, -Fn <= 0 and |Ft|² - mu² Fn² <= 0.
  The first coefficient of an interval is the value at its start and the last the value at its end; inside a
  phase the C2 spline makes them the same function of x for consecutive intervals, so the first coefficient of
  every interval but a phase's first is left out (identical rows make the Jacobian rank-deficient and their
  multipliers undetermined), and so is that of a phase's first interval for the rows that are the same function
  at the previous phase's end (:meth:`DynamicsRows._shared_at_start`: the spline is C2 across the boundary too,
  and with continuous forces every torque row and a held contact's friction and residual rows are shared);
- ``contact`` (continuous equalities, §5.2.3), in one of two forms (``SipOptions.contact_form``):

  * ``"equality"`` (the paper's): the monomial coefficients 0..Ne of every contact residual vanish. With the
    default Ne = 2 a fixed foot gives 18 rows per interval while the C2 cubic spline adds one control point per
    DoF per interval, so the equality rows can outnumber the free variables they touch: the Jacobian is
    rank-deficient, the point feasible only within a tolerance (§5.2.3 admits it) and IPOPT's multipliers do not
    converge (docs/decisions.md);
  * ``"tolerance"``: every Bernstein coefficient of the residual's interpolating polynomial (the same map as
    the inequalities) lies in ±``contact_tol`` [m, rad]: a two-sided inequality that is a *guaranteed* drift
    bound of that polynomial over the whole interval (Bernstein convex hull), no longer over-determined, with
    a feasible set that has an interior. ``contact_tol`` = 0.5 mm / 5e-4 rad, half the audit's 1 mm (the
    interpolation error of the order-n polynomial comes on top; the audit checks the residual itself). This is the
    default; ``"equality"`` stays available (``mcsip optimize --contact equality``);

  a constant component (kappa = 0: "found by the optimizer, constant while touching") is, in the tolerance form,
  *held*: a position row like a fixed component's, ``R_t^T (p - p_t)`` or ``log3(R_t^T R)`` minus a variable
  ``h`` of its own (one per contact life and component, ``Plan.holds``), within ±``contact_tol``, plus its rate
  row. Why not only its rate (the paper's form, kept by the equality form): a drift is then the integral of the
  rate over the whole contact, so bounding it to the audit's 1 mm over seconds of contact needs a rate bound far
  below the contact velocity limit, a needle-thin feasible set; held, both bounds are the fixed components';

  the contact velocity (the scenario's ``contact_velocity_limit``, tolerance form): the position band alone lets a
  surface move inside it, a touchdown then arrives at speed (an impact the rigid-contact plan does not model) and a held
  foot may sink or slide within the band. So every held component also has a rate row, ``<contact>.d<comp>``:
  ``R_t^T pdot`` [m/s] and ``R_t^T omega`` [rad/s] of the surface frame (:mod:`pipeline.model.contact`), polynomials in
  time like the residuals, whose Bernstein coefficients lie within the limit (linear for x, y, z, angular for the
  rotations). Rows scaled as the residuals (cm/s).
  The first coefficient of a contact's first interval is the velocity at its start, which the C2 spline shares
  with the end of the previous phase: the swing arrives at rest. Their Jacobians are the kernel's (the q- and
  v-derivatives of the frame velocity), their curvature the CasADi mirror's (its velocity residual block).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from pipeline import GRAVITY
from pipeline.sip.cost import MotionCost
from pipeline.sip.interval_bounds import interval_polynomial
from pipeline.sip.posture_chain import PostureChain, supporting_dofs
from pipeline.trajectory.bspline import SplineLayout
from pipeline.trajectory.plan import phase_kernels

if TYPE_CHECKING:
    from pipeline.scenario.schema import Scenario
    from pipeline.model.robot import RobotModel
    from pipeline.sip.problem import SipOptions, VariableLayout

CONTACT_SCALE = 100.0      # residual rows in cm (and 0.01 rad)
ROW_FAMILIES = ("torque", "friction", "contact")


def holds_constants(options) -> bool:
    """Whether a contact's constant components are held about variables of their own: in the tolerance form (a
    position row like a fixed component's, module docstring); the equality form keeps the paper's vanishing rate."""
    return options.contact_form == "tolerance"


class _Block(NamedTuple):
    """A dense Jacobian block family of one phase: rows x cols per interval, values row-major."""

    rows: np.ndarray             # (m_k, R) global row indices, -1 where ``keep`` is False
    cols: np.ndarray             # (m_k, C) global variable indices
    keep: np.ndarray             # (m_k, R) rows that exist (see the module docstring: no duplicate knot rows)
    entries: np.ndarray          # (m_k, R, C) Jacobian entries kept: rows kept x the pattern of each row
    kept: np.ndarray             # (n_rows, 2) (interval in the phase, r) of each existing row, in row order


class DynamicsRows:
    """The ``torque``, ``friction`` and ``contact`` rows of every phase, and the cost (module docstring).

    ``scenario``, ``robot``, ``options`` (:class:`~pipeline.sip.problem.SipOptions`) as the problem's;
    ``variables`` its :class:`~pipeline.sip.problem.VariableLayout`, ``chain`` its posture chain, ``held`` /
    ``hold_of`` its held constant components and their variables; the rows start at row ``first_row``."""

    def __init__(self, scenario: Scenario, robot: RobotModel, options: SipOptions, variables: VariableLayout,
                 chain: PostureChain, held: list, hold_of: dict, *, first_row: int = 0):
        sc = scenario
        self.scenario, self.robot, self.options = scenario, robot, options
        self.vars, self.chain, self.held, self.hold_of = variables, chain, held, hold_of
        self.K = sc.num_phases
        self.intervals_per_phase = sc.sip.intervals_per_phase
        self.poly = interval_polynomial(sc.sip.poly_order)
        self.tau = self.poly.tau                                           # (n+1,) Lobatto nodes
        self.w_quad = self.poly.to_monomial.T @ (1.0 / np.arange(1, self.poly.order + 2))   # (n+1,) ∫ weights
        Ne = sc.sip.equality_order
        if options.discretization == "sip":
            self.map_ineq = self.poly.to_bernstein                         # (n+1, n+1)
            self.map_eq = self.poly.to_monomial[: Ne + 1]                  # (Ne+1, n+1)
        else:                                      # the values at the interval ends (tau = 0, 1: Lobatto nodes)
            ends = np.zeros((2, self.poly.order + 1))
            ends[0, 0] = ends[1, -1] = 1.0
            self.map_ineq = self.map_eq = ends
        self.map_contact = self.map_eq if options.contact_form == "equality" else self.map_ineq
        # rate rows for the fixed components (the contact velocity bound); not in the equality form, whose
        # vanishing monomial coefficients 0..Ne already hold the residual's rate at zero
        self.velocity_limit = sc.contact_velocity_limit if options.contact_form == "tolerance" else None
        self.hold_constants = holds_constants(options)
        self.kernels = phase_kernels(sc, robot, friction_form=options.friction_form,
                                     fixed_rates=self.velocity_limit is not None, hold_constants=self.hold_constants)
        self.mg = robot.total_mass * GRAVITY
        self.cost = MotionCost(sc.cost, self.w_quad, intervals_per_phase=self.intervals_per_phase,
                               variables=variables, chain=chain, curvature=options.cost_curvature)
        self._rows_lb: list[np.ndarray] = []
        self._rows_ub: list[np.ndarray] = []
        self._row_info: list[tuple] = []     # per block: (family, phase, labels, n_coef, first row)
        self.m_rows = first_row
        self._build_kernel_blocks()
        self._second_order = self._build_second_order() if options.hessian == "exact" else None

    def jacobian_structure(self) -> tuple[list, list]:
        """(rows, cols) of the blocks' Jacobian entries, in :meth:`evaluate`'s order (lists of arrays)."""
        rows, cols = [], []
        for fam, k, _, _, _ in self._row_info:
            blk = self.blocks[(fam, k)]
            shape = blk.entries.shape
            rows.append(np.broadcast_to(blk.rows[:, :, None], shape)[blk.entries])
            cols.append(np.broadcast_to(blk.cols[:, None, :], shape)[blk.entries])
        return rows, cols

    def hessian_pairs(self) -> list[np.ndarray]:
        """Per phase, the (p, 2) upper-triangle (row, col) pairs of its torque blocks' columns (sorted ascending by
        construction): the entries of the Gauss-Newton and exact blocks, in their order."""
        pairs = []
        for (fam, k), blk in self.blocks.items():
            if fam != "torque":
                continue
            C = blk.cols.shape[1]
            a, b = np.triu_indices(C)
            pairs.append(np.stack([blk.cols[:, a].ravel(), blk.cols[:, b].ravel()], axis=1))
        return pairs

    def evaluate(self, x: np.ndarray, plan, layout, g: np.ndarray, jac_parts: list, grad: np.ndarray,
                 terms: dict, *, gauss_newton: bool):
        """Every phase's kernel at its Lobatto nodes: the rows written into ``g``, their Jacobian values appended
        to ``jac_parts`` (:meth:`jacobian_structure`'s order), the cost's integrals added to ``grad`` and
        ``terms``. Returns ``(f, kernel evaluations per phase, Gauss-Newton blocks or [])``: f the integrals' sum
        (the c T term is not in it)."""
        m = self.intervals_per_phase
        h = plan.durations / m                                            # (K,) interval lengths
        f = 0.0
        evs, hess_parts = [], []
        for k in range(self.K):
            js = np.arange(k * m, (k + 1) * m)
            ev = self.kernels[k].evaluate_intervals(layout, plan.ctrl, plan.beta[k], js, self.tau,
                                                    families=("torque", "friction", "contact", "cost_torque",
                                                              "cost_jerk", "jerk"))
            evs.append(ev)
            if gauss_newton:
                hess_parts.append(self.cost.gauss_newton_block(k, ev, h[k]))
            self._kernel_rows(k, ev, x, g, jac_parts)
            f = self.cost.add_phase(k, ev, h[k], f, grad, terms)
        return f, evs, hess_parts

    def describe(self, fam: str, k: int, labels: tuple, ncoef: int, off: int) -> dict:
        """Name, phase, interval and coefficient of the ``off``-th row of block (``fam``, phase ``k``)."""
        blk = self.blocks[(fam, k)]
        jj, r = (int(v) for v in blk.kept[off])
        label, coef = divmod(r, ncoef)
        return {"name": f"{fam}/{labels[label]}", "phase": k, "interval": k * self.intervals_per_phase + jj,
                "coefficient": coef}

    def _build_kernel_blocks(self) -> None:
        """The rows of the dynamics kernel, per phase: ``torque``, ``friction`` and ``contact`` (module docstring),
        as dense per-interval blocks (:class:`_Block`, ``blocks[(family, phase)]``), with their bounds."""
        options, robot, m = self.options, self.robot, self.intervals_per_phase
        free, ctrl_idx, beta_idx, dur_idx = self.vars.free_dofs, self.vars.ctrl, self.vars.beta, self.vars.durations
        ctol = 0.0 if options.contact_form == "equality" else options.contact_tol * CONTACT_SCALE
        self.blocks: dict[tuple[str, int], _Block] = {}
        for k in range(self.K):
            kern = self.kernels[k]
            js = np.arange(k * m, (k + 1) * m)
            tcols = dur_idx[self.chain.local_durations(k)]
            bcols = beta_idx[k].ravel()
            fric_ub = np.zeros(len(kern.friction_rows))
            if kern.contacts.friction_form == "cone":                      # rows (-Fn, cone) per point
                fric_ub[0::2] = -options.min_normal_force / (robot.total_mass * GRAVITY)
                fric_ub[1::2] = -options.cone_margin / (robot.total_mass * GRAVITY) ** 2
            tols = self._contact_tolerances(kern)        # as ctol scaled (the same arithmetic as before the rates)
            ctol_rows = np.where(tols == options.contact_tol, ctol, ctol * tols / options.contact_tol)
            hcols, H = self._hold_columns(k)                          # (nh,), (r, nh)
            for fam, labels, lo_, hi_, ncoef in (
                ("torque", kern.torque_rows, -np.ones(len(kern.torque_rows)), np.ones(len(kern.torque_rows)),
                 self.map_ineq.shape[0]),
                ("friction", kern.friction_rows, None, fric_ub, self.map_ineq.shape[0]),
                ("contact", kern.contact_rows, -ctol_rows, ctol_rows, self.map_contact.shape[0]),
            ):
                R = len(labels) * ncoef
                if R == 0:
                    continue
                keep = np.ones((m, R), dtype=bool)
                if ncoef > 1:          # the first Bernstein coefficient of interval j > 0 is the value at its start,
                    first = np.arange(R) % ncoef == 0             # = the last one of interval j - 1 (C2 spline)
                    keep[1:, first] = False
                    keep[0, first & np.repeat(self._shared_at_start(k, fam, labels), ncoef)] = False
                rows = np.full((m, R), -1)
                rows[keep] = self.m_rows + np.arange(int(keep.sum()))
                extra = hcols if fam == "contact" else np.zeros(0, dtype=int)
                cols = np.array([np.concatenate([ctrl_idx[j:j + 4].ravel(), bcols, tcols, extra]) for j in js])
                C = cols.shape[1]
                pattern = (self._contact_mask(kern, free, ncoef, bcols.size, tcols.size, H) if fam == "contact"
                           else np.ones((R, C), dtype=bool))
                entries = keep[:, :, None] & pattern[None]
                self.blocks[(fam, k)] = _Block(rows, cols, keep, entries, np.argwhere(keep))
                lo_row = np.full(len(labels), -np.inf) if lo_ is None else lo_
                self._rows_lb.append(np.tile(np.repeat(lo_row, ncoef), m)[keep.ravel()])
                self._rows_ub.append(np.tile(np.repeat(hi_, ncoef), m)[keep.ravel()])
                self._row_info.append((fam, k, tuple(labels), ncoef, self.m_rows))
                self.m_rows += int(keep.sum())

    def _shared_at_start(self, k: int, fam: str, labels) -> np.ndarray:
        """(len(labels),) bool: the rows of family ``fam`` whose value at phase k's start is a row of phase k - 1's
        end already, the same function of the free variables (module docstring), so that the first coefficient of
        phase k's first interval is left out. The spline is C2 across the boundary, so q, v, a are shared; a
        held contact's residual rows (position and rate) are then the same, with the Bernstein map (whose first
        and last coefficients are the values at the ends; not the equality form's monomial one). With share
        "gamma" (``sip.load_transfer`` continuous or linear) the forces are too: a contact created or released
        at the boundary has zero weight there and drops out of the distribution exactly, the others' weights are
        linked across it (the ``load_transfer`` rows), so every torque row and a held contact's friction rows
        are the same (Gamma F / gamma_c included); with share "beta" (the paper's, forces may jump) only the torque
        rows of the joints that move no contact point of either phase (the RNEA's alone). Why: identical rows
        make the Jacobian rank-deficient where they are active and split their multiplier arbitrarily."""
        if k == 0:
            return np.zeros(len(labels), dtype=bool)
        kern, prev = self.kernels[k], self.kernels[k - 1]
        before = set(getattr(prev, f"{fam}_rows"))
        shared = np.array([lab in before for lab in labels], dtype=bool)
        if fam == "contact":
            return shared & (self.map_contact is self.map_ineq)
        if kern.share == "gamma":
            return shared
        if fam == "friction":
            return np.zeros(len(labels), dtype=bool)
        # share "beta": the forces may jump, but a joint that moves no contact point of either phase has the
        # torque D_j of the RNEA alone on both sides
        from pipeline.model.dynamics import _support_mask

        model = self.robot.model
        moved = np.zeros(model.nv, dtype=bool)
        for kk in (kern, prev):
            for c in kk.contacts.contacts:
                moved |= _support_mask(model, model.frames[self.robot.frame_id(c.frame)].parentJoint).astype(bool)
        return ~moved[kern.vi]

    def _contact_tolerances(self, kern) -> np.ndarray:
        """(r,) the ``contact`` rows' bounds of phase kernel ``kern`` before scaling: ``contact_tol`` [m, rad] for a
        position row (a fixed component, or a held constant one about its variable); for a rate row [m/s, rad/s]
        ``contact_velocity_limit`` (linear or angular), 0 in the equality form (no rate limit: its rows are
        equalities)."""
        from pipeline.model.contact import POSE_COMPONENTS

        lim = self.velocity_limit
        out = []
        for label in kern.contact_rows:
            comp = label.rsplit(".", 1)[1]
            if not comp.startswith("d"):
                out.append(self.options.contact_tol)
            else:
                out.append(0.0 if lim is None else lim[int(POSE_COMPONENTS.index(comp[1:]) >= 3)])
        return np.array(out, dtype=float)

    def _hold_columns(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The hold variables of phase k's contact rows: their x indices (nh,) and the (r, nh) 0/1 matrix of which
        position row (of :attr:`DynamicsKernel.contact_rows`) is about which (a held row's value is its residual
        minus its variable)."""
        kern = self.kernels[k]
        held = kern.contacts.held_rows()
        cols = sorted({self.hold_of[(k, kern.contacts.contacts[ci].name, comp)] for _, ci, comp in held})
        H = np.zeros((len(kern.contact_rows), len(cols)))
        for r, ci, comp in held:
            H[r, cols.index(self.hold_of[(k, kern.contacts.contacts[ci].name, comp)])] = 1.0
        return np.array(cols, dtype=int), H

    def _contact_mask(self, kern, free, ncoef: int, nb: int, nt: int, H: np.ndarray) -> np.ndarray:
        """(R, C) pattern of a phase's contact block: a contact's residual rows depend only on the DoFs that
        support its surface frame (base + one leg, base + chest + one arm, ...), on the durations (not on beta)
        and, a held row, on its hold variable (``H``, :meth:`_hold_columns`). Same NLP, fewer structural nonzeros
        (see the module docstring)."""
        model = self.robot.model
        parts = []
        for c in kern.contacts.contacts:
            sup = supporting_dofs(model, self.vars.free_dofs, [model.frames[self.robot.frame_id(c.frame)].parentJoint])
            row = np.concatenate([np.tile(sup, 4), np.zeros(nb, dtype=bool), np.ones(nt, dtype=bool)])
            nr = len(c.residual_names(kern.contacts.fixed_rates, kern.contacts.hold_constants))
            parts.append(np.broadcast_to(row, (nr, row.size)))
        rows = np.concatenate([np.concatenate(parts, axis=0), H > 0], axis=1)      # (r, C) per residual row
        return np.repeat(rows, ncoef, axis=0)

    def _build_second_order(self):
        """One :class:`~pipeline.sip.second_order.SampleHessian` per distinct contact set (phases share them)."""
        from pipeline.sip.second_order import SampleHessian

        made: dict = {}
        out = []
        for kern in self.kernels:
            pc = kern.contacts
            key = (pc.friction_form, tuple((c.surface, c.points, c.target_position.tobytes(),
                                            c.target_rotation.tobytes(), c.env_rotation.tobytes(), c.friction,
                                            c.alpha, c.fixed.tobytes(), c.constant.tobytes()) for c in pc.contacts))
            if key not in made:
                made[key] = SampleHessian(kern)
            out.append(made[key])
        return out

    def exact_hessian_blocks(self, evs: list, plan, sigma: float, lam: np.ndarray) -> np.ndarray:
        """Per interval, the Hessian of ``sigma f + lam . g`` over the interval's columns (the torque block's: its 4
        control points of every free DoF, the phase's beta, the local durations), upper triangles concatenated
        in the order of :meth:`_build_hessian_structure`.

        What it holds, per Lobatto node (the rows are functions of z = (q, v, a, beta) at the nodes, the node
        weights mu come from the multipliers of the Bernstein rows through the interpolation map):

        - exact in z: the torque, force and contact-residual curvature (:mod:`pipeline.sip.second_order`), the
          friction rows' (phi(F) quadratic: J_F^T Hess phi J_F plus the force curvature), the torque cost's
          (2 w J^T J plus 2 w tau . Hess tau; with ``SipOptions(cost_curvature="gauss-newton")`` its Gauss-Newton
          part 2 w J^T J only: the second term is indefinite where the torques are large, and IPOPT then
          regularizes the whole Newton matrix);
        - chained to x exactly in the control points and beta (z is linear in them), with the mixed
          control-point/duration terms of the basis (grad_z l . d2z/dP dT) and the cost's h = T/m factor;
        - approximated: d2z/dT2 by the interior-interval scaling (v ~ 1/T, a ~ 1/T^2: 2 v/T^2, 6 a/T^2, own phase);
        - left out: the jerk cost's curvature beyond Gauss-Newton. The velocity, collision and region rows'
          curvature is added by :meth:`hessian_values` (the families' own, :meth:`_collision_hessian`).
        """
        from pipeline.model.contact import friction_values

        K, m, nq = self.K, self.intervals_per_phase, self.poly.order + 1
        layout = SplineLayout(plan.durations, m)
        h = plan.durations / m
        out = []
        for k in range(K):
            kern, ev, sh = self.kernels[k], evs[k], self._second_order[k]
            se = ev.sample
            n, npt = m * nq, kern.n_points
            mus = {}
            for fam, width in (("torque", len(kern.torque_rows)), ("friction", len(kern.friction_rows)),
                               ("contact", len(kern.contact_rows))):
                if (fam, k) not in self.blocks or width == 0:
                    mus[fam] = np.zeros((n, width))
                    continue
                blk = self.blocks[(fam, k)]
                Mmap = self.map_contact if fam == "contact" else self.map_ineq
                lam_rows = np.zeros(blk.keep.shape)
                lam_rows[blk.keep] = lam[blk.rows[blk.keep]]
                lam_c = lam_rows.reshape(m, width, Mmap.shape[0])
                mus[fam] = (np.einsum("mrc,ci->mir", lam_c, Mmap) * self._row_scale(fam, kern)).reshape(n, width)
            cost_w, cost_gn = self.cost.torque_node_terms(sigma, h[k], se.torque.value, se.torque.jac)
            Jt = se.torque.jac                                                    # (n, 30, nz)
            mu_tau = mus["torque"] + cost_w
            F = se.friction_force.value.reshape(n, npt, 3)                       # what the friction rows are on
            JF = se.friction_force.jac                                            # (n, 3 np, nz)
            _, dg_dF = friction_values(kern.contacts, F)                          # (n, np, kf, 3)
            kf = dg_dF.shape[2]
            mu_f = mus["friction"].reshape(n, npt, kf)
            nu = np.einsum("npk,npkj->npj", mu_f, dg_dF).reshape(n, 3 * npt)
            z = np.concatenate(self._node_z(ev, layout, plan, k), axis=1)
            # an interval's last node is the next one's first (the spline is C2 inside the phase: same z), and the
            # functional is linear in its weights: one evaluation there with the two nodes' weights summed, its
            # Hessian chained through the left interval (the right one's extra control point has a zero basis,
            # first and second derivative at the knot); 1 / nq of the samples saved
            keep, into = self._shared_nodes(m, nq)
            Hz = np.zeros((n, sh.nz, sh.nz))
            mu_tau_h = mu_tau if self.cost.curvature == "exact" else mus["torque"]
            Hz[keep] = sh.hessian(z[keep], *(self._merge_weights(w, into, keep.size)
                                             for w in (mu_tau_h, nu, mus["contact"])))  # (n, nz, nz)
            Hz += cost_gn
            if kern.contacts.friction_form == "cone":
                pc = kern.contacts.point_contact
                Re = kern.contacts.env_rotation[pc]                               # (np, 3, 3)
                mu2 = kern.contacts.friction[pc] ** 2
                D = np.zeros((npt, 3, 3))
                D[:, 0, 0] = D[:, 1, 1] = 2.0
                D[:, 2, 2] = -2.0 * mu2
                Q = Re @ D @ np.swapaxes(Re, 1, 2)                                # (np, 3, 3) Hess of the cone row
                JFp = JF.reshape(n, npt, 3, -1)
                Hz += np.einsum("np,npic,pij,npjd->ncd", mu_f[..., 1], JFp, Q, JFp, optimize=True)
            gz = (np.einsum("nr,nrc->nc", mu_tau, Jt) + np.einsum("nr,nrc->nc", mus["friction"], se.friction.jac)
                  + np.einsum("nr,nrc->nc", mus["contact"], se.contact.jac))     # (n, nz) grad of the node l
            out.append(self._chain_hessian(k, ev, layout, plan, Hz, gz, sigma))
        return np.concatenate(out)

    @staticmethod
    def _shared_nodes(m: int, nq: int):
        """The distinct Lobatto nodes of a phase's m intervals (node i of interval j at j * nq + i; interval j's last
        node is interval j + 1's first): ``keep`` (m (nq - 1) + 1,) node indices, ``into`` (m nq,) each node's
        position in ``keep``."""
        node = np.arange(m * nq)
        first = (node % nq == 0) & (node > 0)
        keep = node[~first]
        pos = np.cumsum(~first) - 1
        into = np.where(first, pos[np.maximum(node - 1, 0)], pos)
        return keep, into

    @staticmethod
    def _merge_weights(w: np.ndarray, into: np.ndarray, n_keep: int) -> np.ndarray:
        """Per-node weights (n, k) summed onto the distinct nodes, (n_keep, k)."""
        out = np.zeros((n_keep, w.shape[1]))
        np.add.at(out, into, w)
        return out

    def _node_z(self, ev, layout, plan, k):
        """(q, v, a, beta) at the Lobatto nodes of phase k's intervals, (n, nv) x 3 and (n, nc)."""
        m = self.intervals_per_phase
        js = np.arange(k * m, (k + 1) * m)
        N = np.concatenate([layout.basis(int(j), self.tau, 2).N for j in js], axis=1)   # (3, n, 4)
        Pa = plan.ctrl[ev.ctrl]                                               # (n, 4, nv)
        X = np.einsum("rsc,sci->rsi", N, Pa)
        return X[0], X[1], X[2], ev.beta

    def _chain_hessian(self, k, ev, layout, plan, Hz, gz, sigma):
        """Node Hessians Hz (n, nz, nz) and gradients gz (n, nz) of phase k chained to each interval's columns,
        plus the duration terms (see :meth:`exact_hessian_blocks`); returns the upper triangles, (m * C(C+1)/2,)."""
        m, free = self.intervals_per_phase, self.vars.free_dofs
        nv, nf, nq = self.robot.nv, free.size, self.poly.order + 1
        nc = self.kernels[k].nc
        tl = self.chain.local_durations(k)
        C = 4 * nf + 2 * nc + len(tl)
        nz = 3 * nv + nc
        js = np.arange(k * m, (k + 1) * m)
        sig = ((np.repeat(js, nq) % m) + np.tile(self.tau, m)) / m
        lin = np.stack((1.0 - sig, sig), axis=-1)                             # (n, 2)
        T = plan.durations
        h = T / m
        res = []
        iu = np.triu_indices(C)
        # (m, 4, 1 + nq, 4, nt, nt): at tau = 0.5 (index 0, for the constant jerk) and at the Lobatto nodes
        d2N = self.chain.basis_duration_hessian(plan.durations, js, tl, np.concatenate([[0.5], self.tau]), 3)
        for jj, j in enumerate(js):
            b = layout.basis(int(j), self.tau, 2)                             # N (3, nq, 4), dN_dT (3, nq, 4, K)
            b3 = layout.basis(int(j), np.array([0.5]), 3)
            Pa = plan.ctrl[j:j + 4]                                           # (4, nv)
            sl = slice(jj * nq, (jj + 1) * nq)
            # z = Z x over the interval's columns [control points (4 nf) | shares (2 nc) | durations (nt)]: the
            # control-point part is N[o, i, c] on (derivative o, free DoF f) x (point c, f), so its products are
            # taken on that structure (:meth:`_chained`); the rest, Zr, is dense and narrow
            Zr = np.zeros((nq, nz, C - 4 * nf))
            for ci in range(nc):
                Zr[:, 3 * nv + ci, 2 * ci] = lin[sl, 0]
                Zr[:, 3 * nv + ci, 2 * ci + 1] = lin[sl, 1]
            dX = np.einsum("oicK,cv->oivK", b.dN_dT[..., tl], Pa)             # (3, nq, nv, len(tl))
            Zr[:, :3 * nv, 2 * nc:] = dX.transpose(1, 0, 2, 3).reshape(nq, 3 * nv, -1)
            H = self._chained(Hz[sl], b.N, Zr, free, nv)
            # mixed control point / duration terms of the basis: grad_z l . d2 z / dP dT
            g = gz[sl, :3 * nv].reshape(nq, 3, nv)[:, :, free]                # (nq, 3, nf)
            M = np.einsum("iof,oicK->cfK", g, b.dN_dT[..., tl])               # (4, nf, len(tl))
            H[:4 * nf, 4 * nf + 2 * nc:] += M.reshape(4 * nf, -1)
            H[4 * nf + 2 * nc:, :4 * nf] += M.reshape(4 * nf, -1).T
            # durations: grad_z l . d2 z / dT dT' (basis second derivatives by central differences of dN_dT, which
            # is exact: the basis is cheap and smooth in the knots)
            d2X = np.einsum("oicKL,cv->oivKL", d2N[jj, :3, 1:], Pa)                     # (3, nq, nv, nt, nt)
            gq = gz[sl, :3 * nv].reshape(nq, 3, nv).transpose(1, 0, 2)         # (3, nq, nv)
            H[4 * nf + 2 * nc:, 4 * nf + 2 * nc:] += np.einsum("oiv,oivKL->KL", gq, d2X)
            self.cost.add_interval_curvature(H, ev, sl, sigma, k, h[k], nf=nf, nc=nc, tl=tl, nv=nv,
                                             actuated=self.kernels[k].vi, Pa=Pa, b3=b3, d2N_jerk=d2N[jj, 3, 0])
            res.append(H[iu])
        return np.concatenate(res)

    @staticmethod
    def _chained(Hz: np.ndarray, N: np.ndarray, Zr: np.ndarray, free: np.ndarray, nv: int) -> np.ndarray:
        """sum_i Z_i^T Hz_i Z_i (C, C) over an interval's nodes i, Z_i = [Zc_i | Zr_i]: Zc_i (nz, 4 nf) the control
        points' part, N[o, i, c] at row o nv + free[f] and column c nf + f (o = 0, 1, 2: q, v, a), Zr_i (nz, r)
        dense. ``Hz`` (nq, nz, nz), ``N`` (3, nq, 4) the basis and its first two derivatives at the nodes, ``Zr``
        (nq, nz, r), ``free`` (nf,) the free DoFs' v indices. Why not Z^T Hz Z densely: Zc has one nonzero per
        row and column block, and the dense product costs nf times more (C ~ 4 nf)."""
        nq, nz, r = Zr.shape
        nf = free.size
        rows = (np.arange(3)[:, None] * nv + free[None, :]).ravel()          # (3 nf,) the (o, f) rows of z
        Hf = Hz[:, rows][:, :, rows].reshape(nq, 3, nf, 3, nf)
        Y = Hz @ Zr                                                           # (nq, nz, r)
        Yf = Y[:, rows].reshape(nq, 3, nf, r)
        H = np.empty((4 * nf + r, 4 * nf + r))
        # the two N first (a (3, 4, 3, 4, nq) product), then Hf: the order np.einsum_path finds, fixed here (its
        # search per call costs more than the product)
        H[:4 * nf, :4 * nf] = np.einsum("oic,iofpg,pid->cfdg", N, Hf, N,
                                        optimize=["einsum_path", (0, 2), (0, 1)]).reshape(4 * nf, 4 * nf)
        H[:4 * nf, 4 * nf:] = np.einsum("oic,iofr->cfr", N, Yf).reshape(4 * nf, r)
        H[4 * nf:, :4 * nf] = H[:4 * nf, 4 * nf:].T
        H[4 * nf:, 4 * nf:] = np.einsum("izr,izs->rs", Zr, Y)
        return H

    def _kernel_rows(self, k: int, ev, x: np.ndarray, g: np.ndarray, jac_parts: list) -> None:
        """Phase k's torque, friction and contact rows from its kernel evaluation ``ev`` at the Lobatto nodes:
        the rows' polynomial coefficients (Bernstein, or monomial for the equality form) of the scaled values,
        written into ``g`` (m_rows,), and their Jacobian values appended to ``jac_parts`` in the blocks' order. A
        held component's row is its residual minus its variable."""
        m, nq, free = self.intervals_per_phase, self.poly.order + 1, self.vars.free_dofs
        kern = self.kernels[k]
        tlocal = self.chain.local_durations(k)
        for fam in ("torque", "friction", "contact"):
            if (fam, k) not in self.blocks:
                continue
            fa = getattr(ev, fam)
            M = self.map_contact if fam == "contact" else self.map_ineq
            scale = self._row_scale(fam, kern)                        # (r,)
            r = fa.value.shape[1]
            val = fa.value.reshape(m, nq, r) * scale
            dc = fa.d_ctrl[..., free].reshape(m, nq, r, -1) * scale[:, None]
            db = fa.d_beta.reshape(m, nq, r, -1) * scale[:, None]
            dt = fa.d_T[..., tlocal].reshape(m, nq, r, -1) * scale[:, None]
            coef = np.einsum("ci,mir->mrc", M, val)                   # (m, r, ncoef)
            parts = [np.einsum("ci,mirx->mrcx", M, d) for d in (dc, db, dt)]
            if fam == "contact" and self.held:
                # a held row: residual - its variable, in every coefficient (Bernstein and monomial maps of a
                # constant: the constant in every Bernstein coefficient, in the 0th monomial one)
                hcols, H = self._hold_columns(k)
                c0 = M.sum(axis=1)                                     # (ncoef,) the map of a constant 1
                coef -= (scale * (H @ x[hcols]))[None, :, None] * c0[None, None, :]
                parts.append(np.broadcast_to(-(scale[:, None] * H)[None, :, None, :] * c0[None, None, :, None],
                                             (m, r, M.shape[0], hcols.size)))
            blk = self.blocks[(fam, k)]
            g[blk.rows[blk.keep]] = coef.reshape(m, -1)[blk.keep]
            J = np.concatenate(parts, axis=3)
            jac_parts.append(J.reshape(blk.entries.shape)[blk.entries])

    def _row_scale(self, fam: str, kern) -> np.ndarray:
        if fam == "torque":
            return 1.0 / self.robot.torque_limit
        if fam == "friction":
            per = kern.contacts.friction_per_point
            if kern.contacts.friction_form == "cone":
                return np.tile([1.0 / self.mg, 1.0 / self.mg**2], kern.contacts.n_points)
            return np.full(per * kern.contacts.n_points, 1.0 / self.mg)
        return np.full(len(kern.contact_rows), CONTACT_SCALE)

    def approximation_remainder(self, plan, *, samples: int = 41) -> dict[str, dict]:
        """How far each continuous constraint strays from its interpolating polynomial between the nodes (§5.2):
        per family (torque, friction, contact) the max over intervals and rows of |g - p| on ``samples`` equally
        spaced tau per interval, in the rows' scaled units (torque / limit, force / (m g), cone / (m g)^2,
        residual [cm]), with the worst row's name and interval. The Bernstein bound holds for p; the audit then
        checks g itself on its dense grid. The grid discretization bounds no polynomial (its rows are values at
        the knots): empty dict."""
        from pipeline.sip.interval_bounds import remainder

        if self.options.discretization != "sip":
            return {}
        layout = SplineLayout(plan.durations, self.intervals_per_phase)
        m = self.intervals_per_phase
        tau_d = np.linspace(0.0, 1.0, samples)
        out: dict[str, dict] = {}
        for k in range(self.K):
            kern = self.kernels[k]
            js = np.arange(k * m, (k + 1) * m)
            fams = [f for f in ("torque", "friction", "contact") if (f, k) in self.blocks]
            ev_n = kern.evaluate_intervals(layout, plan.ctrl, plan.beta[k], js, self.tau, families=tuple(fams))
            ev_d = kern.evaluate_intervals(layout, plan.ctrl, plan.beta[k], js, tau_d, families=tuple(fams))
            for fam in fams:
                scale = self._row_scale(fam, kern)
                gn = getattr(ev_n, fam).value.reshape(m, self.tau.size, -1) * scale
                gd = getattr(ev_d, fam).value.reshape(m, samples, -1) * scale
                rem = np.array([remainder(self.poly, gn[i], gd[i], tau_d) for i in range(m)])   # (m, r)
                i, r = np.unravel_index(int(np.argmax(rem)), rem.shape)
                labels = self._row_labels(fam, k)
                if rem[i, r] > out.get(fam, {}).get("max", -1.0):
                    out[fam] = {"max": float(rem[i, r]), "row": f"{fam}/{labels[r]}", "interval": int(js[i]),
                                "phase": k}
        return out

    def _row_labels(self, fam: str, k: int) -> tuple:
        for f, kk, labels, _, _ in self._row_info:
            if f == fam and kk == k:
                return labels
        return ()
