"""The semi-infinite program of Lengagne et al. (2013, §4-6) as one sparse NLP for IPOPT.

Variables x (:class:`VariableLayout`):

- the control points of every DoF that moves (base included; the scenario's constant joints are left out),
  ``ctrl[c, i]`` for all c: the first three are fixed by their bounds (the start posture, at rest);
- the share coefficients of every (phase, contact): values at the phase start and end, linear in time: the
  paper's beta (``sip.load_transfer: free``; the first contact's fixed at 1 in every phase, as the forces depend on
  the ratios of the betas only) or the weights gamma (``continuous``, see ``load_transfer`` below);
- the phase durations T_k (bounded by the scenario's ``duration_bounds``; a fixed duration has lb = ub).

Constraints, each row named (:meth:`SipProblem.describe_row`), in families:

- ``torque``, ``friction`` (continuous inequalities, §5.2.2) and ``contact`` (continuous equalities, §5.2.3, or their
  tolerance form with the contact velocity rows): the rows of the dynamics kernel, per phase and interval
  (:mod:`pipeline.sip.dynamics_rows`);
- ``velocity`` (App. B.3): the first-derivative control points within the velocity limits (exact over time);
- ``collision`` (§5.3) and ``collision_knot``: the interval minima of the checked pairs' signed distances and the
  distances at the interval ends, each >= the pair's margin (:mod:`pipeline.sip.collision_rows`);
- ``region``: a partially defined contact (a wrist "anywhere on the table top") is created inside its surface
  (:mod:`pipeline.sip.region`); the contact rows then hold it there;
- ``task``: the scenario's pose tasks, a robot frame at its target position within +- its tolerance at an instant
  (a fraction of a phase, moving with the durations), in cm (:mod:`pipeline.sip.tasks`);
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
the durations), the region and task rows, and the collision rows wherever the witnesses stay on their features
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
from pipeline.sip.collision_rows import CollisionKnots, CollisionMinima
from pipeline.sip.cost import COST_CURVATURES
from pipeline.sip.dynamics_rows import CONTACT_SCALE, DynamicsRows, holds_constants
from pipeline.sip.posture_chain import supporting_dofs
from pipeline.sip.posture_chain import PostureChain
from pipeline.sip.region import ContactRegions
from pipeline.sip.tasks import PoseTasks
from pipeline.sip.velocity import JointVelocity
from pipeline.trajectory.plan import Plan, held_components, hold_values, plan_share, share_boundaries
from pipeline.scenario.region import contact_regions

if TYPE_CHECKING:
    from pipeline.model.robot import RobotModel
    from pipeline.scenario.schema import Scenario

DISCRETIZATIONS = ("sip", "grid")
CONTACT_FORMS = ("equality", "tolerance")
HESSIANS = ("lbfgs", "gauss-newton", "exact")
FAMILIES = ("torque", "friction", "contact", "velocity", "collision", "collision_knot", "region", "task",
            "load_transfer", "rest")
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
        A = sc.sip.activation_distance
        self.col_blend = min(SATURATION_BLEND, 0.5 * (A - sc.collision.max_margin))
        self.collision = CollisionModel(robot, sc, split_ground=True, activation_distance=A + ACTIVATION_BAND)
        self.mg = robot.total_mass * GRAVITY
        self.hold_constants = holds_constants(options)

        self._build_variables()
        # the rows of the dynamics kernel (torque, friction, contact) and the cost they share it with
        self.dynamics = dyn = DynamicsRows(sc, robot, options, self.vars, self.chain, self.held, self.hold_of)
        self.cost, self.kernels, self.blocks, self.tau = dyn.cost, dyn.kernels, dyn.blocks, dyn.tau

        # ---------------------------------------------------------------- constraint rows and pattern
        self._rows_lb: list[np.ndarray] = list(dyn._rows_lb)
        self._rows_ub: list[np.ndarray] = list(dyn._rows_ub)
        self._row_info: list[tuple] = list(dyn._row_info)   # per block: (family, phase, labels, n_coef or None, first)
        self.m_rows = dyn.m_rows
        self.families: list[tuple[ConstraintFamily, int]] = []      # (family, first row), in row order
        self._family_rows: list[int] = []                            # each family's number of rows
        self._add_velocity_family()
        self._add_collision_families()
        self._add_region_family()
        self._add_task_family()
        self._add_transfer_and_rest_families(families)
        self.m = self.m_rows                                              # the NLP's number of rows
        self.g_lb = np.concatenate(self._rows_lb)
        self.g_ub = np.concatenate(self._rows_ub)
        self._structure = self._build_structure()
        self._hess_structure, self._hess_map = self._build_hessian_structure()
        # each family's fixed curvature entries as positions in the pattern (None: it gives entries per iterate)
        self._family_hess_pos = [None if hasattr(fam, "hessian_entries")
                                 else self._hess_index(*(np.asarray(a, dtype=int)
                                                         for a in fam.hessian_structure(self.vars)))
                                 for fam, _ in self.families]
        self._data: SipData | None = None                 # the last iterate's evaluation

    def _add_velocity_family(self) -> None:
        """The ``velocity`` rows (:mod:`pipeline.sip.velocity`, App. B.3): the derivative control points of the
        actuated free joints within their velocity limits [rad/s]."""
        robot = self.robot
        joint_of_v = {int(v): j for j, v in enumerate(robot.v_index)}
        vel_dofs = [int(d) for d in self.vars.free_dofs if int(d) in joint_of_v]
        self._add_family(JointVelocity(vel_dofs, [robot.velocity_limit[joint_of_v[d]] for d in vel_dofs],
                                       [robot.joint_names[joint_of_v[d]] for d in vel_dofs], num_phases=self.K,
                                       intervals_per_phase=self.intervals_per_phase))

    def _add_region_family(self) -> None:
        """The ``region`` rows (:mod:`pipeline.sip.region`): the in-plane coordinates of each partially defined
        contact inside its surface where it is created (``regions``: per such contact, its region, the interval
        of its creation and its surface frame), in dm."""
        sc, m = self.scenario, self.intervals_per_phase
        spans = sc.contact_spans()
        self.regions = [(r, spans[c][0] * m, self.robot.frame_id(sc.contacts[c].surface))
                        for c, r in contact_regions(sc).items()]
        self.region_first = self.m_rows
        self.region = ContactRegions(self.regions, self.robot.model, self.chain, scale=COLLISION_SCALE)
        if self.regions:
            self._add_family(self.region)

    def _add_task_family(self) -> None:
        """The ``task`` rows (:mod:`pipeline.sip.tasks`): each pose task's frame position at its instant minus the
        target, within +- its tolerance (``tasks``: per task, the task, the interval and normalized time of its
        instant and its frame), in cm; only when the scenario has tasks."""
        m = self.intervals_per_phase
        self.tasks = [(t, *t.interval(m), self.robot.frame_id(t.frame)) for t in self.scenario.tasks]
        self.task_first = self.m_rows
        self.task = PoseTasks(self.tasks, self.robot.model, self.chain, scale=CONTACT_SCALE)
        if self.tasks:
            self._add_family(self.task)

    def _add_transfer_and_rest_families(self, families: Sequence[ConstraintFamily]) -> None:
        """The last rows of :mod:`pipeline.sip.family`'s protocol, in this order: ``load_transfer`` (share "gamma":
        each contact's weight continuous across the phase boundaries; ``sip.load_transfer`` linear: each phase's
        total weight the same at both ends, the shares linear in time), the caller's ``families`` in their order
        (none may take a name of :data:`FAMILIES`), ``rest`` at the end (the last three control points equal)."""
        sc, K, free = self.scenario, self.K, self.vars.free_dofs
        self.load_transfer = self._share_links() if self.share == "gamma" else []
        self.share_sums = ([self.vars.beta[k] for k in range(K)] if sc.sip.load_transfer == "linear" else [])
        own = ([LoadTransfer(self.load_transfer, self.share_sums, self.intervals_per_phase)]
               if self.load_transfer or self.share_sums else [])
        for fam in families:
            if fam.name in FAMILIES:
                raise ValueError(f"constraint family {fam.name!r}: a name of the problem's own "
                                 f"({', '.join(FAMILIES)})")
        rest = EndAtRest(free, [self.initial.dof_names[int(d)] for d in free])
        self.lt_first = self.m_rows
        for fam in own + list(families) + [rest]:
            self._add_family(fam)
        self.rest_first = self.families[-1][1]

    def _build_variables(self) -> None:
        """The variables x (:class:`VariableLayout`, module docstring) and their bounds ``x_lb``, ``x_ub``
        (:meth:`_variable_bounds`); the held constant components (``held``, ``hold_of``), the chain rule from
        the posture to x (``chain``, :class:`~pipeline.sip.posture_chain.PostureChain`) and the control points of
        the initial plan (``P_fixed``: its constant joints' columns stay)."""
        sc, robot, initial = self.scenario, self.robot, self.initial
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
        self.held = held_components(sc) if self.hold_constants else []
        hold_idx, self.hold_of = self._hold_variables(n)
        n += hold_idx.size
        self.vars = VariableLayout(free, ctrl_idx, beta_idx, dur_idx, hold_idx, n)
        self.chain = PostureChain(self.vars, num_phases=K, intervals_per_phase=m, nv=robot.nv)
        self.n = n
        self.P_fixed = initial.ctrl.copy()
        self.share = plan_share(sc)
        self.x_lb, self.x_ub = self._variable_bounds()

    def _hold_variables(self, first: int) -> tuple[np.ndarray, dict[tuple[int, str, int], int]]:
        """The variables of the held constant components (``held``: one per contact life and component), from
        index ``first`` on: their indices (n_h,) and ``hold_of[(phase, contact, component)]``, the index of the
        variable a phase's contact holds that component at."""
        n_hold = sum(len(comps) for *_, comps in self.held)
        hold_idx = first + np.arange(n_hold)
        hold_of: dict[tuple[int, str, int], int] = {}
        i = 0
        for name, first_phase, last_phase, comps in self.held:
            for comp in comps:
                for k in range(first_phase, last_phase + 1):
                    hold_of[(k, name, comp)] = int(hold_idx[i])
                i += 1
        return hold_idx, hold_of

    def _variable_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The bounds (n,) of x: the joint limits on the control points (convex hull, App. B.2; the scenario's
        ``joint_bounds`` tighten the robot's), base pitch and roll within ±1.2 rad (away from the Euler angles'
        gimbal lock), the start posture at rest (the first three control points fixed at the initial plan's), the
        share coefficients' (:meth:`_share_bounds`), the durations' (``duration_bounds``; a fixed duration
        has lb = ub) [s]; the held components are free."""
        sc, robot, initial = self.scenario, self.robot, self.initial
        V = self.vars
        free, ctrl_idx, dur_idx = V.free_dofs, V.ctrl, V.durations
        lb, ub = np.full(V.n, -np.inf), np.full(V.n, np.inf)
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
        self._share_bounds(lb, ub)
        lo, hi = sc.duration_bounds
        lb[dur_idx], ub[dur_idx] = lo, hi
        for p in sc.phases:
            if p.fixed_duration:
                lb[dur_idx[p.index]] = ub[dur_idx[p.index]] = p.duration
        return lb, ub

    def _share_bounds(self, lb: np.ndarray, ub: np.ndarray) -> None:
        """The share coefficients' bounds and gauges, into ``lb``, ``ub``: ``beta_bounds`` for all; share "beta":
        each phase's first contact's beta = 1; share "gamma": gamma = 0 where a contact is created or released
        and the first contact's gamma at the start = 1 (the module docstring)."""
        sc, K, beta_idx = self.scenario, self.K, self.vars.beta
        for k in range(K):
            lb[beta_idx[k]], ub[beta_idx[k]] = self.options.beta_bounds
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
        pair_support = np.array([supporting_dofs(robot.model, self.vars.free_dofs,
                                                 np.concatenate([col._joint_a[pr], col._joint_b[pr]]))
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
        self._family_rows.append(len(labels))
        self.m_rows += len(labels)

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
    def _build_structure(self):
        rows, cols = self.dynamics.jacobian_structure()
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
        pairs = self.dynamics.hessian_pairs()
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
            pos, v = self._family_hessian(x, lam)
            np.add.at(out, pos, v)
            return out
        blocks = self.evaluation(x).gauss_newton
        vals = np.bincount(self._hess_map, weights=blocks, minlength=self._hess_structure[0].size)
        return obj_factor * vals

    def _family_hessian(self, x, lam):
        """Curvature of the families (:mod:`pipeline.sip.family`), in row order: (positions in
        :meth:`hessian_structure`, values)."""
        pos, vals = [np.zeros(0, dtype=np.int64)], [np.zeros(0)]
        if self.families:
            at = self.evaluation(x).at
            for (fam, first), nr, fixed in zip(self.families, self._family_rows, self._family_hess_pos):
                if fixed is None:                              # entries inside its declared envelope
                    hr, hc, hv = fam.hessian_entries(at, lam[first: first + nr])
                    pos.append(self._hess_index(np.asarray(hr, dtype=int), np.asarray(hc, dtype=int)))
                    vals.append(np.asarray(hv, dtype=float))
                elif fixed.size:
                    pos.append(fixed)
                    vals.append(np.asarray(fam.hessian(at, lam[first: first + nr]), dtype=float))
        return np.concatenate(pos), np.concatenate(vals)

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

    # -------------------------------------------------------------------- evaluation
    def evaluation(self, x: np.ndarray) -> SipData:
        """The evaluation of everything at x (:class:`SipData`); the last one is kept, so the values and
        derivatives IPOPT asks for at one iterate are computed once."""
        key = np.asarray(x, dtype=float).tobytes()
        if self._data is not None and self._data.key == key:
            return self._data
        plan = self.unpack(x)
        layout = SplineLayout(plan.durations, self.intervals_per_phase)
        g = np.zeros(self.m_rows)
        jac_parts: list[np.ndarray] = []
        terms = {"torque": 0.0, "jerk": 0.0}
        grad = np.zeros(self.n)
        f, evs, hess_parts = self.dynamics.evaluate(x, plan, layout, g, jac_parts, grad, terms,
                                                    gauss_newton=self.options.hessian == "gauss-newton")
        f = self.cost.add_duration(plan.durations, f, grad, terms)
        # the families (pipeline.sip.family), in row order: velocity, collision, collision_knot, region, task,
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
        """:meth:`pipeline.sip.dynamics_rows.DynamicsRows.approximation_remainder` at x."""
        return self.dynamics.approximation_remainder(self.unpack(x), samples=samples)

    def exact_hessian_blocks(self, x: np.ndarray, sigma: float, lam: np.ndarray) -> np.ndarray:
        """:meth:`pipeline.sip.dynamics_rows.DynamicsRows.exact_hessian_blocks` at x."""
        d = self.evaluation(x)
        return self.dynamics.exact_hessian_blocks(d.kernel, d.at.plan, sigma, lam)

    def describe_row(self, i: int) -> dict:
        """Family, name, phase and interval of constraint row i."""
        for fam, k, labels, ncoef, first in reversed(self._row_info):
            if i >= first:
                break
        off = i - first
        info = {"family": fam}
        if fam in ("torque", "friction", "contact"):
            info.update(self.dynamics.describe(fam, k, labels, ncoef, off))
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
