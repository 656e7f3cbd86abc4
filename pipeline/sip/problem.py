"""The semi-infinite program of Lengagne et al. (2013, §4-6) as one sparse NLP for IPOPT.

Variables x (:class:`VariableLayout`):

- the control points of every DoF that moves (base included; the scenario's constant joints are left out),
  ``ctrl[c, i]`` for all c: the first three are fixed by their bounds (the start posture, at rest);
- the share coefficients of every (phase, contact): values at the phase start and end, linear in time: the
  paper's beta (``sip.load_transfer: free``; the first contact's fixed at 1 in every phase, as the forces depend on
  the ratios of the betas only) or the weights gamma (``continuous``, see ``load_transfer`` below);
- the phase durations T_k (bounded by the scenario's ``duration_bounds``; a fixed duration has lb = ub).

Constraints, each row named (:meth:`SipProblem.describe_row`), in families:

- ``torque``, ``friction`` (continuous inequalities, §5.2.2): on each interval, the constraint is evaluated at
  the n + 1 Chebyshev-Lobatto nodes and its interpolating polynomial's Bernstein coefficients
  (:mod:`pipeline.sip.interval_bounds`) are bounded: torque within ±limit, -Fn <= 0 and |Ft|² - mu² Fn² <= 0.
  The first coefficient of an interval is the value at its start and the last the value at its end; inside a
  phase the C2 spline makes them the same function of x for consecutive intervals, so the first coefficient of
  every interval but a phase's first is left out (identical rows make the Jacobian rank-deficient and their
  multipliers undetermined; sit_on_chair: 1/6 fewer rows in these families);
- ``contact`` (continuous equalities, §5.2.3), in one of two forms (``SipOptions.contact_form``):

  * ``"equality"`` (the paper's): the monomial coefficients 0..Ne of every contact residual vanish. With the
    default Ne = 2 a fixed foot gives 18 rows per interval while the C2 cubic spline adds one control point per
    DoF per interval: on ``shift_weight`` 270 contact + 64 rest equalities face 224 effective free variables, so
    the equality Jacobian is rank-deficient, the point is feasible only within a tolerance (§5.2.3 admits it) and
    IPOPT's multipliers do not converge (400 iterations, objective 85, still 5e-4 infeasible);
  * ``"tolerance"``: every Bernstein coefficient of the residual's interpolating polynomial (the same map as
    the inequalities) lies in ±``contact_tol`` [m, rad]: a two-sided inequality that is a *guaranteed* drift
    bound of that polynomial over the whole interval (Bernstein convex hull), no longer over-determined, with
    a feasible set that has an interior. ``contact_tol`` = 0.5 mm / 5e-4 rad, half the audit's 1 mm (the
    interpolation error of the order-n polynomial comes on top: on ``shift_weight`` solved with 2 intervals per
    phase the residual sampled 40 times per interval peaks at 0.496 mm). Measured on ``shift_weight``
    (L-BFGS, 300 iterations): equality (Ne = 2) objective 85 and still 5e-4 infeasible; tolerance 0.2 mm: 16.3,
    0.5 mm: 14.2, 1 mm: 12.1, all feasible. This is the default; ``"equality"`` stays available
    (``mcsip optimize --contact equality``);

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
  v-derivatives of the frame velocity), their curvature the CasADi mirror's (its velocity residual block);
- ``velocity`` (App. B.3): the first-derivative control points within the velocity limits (exact over time);
- ``collision`` (§5.3): the minimum over each interval of each checked pair's signed distance (golden-section
  search, :mod:`pipeline.collision.distance`) >= the pair's margin
  (:meth:`pipeline.scenario.schema.CollisionSettings.pair_margin`; an end-sphere row takes its capsule pair's),
  saturated smoothly to a constant near ``activation_distance`` beyond which entries are not refined
  (:meth:`SipProblem._saturate`: no jump when an entry switches); a body against the floor is one row per end sphere of
  its capsules (``split_ground``: the same constraint, without the kink of a level foot); at lift-off and touch-down
  intervals of a pair whose body touches that environment body at the boundary (``transition`` entries), >=
  TRANSITION_BOUND, about 0 (d is about 0 at the boundary, where the contact rows hold the surface on the body);
- ``collision_knot``: the same distances at the interval ends (knots) of the non-transition entries, >= margin +
  KNOT_CLEARANCE. Why: the interval minimum is not differentiable where its argmin jumps, and at the optimum it
  typically does: a swing foot that must clear the floor over its middle interval has its minimum at *both* ends
  (a hump). Newton's method cycles on that kink (shift_weight, exact Hessian: 2-cycles at mu = 0.1, still
  5e-3 infeasible after 200 iterations; without these rows, Solve_Succeeded in 47). With the ends as smooth rows
  of their own asking 1 mm more, the interval row is inactive wherever its minimum is at an end (it then equals
  a knot row, which is >= margin + 1 mm) and active only for a true interior minimum, where it is smooth;
- ``region``: a partially defined contact (a wrist "anywhere on the table top") is created inside its surface,
  :data:`pipeline.scenario.region.REGION_MARGIN` from the edges (:mod:`pipeline.scenario.region`): the surface frame's
  in-plane coordinates at the start of the contact's first phase; the contact rows then hold it there;
- ``load_transfer`` (``sip.load_transfer: continuous``): the planned forces do not jump at a phase boundary, by
  construction. The forces are F = W^-1 G^T Psi^-1 w (App. A) with W^-1 = gamma_c W0^-1; q, v, a are continuous (C2
  spline), so the forces are continuous wherever every contact's weight gamma_c is, and a contact that appears or
  disappears at a boundary has gamma_c = 0 there. So with this setting the share coefficients are the weights gamma
  themselves (share "gamma", :mod:`pipeline.model.dynamics`), linear over each phase like the paper's beta, with gamma =
  0 (a fixed variable) at a contact's creation and release (a contact created at a boundary starts with no load and
  picks it up over its phase; one about to be released hands its load over during its last phase), one row per
  contact held across a boundary b: gamma at phase b - 1's end - gamma at phase b's start = 0 (linear, two nonzeros,
  no curvature), and one gauge for the whole motion: the forces are invariant to one common scaling of every gamma
  (and only to that: scaling one boundary's weights alone changes the ratios inside the phases on both sides), so
  the first contact's gamma at the start is 1; a gauge at every boundary would restrict the distribution
  (docs/decisions.md: it also solved worse). The friction rows are then on Gamma F / gamma_c (Gamma = sum of the
  phase's gammas), which stays defined and in the cone at gamma_c = 0 (a contact picks up its load along a direction
  inside its cone, its centre of pressure inside the support; the minimum normal force is ``min_normal_force`` times
  the contact's share gamma_c / Gamma) and does not depend on the weights' common scale
  (:mod:`pipeline.model.dynamics`). Why by construction and not by rows on the force jumps: rows bound the jumps only
  within a tolerance, at the price of coupled two-sided bands on nonlinear functions of every beta on both sides (the
  paper's beta reaches zero load only at beta = infinity), which IPOPT did not solve (docs/decisions.md); the weights
  make the continuity exact and linear. ``linear``: the same, plus one row per phase, its gammas' sum at the start = at
  the end (so the total weight Gamma is the same over the whole motion and every contact's share gamma_c / Gamma is
  linear in time: a released foot's share falls to zero evenly over its last phase; with ``continuous`` a share can stay
  near 1 until the last percent of the phase when the other weights are small, a near-jump the continuity does
  not forbid). ``free``: the paper's formulation, beta per phase, the forces may jump at a boundary;
- ``rest``: zero velocity and acceleration at the end (the last three control points equal).
Joint position limits are bounds on the control points (convex hull, App. B.2).

Cost (eq. 6.1): a ∫Σtau² + b ∫Σjerk² + c T, integrated per interval by the quadrature of the Lobatto nodes
(exact for the interpolating polynomial; the jerk of a cubic spline is constant per interval, so exact).

``discretization="grid"`` is the classical time-grid transcription the paper criticizes (the audit's baseline):
the same variables, cost and bounds, with every continuous constraint imposed only at the grid points, the spline
knots (both ends of every interval; a phase's points are its m + 1 knots, with that phase's contacts). Torque,
friction and contact rows are the values there (the interpolation map selects the nodes tau = 0 and 1, the
start dropped for all but a phase's first interval as for the Bernstein rows; ``contact_form`` "equality": the
residual vanishes there, "tolerance": within ±``contact_tol``); ``collision``: the distance of every checked
pair at every knot of its non-transition intervals (the ``collision_knot`` construction) >= margin, no interval
minima and no extra clearance; velocity, region and rest rows as above (they are exact over time already).
Nothing is bounded between the points: the audit measures what happens there. Rows are scaled to O(1): torques
by their limits, forces by m g, residuals to cm, distances to dm.

Jacobian: exact, from the kernel's analytic derivatives chained through the spline basis; its pattern is fixed
(dense blocks per interval and family), so IPOPT sees the true sparsity. The ``contact`` rows of a contact keep only
the columns of the DoFs that support its surface frame (and the durations; not beta), the ``collision`` rows those
of the DoFs supporting either body of the pair: the dropped entries are structurally zero, so the NLP is unchanged
(sit_on_chair: 4.22 M -> 3.38 M nonzeros; contact 0.85 M -> 0.35 M, collision 0.67 M -> 0.32 M).

Hessian (``SipOptions(hessian="exact")``, :meth:`SipProblem.hessian_values`): the Hessian of the Lagrangian over the
same per-interval blocks, exact for the cost and the torque, friction, contact (with their rate rows),
velocity rows (the load_transfer rows are linear; second derivatives
of the kernel from its CasADi mirror, :mod:`pipeline.sip.second_order`, chained exactly through the spline basis and
the durations), the region rows, and the collision rows wherever the witnesses stay on their features
(:meth:`pipeline.collision.distance.CollisionModel.core_hessian`, plus an interior interval minimum's argmin motion:
:meth:`SipProblem._collision_hessian`). Tested against finite differences (``tests/test_second_order.py``,
``tests/test_collision.py``). With it IPOPT converges to its tolerance (shift_weight: Solve_Succeeded after 36
iterations, 21 s; sit_on_chair: after 60 L-BFGS + 132 exact iterations, 491 s) where L-BFGS creeps (unconverged).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from pipeline import GRAVITY
from pipeline.trajectory.bspline import SplineLayout
from pipeline.sip.family import ConstraintFamily, EndAtRest, FamilyInput, LoadTransfer
from pipeline.sip.interval_bounds import interval_polynomial
from pipeline.trajectory.plan import Plan, held_components, hold_values, phase_kernels, plan_share, share_boundaries
from pipeline.scenario.region import REGION_MARGIN, contact_regions

DISCRETIZATIONS = ("sip", "grid")
CONTACT_FORMS = ("equality", "tolerance")
HESSIANS = ("lbfgs", "gauss-newton", "exact")
COST_CURVATURES = ("exact", "gauss-newton")
FAMILIES = ("torque", "friction", "contact", "velocity", "collision", "collision_knot", "region", "load_transfer",
            "rest")
CONTACT_SCALE = 100.0      # residual rows in cm (and 0.01 rad)
COLLISION_SCALE = 10.0     # distance rows in dm
KNOT_CLEARANCE = 1e-3      # [m] the collision_knot rows ask this much beyond the margin (see the module docstring)
SATURATION_BLEND = 0.01    # [m] collision rows saturate smoothly over this width below the activation distance
ARGMIN_STEP = 2e-3         # normalized-time step of the argmin curvature's central differences
ARGMIN_MIN_CURVATURE = 1e-6  # [m] floor of d2 d/dtau2 in the argmin term (a flat minimum: an ill-posed argmin)
ARGMIN_SMOOTHNESS = 0.2    # relative gap of d2 d/dtau2 at steps h and 2h above which a minimum is a kink in tau
ACTIVATION_BAND = 0.005    # [m] entries are refined up to this far beyond the activation distance (see _saturate)
TRANSITION_BOUND = -5e-5   # [m] a pair in the interval next to its contact's creation or release (a swing foot vs
                           # the floor): no penetration, as the audit requires there (within its 1e-4 m collision
                           # tolerance); not 0, which at the boundary would duplicate the equality form's contact
                           # rows (parallel active gradients, IPOPT's multipliers blow up)


@dataclass(frozen=True)
class SipOptions:
    """Settings of the NLP that are not in the scenario."""

    discretization: str = "sip"          # "sip" or "grid"
    beta_bounds: tuple[float, float] = (0.01, 100.0)   # the share coefficients' bounds (beta, or gamma where it
                                                       # is not fixed at 0 or at the gauge's 1)
    friction_form: str = "cone"
    min_normal_force: float = 2.0        # [N] per contact point: keeps the centre of pressure strictly inside the
                                         # support, where the friction rows are not degenerate (at F = 0 every row
                                         # of a point is active and the cone's gradient vanishes)
    hessian: str = "lbfgs"               # one of HESSIANS: "lbfgs" (IPOPT's), "gauss-newton" (cost only) or
                                         # "exact" (the Lagrangian's, see exact_hessian_blocks)
    cost_curvature: str = "exact"        # with hessian "exact": the torque cost's curvature, one of
                                         # COST_CURVATURES: "exact" (2 w J^T J + 2 w tau . Hess tau) or
                                         # "gauss-newton" (2 w J^T J only, see exact_hessian_blocks)
    contact_form: str = "tolerance"      # "equality": monomial coefficients 0..Ne = 0 (§5.2.3); "tolerance":
                                         # Bernstein coefficients within ±contact_tol (see the module docstring)
    contact_tol: float = 5e-4            # [m, rad] drift bound of the "tolerance" form (half the audit's 1 mm)
    cone_margin: float = 4.0             # [N^2] friction cone rows |Ft|^2 - mu^2 Fn^2 <= -cone_margin: a margin
                                         # ~cone_margin / (2 mu Fn) [N] for the remainder between the nodes (at 0 an
                                         # exact-Hessian plan's seat cone was 0.006 N outside for 1 ms: audit FAIL)


class _CurvatureItem(NamedTuple):
    """One collision or collision_knot row in :meth:`SipProblem._collision_hessian`: its multiplier (scaled to
    metres), interval and tau (the argmin, or the knot's end), primitive pair, witnesses and normal (world), distance
    d [m], dd/dq (nv,), supporting-DoF mask over the row's Jacobian columns, and the pair of an interval minimum (-1
    for a knot: its tau does not move)."""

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


class VariableLayout(NamedTuple):
    """Where each parameter lives in x."""

    free_dofs: np.ndarray        # (nf,) columns of P (Pinocchio v order) that are variables
    ctrl: np.ndarray             # (n_ctrl, nf) index in x of P[c, free_dofs[i]]
    beta: list                   # per phase, (nc_k, 2) indices in x
    durations: np.ndarray        # (K,) indices in x
    holds: np.ndarray            # (n_h,) indices in x of the held constant components (held_components)
    n: int


class _Block(NamedTuple):
    """A dense Jacobian block family of one phase: rows x cols per interval, values row-major."""

    rows: np.ndarray             # (m_k, R) global row indices, -1 where ``keep`` is False
    cols: np.ndarray             # (m_k, C) global variable indices
    keep: np.ndarray             # (m_k, R) rows that exist (see the module docstring: no duplicate knot rows)
    entries: np.ndarray          # (m_k, R, C) Jacobian entries kept: rows kept x the pattern of each row
    kept: np.ndarray             # (n_rows, 2) (interval in the phase, r) of each existing row, in row order


class SipProblem:
    """min f(x) s.t. g_lb <= g(x) <= g_ub, x_lb <= x <= x_ub (see the module docstring).

    ``scenario``: a :class:`~pipeline.scenario.schema.Scenario`; ``robot``: the ZYX-root
    :class:`~pipeline.model.robot.RobotModel`; ``initial``: the :class:`~pipeline.trajectory.plan.Plan` to start from
    (its first control points fix the start posture); ``families``: further constraint families
    (:class:`~pipeline.sip.family.ConstraintFamily`), their rows after the problem's own, before ``rest``.
    """

    def __init__(self, scenario, robot, initial: Plan, options: SipOptions | None = None, *,
                 families: Sequence[ConstraintFamily] = ()):
        from pipeline.collision.distance import CollisionModel

        self.options = options = options or SipOptions()
        if options.discretization not in DISCRETIZATIONS:
            from pipeline.errors import McsipError, unknown_name_message

            raise McsipError(unknown_name_message("discretization", options.discretization, DISCRETIZATIONS))
        if options.hessian not in HESSIANS:
            from pipeline.errors import McsipError, unknown_name_message

            raise McsipError(unknown_name_message("hessian", options.hessian, HESSIANS))
        if options.cost_curvature not in COST_CURVATURES:
            from pipeline.errors import McsipError, unknown_name_message

            raise McsipError(unknown_name_message("cost curvature", options.cost_curvature, COST_CURVATURES))
        if options.contact_form not in CONTACT_FORMS:
            from pipeline.errors import McsipError, unknown_name_message

            raise McsipError(unknown_name_message("contact form", options.contact_form, CONTACT_FORMS))
        self.scenario, self.robot, self.initial = scenario, robot, initial
        sc = scenario
        self.K = K = sc.num_phases
        self.m = m = sc.sip.intervals_per_phase
        if initial.intervals_per_phase != m or initial.num_phases != K:
            raise ValueError("initial plan does not match the scenario's phases and intervals")
        self.n_ctrl = n_ctrl = K * m + 3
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
        ctol = 0.0 if options.contact_form == "equality" else options.contact_tol * CONTACT_SCALE
        # rate rows for the fixed components (the contact velocity bound); not in the equality form, whose
        # vanishing monomial coefficients 0..Ne already hold the residual's rate at zero
        self.velocity_limit = sc.contact_velocity_limit if options.contact_form == "tolerance" else None
        # the tolerance form holds a constant component as a fixed one around a variable of its own (its value
        # while the contact lasts); the equality form keeps the paper's vanishing rate (monomial coefficients)
        self.hold_constants = options.contact_form == "tolerance"
        self.kernels = phase_kernels(sc, robot, friction_form=options.friction_form,
                                     fixed_rates=self.velocity_limit is not None, hold_constants=self.hold_constants)
        A = sc.sip.activation_distance
        self.col_blend = min(SATURATION_BLEND, 0.5 * (A - sc.collision.max_margin))
        self.col_constant = A - 0.5 * self.col_blend                     # value of the entries beyond A
        self.collision = CollisionModel(robot, sc, split_ground=True, activation_distance=A + ACTIVATION_BAND)
        self.mg = robot.total_mass * GRAVITY

        # ---------------------------------------------------------------- variables
        constant = {robot.v_index[robot.joint_index(j)] for j in sc.constant_joints}
        free = np.array([i for i in range(robot.nv) if i not in constant], dtype=int)
        nf = free.size
        n = 0
        ctrl_idx = np.arange(n_ctrl * nf).reshape(n_ctrl, nf)
        n += n_ctrl * nf
        beta_idx = []
        for k in range(K):
            nc = len(sc.phases[k].contacts)
            beta_idx.append(n + np.arange(2 * nc).reshape(nc, 2))
            n += 2 * nc
        dur_idx = n + np.arange(K)
        n += K
        # held constant components: one variable per contact life and component; hold_of[(phase, contact, comp)]
        self.held = held_components(sc) if self.hold_constants else []
        n_hold = sum(len(comps) for *_, comps in self.held)
        hold_idx = n + np.arange(n_hold)
        self.hold_of: dict[tuple[int, str, int], int] = {}
        i = 0
        for name, first, last, comps in self.held:
            for comp in comps:
                for k in range(first, last + 1):
                    self.hold_of[(k, name, comp)] = int(hold_idx[i])
                i += 1
        n += n_hold
        self.vars = VariableLayout(free, ctrl_idx, beta_idx, dur_idx, hold_idx, n)
        self.n = n
        self.P_fixed = initial.ctrl.copy()
        lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
        joint_of_v = {int(v): j for j, v in enumerate(robot.v_index)}
        q_lower, q_upper = sc.joint_limits(robot)                          # the robot's, tightened by joint_bounds
        for i, dof in enumerate(free):
            if dof in joint_of_v:
                lb[ctrl_idx[:, i]] = q_lower[joint_of_v[dof]]
                ub[ctrl_idx[:, i]] = q_upper[joint_of_v[dof]]
            elif dof in (4, 5):                                            # base pitch, roll: away from gimbal lock
                lb[ctrl_idx[:, i]], ub[ctrl_idx[:, i]] = -1.2, 1.2
        for c in range(3):                                                 # start posture at rest
            lb[ctrl_idx[c]] = ub[ctrl_idx[c]] = initial.ctrl[c, free]
        self.share = plan_share(sc)
        for k in range(K):
            lb[beta_idx[k]], ub[beta_idx[k]] = options.beta_bounds
            if self.share == "beta":
                # the forces are invariant to scaling every beta of a phase by one factor (F = W^-1 G^T Psi^-1 w
                # is homogeneous of degree 0 in beta): fix the gauge with the first contact's beta = 1
                lb[beta_idx[k][0]] = ub[beta_idx[k][0]] = 1.0
        if self.share == "gamma":
            # gamma = 0 where a contact is created or released (no load there), and one gauge for the motion
            # (see the module docstring): the first contact's gamma at the start = 1
            for name, first, last in share_boundaries(sc):
                if first > 0:
                    i = beta_idx[first][sc.phases[first].contacts.index(name), 0]
                    lb[i] = ub[i] = 0.0
                if last < K - 1:
                    i = beta_idx[last][sc.phases[last].contacts.index(name), 1]
                    lb[i] = ub[i] = 0.0
            lb[beta_idx[0][0, 0]] = ub[beta_idx[0][0, 0]] = 1.0           # the gauge
        lo, hi = sc.duration_bounds
        lb[dur_idx], ub[dur_idx] = lo, hi
        for p in sc.phases:
            if p.fixed_duration:
                lb[dur_idx[p.index]] = ub[dur_idx[p.index]] = p.duration
        self.x_lb, self.x_ub = lb, ub

        # ---------------------------------------------------------------- constraint rows and pattern
        self._rows_lb: list[np.ndarray] = []
        self._rows_ub: list[np.ndarray] = []
        self._row_info: list[tuple] = []     # per block: (family, phase, labels, n_coef or None, first row)
        self.m_rows = 0
        self.blocks: dict[tuple[str, int], _Block] = {}
        for k in range(K):
            kern = self.kernels[k]
            js = np.arange(k * m, (k + 1) * m)
            tcols = dur_idx[self._local_durations(k)]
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
                    keep[1:, np.arange(R) % ncoef == 0] = False   # = the last one of interval j - 1 (C2 spline)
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
        # velocity: derivative control points of the actuated free joints
        self.vel_dofs = np.array([i for i, d in enumerate(free) if int(d) in joint_of_v], dtype=int)   # into free
        self.vel_limit = np.array([robot.velocity_limit[joint_of_v[int(free[i])]] for i in self.vel_dofs])
        nvr = (n_ctrl - 1) * self.vel_dofs.size
        self.vel_first = self.m_rows
        vr = self.m_rows + np.arange(nvr).reshape(n_ctrl - 1, self.vel_dofs.size)
        self.vel_rows = vr
        self._rows_lb.append(-np.ones(nvr))
        self._rows_ub.append(np.ones(nvr))
        self._row_info.append(("velocity", -1, tuple(robot.joint_names[joint_of_v[int(free[i])]]
                                                    for i in self.vel_dofs), None, self.m_rows))
        self.m_rows += nvr
        # collision entries: fixed set (every checked (interval, pair)); transition entries bounded by 0
        layout0 = initial.layout()
        mins0 = self.collision.interval_minima(initial.ctrl, layout0, gradients=False)
        sip = options.discretization == "sip"
        have = {(int(j), int(p)) for j, p, t in zip(mins0.interval, mins0.pair, mins0.transition) if not t}
        keep_col = slice(None) if sip else slice(0)            # the grid: no interval minima
        self.col_interval = mins0.interval[keep_col].copy()
        self.col_pair = mins0.pair[keep_col].copy()
        self.col_transition = mins0.transition[keep_col].copy()
        ncol = self.col_interval.size
        self.col_first = self.m_rows
        pair_margin = sc.collision.margins()[self.collision.parent]           # (n_pairs,) [m] each pair's margin
        if ncol:
            self._rows_lb.append(np.where(self.col_transition, TRANSITION_BOUND, pair_margin[self.col_pair])
                                 * COLLISION_SCALE)
            self._rows_ub.append(np.full(ncol, np.inf))
            self._row_info.append(("collision", -1, tuple(self.collision.names), None, self.m_rows))
            self.m_rows += ncol
        # collision_knot (the grid: its collision rows): the distance at each end of the non-transition entries'
        # intervals (one row per knot and pair), >= margin + KNOT_CLEARANCE (the grid: >= margin)
        knots = []
        for j, p in sorted(have):
            knots.append((j, 0.0, p))
            if (j + 1, p) not in have:
                knots.append((j, 1.0, p))
        self.knot_interval = np.array([k[0] for k in knots], dtype=int)
        self.knot_tau = np.array([k[1] for k in knots], dtype=float)
        self.knot_pair = np.array([k[2] for k in knots], dtype=int)
        self.knot_first = self.m_rows
        if knots:
            self._rows_lb.append((pair_margin[self.knot_pair] + (KNOT_CLEARANCE if sip else 0.0)) * COLLISION_SCALE)
            self._rows_ub.append(np.full(len(knots), np.inf))
            self._row_info.append(("collision_knot" if sip else "collision", -1, tuple(self.collision.names), None,
                                   self.m_rows))
            self.m_rows += len(knots)
        # region: in-plane coordinates of a partially defined contact where it is created
        spans = sc.contact_spans()
        self.regions = [(r, spans[c][0] * m, robot.frame_id(sc.contacts[c].surface))
                        for c, r in contact_regions(sc).items()]
        self.region_first = self.m_rows
        if self.regions:
            half = np.concatenate([r.half - REGION_MARGIN for r, _, _ in self.regions]) * COLLISION_SCALE
            self._rows_lb.append(-half)
            self._rows_ub.append(half)
            self._row_info.append(("region", -1, tuple(f"{r.contact}.{a}" for r, _, _ in self.regions
                                                       for a in ("u", "v")), None, self.m_rows))
            self.m_rows += half.size
        self._pin_data = robot.model.createData()
        # the rows of pipeline.sip.family's protocol, in this order: load_transfer (share "gamma": each contact's
        # weight continuous across the phase boundaries; sip.load_transfer linear: each phase's total weight the
        # same at both ends, the shares linear in time), the caller's families in their order, rest at the end
        self.load_transfer = self._share_links() if self.share == "gamma" else []
        self.share_sums = ([self.vars.beta[k] for k in range(K)] if sc.sip.load_transfer == "linear" else [])
        own = [LoadTransfer(self.load_transfer, self.share_sums, m)] if self.load_transfer or self.share_sums else []
        for fam in families:
            if fam.name in FAMILIES:
                raise ValueError(f"constraint family {fam.name!r}: a name of the problem's own "
                                 f"({', '.join(FAMILIES)})")
        rest = EndAtRest(free, [initial.dof_names[int(d)] for d in free])
        self.families: list[tuple[ConstraintFamily, int]] = []      # (family, first row)
        self.lt_first = self.m_rows
        for fam in own + list(families) + [rest]:
            lo, hi = (np.asarray(b, dtype=float) for b in fam.bounds())
            labels = tuple(fam.labels())
            if lo.shape != (len(labels),) or hi.shape != (len(labels),):
                raise ValueError(f"constraint family {fam.name!r}: bounds {lo.shape} / {hi.shape} for "
                                 f"{len(labels)} rows")
            self._rows_lb.append(lo)
            self._rows_ub.append(hi)
            self._row_info.append((fam.name, -1, labels, None, self.m_rows))
            self.families.append((fam, self.m_rows))
            self.m_rows += len(labels)
        self.rest_first = self.families[-1][1]
        self.m = self.m_rows
        self.g_lb = np.concatenate(self._rows_lb)
        self.g_ub = np.concatenate(self._rows_ub)
        self.intervals_per_phase = m
        self._structure = self._build_structure()
        self._hess_structure, self._hess_map = self._build_hessian_structure()
        self._second_order = self._build_second_order() if options.hessian == "exact" else None
        self._key: bytes | None = None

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

    def _share_links(self) -> list[tuple[int, str, int, int]]:
        """The load_transfer rows (share "gamma"): per phase boundary b and contact held across it, (b, contact, x
        index of its gamma at phase b - 1's end, x index of its gamma at phase b's start); the row is their
        difference, = 0."""
        out = []
        for b in range(1, self.K):
            prev, nxt = self.scenario.phases[b - 1].contacts, self.scenario.phases[b].contacts
            for ci, c in enumerate(nxt):
                if c in prev:
                    out.append((b, c, int(self.vars.beta[b - 1][prev.index(c), 1]), int(self.vars.beta[b][ci, 0])))
        return out

    # -------------------------------------------------------------------- packing
    def pack(self, plan: Plan) -> np.ndarray:
        """x of a plan (its constant-joint columns must equal the initial plan's)."""
        x = np.zeros(self.n)
        x[self.vars.ctrl] = plan.ctrl[:, self.vars.free_dofs]
        for k in range(self.K):
            x[self.vars.beta[k]] = plan.beta[k]
        x[self.vars.durations] = plan.durations
        if self.held:
            x[self.vars.holds] = hold_values(plan, self.scenario, self.robot)
        return x

    def unpack(self, x: np.ndarray) -> Plan:
        """The plan of x."""
        P = self.P_fixed.copy()
        P[:, self.vars.free_dofs] = x[self.vars.ctrl]
        return Plan(scenario=self.scenario.name, robot=self.scenario.robot, durations=x[self.vars.durations].copy(),
                    intervals_per_phase=self.intervals_per_phase, ctrl=P, dof_names=self.initial.dof_names,
                    beta=[x[b].copy() for b in self.vars.beta], meta={},
                    holds=x[self.vars.holds].copy() if self.held else None)

    # -------------------------------------------------------------------- structure
    def _support_dofs(self, joints) -> np.ndarray:
        """(nf,) bool: the free DoFs that move any of ``joints`` (Pinocchio joint ids; 0, the universe, has none)."""
        from pipeline.model.dynamics import _support_mask

        model = self.robot.model
        sup = np.zeros(model.nv, dtype=bool)
        for j in joints:
            sup |= _support_mask(model, int(j)).astype(bool)
        return sup[self.vars.free_dofs]

    def _contact_mask(self, kern, free, ncoef: int, nb: int, nt: int, H: np.ndarray) -> np.ndarray:
        """(R, C) pattern of a phase's contact block: a contact's residual rows depend only on the DoFs that
        support its surface frame (base + one leg, base + chest + one arm, ...), on the durations (not on beta)
        and, a held row, on its hold variable (``H``, :meth:`_hold_columns`). Same NLP, fewer structural nonzeros
        (see the module docstring)."""
        model = self.robot.model
        parts = []
        for c in kern.contacts.contacts:
            sup = self._support_dofs([model.frames[self.robot.frame_id(c.frame)].parentJoint])
            row = np.concatenate([np.tile(sup, 4), np.zeros(nb, dtype=bool), np.ones(nt, dtype=bool)])
            nr = len(c.residual_names(kern.contacts.fixed_rates, kern.contacts.hold_constants))
            parts.append(np.broadcast_to(row, (nr, row.size)))
        rows = np.concatenate([np.concatenate(parts, axis=0), H > 0], axis=1)      # (r, C) per residual row
        return np.repeat(rows, ncoef, axis=0)

    def _collision_mask(self, pairs=None) -> np.ndarray:
        """(n_entries, 4 nf + K) pattern of the collision rows of ``pairs`` (default: the entries'): the DoFs
        supporting either body of the pair (environment bodies: none), and every duration."""
        col = self.collision
        per_pair = np.array([self._support_dofs(np.concatenate([col._joint_a[pr], col._joint_b[pr]]))
                             for pr in col._prims]).reshape(col.n_pairs, -1)
        m = per_pair[self.col_pair if pairs is None else pairs]             # (ne, nf)
        return np.concatenate([np.tile(m, (1, 4)), np.ones((m.shape[0], self.K), dtype=bool)], axis=1)

    def _build_structure(self):
        rows, cols = [], []
        for fam, k, labels, ncoef, first in self._row_info:
            if fam in ("torque", "friction", "contact"):
                blk = self.blocks[(fam, k)]
                shape = blk.entries.shape
                rows.append(np.broadcast_to(blk.rows[:, :, None], shape)[blk.entries])
                cols.append(np.broadcast_to(blk.cols[:, None, :], shape)[blk.entries])
        V = self.vars
        nvd = self.vel_dofs.size
        # velocity row (r, i): ctrl r and r+1 of DoF i, and every duration
        for r in range(self.n_ctrl - 1):
            for i in range(nvd):
                row = self.vel_rows[r, i]
                cs = np.concatenate([V.ctrl[[r, r + 1], self.vel_dofs[i]], V.durations])
                rows.append(np.full(cs.size, row))
                cols.append(cs)
        # collision entry e: ctrl j..j+3 of every free DoF and every duration
        j = self.col_interval
        nf = V.free_dofs.size
        ce = np.concatenate([V.ctrl[j[:, None] + np.arange(4)].reshape(j.size, 4 * nf),
                             np.broadcast_to(V.durations, (j.size, self.K))], axis=1)
        self._col_mask = self._collision_mask()
        rows.append(np.broadcast_to((self.col_first + np.arange(j.size))[:, None], ce.shape)[self._col_mask])
        cols.append(ce[self._col_mask])
        jk = self.knot_interval
        ck = np.concatenate([V.ctrl[jk[:, None] + np.arange(4)].reshape(jk.size, 4 * nf),
                             np.broadcast_to(V.durations, (jk.size, self.K))], axis=1)
        self._knot_mask = self._collision_mask(self.knot_pair)
        rows.append(np.broadcast_to((self.knot_first + np.arange(jk.size))[:, None], ck.shape)[self._knot_mask])
        cols.append(ck[self._knot_mask])
        for i, (_, j0, _) in enumerate(self.regions):
            cs = np.concatenate([V.ctrl[j0:j0 + 4].ravel(), V.durations])
            for a in range(2):
                rows.append(np.full(cs.size, self.region_first + 2 * i + a))
                cols.append(cs)
        self._family_nnz = []
        for fam, first in self.families:
            fr, fc = (np.asarray(a, dtype=int) for a in fam.jacobian_structure(V))
            rows.append(first + fr)
            cols.append(fc)
            self._family_nnz.append(fr.size)
        return np.concatenate(rows), np.concatenate(cols)

    def jacobian_structure(self):
        return self._structure

    def _build_hessian_structure(self):
        """Upper-triangle pattern of the Gauss-Newton Hessian: the torque-block columns of every interval
        (sorted ascending by construction), plus the full diagonal."""
        pairs = []
        for (fam, k), blk in self.blocks.items():
            if fam != "torque":
                continue
            C = blk.cols.shape[1]
            a, b = np.triu_indices(C)
            pairs.append(np.stack([blk.cols[:, a].ravel(), blk.cols[:, b].ravel()], axis=1))
        for fam, _ in self.families:                    # the families' curvature (none for linear ones)
            hr, hc = (np.asarray(a, dtype=int) for a in fam.hessian_structure(self.vars))
            pairs.append(np.stack([np.minimum(hr, hc), np.maximum(hr, hc)], axis=1))
        diag = np.arange(self.n)
        pairs.append(np.stack([diag, diag], axis=1))
        allp = np.concatenate(pairs)
        key = allp[:, 0] * self.n + allp[:, 1]
        uniq, inv = np.unique(key, return_inverse=True)
        n_block = allp.shape[0] - self.n
        return (uniq // self.n, uniq % self.n), inv[:n_block]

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

    @property
    def provides_hessian(self) -> bool:
        """True when IPOPT should use :meth:`hessian_values` instead of its L-BFGS."""
        return self.options.hessian in ("gauss-newton", "exact")

    def hessian_structure(self):
        return self._hess_structure

    def hessian_values(self, x, obj_factor, lam_g):
        """The Hessian of the Lagrangian ``obj_factor f + lam_g . g`` (upper triangle, :meth:`hessian_structure`).

        ``"gauss-newton"``: the objective's Gauss-Newton model 2 a Σ h w J_tau^T J_tau + 2 b Σ h J_jerk^T J_jerk,
        the constraints' curvature neglected. ``"exact"``: :meth:`exact_hessian_blocks`."""
        if self.options.hessian == "exact":
            lam = np.asarray(lam_g, dtype=float)
            blocks = self.exact_hessian_blocks(x, obj_factor, lam)
            out = np.bincount(self._hess_map, weights=blocks, minlength=self._hess_structure[0].size)
            for r, c, v in (self._velocity_hessian(x, lam), self._collision_hessian(x, lam),
                            self._family_hessian(x, lam)):
                np.add.at(out, self._hess_index(r, c), v)
            return out
        blocks = self._evaluate(x)[4]
        vals = np.bincount(self._hess_map, weights=blocks, minlength=self._hess_structure[0].size)
        return obj_factor * vals

    def _family_hessian(self, x, lam):
        """Curvature of the caller's families (:mod:`pipeline.sip.family`): (rows, cols, values)."""
        rows, cols, vals = [np.zeros(0, dtype=int)], [np.zeros(0, dtype=int)], [np.zeros(0)]
        if self.families:
            at = FamilyInput(x=x, plan=self.unpack(x))
            for fam, first in self.families:
                hr, hc = fam.hessian_structure(self.vars)
                if len(hr):
                    rows.append(np.asarray(hr, dtype=int))
                    cols.append(np.asarray(hc, dtype=int))
                    vals.append(np.asarray(fam.hessian(at, lam[first: first + len(fam.labels())]), dtype=float))
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)

    def _hess_index(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Positions in :meth:`hessian_structure` of the entries (rows, cols) (either triangle)."""
        hr, hc = self._hess_structure
        if not hasattr(self, "_hess_keys"):
            self._hess_keys = hr.astype(np.int64) * self.n + hc
        a, b = np.minimum(rows, cols), np.maximum(rows, cols)
        key = a.astype(np.int64) * self.n + b
        pos = np.searchsorted(self._hess_keys, key)
        if np.any(pos >= self._hess_keys.size) or np.any(self._hess_keys[np.minimum(pos, self._hess_keys.size - 1)]
                                                         != key):
            raise RuntimeError("Hessian entry outside the declared pattern")
        return pos

    def _collision_hessian(self, x, lam, *, rel_threshold: float = 1e-6):
        """Curvature of the collision, collision_knot and region rows; (rows, cols, values), upper triangle.

        Collision rows, row = sat(d(q(x))) at the argmin tau* (the knot's tau for collision_knot):

            Hess row = sat'(d) [Z^T H_q Z + (dN/dT terms) - g_tau g_tau^T / d_tautau] + sat''(d) g g^T

        with H_q the distance's Hessian in q at fixed tau
        (:meth:`pipeline.collision.distance.CollisionModel.core_hessian`: the core points fixed in their bodies, the
        normal's turning, the witnesses sliding on their segments, faces and edges; exact wherever the witness features
        do not change), Z = dq/dx (the control points of the supporting DoFs and the local durations), the mixed and
        second duration terms of the basis through dd/dq, and g = dd/dx. The middle term is the motion of an interior
        argmin (implicit function theorem on dd/dtau = 0: the minimum of a family is less curved than its members):
        g_tau = dg/dtau and d_tautau by central differences in tau of the distance and its Danskin gradient
        (:data:`ARGMIN_STEP`), d_tautau floored at :data:`ARGMIN_MIN_CURVATURE`; no term for an argmin at an interval
        end (it does not move) nor at a kink in tau (:data:`ARGMIN_SMOOTHNESS`). Region rows: the in-plane coordinates
        of a frame point, exact. Entries whose weight is below ``rel_threshold`` times the largest are skipped."""
        from pipeline.sip.second_order import PointHessian

        self._evaluate(x)
        empty = (np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0))
        if getattr(self, "_point_hessian", None) is None:
            self._point_hessian = PointHessian(self.robot.model)
        plan = self.unpack(x)
        layout = SplineLayout(plan.durations, self.intervals_per_phase)
        mins = self._col_mins                     # None without interval minima (the grid)
        items: list[_CurvatureItem] = []
        lam_c = lam[self.col_first: self.col_first + self.col_interval.size] * COLLISION_SCALE
        for e in (np.flatnonzero(mins.active & (lam_c != 0.0)) if mins is not None else ()):
            items.append(_CurvatureItem(lam_c[e], int(mins.interval[e]), float(mins.tau[e]), int(mins.prim[e]),
                                        mins.witness_a[e], mins.witness_b[e], mins.normal[e], float(mins.value[e]),
                                        mins.grad_ctrl[e].sum(axis=0), self._col_mask[e], int(mins.pair[e])))
        if self.knot_interval.size:
            kw, kgq, kval = self._knot_witness, self._knot_gq, self._knot_value
            lam_k = lam[self.knot_first: self.knot_first + self.knot_interval.size] * COLLISION_SCALE
            for i in np.flatnonzero(lam_k != 0.0):
                items.append(_CurvatureItem(lam_k[i], int(self.knot_interval[i]), float(self.knot_tau[i]),
                                            int(kw["prim"][i]), kw["pa"][i], kw["pb"][i], kw["n"][i], float(kval[i]),
                                            kgq[i], self._knot_mask[i], -1))
        rows, cols, vals = [], [], []
        if items:
            _, d1, d2 = self._saturate(np.array([it.d for it in items]))
            lam_all = np.array([it.lam for it in items])
            w1, w2 = lam_all * d1, lam_all * d2
            big = (np.abs(w1) + np.abs(w2)) > rel_threshold * max(1e-30, float(np.max(np.abs(w1) + np.abs(w2))))
            sel = np.flatnonzero(big)
            h = ARGMIN_STEP
            moving = [i for i in sel if items[i].pair >= 0 and 2 * h <= items[i].tau <= 1.0 - 2 * h and w1[i] != 0.0]
            g_tau, d_tt = self._argmin_derivatives(plan, layout, [items[i] for i in moving], h)
            argmin = dict(zip(moving, zip(g_tau, d_tt)))
            core = self.collision.core_hessian
            for i in sel:
                it = items[i]
                idx, H, g = self._spline_point_hessian(
                    plan, layout, it.interval, it.tau,
                    lambda q: core(q, it.prim, it.witness_a, it.witness_b, it.normal, self._point_hessian), w1[i],
                    it.gq, it.mask)
                H += w2[i] * np.outer(g, g)
                if i in argmin and argmin[i][0] is not None:
                    gt, dtt = argmin[i]
                    H -= w1[i] * np.outer(gt, gt) / max(dtt, ARGMIN_MIN_CURVATURE)
                a_, b_ = np.triu_indices(idx.size)
                rows.append(idx[a_])
                cols.append(idx[b_])
                vals.append(H[a_, b_])
        if self.regions:
            lam_r = lam[self.region_first: self.region_first + 2 * len(self.regions)] * COLLISION_SCALE
            mask = np.ones(self.vars.free_dofs.size, dtype=bool)
            for i, (reg, j0, fid) in enumerate(self.regions):
                lr = lam_r[2 * i: 2 * i + 2]
                if not np.any(lr):
                    continue
                direction = lr @ reg.axes                              # the rows' weighted in-plane axes
                idx, H, _ = self._spline_point_hessian(plan, layout, j0, 0.0,
                                                       lambda q: self._frame_point_hessian(q, fid, direction), 1.0,
                                                       lr @ self._region_jac_q[i], mask)
                a_, b_ = np.triu_indices(idx.size)
                rows.append(idx[a_])
                cols.append(idx[b_])
                vals.append(H[a_, b_])
        if not rows:
            return empty
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)

    def _frame_point_hessian(self, q, fid, direction):
        """Hessian in q of ``direction . p`` for the origin p of frame ``fid``."""
        import pinocchio as pin

        model, data = self.robot.model, self._pin_data
        pin.framesForwardKinematics(model, data, q)
        joint = int(model.frames[fid].parentJoint)
        return self._point_hessian(joint, q, data.oMi[joint].actInv(data.oMf[fid].translation), direction)

    def _local_durations(self, k: int) -> list[int]:
        """The phases whose durations move the basis in phase k's intervals: its own and its neighbours."""
        return [p for p in (k - 1, k, k + 1) if 0 <= p < self.K]

    @staticmethod
    def _x_gradient(b, Pc, gq, dofs, tl):
        """ds/dx of s(q(interval, tau)) from ds/dq ``gq`` (nv,): the 4 control points of ``dofs`` (control-point
        major), then the durations ``tl``; ``b`` the basis at (interval, tau), ``Pc`` its 4 control points."""
        return np.concatenate([np.outer(b.N[0, 0], gq[dofs]).ravel(), (gq @ (Pc.T @ b.dN_dT[0, 0]))[tl]])

    def _spline_point_hessian(self, plan, layout, j, tau, hessian_q, weight, gq, sup):
        """Hessian in x of ``weight * s(q(x))`` for a function s of the posture q = q(interval j, tau) = N(T) P:
        its curvature in q (``hessian_q(q)``, (nv, nv)) through dq/dx, the mixed control point / duration terms
        (dN/dT) and the basis' curvature in the durations, both through ``gq`` = ds/dq (nv,) (before ``weight``);
        ``sup``: the supporting DoFs (a mask over the free DoFs). Returns ``(idx, H, g)``: the x indices
        (supporting control points, then the neighbouring phases' durations), the dense block and ds/dx in that
        order."""
        V, free, model = self.vars, self.vars.free_dofs, self.robot.model
        tl = self._local_durations(j // self.intervals_per_phase)
        dofs = free[sup[:free.size]]
        b = layout.basis(j, np.array([tau]), 0)
        Pc = plan.ctrl[b.ctrl]
        Hq = hessian_q(b.N[0, 0] @ Pc)
        L = 4 * dofs.size + len(tl)
        Z = np.zeros((model.nv, L))
        for c in range(4):
            Z[dofs, c * dofs.size + np.arange(dofs.size)] = b.N[0, 0][c]
        Z[:, 4 * dofs.size:] = Pc.T @ b.dN_dT[0, 0][:, tl]
        g = self._x_gradient(b, Pc, gq, dofs, tl)
        H = weight * (Z.T @ Hq @ Z)
        # q = N(T) P: grad_q s . d2q/dP dT (mixed) and . d2q/dT2 (the basis' curvature in the durations)
        M = weight * (b.dN_dT[0, 0][:, tl][:, None, :] * gq[dofs][None, :, None]).reshape(4 * dofs.size, -1)
        H[:4 * dofs.size, 4 * dofs.size:] += M
        H[4 * dofs.size:, :4 * dofs.size] += M.T
        d2N = self._basis_duration_hessian(plan.durations, [j], tl, np.array([tau]), 0)[0, 0, 0]
        H[4 * dofs.size:, 4 * dofs.size:] += weight * np.einsum("cKL,cv,v->KL", d2N, Pc, gq)
        idx = np.concatenate([V.ctrl[j:j + 4][:, sup[:free.size]].ravel(), V.durations[tl]])
        return idx, H, g

    def _argmin_derivatives(self, plan, layout, items, h):
        """For interval-minimum items (see :meth:`_collision_hessian`): d g/dtau in the items' x order and
        d2 d/dtau2 at tau*, by central differences of width ``h`` (normalized time) of the distance and its
        Danskin gradient. A minimum at a kink in tau (a witness changing features there: the distance's second
        differences at h and 2 h differ, twice as large at h for a V) gets ``None``: its argmin stays at the kink
        (no term). Returns (list of (L,) arrays or None, (m,) array)."""
        if not items:
            return [], np.zeros(0)
        free = self.vars.free_dofs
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
            tl = self._local_durations(it.interval // self.intervals_per_phase)
            dofs = free[it.mask[:free.size]]
            gs = [self._x_gradient(bases[s], plan.ctrl[bases[s].ctrl], gq[s], dofs, tl) for s in (2 * m, 2 * m + 1)]
            g_tau.append((gs[1] - gs[0]) / (2.0 * h))
        return g_tau, d_tt

    def _velocity_hessian(self, x, lam):
        """Curvature of the velocity rows R = w(T) (P[r+1] - P[r]) / limit, w = 3 / (u[r+4] - u[r+1]), knots u
        linear in T: d2/dP dT = +-dw/dT, d2/dT2 = (6 / den^3) dden dden^T (P[r+1] - P[r]); (rows, cols, values),
        upper triangle."""
        V, free = self.vars, self.vars.free_dofs
        plan = self.unpack(x)
        layout = SplineLayout(plan.durations, self.intervals_per_phase)
        u, du = layout.knots, layout.dknots_dT                            # (n_knots,), (n_knots, K)
        n_r = self.n_ctrl - 1
        i = np.arange(n_r)
        den = u[i + 4] - u[i + 1]
        dden = du[i + 4] - du[i + 1]                                      # (n_r, K)
        lv = lam[self.vel_rows] / self.vel_limit[None, :]                 # (n_r, nvd)
        dofs = free[self.vel_dofs]
        diff = plan.ctrl[1:, dofs] - plan.ctrl[:-1, dofs]                 # (n_r, nvd)
        dw = -3.0 / den[:, None] ** 2 * dden                              # (n_r, K)
        rows, cols, vals = [], [], []
        K = self.K
        for sgn, c_off in ((1.0, 1), (-1.0, 0)):
            pidx = V.ctrl[i + c_off][:, self.vel_dofs]                    # (n_r, nvd)
            v = sgn * lv[:, :, None] * dw[:, None, :]                     # (n_r, nvd, K)
            nz = np.abs(dw[:, None, :]) > 0
            nz = np.broadcast_to(nz, v.shape)
            rows.append(np.broadcast_to(pidx[..., None], v.shape)[nz])
            cols.append(np.broadcast_to(V.durations[None, None, :], v.shape)[nz])
            vals.append(v[nz])
        tt = np.einsum("r,rK,rL,r->KL", 6.0 / den ** 3, dden, dden, np.sum(lv * diff, axis=1))
        a, b = np.triu_indices(K)
        keep = tt[a, b] != 0.0
        rows.append(V.durations[a[keep]])
        cols.append(V.durations[b[keep]])
        vals.append(tt[a, b][keep])
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)

    def exact_hessian_blocks(self, x, sigma: float, lam: np.ndarray) -> np.ndarray:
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
          curvature is added by :meth:`hessian_values` (:meth:`_velocity_hessian`, :meth:`_collision_hessian`).
        """
        from pipeline.model.contact import friction_values

        self._evaluate(x)
        evs = self._cache_ev
        K, m, nq = self.K, self.intervals_per_phase, self.poly.order + 1
        plan = self.unpack(x)
        layout = SplineLayout(plan.durations, m)
        h = plan.durations / m
        a_w = self.scenario.cost.torque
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
            wcost = np.tile(sigma * a_w * h[k] * self.w_quad, m)                 # (n,) weight of |tau|^2
            tau = se.torque.value
            Jt = se.torque.jac                                                    # (n, 30, nz)
            mu_tau = mus["torque"] + 2.0 * wcost[:, None] * tau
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
            mu_tau_h = mu_tau if self.options.cost_curvature == "exact" else mus["torque"]
            Hz[keep] = sh.hessian(z[keep], *(self._merge_weights(w, into, keep.size)
                                             for w in (mu_tau_h, nu, mus["contact"])))  # (n, nz, nz)
            Hz += 2.0 * wcost[:, None, None] * (np.swapaxes(Jt, 1, 2) @ Jt)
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

    def _basis_duration_hessian(self, T, js, tl, taus, order: int, eps: float = 1e-6) -> np.ndarray:
        """d2 N / dT_a dT_b for a, b in ``tl`` of the intervals ``js`` at normalized times ``taus``, orders 0..order:
        (len(js), order + 1, len(taus), 4, nt, nt), by central differences of the exact dN_dT. The shifted layouts
        are built once per duration vector T (the Hessian of one x asks for them from every phase and collision
        entry)."""
        key = T.tobytes()
        if getattr(self, "_shifted_key", None) != key:
            self._shifted_key, self._shifted = key, {}
        m = self.intervals_per_phase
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

    def _chain_hessian(self, k, ev, layout, plan, Hz, gz, sigma):
        """Node Hessians Hz (n, nz, nz) and gradients gz (n, nz) of phase k chained to each interval's columns,
        plus the duration terms (see :meth:`exact_hessian_blocks`); returns the upper triangles, (m * C(C+1)/2,)."""
        m, free = self.intervals_per_phase, self.vars.free_dofs
        nv, nf, nq = self.robot.nv, free.size, self.poly.order + 1
        nc = self.kernels[k].nc
        tl = self._local_durations(k)
        C = 4 * nf + 2 * nc + len(tl)
        nz = 3 * nv + nc
        js = np.arange(k * m, (k + 1) * m)
        sig = ((np.repeat(js, nq) % m) + np.tile(self.tau, m)) / m
        lin = np.stack((1.0 - sig, sig), axis=-1)                             # (n, 2)
        T = plan.durations
        h = T / m
        a_w, b_w = self.scenario.cost.torque, self.scenario.cost.jerk
        res = []
        iu = np.triu_indices(C)
        # (m, 4, 1 + nq, 4, nt, nt): at tau = 0.5 (index 0, for the constant jerk) and at the Lobatto nodes
        d2N = self._basis_duration_hessian(plan.durations, js, tl, np.concatenate([[0.5], self.tau]), 3)
        for jj, j in enumerate(js):
            b = layout.basis(int(j), self.tau, 2)                             # N (3, nq, 4), dN_dT (3, nq, 4, K)
            b3 = layout.basis(int(j), np.array([0.5]), 3)
            Pa = plan.ctrl[j:j + 4]                                           # (4, nv)
            sl = slice(jj * nq, (jj + 1) * nq)
            Z = np.zeros((nq, nz, C))
            for o in range(3):
                for c in range(4):
                    Z[:, o * nv + free, c * nf + np.arange(nf)] = b.N[o, :, c][:, None]
            for ci in range(nc):
                Z[:, 3 * nv + ci, 4 * nf + 2 * ci] = lin[sl, 0]
                Z[:, 3 * nv + ci, 4 * nf + 2 * ci + 1] = lin[sl, 1]
            dX = np.einsum("oicK,cv->oivK", b.dN_dT[..., tl], Pa)             # (3, nq, nv, len(tl))
            for o in range(3):
                Z[:, o * nv: (o + 1) * nv, 4 * nf + 2 * nc:] = dX[o]
            H = np.swapaxes(Z, 1, 2) @ Hz[sl] @ Z                             # (nq, C, C)
            H = H.sum(axis=0)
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
            t_own = 4 * nf + 2 * nc + tl.index(k)
            # cost = h_k S(x): the h factor's cross terms (1/m) dS/dx, both ways
            dS = np.zeros(C)
            for fam_name, weight in (("cost_torque", a_w), ("cost_jerk", b_w)):
                fa = getattr(ev, fam_name)
                wk = sigma * weight * self.w_quad                             # (nq,)
                dS[:4 * nf] += np.einsum("i,icx->cx", wk, fa.d_ctrl[sl, 0][..., free]).ravel()
                if fa.d_beta.size:
                    dS[4 * nf: 4 * nf + 2 * nc] += np.einsum("i,ix->x", wk, fa.d_beta[sl, 0].reshape(nq, -1))
                dS[4 * nf + 2 * nc:] += np.einsum("i,iK->K", wk, fa.d_T[sl, 0][:, tl])
            H[t_own, :] += dS / m
            H[:, t_own] += dS / m
            # jerk cost b h |jerk|^2, jerk = N3(T) P (constant over the interval): Gauss-Newton, plus the basis
            # curvature in the durations (mixed and second) weighted by the gradient 2 b h jerk
            jk = ev.jerk
            nj = len(self.kernels[k].torque_rows)                            # actuated joints
            Jj = np.zeros((nj, C))
            Jj[:, :4 * nf] = jk.d_ctrl[sl][0][..., free].reshape(nj, -1)
            Jj[:, 4 * nf + 2 * nc:] = jk.d_T[sl][0][:, tl]
            H += (2.0 * sigma * b_w * h[k]) * (Jj.T @ Jj)
            gj = np.zeros(nv)
            gj[self.kernels[k].vi] = 2.0 * sigma * b_w * h[k] * jk.value[sl][0]
            Mj = np.einsum("f,cK->cfK", gj[free], b3.dN_dT[3, 0][:, tl])
            H[:4 * nf, 4 * nf + 2 * nc:] += Mj.reshape(4 * nf, -1)
            H[4 * nf + 2 * nc:, :4 * nf] += Mj.reshape(4 * nf, -1).T
            H[4 * nf + 2 * nc:, 4 * nf + 2 * nc:] += np.einsum("v,cKL,cv->KL", gj, d2N[jj, 3, 0], Pa)
            res.append(H[iu])
        return np.concatenate(res)

    # -------------------------------------------------------------------- evaluation
    def _evaluate(self, x: np.ndarray):
        key = x.tobytes()
        if key == self._key:
            return self._cache
        V, K, m = self.vars, self.K, self.intervals_per_phase
        plan = self.unpack(x)
        layout = SplineLayout(plan.durations, m)
        P = plan.ctrl
        nq = self.poly.order + 1
        free = V.free_dofs
        g = np.zeros(self.m_rows)
        jac_parts = []
        f = 0.0
        terms = {"torque": 0.0, "jerk": 0.0}
        hess_parts = []
        evs = []
        grad = np.zeros(self.n)
        a_w, b_w, c_w = self.scenario.cost.torque, self.scenario.cost.jerk, self.scenario.cost.duration
        h = plan.durations / m                                            # (K,) interval lengths
        for k in range(K):
            kern = self.kernels[k]
            js = np.arange(k * m, (k + 1) * m)
            ev = kern.evaluate_intervals(layout, P, plan.beta[k], js, self.tau,
                                         families=("torque", "friction", "contact", "cost_torque", "cost_jerk",
                                                   "jerk"))
            evs.append(ev)
            tlocal = self._local_durations(k)
            if self.options.hessian == "gauss-newton":
                # Gauss-Newton blocks over the torque-block columns (ctrl j..j+3 x free, beta_k, local durations);
                # the exact Hessian has its own (exact_hessian_blocks), L-BFGS none
                tq = ev.torque
                r30 = tq.value.shape[1]
                Jt = np.concatenate([tq.d_ctrl[..., free].reshape(m, nq, r30, -1), tq.d_beta.reshape(m, nq, r30, -1),
                                     tq.d_T[..., tlocal].reshape(m, nq, r30, -1)], axis=3)       # (m, nq, 30, C)
                G = (2.0 * a_w * h[k]) * np.einsum("q,mqrc,mqrd->mcd", self.w_quad, Jt, Jt)
                jk = ev.jerk
                Jj = np.concatenate([jk.d_ctrl[..., free].reshape(m, nq, r30, -1)[:, 0],
                                     np.zeros((m, r30, Jt.shape[3] - 4 * free.size - len(tlocal))),
                                     jk.d_T[..., tlocal].reshape(m, nq, r30, -1)[:, 0]], axis=2)   # (m, 30, C)
                G += (2.0 * b_w * h[k]) * np.einsum("mrc,mrd->mcd", Jj, Jj)
                iu = np.triu_indices(G.shape[1])
                hess_parts.append(G[:, iu[0], iu[1]].ravel())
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
            # cost
            w = self.w_quad
            for fam_name, weight in (("cost_torque", a_w), ("cost_jerk", b_w)):
                fa = getattr(ev, fam_name)
                val = fa.value[:, 0].reshape(m, nq)                       # (m, nq)
                wk = weight * h[k] * w                                    # (nq,)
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
        f += c_w * float(np.sum(plan.durations))
        grad[V.durations] += c_w
        # velocity
        dctrl = layout.derivative_ctrl(P, order=1)
        R = dctrl.R[:, free[self.vel_dofs]] / self.vel_limit                # (n_ctrl-1, nvd)
        g[self.vel_rows] = R
        D = dctrl.dR_dP
        d0, d1 = D.diagonal(0), D.diagonal(1)                             # (n_ctrl-1,) each
        dT = dctrl.dR_dT[:, free[self.vel_dofs], :] / self.vel_limit[None, :, None]   # (n_ctrl-1, nvd, K)
        vel_vals = np.concatenate([np.broadcast_to((d0[:, None] / self.vel_limit)[..., None], R.shape + (1,)),
                                   np.broadcast_to((d1[:, None] / self.vel_limit)[..., None], R.shape + (1,)),
                                   dT], axis=2)
        jac_parts.append(vel_vals.reshape(-1))
        # collision (interval minima: the SIP only)
        self._col_mins = None
        if self.col_interval.size:
            mins = self.collision.interval_minima(P, layout, gradients=True)
            if not (np.array_equal(mins.interval, self.col_interval) and np.array_equal(mins.pair, self.col_pair)):
                raise RuntimeError("collision entries changed between evaluations")
            # every row is a C1 function of x consistent with its derivative away from the kinks of the interval
            # minimum (see the module docstring): saturated to a constant beyond the activation distance
            # (_saturate; an unrefined entry's coarse minimum moves with x but has no gradient: reporting it made
            # IPOPT's line search see changes its Jacobian does not, shift_weight stalled)
            self._col_mins = mins
            sat, dsat, _ = self._saturate(mins.value)
            gv = np.where(mins.active, sat, self.col_constant)
            dsat = np.where(mins.active, dsat, 0.0)
            gc, gT = mins.grad_ctrl[..., free] * dsat[:, None, None], mins.grad_durations * dsat[:, None]
            g[self.col_first: self.col_first + gv.size] = gv * COLLISION_SCALE
            jac_parts.append(np.concatenate([gc.reshape(gv.size, -1), gT], axis=1)[self._col_mask] * COLLISION_SCALE)
        if self.knot_interval.size:
            kv, kc, kT = self.knot_rows(P, layout)
            g[self.knot_first: self.knot_first + kv.size] = kv * COLLISION_SCALE
            jac_parts.append(np.concatenate([kc[..., free].reshape(kv.size, -1), kT], axis=1)[self._knot_mask]
                             * COLLISION_SCALE)
        # region
        if self.regions:
            rv, rj = self.region_rows(P, layout)
            g[self.region_first: self.region_first + rv.size] = rv
            jac_parts.append(rj.ravel())
        # the families (pipeline.sip.family): load_transfer, the caller's, rest
        at = FamilyInput(x=x, plan=plan)
        for (fam, first), nnz in zip(self.families, self._family_nnz):
            fv, fj = fam.evaluate(at)
            g[first: first + len(fv)] = fv
            if np.shape(fj) != (nnz,):
                raise RuntimeError(f"constraint family {fam.name!r}: {np.shape(fj)} Jacobian values for its "
                                   f"{nnz}-entry structure")
            jac_parts.append(np.asarray(fj, dtype=float))
        terms["duration"] = c_w * float(np.sum(plan.durations))
        self._terms = terms
        self._cache = (f, grad, g, np.concatenate(jac_parts), np.concatenate(hess_parts) if hess_parts else None)
        self._cache_ev = evs
        self._key = key
        return self._cache

    def knot_rows(self, P, layout):
        """The ``collision_knot`` rows before scaling: the saturated distance (:meth:`_saturate`) of each knot's
        pair at the knot [m], (nk,), and its gradients (nk, 4, nv) (control points of the knot's interval) and
        (nk, K). Each knot configuration is placed once (pair_distances over all pairs)."""
        nk, nv, K = self.knot_interval.size, P.shape[1], self.K
        val = np.empty(nk)
        gc = np.zeros((nk, 4, nv))
        gT = np.zeros((nk, K))
        wit = {"pa": np.zeros((nk, 3)), "pb": np.zeros((nk, 3)), "n": np.zeros((nk, 3)), "prim": np.zeros(nk, dtype=int)}
        gq = np.zeros((nk, nv))
        key = self.knot_interval * 2 + self.knot_tau.astype(int)
        for kk in np.unique(key):
            sel = np.flatnonzero(key == kk)
            j, tau = int(kk // 2), float(kk % 2)
            b = layout.basis(j, np.array([tau]), 0)
            q = b.N[0, 0] @ P[b.ctrl]
            pd = self.collision.pair_distances(q, gradients=True)
            pairs = self.knot_pair[sel]
            G = pd.gradient[pairs]                                         # (s, nv)
            for name, arr in (("pa", pd.witness_a), ("pb", pd.witness_b), ("n", pd.normal), ("prim", pd.prim)):
                wit[name][sel] = arr[pairs]
            gq[sel] = G
            val[sel] = pd.value[pairs]
            gc[sel] = b.N[0, 0][None, :, None] * G[:, None, :]
            gT[sel] = G @ (P[b.ctrl].T @ b.dN_dT[0, 0])
        self._knot_witness, self._knot_gq, self._knot_value = wit, gq, val    # for _collision_hessian
        sat, dsat, _ = self._saturate(val)
        return sat, gc * dsat[:, None, None], gT * dsat[:, None]

    def _saturate(self, d: np.ndarray):
        """The collision row of a (soft) minimum d [m], and its first and second derivatives in d.

        Entries whose coarse minimum is beyond the activation distance A are not refined and read as a constant.
        Switching an entry between "constant" and "its minimum" must not make the row jump nor its gradient
        (at IPOPT's large barrier parameters the barrier of even a far-from-active row then jumps, and Newton's
        method stalls: shift_weight, 110 iterations at mu = 0.1). So the row is the saturation of d,

            sat(d) = d                           for d <= A - e,
                     A - e/2 - u^2/(2e), u = A - d,   for A - e < d < A,
                     A - e/2                     for d >= A,

        with e = SATURATION_BLEND: continuously differentiable with a Lipschitz gradient, sat(d) <= d everywhere
        (conservative), equal to d wherever a row can be active (A - e > margin). Entries are refined up to
        A + ACTIVATION_BAND, so an entry switches where its refined minimum is already beyond A (the coarse
        minimum exceeds the refined one by far less than the band), where sat is constant: no jump at all."""
        A, e = self.scenario.sip.activation_distance, self.col_blend
        u = A - d
        mid = (u > 0.0) & (u < e)
        val = np.where(u >= e, d, np.where(mid, A - u * u / (2.0 * e) - 0.5 * e, A - 0.5 * e))
        d1 = np.where(u >= e, 1.0, np.where(mid, u / e, 0.0))
        d2 = np.where(mid, -1.0 / e, 0.0)
        return val, d1, d2

    def region_rows(self, P, layout) -> tuple[np.ndarray, np.ndarray]:
        """The ``region`` rows (scaled to dm) and their Jacobian values, (2 nr,) and (2 nr, 4 nf + K) in the order of
        the pattern: the in-plane coordinates of each region contact's surface frame at the start of its first
        phase, whose posture q(t) = sum_c N_c P_c depends on 4 control points and, through the knots, on the
        durations."""
        import pinocchio as pin

        model, data, free = self.robot.model, self._pin_data, self.vars.free_dofs
        val = np.empty(2 * len(self.regions))
        jac = np.empty((val.size, 4 * free.size + self.K))
        self._region_jac_q = []                         # (2, nv) per region, for _collision_hessian
        for i, (reg, j0, fid) in enumerate(self.regions):
            b = layout.basis(j0, np.array([0.0]), 0)
            Pc = P[b.ctrl]                                                 # (4, nv)
            q = b.N[0, 0] @ Pc
            pin.computeJointJacobians(model, data, q)                      # 1-DoF root joints: v = dq/dt
            pin.updateFramePlacements(model, data)
            A = reg.axes @ pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]   # (2, nv)
            self._region_jac_q.append(A)
            val[2 * i: 2 * i + 2] = reg.coordinates(data.oMf[fid].translation)
            jac[2 * i: 2 * i + 2, : 4 * free.size] = (b.N[0, 0][None, :, None] * A[:, None, free]).reshape(2, -1)
            jac[2 * i: 2 * i + 2, 4 * free.size:] = A @ (Pc.T @ b.dN_dT[0, 0])       # (2, K)
        return val * COLLISION_SCALE, jac * COLLISION_SCALE

    def _row_scale(self, fam: str, kern) -> np.ndarray:
        if fam == "torque":
            return 1.0 / self.robot.torque_limit
        if fam == "friction":
            per = kern.contacts.friction_per_point
            if kern.contacts.friction_form == "cone":
                return np.tile([1.0 / self.mg, 1.0 / self.mg**2], kern.contacts.n_points)
            return np.full(per * kern.contacts.n_points, 1.0 / self.mg)
        return np.full(len(kern.contact_rows), CONTACT_SCALE)

    # -------------------------------------------------------------------- NlpProblem
    def objective(self, x):
        return self._evaluate(x)[0]

    def gradient(self, x):
        return self._evaluate(x)[1]

    def constraints(self, x):
        return self._evaluate(x)[2]

    def jacobian_values(self, x):
        return self._evaluate(x)[3]

    # -------------------------------------------------------------------- reporting
    def cost_terms(self, x) -> dict[str, float]:
        """The terms of eq. 6.1 at x: a ∫Στ², b ∫Σjerk², c T, their total, and T [s]."""
        f = self._evaluate(x)[0]
        return {"torque_term": self._terms["torque"], "jerk_term": self._terms["jerk"],
                "duration_term": self._terms["duration"], "total": f,
                "total_duration_s": float(np.sum(x[self.vars.durations]))}

    def approximation_remainder(self, x: np.ndarray, *, samples: int = 41) -> dict[str, dict]:
        """How far each continuous constraint strays from its interpolating polynomial between the nodes (§5.2):
        per family (torque, friction, contact) the max over intervals and rows of |g - p| on ``samples`` equally
        spaced tau per interval, in the rows' scaled units (torque / limit, force / (m g), cone / (m g)^2,
        residual [cm]), with the worst row's name and interval. The Bernstein bound holds for p; the audit then
        checks g itself on its dense grid. The grid discretization bounds no polynomial (its rows are values at
        the knots): empty dict."""
        from pipeline.sip.interval_bounds import remainder

        if self.options.discretization != "sip":
            return {}
        plan = self.unpack(x)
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

    def describe_row(self, i: int) -> dict:
        """Family, name, phase and interval of constraint row i."""
        for fam, k, labels, ncoef, first in reversed(self._row_info):
            if i >= first:
                break
        off = i - first
        info = {"family": fam}
        if fam in ("torque", "friction", "contact"):
            blk = self.blocks[(fam, k)]
            jj, r = (int(v) for v in blk.kept[off])
            label, coef = divmod(r, ncoef)
            info.update(name=f"{fam}/{labels[label]}", phase=k, interval=k * self.intervals_per_phase + jj,
                        coefficient=coef)
        elif fam == "velocity":
            c, d = divmod(off, len(labels))
            info.update(name=f"velocity/{labels[d]}", control_point=c)
        elif fam in ("collision", "collision_knot") and first == self.knot_first and self.knot_interval.size:
            j = int(self.knot_interval[off])                # a knot row (the grid's collision rows are all knots)
            info.update(name=f"{self.collision.names[int(self.knot_pair[off])]}@knot", interval=j,
                        phase=j // self.intervals_per_phase, end=int(self.knot_tau[off]))
        elif fam == "collision":
            j = int(self.col_interval[off])
            info.update(name=self.collision.names[int(self.col_pair[off])], interval=j,
                        phase=j // self.intervals_per_phase, transition=bool(self.col_transition[off]))
        elif fam == "region":
            _, j0, _ = self.regions[off // 2]
            info.update(name=f"region/{labels[off]}", interval=j0, phase=j0 // self.intervals_per_phase)
        else:                                                # a family of pipeline.sip.family's protocol
            info["name"] = f"{fam}/{labels[off]}"
            family = next(f for f, f_first in self.families if f_first == first)
            if hasattr(family, "describe"):
                info.update(family.describe(off))
        return info

    def violations(self, x, top: int = 5, *, threshold: float = 1e-9) -> list[dict]:
        """The ``top`` most violated rows at x (violation > ``threshold``, scaled), described, with their
        violation and time span [s]."""
        g = self.constraints(x)
        viol = np.maximum(self.g_lb - g, 0.0) + np.maximum(g - self.g_ub, 0.0)
        order = np.argsort(-viol)[:top]
        durations = x[self.vars.durations]
        starts = np.concatenate([[0.0], np.cumsum(np.repeat(durations / self.intervals_per_phase,
                                                            self.intervals_per_phase))])
        out = []
        for i in order:
            if viol[i] <= threshold:
                break
            d = self.describe_row(int(i))
            d["violation_scaled"] = float(viol[i])
            if "interval" in d:
                d["t_start"], d["t_end"] = float(starts[d["interval"]]), float(starts[d["interval"] + 1])
            out.append(d)
        return out

    def family_violations(self, x) -> dict[str, float]:
        """Max scaled violation per family at x (as the solver sees it)."""
        g = self.constraints(x)
        viol = np.maximum(self.g_lb - g, 0.0) + np.maximum(g - self.g_ub, 0.0)
        out = {}
        bounds = [(info[0], info[4]) for info in self._row_info] + [("end", self.m_rows)]
        for (fam, first), (_, nxt) in zip(bounds[:-1], bounds[1:]):
            out[fam] = max(out.get(fam, 0.0), float(np.max(viol[first:nxt], initial=0.0)))
        return out

    def family_sizes(self) -> dict[str, int]:
        """Number of constraint rows per family."""
        out: dict[str, int] = {}
        bounds = [(info[0], info[4]) for info in self._row_info] + [("end", self.m_rows)]
        for (fam, first), (_, nxt) in zip(bounds[:-1], bounds[1:]):
            out[fam] = out.get(fam, 0) + (nxt - first)
        return out

    def invalidate_cache(self) -> None:
        """Forget the cached evaluation, so that the next value or derivative at any x runs the kernels again
        (a benchmark timing one full evaluation)."""
        self._key = None
