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
  multipliers undetermined);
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
  v-derivatives of the frame velocity), their curvature the CasADi mirror's (its velocity residual block);
- ``velocity`` (App. B.3): the first-derivative control points within the velocity limits (exact over time);
- ``collision`` (§5.3) and ``collision_knot``: the interval minima of the checked pairs' signed distances and the
  distances at the interval ends, each >= the pair's margin (:mod:`pipeline.sip.collision_rows`);
- ``region``: a partially defined contact (a wrist "anywhere on the table top") is created inside its surface
  (:mod:`pipeline.sip.region`); the contact rows then hold it there;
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
of the DoFs supporting either body of the pair: the dropped entries are structurally zero, so the NLP is unchanged.

Hessian (``SipOptions(hessian="exact")``, :meth:`SipProblem.hessian_values`): the Hessian of the Lagrangian over the
same per-interval blocks, exact for the cost and the torque, friction, contact (with their rate rows),
velocity rows (the load_transfer rows are linear; second derivatives
of the kernel from its CasADi mirror, :mod:`pipeline.sip.second_order`, chained exactly through the spline basis and
the durations), the region rows, and the collision rows wherever the witnesses stay on their features
(:mod:`pipeline.sip.collision_rows`). Tested against finite differences (``tests/test_second_order.py``,
``tests/test_collision.py``). With it IPOPT converges to its tolerance where L-BFGS creeps (docs/decisions.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, Sequence

import numpy as np

from pipeline import GRAVITY
from pipeline.trajectory.bspline import SplineLayout
from pipeline.sip.family import ConstraintFamily, EndAtRest, FamilyInput, LoadTransfer
from pipeline.sip.interval_bounds import interval_polynomial
from pipeline.sip.collision_rows import CollisionKnots, CollisionMinima
from pipeline.sip.cost import COST_CURVATURES, MotionCost
from pipeline.sip.posture_chain import PostureChain
from pipeline.sip.region import ContactRegions
from pipeline.sip.velocity import JointVelocity
from pipeline.trajectory.plan import Plan, held_components, hold_values, phase_kernels, plan_share, share_boundaries
from pipeline.scenario.region import contact_regions

if TYPE_CHECKING:
    from pipeline.model.robot import RobotModel
    from pipeline.scenario.schema import Scenario

DISCRETIZATIONS = ("sip", "grid")
CONTACT_FORMS = ("equality", "tolerance")
HESSIANS = ("lbfgs", "gauss-newton", "exact")
FAMILIES = ("torque", "friction", "contact", "velocity", "collision", "collision_knot", "region", "load_transfer",
            "rest")
CONTACT_SCALE = 100.0      # residual rows in cm (and 0.01 rad)
COLLISION_SCALE = 10.0     # distance rows in dm
KNOT_CLEARANCE = 1e-3      # [m] the collision_knot rows ask this much beyond the margin (pipeline.sip.collision_rows)
SATURATION_BLEND = 0.01    # [m] collision rows saturate smoothly over this width below the activation distance
ACTIVATION_BAND = 0.005    # [m] entries are refined up to this far beyond the activation distance
                           # (see pipeline.sip.collision_rows.saturate)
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


def _checked(options: "SipOptions") -> "SipOptions":
    """``options`` if every named choice in it is valid, else a :class:`~pipeline.errors.McsipError` naming the
    valid ones."""
    from pipeline.errors import McsipError, unknown_name_message

    for what, value, valid in (("discretization", options.discretization, DISCRETIZATIONS),
                               ("hessian", options.hessian, HESSIANS),
                               ("cost curvature", options.cost_curvature, COST_CURVATURES),
                               ("contact form", options.contact_form, CONTACT_FORMS)):
        if value not in valid:
            raise McsipError(unknown_name_message(what, value, valid))
    return options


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


class SipData(NamedTuple):
    """One iterate's evaluation (:meth:`SipProblem.evaluation`): the per-iterate buffers of the problem and, in
    ``at.scratch``, of its families."""

    key: bytes                       # x, as bytes
    at: FamilyInput                  # the iterate as the families see it
    f: float                         # the cost (eq. 6.1)
    grad: np.ndarray                 # (n,) its gradient
    g: np.ndarray                    # (m,) the rows
    jac: np.ndarray                  # (nnz,) their Jacobian, in the order of jacobian_structure()
    gauss_newton: np.ndarray | None  # the cost's Gauss-Newton blocks (SipOptions(hessian="gauss-newton")), else None
    kernel: list                     # per phase, the kernel's evaluation at the Lobatto nodes (the exact Hessian)
    terms: dict                      # the cost's terms: "torque", "jerk", "duration"


class SipProblem:
    """min f(x) s.t. g_lb <= g(x) <= g_ub, x_lb <= x <= x_ub (see the module docstring).

    ``scenario``: a :class:`~pipeline.scenario.schema.Scenario`; ``robot``: the ZYX-root
    :class:`~pipeline.model.robot.RobotModel`; ``initial``: the :class:`~pipeline.trajectory.plan.Plan` to start from
    (its first control points fix the start posture); ``families``: further constraint families
    (:class:`~pipeline.sip.family.ConstraintFamily`), their rows after the problem's own, before ``rest``.
    """

    def __init__(self, scenario: Scenario, robot: RobotModel, initial: Plan, options: SipOptions | None = None, *,
                 families: Sequence[ConstraintFamily] = ()):
        from pipeline.collision.distance import CollisionModel

        self.options = options = _checked(options or SipOptions())
        self.scenario, self.robot, self.initial = scenario, robot, initial
        sc = scenario
        self.K = K = sc.num_phases
        self.intervals_per_phase = m = sc.sip.intervals_per_phase
        if initial.intervals_per_phase != m or initial.num_phases != K:
            raise ValueError("initial plan does not match the scenario's phases and intervals")
        self.n_ctrl = K * m + 3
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
        # the tolerance form holds a constant component as a fixed one around a variable of its own (its value
        # while the contact lasts); the equality form keeps the paper's vanishing rate (monomial coefficients)
        self.hold_constants = options.contact_form == "tolerance"
        self.kernels = phase_kernels(sc, robot, friction_form=options.friction_form,
                                     fixed_rates=self.velocity_limit is not None, hold_constants=self.hold_constants)
        A = sc.sip.activation_distance
        self.col_blend = min(SATURATION_BLEND, 0.5 * (A - sc.collision.max_margin))
        self.collision = CollisionModel(robot, sc, split_ground=True, activation_distance=A + ACTIVATION_BAND)
        self.mg = robot.total_mass * GRAVITY

        self._build_variables()
        self.cost = MotionCost(sc.cost, self.w_quad, intervals_per_phase=m, variables=self.vars, chain=self.chain,
                               curvature=options.cost_curvature)
        free = self.vars.free_dofs
        joint_of_v = {int(v): j for j, v in enumerate(robot.v_index)}

        # ---------------------------------------------------------------- constraint rows and pattern
        self._rows_lb: list[np.ndarray] = []
        self._rows_ub: list[np.ndarray] = []
        self._row_info: list[tuple] = []     # per block: (family, phase, labels, n_coef or None, first row)
        self.m_rows = 0
        self._build_kernel_blocks()
        # velocity (pipeline.sip.velocity): the derivative control points of the actuated free joints
        self.families: list[tuple[ConstraintFamily, int]] = []      # (family, first row), in row order
        vel_dofs = [int(d) for d in free if int(d) in joint_of_v]
        self._add_family(JointVelocity(vel_dofs, [robot.velocity_limit[joint_of_v[d]] for d in vel_dofs],
                                       [robot.joint_names[joint_of_v[d]] for d in vel_dofs], num_phases=K,
                                       intervals_per_phase=m))
        self._add_collision_families()
        # region: in-plane coordinates of a partially defined contact where it is created
        spans = sc.contact_spans()
        self.regions = [(r, spans[c][0] * m, robot.frame_id(sc.contacts[c].surface))
                        for c, r in contact_regions(sc).items()]
        self.region_first = self.m_rows
        self.region = ContactRegions(self.regions, robot.model, self.chain, scale=COLLISION_SCALE)
        if self.regions:
            self._add_family(self.region)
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
        self.lt_first = self.m_rows
        for fam in own + list(families) + [rest]:
            self._add_family(fam)
        self.rest_first = self.families[-1][1]
        self.m = self.m_rows                                              # the NLP's number of rows
        self.g_lb = np.concatenate(self._rows_lb)
        self.g_ub = np.concatenate(self._rows_ub)
        self._structure = self._build_structure()
        self._hess_structure, self._hess_map = self._build_hessian_structure()
        self._second_order = self._build_second_order() if options.hessian == "exact" else None
        self._data: SipData | None = None                 # the last iterate's evaluation

    def _build_variables(self) -> None:
        """The variables x (:class:`VariableLayout`, module docstring) and their bounds ``x_lb``, ``x_ub``: joint
        limits on the control points (convex hull), the start posture at rest, the share coefficients' bounds and
        gauges, the duration bounds; and the held constant components (``held``, ``hold_of``)."""
        sc, robot, initial, options = self.scenario, self.robot, self.initial, self.options
        K, m, n_ctrl = self.K, self.intervals_per_phase, self.n_ctrl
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
        self.chain = PostureChain(self.vars, num_phases=K, intervals_per_phase=m, nv=robot.nv)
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

    def _add_collision_families(self) -> None:
        """The ``collision`` and ``collision_knot`` families (:mod:`pipeline.sip.collision_rows`)."""
        sc, robot, initial, options = self.scenario, self.robot, self.initial, self.options
        A = sc.sip.activation_distance
        # the interval minima of a fixed set of entries (every checked
        # (interval, pair) at the initial plan; transition entries bounded by about 0), then the knot rows: the
        # distance at each end of the non-transition entries' intervals (one row per knot and pair), >= margin +
        # KNOT_CLEARANCE. The grid: no interval minima, its collision rows are the knot rows, >= margin
        layout0 = initial.layout()
        mins0 = self.collision.interval_minima(initial.ctrl, layout0, gradients=False)
        sip = options.discretization == "sip"
        have = {(int(j), int(p)) for j, p, t in zip(mins0.interval, mins0.pair, mins0.transition) if not t}
        keep_col = slice(None) if sip else slice(0)            # the grid: no interval minima
        col = self.collision
        pair_margin = sc.collision.margins()[col.parent]                   # (n_pairs,) [m] each pair's margin
        pair_support = np.array([self._support_dofs(np.concatenate([col._joint_a[pr], col._joint_b[pr]]))
                                 for pr in col._prims]).reshape(col.n_pairs, -1)
        common = dict(activation=A, blend=self.col_blend, scale=COLLISION_SCALE, pair_support=pair_support,
                      model=robot.model)
        transition = mins0.transition[keep_col]
        self.collision_minima = CollisionMinima(
            col, self.chain, interval=mins0.interval[keep_col], pair=mins0.pair[keep_col], transition=transition,
            lower=np.where(transition, TRANSITION_BOUND, pair_margin[mins0.pair[keep_col]]), **common)
        self.col_first = self.m_rows
        if self.collision_minima.interval.size:
            self._add_family(self.collision_minima)
        knots = []
        for j, p in sorted(have):
            knots.append((j, 0.0, p))
            if (j + 1, p) not in have:
                knots.append((j, 1.0, p))
        knots = np.array(knots, dtype=float).reshape(-1, 3)
        knot_pair = knots[:, 2].astype(int)
        self.collision_knots = CollisionKnots(
            col, self.chain, interval=knots[:, 0].astype(int), tau=knots[:, 1], pair=knot_pair,
            lower=pair_margin[knot_pair] + (KNOT_CLEARANCE if sip else 0.0),
            name="collision_knot" if sip else "collision", **common)
        self.knot_first = self.m_rows
        if knot_pair.size:
            self._add_family(self.collision_knots)
        cm, ck = self.collision_minima, self.collision_knots
        self.col_interval, self.col_pair, self.col_transition = cm.interval, cm.pair, cm.transition
        self.knot_interval, self.knot_tau, self.knot_pair = ck.interval, ck.tau, ck.pair

    def _add_family(self, fam: ConstraintFamily) -> None:
        """Append the rows of ``fam`` (:mod:`pipeline.sip.family`'s protocol) after the rows so far."""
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

    def _build_structure(self):
        rows, cols = [], []
        for fam, k, labels, ncoef, first in self._row_info:
            if fam in ("torque", "friction", "contact"):
                blk = self.blocks[(fam, k)]
                shape = blk.entries.shape
                rows.append(np.broadcast_to(blk.rows[:, :, None], shape)[blk.entries])
                cols.append(np.broadcast_to(blk.cols[:, None, :], shape)[blk.entries])
        V = self.vars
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
        """Upper-triangle pattern of the Hessian: the torque-block columns of every interval (sorted ascending by
        construction), the families' curvature entries and the full diagonal. Returns ((rows, cols), map): the
        pattern, sorted, and each torque-block entry's position in it (the Gauss-Newton and exact blocks)."""
        pairs = []
        for (fam, k), blk in self.blocks.items():
            if fam != "torque":
                continue
            C = blk.cols.shape[1]
            a, b = np.triu_indices(C)
            pairs.append(np.stack([blk.cols[:, a].ravel(), blk.cols[:, b].ravel()], axis=1))
        n_block = sum(p.shape[0] for p in pairs)                  # the blocks' entries, mapped by _hess_map
        for fam, _ in self.families:                    # the families' curvature (none for linear ones)
            hr, hc = (np.asarray(a, dtype=int) for a in fam.hessian_structure(self.vars))
            pairs.append(np.stack([np.minimum(hr, hc), np.maximum(hr, hc)], axis=1))
        diag = np.arange(self.n)
        pairs.append(np.stack([diag, diag], axis=1))
        allp = np.concatenate(pairs)
        key = allp[:, 0] * self.n + allp[:, 1]
        uniq, inv = np.unique(key, return_inverse=True)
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
            r, c, v = self._family_hessian(x, lam)
            np.add.at(out, self._hess_index(r, c), v)
            return out
        blocks = self.evaluation(x).gauss_newton
        vals = np.bincount(self._hess_map, weights=blocks, minlength=self._hess_structure[0].size)
        return obj_factor * vals

    def _family_hessian(self, x, lam):
        """Curvature of the families (:mod:`pipeline.sip.family`), in row order: (rows, cols, values)."""
        rows, cols, vals = [np.zeros(0, dtype=int)], [np.zeros(0, dtype=int)], [np.zeros(0)]
        if self.families:
            at = self.evaluation(x).at
            for fam, first in self.families:
                if hasattr(fam, "hessian_entries"):             # entries inside its declared envelope
                    hr, hc, hv = fam.hessian_entries(at, lam[first: first + len(fam.labels())])
                    rows.append(np.asarray(hr, dtype=int))
                    cols.append(np.asarray(hc, dtype=int))
                    vals.append(np.asarray(hv, dtype=float))
                    continue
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
          curvature is added by :meth:`hessian_values` (the families' own, :meth:`_collision_hessian`).
        """
        from pipeline.model.contact import friction_values

        evs = self.evaluation(x).kernel
        K, m, nq = self.K, self.intervals_per_phase, self.poly.order + 1
        plan = self.unpack(x)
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
            self.cost.add_interval_curvature(H, ev, sl, sigma, k, h[k], nf=nf, nc=nc, tl=tl, nv=nv,
                                             actuated=self.kernels[k].vi, Pa=Pa, b3=b3, d2N_jerk=d2N[jj, 3, 0])
            res.append(H[iu])
        return np.concatenate(res)

    # -------------------------------------------------------------------- evaluation
    def evaluation(self, x: np.ndarray) -> SipData:
        """The evaluation of everything at x (:class:`SipData`); the last one is kept, so the values and
        derivatives IPOPT asks for at one iterate are computed once."""
        key = np.asarray(x, dtype=float).tobytes()
        if self._data is not None and self._data.key == key:
            return self._data
        K, m = self.K, self.intervals_per_phase
        plan = self.unpack(x)
        layout = SplineLayout(plan.durations, m)
        g = np.zeros(self.m_rows)
        jac_parts = []
        f = 0.0
        terms = {"torque": 0.0, "jerk": 0.0}
        hess_parts = []
        evs = []
        grad = np.zeros(self.n)
        h = plan.durations / m                                            # (K,) interval lengths
        for k in range(K):
            js = np.arange(k * m, (k + 1) * m)
            ev = self.kernels[k].evaluate_intervals(layout, plan.ctrl, plan.beta[k], js, self.tau,
                                                    families=("torque", "friction", "contact", "cost_torque",
                                                              "cost_jerk", "jerk"))
            evs.append(ev)
            if self.options.hessian == "gauss-newton":
                hess_parts.append(self.cost.gauss_newton_block(k, ev, h[k]))
            self._kernel_rows(k, ev, x, g, jac_parts)
            f = self.cost.add_phase(k, ev, h[k], f, grad, terms)
        f = self.cost.add_duration(plan.durations, f, grad, terms)
        # the families (pipeline.sip.family), in row order: velocity, collision, collision_knot, region,
        # load_transfer, the caller's, rest
        at = FamilyInput(x=np.array(x, dtype=float), plan=plan)
        for (fam, first), nnz in zip(self.families, self._family_nnz):
            fv, fj = fam.evaluate(at)
            g[first: first + len(fv)] = fv
            if np.shape(fj) != (nnz,):
                raise RuntimeError(f"constraint family {fam.name!r}: {np.shape(fj)} Jacobian values for its "
                                   f"{nnz}-entry structure")
            jac_parts.append(np.asarray(fj, dtype=float))
        self._data = SipData(key, at, f, grad, g, np.concatenate(jac_parts),
                             np.concatenate(hess_parts) if hess_parts else None, evs, terms)
        return self._data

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

    # -------------------------------------------------------------------- NlpProblem
    def objective(self, x):
        return self.evaluation(x).f

    def gradient(self, x):
        return self.evaluation(x).grad

    def constraints(self, x):
        return self.evaluation(x).g

    def jacobian_values(self, x):
        return self.evaluation(x).jac

    # -------------------------------------------------------------------- reporting
    def cost_terms(self, x) -> dict[str, float]:
        """The terms of eq. 6.1 at x: a ∫Στ², b ∫Σjerk², c T, their total, and T [s]."""
        d = self.evaluation(x)
        return {"torque_term": d.terms["torque"], "jerk_term": d.terms["jerk"],
                "duration_term": d.terms["duration"], "total": d.f,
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
        self._data = None
