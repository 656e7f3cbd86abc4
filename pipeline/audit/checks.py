"""Independent audit of a plan on a dense time grid: every constraint, between the optimizer's grid points too.

The paper's claim (Lengagne et al. 2013, Sections 5 and 6) is that a plan found by semi-infinite programming
satisfies its constraints over the whole time span, not only where the optimizer sampled them. This module
checks it without any of the optimizer's code or approximations (no polynomial bounds, no
:mod:`pipeline.model.dynamics`, no coal): it evaluates the plan at ``rate`` Hz and returns, per constraint family and
per named constraint, the worst margin, where it happens and how long the plan is in violation. Pure
computation: the reports are :mod:`pipeline.audit.reports`, the files and plots :mod:`stages.audit`.

Samples. ``t_i = i / rate`` over ``[0, T]`` (and T) plus, at every phase boundary, one sample at the end of the
phase before and one at the start of the phase after (the two phases have different contact sets, hence
different forces and constraints at that instant). A grid sample stands for the time nearer to it than to its
neighbours (``1 / rate`` inside, half at both ends; the weights sum to T), the added boundary samples for 0 s:
the time in violation is the sum of the weights of the violating samples.

Evaluation of each sample (k = its phase, tau = normalized phase time):

- ``q, v, a``: the plan's cubic B-splines evaluated by ``scipy.interpolate.BSpline`` on the plan's knots.
- Contact forces, Appendix A, directly: the required wrench about the centre of mass from the centroidal
  dynamics, ``w = [m (c'' - g) ; dL_G/dt]`` (``pin.computeCentroidalMomentumTimeVariation``), then
  ``F = W^-1 G^T Psi^-1 w`` with ``G_i = [I ; [p_i - c]x]``, ``W_i^-1 = gamma R_e diag(1/alpha, 1/alpha, 1)
  R_e^T``, ``Psi = sum_i G_i W_i^-1 G_i^T`` (``R_e`` = the contact's target rotation, the weight gamma from the
  plan's share coefficients: 1 / beta, or gamma itself with ``sip.load_transfer: continuous``; alpha and mu from
  the scenario). ``F``: force of the environment on the robot, world frame [N].
- Torques: ``tau = rnea(q, v, a) - sum_i J_i^T F_i`` on the actuated joints (``J_i``: Pinocchio's
  LOCAL_WORLD_ALIGNED frame Jacobian of contact point i). Its six root rows must vanish: their maximum is the
  ``base_wrench_residual`` diagnostic, a check of the centroidal wrench against the RNEA's base rows.
- Distances: python-fcl (:class:`pipeline.collision.fcl_distance.FclDistance`) from the link placements, with a
  conservative prefilter (below).

Families and margins (margin >= 0: satisfied; a constraint is *violated* where margin < -tolerance):

============================  =========================================================  =====
family                        margin of each named constraint                            unit
============================  =========================================================  =====
``joint_position`` (joint)    ``min(q - lower, upper - q)`` (scenario's joint_bounds)    rad
``joint_velocity`` (joint)    ``1 - |dq/dt| / velocity_limit``                           -
``torque`` (joint)            ``1 - |tau| / torque_limit``                               -
``friction`` (point.normal)   ``Fn`` (unilateral contact)                                N
``friction`` (point.cone)     ``mu Fn - |Ft|`` (Coulomb cone, eq. 3.4)                   N
``contact_position``          ``-|e|``, e = x, y, z of ``R_t^T (p - p_t)``               m
``contact_orientation``       ``-|e|``, e = components of ``log3(R_t^T R)``              rad
``contact_region`` (c.u, c.v) ``h - |a (p - c)|``: inside the surface (pipeline.scenario.region)    m
``collision`` (pair)          ``d - margin_required``                                    m
``contact_velocity``          ``1 - |de/dt| / limit``, e = each fixed and constant       -
(contact.component)           component of the contact vector (as ``contact_*``)
``force_jump`` (contact)      ``limit - |F(t_b+) - F(t_b-)|`` at each phase boundary     N
``task_pose`` (task.axis)     ``tolerance - |p - p_target|`` per axis at the task's      m
                              instant (the scenario's pose ``tasks``)
============================  =========================================================  =====

Forces are in the contact frame ``R_e`` (z normal). Contact drift is evaluated over the whole span of a contact
(all its consecutive phases): a *fixed* component against its target, a *constant* one against its value at the
contact's creation (the start of its first phase); free components are not checked.

Contact velocity (``contact_velocity``). Over a contact's whole span (its first sample, the touchdown, included)
the rate of each fixed and each constant component, from the plan's ``q, v`` and Pinocchio's 6-D
LOCAL_WORLD_ALIGNED frame Jacobian of the surface frame (``[p' ; w] = J v``, world): ``d/dt R_t^T (p - p_t) =
R_t^T p'`` [m/s] for x, y, z and ``d/dt log3(R_t^T R) = Jlog3(R_t^T R) R^T w`` [rad/s] for roll, pitch, yaw
(the environment is static: these are the velocities relative to it). The limit is the scenario's
``contact_velocity_limit`` (linear for x, y, z, angular for the rotations). Per contact, ``details`` gives the
worst translation and rotation rate, its component, time, phase and the surface position then, and the rates at
the contact's creation (rounded for the JSON: rates to 1e-7, times to 0.1 ms, positions to 10 um).

Load continuity (``force_jump``). At every phase boundary t_b between two phases, the jump of each contact's
planned force (sum over its points, world, zero on the side where it is not active) between the sample at the end
of the phase before and the one at the start of the phase after, ``|F(t_b+) - F(t_b-)|`` [N]; the limit is
``force_jump_limit`` x m g (default :data:`FORCE_JUMP_LIMIT`: 5 %). The margin sits on the boundary sample of the
phase after, NaN elsewhere; a jump is instantaneous, so its time in violation is 0 s. ``details`` gives, per
contact, the largest jump [N and fraction of m g], its boundary, time and the normal loads on both sides.

Pose tasks (``task_pose``). For every pose task of the scenario (:class:`pipeline.scenario.schema.PoseTask`), at its
instant t = sum(T[:k]) + f T_k of the plan's durations: q(t) from the plan's splines (scipy, as the samples),
the frame's origin p by Pinocchio's forward kinematics (``framesForwardKinematics``), the margins ``tolerance -
|p - p_target|`` [m] of x, y and z. The family has its own samples, one per task at its instant (weight 0 s: a
task is an instant, its time in violation is 0 s); ``details`` gives, per task, the worst error [m], its axis,
the time and phase, the frame's position and the target (rounded for the JSON: positions to 1 um).

Gating (:data:`GATING`). A family whose ``gating`` flag is False is evaluated and reported like the others (its
own pass / fail in ``audit.json``, ``audit.md``, ``junit.xml``), but does not decide the plan's verdict
(:attr:`AuditResult.passed`, the audit stage's exit code). Every family gates by default; ``force_jump`` does not
with ``sip.load_transfer: free`` (the paper's formulation lets the forces jump, on purpose).

Collision pairs. A robot-environment pair is not checked in the phases where that body touches that environment
body (:meth:`pipeline.scenario.schema.Scenario.robot_environment_pairs`). In the phase before a touch-down or after a
lift-off of such a pair (a swing foot and the floor) its distance is ~0 at the boundary by construction, so
within ``transition_window`` of that boundary (default: one SIP interval, ``T_k / intervals_per_phase``, the
optimizer's "transition" intervals) the required margin is 0: no penetration, instead of the pair's margin
(its own, ``[a, b, margin]`` in the scenario, or ``collision.margin``).

Distance prefilter (``exact_distances=False``, the default). The signed distance to a convex set is
1-Lipschitz, so for a capsule (segment of length L, radius r) cut into ``k`` equal pieces of length ``l = L/k``:

- against a convex environment body with exact point signed distance ``f`` (box, cylinder, sphere in closed form),
  ``d >= min_pieces (f(a) + f(b) - l) / 2 - r`` over the piece ends a, b (``f(s) >= f(a) - s`` and
  ``f(s) >= f(b) - (l - s)``);
- against another capsule, every point of a piece is within ``l/2`` of its centre, so
  ``d >= min_pieces |c_i - c_j| - l_1/2 - l_2/2 - r_1 - r_2``.

Both are lower bounds of the true distance whenever the bodies are separated (a capsule lies in the union of
its pieces' balls, resp. within the Lipschitz cone of its piece ends). The prefilter skips a sample only if
its bound exceeds ``margin_required + distance_slack > 0``, i.e. only separated bodies farther than the
margin: a skipped sample cannot be a violation, so pass/fail and the time in violation are exact. Every other
sample is evaluated with python-fcl. A pair's worst margin is exact when it is below ``distance_slack`` (its
argmin sample was evaluated) and in general whenever its minimum falls on an fcl sample; otherwise it is the
bound's minimum, a lower bound of the true worst margin, flagged ``exact = False`` in the summary.
``exact_distances=True`` evaluates every pair at every sample with fcl (the reference of the tests).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin

from pipeline import GRAVITY
from pipeline.model.contact import share_weights
from pipeline.errors import ArtifactError, InfeasibleError, McsipError, ScenarioError, unknown_name_message
from pipeline.trajectory.plan import plan_share
from pipeline.scenario.schema import POSE_COMPONENTS, SHAPES

if TYPE_CHECKING:
    from pipeline.collision.fcl_distance import FclDistance
    from pipeline.trajectory.plan import Plan
    from pipeline.scenario.schema import Contact, Scenario
    from pipeline.model.robot import RobotModel

#: Constraint families, in report order.
FAMILIES = ("joint_position", "joint_velocity", "torque", "friction", "contact_position", "contact_orientation",
            "contact_region", "collision", "contact_velocity", "force_jump", "task_pose")

#: Unit of each family's margins.
FAMILY_UNITS = {"joint_position": "rad", "joint_velocity": "-", "torque": "-", "friction": "N",
                "contact_position": "m", "contact_orientation": "rad", "contact_region": "m", "collision": "m",
                "contact_velocity": "-", "force_jump": "N", "task_pose": "m"}

#: Whether a family's failure fails the audit (see the module docstring). The ONE place to flip: the two families
#: of issue 17 report their verdict but do not gate until the SIP has contact-velocity and load-continuity rows.
GATING = {f: True for f in FAMILIES}


def default_gating(scenario) -> dict:
    """:data:`GATING` for this scenario: ``force_jump`` informs but does not gate with ``sip.load_transfer: free``."""
    return {**GATING, "force_jump": GATING["force_jump"] and scenario.sip.load_transfer != "free"}

#: Default limit of a planned force jump at a phase boundary, as a fraction of the robot's weight m g [-].
FORCE_JUMP_LIMIT = 0.05

#: Pieces per capsule in the distance lower bounds (bound slack <= L / (2 k) per capsule).
BOUND_PIECES = 4

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class AuditFailed(McsipError):
    """The plan violates at least one constraint family beyond its tolerance (raised after the reports exist).

    ``failing``: family -> its ``audit.json`` entry, for the failing families.
    """

    exit_code = 4

    def __init__(self, message: str, failing: dict | None = None):
        super().__init__(message)
        self.failing = failing or {}


@dataclass(frozen=True, kw_only=True)
class Tolerances:
    """How far below zero a margin may go before the constraint counts as violated (see the module table)."""

    # Joint position limits [rad].
    joint_position: float = 1e-6
    # Joint velocity limits, relative to the limit [-].
    joint_velocity: float = 1e-6
    # Torque limits, relative to the limit [-].
    torque: float = 1e-6
    # Unilateral and friction-cone margins, relative to the robot's weight m g [-] (so 5.6e-4 N for HRP-2).
    friction_relative_to_weight: float = 1e-6
    # Contact drift of fixed and constant translation components [m].
    contact_position: float = 1e-3
    # Contact drift of fixed and constant rotation components [rad].
    contact_orientation: float = 1e-2
    # A partially defined contact's surface frame within its environment face (pipeline.scenario.region) [m].
    contact_region: float = 1e-4
    # Collision: d >= margin_required - this [m].
    collision: float = 1e-4
    # Contact velocity, relative to its limit [-]: the SIP bounds the interpolating polynomial of each rate at the
    # limit, the true rate differs from it by the polynomial's approximation error, which this allows on top
    # (rate <= 2 x limit; the SIP's position tolerance is likewise half of contact_position).
    contact_velocity: float = 1.0
    # Force jump at a phase boundary, relative to the robot's weight m g [-] (as friction).
    force_jump_relative_to_weight: float = 1e-6
    # A pose task's frame beyond the task's own tolerance [m] (the SIP bounds it exactly at the instant, to the
    # solver's constraint tolerance on its cm rows; as contact_region).
    task_pose: float = 1e-4

    def absolute(self, weight: float) -> dict[str, float]:
        """Tolerance of every family in its margin unit; ``weight`` = m g [N]."""
        return {"joint_position": self.joint_position, "joint_velocity": self.joint_velocity,
                "torque": self.torque, "friction": self.friction_relative_to_weight * weight,
                "contact_position": self.contact_position, "contact_orientation": self.contact_orientation,
                "contact_region": self.contact_region, "collision": self.collision,
                "contact_velocity": self.contact_velocity,
                "force_jump": self.force_jump_relative_to_weight * weight, "task_pose": self.task_pose}


class Samples(NamedTuple):
    """The dense evaluation grid, sorted by (t, phase). n samples."""

    t: np.ndarray        # (n,) [s]
    phase: np.ndarray    # (n,) phase index the sample is evaluated in
    tau: np.ndarray      # (n,) normalized time in that phase, [0, 1]
    weight: np.ndarray   # (n,) [s] of motion each sample stands for (1/rate inside, 0 for added boundary samples)
    q: np.ndarray        # (n, nv) [rad, m], Pinocchio v order of the ZYX-root model
    v: np.ndarray        # (n, nv) dq/dt
    a: np.ndarray        # (n, nv) d2q/dt2


class Series(NamedTuple):
    """One family's margins at every sample: ``margin`` (n, m) in ``unit``, NaN where not applicable
    (inactive contact, unchecked pair). ``exact`` (n, m): False where the value is the prefilter's lower bound
    (collision only, None otherwise)."""

    family: str
    names: tuple[str, ...]
    margin: np.ndarray
    unit: str
    tolerance: float
    exact: np.ndarray | None = None


class ConstraintSummary(NamedTuple):
    """Worst margin of one named constraint over the motion; None fields if it never applies.
    ``exact`` is False when the worst margin is only a lower bound (distance prefilter)."""

    name: str
    worst_margin: float | None
    t_worst: float | None
    phase_worst: int | None
    time_in_violation_s: float
    exact: bool = True


class FamilySummary(NamedTuple):
    """Worst margin of a family, the constraint and time where it happens, the time where any is violated."""

    family: str
    unit: str
    tolerance: float
    passed: bool
    worst_margin: float | None
    worst_constraint: str | None
    t_worst: float | None
    phase_worst: int | None
    time_in_violation_s: float
    n_constraints: int
    n_violated: int
    constraints: tuple[ConstraintSummary, ...]
    exact: bool = True          # False if worst_margin is only a lower bound (distance prefilter)


class Violation(NamedTuple):
    """One contiguous stretch of samples where a named constraint is violated."""

    family: str
    constraint: str
    t_start: float        # [s] first violating sample
    t_end: float          # [s] last violating sample
    duration_s: float     # [s] weight of its samples
    worst_margin: float
    t_worst: float
    phase_worst: int
    interval: int         # spline interval of t_worst (in the phase the sample belongs to)
    tau_interval: float   # normalized time of t_worst in that interval, [0, 1]
    grid_gap_s: float     # [s] distance of t_worst to the nearest grid point (knots, or plan.meta grid)
    on_grid: bool         # a grid point lies in [t_start, t_end]: a check at the grid points could see it


@dataclass
class AuditResult:
    """Everything the audit found; arrays over the n samples for the plots."""

    scenario: str
    rate: float                                 # [Hz]
    samples: Samples
    phase_start: np.ndarray                     # (K+1,) [s]
    tolerances: Tolerances
    families: dict[str, FamilySummary]
    series: dict[str, Series]
    violations: list[Violation]
    grid_times: np.ndarray                      # grid points the violations are located against [s]
    grid_source: str                            # "plan.meta" or "knots"
    joint_names: tuple[str, ...]
    torque: np.ndarray                          # (n, 30) [N.m], SoT order
    torque_limit: np.ndarray                    # (30,) [N.m]
    point_names: tuple[str, ...]                # P = every (contact, point) of the scenario, "LF0.l_sole_p0"
    point_surface: tuple[str, ...]              # (P,) robot surface of each point
    forces: np.ndarray                          # (n, P, 3) [N] world, zero where inactive
    force_active: np.ndarray                    # (n, P) bool
    pair_names: tuple[str, ...]
    pair_is_self: np.ndarray                    # (n_pairs,) bool
    distance: np.ndarray                        # (n, n_pairs) [m] exact where distance_exact, else lower bound
    distance_exact: np.ndarray                  # (n, n_pairs) bool
    required_margin: np.ndarray                 # (n, n_pairs) [m], NaN where the pair is not checked
    diagnostics: dict = field(default_factory=dict)
    gating: dict = field(default_factory=lambda: dict(GATING))   # family -> whether it decides the verdict
    details: dict = field(default_factory=dict)  # family -> per-contact figures (contact_velocity, force_jump)

    @property
    def passed(self) -> bool:
        """Every gating family passes (:data:`GATING`)."""
        return all(f.passed for k, f in self.families.items() if self.gating.get(k, True))

    def failing(self) -> dict[str, FamilySummary]:
        """The gating families that fail, in report order."""
        return {k: f for k, f in self.families.items() if not f.passed and self.gating.get(k, True)}

    def failing_non_gating(self) -> dict[str, FamilySummary]:
        """The families that fail but do not gate (reported, not deciding the verdict), in report order."""
        return {k: f for k, f in self.families.items() if not f.passed and not self.gating.get(k, True)}


# ---------------------------------------------------------------------------------------------------- plan
def check_plan(plan, scenario, robot) -> None:
    """Raise :class:`ArtifactError` if ``plan`` does not fit ``scenario`` and ``robot`` (names, shapes, beta)."""
    names = tuple(robot.model.names[j] for j in range(1, robot.model.njoints))
    problems = []
    if plan.robot != robot.spec.name:
        problems.append(f"it is a plan for robot {plan.robot!r}, not {robot.spec.name!r}")
    if plan.scenario != scenario.name:
        problems.append(f"it is a plan of scenario {plan.scenario!r}, not {scenario.name!r}")
    if plan.num_phases != scenario.num_phases:
        problems.append(f"it has {plan.num_phases} phases, the scenario {scenario.num_phases}")
    if tuple(plan.dof_names) != names:
        problems.append("its DoF names differ from the robot model's")
    if plan.ctrl.shape != (plan.layout().n_ctrl, robot.nv):
        problems.append(f"its control points have shape {plan.ctrl.shape}, expected "
                        f"({plan.layout().n_ctrl}, {robot.nv})")
    if not problems:
        for k in range(scenario.num_phases):
            nc = len(scenario.phases[k].contacts)
            b = np.asarray(plan.beta[k])
            if b.shape != (nc, 2):
                problems.append(f"beta of phase {k} has shape {b.shape}, expected ({nc}, 2)")
            elif plan_share(scenario) == "beta" and (not np.all(np.isfinite(b)) or np.any(b <= 0)):
                problems.append(f"beta of phase {k} must be finite and > 0, got {b.tolist()}")
            elif plan_share(scenario) == "gamma" and (not np.all(np.isfinite(b)) or np.any(b < 0)
                                                       or np.all(b == 0, axis=0).any()):
                problems.append(f"the contact weights (gamma) of phase {k} must be finite, >= 0 and not all zero "
                                f"at a phase end, got {b.tolist()}")
        if not np.all(np.isfinite(plan.ctrl)):
            problems.append("its control points are not all finite")
    if problems:
        raise ArtifactError(f"plan does not fit scenario {scenario.name!r}: " + "; ".join(problems))


def dense_samples(plan, rate: float) -> Samples:
    """The grid ``i / rate`` on [0, T] plus both sides of every phase boundary, with q, v, a (see module)."""
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be a finite number > 0 [Hz], got {rate!r}")
    starts = plan.phase_start
    T, K = float(starts[-1]), plan.num_phases
    n = int(math.floor(T * rate + 1e-9))
    t_grid = np.arange(n + 1) / rate
    if T - t_grid[-1] > 1e-9 / rate:
        t_grid = np.append(t_grid, T)
    ph_grid = np.clip(np.searchsorted(starts, t_grid, side="right") - 1, 0, K - 1)
    cell = np.diff(t_grid)                                   # Voronoi cells: the weights sum to T
    w_grid = 0.5 * (np.concatenate(([0.0], cell)) + np.concatenate((cell, [0.0])))
    t_extra, ph_extra = [], []
    for k in range(K):
        for tb in (starts[k], starts[k + 1]):
            close = np.abs(t_grid - tb) < 1e-9 / rate
            if not np.any(close & (ph_grid == k)):
                t_extra.append(tb)
                ph_extra.append(k)
    t = np.concatenate((t_grid, t_extra))
    phase = np.concatenate((ph_grid, np.array(ph_extra, dtype=int)))
    weight = np.concatenate((w_grid, np.zeros(len(t_extra))))
    order = np.lexsort((phase, t))
    return samples_at(plan, np.minimum(t[order], T), phase[order], weight[order])


def samples_at(plan, t: np.ndarray, phase: np.ndarray, weight: np.ndarray) -> Samples:
    """Samples of ``plan`` at times ``t`` (n,) [s] in phases ``phase`` (n,), weighing ``weight`` (n,) [s]: tau of
    each in its phase, and q, v, a from the plan's splines (scipy's B-spline, independent of the optimizer's)."""
    from scipy.interpolate import BSpline

    tau = np.clip((t - plan.phase_start[phase]) / plan.durations[phase], 0.0, 1.0)
    spline = BSpline(plan.layout().knots, plan.ctrl, 3, extrapolate=True)
    q, v, a = spline(t), spline(t, nu=1), spline(t, nu=2)
    return Samples(t=t, phase=phase, tau=tau, weight=weight, q=q, v=v, a=a)


# ------------------------------------------------------------------------------------------------ geometry
def _box_sd(x: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Signed distance of points ``x`` (..., 3) (box frame) to a solid box of half extents ``half`` [m]."""
    d = np.abs(x) - half
    return np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(d.max(axis=-1), 0.0)


def _cylinder_sd(x: np.ndarray, radius: float, half: float) -> np.ndarray:
    """Signed distance of points ``x`` (..., 3) (cylinder frame, axis z) to a solid cylinder [m]."""
    dr = np.hypot(x[..., 0], x[..., 1]) - radius
    dz = np.abs(x[..., 2]) - half
    return np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0)) + np.minimum(np.maximum(dr, dz), 0.0)


def _sphere_sd(x: np.ndarray, radius: float) -> np.ndarray:
    """Signed distance of points ``x`` (..., 3) (sphere frame, centre at the origin) to a solid sphere [m]."""
    return np.linalg.norm(x, axis=-1) - radius


def _environment_sd(env, x: np.ndarray) -> np.ndarray:
    """Signed distance of points ``x`` (..., 3) (``env``'s body frame) to the environment body ``env`` [m]."""
    if env.shape == "box":
        return _box_sd(x, env.half_extents())
    if env.shape == "cylinder":
        return _cylinder_sd(x, float(env.radius), 0.5 * float(env.length))
    if env.shape == "sphere":
        return _sphere_sd(x, float(env.radius))
    raise ScenarioError(unknown_name_message("environment shape", env.shape, SHAPES))


class DistanceBounds:
    """Conservative lower bounds of the pair distances from link placements (see the module docstring).

    ``spec``: robot description (``capsules``); ``scenario``: environment and pairs; ``link_names``: order of
    the links in the placements given to :meth:`lower_bounds`.
    """

    def __init__(self, spec, scenario, link_names, *, pieces: int = BOUND_PIECES):
        self.pieces = int(pieces)
        caps = list(spec.capsules)
        self._cap_link = np.array([list(link_names).index(c.link) for c in caps])
        self._p0 = np.array([c.p_from for c in caps], dtype=float)          # (nc, 3) link frame
        self._p1 = np.array([c.p_to for c in caps], dtype=float)
        self._r = np.array([c.radius for c in caps], dtype=float)
        self._L = np.linalg.norm(self._p1 - self._p0, axis=1)               # (nc,)
        body_caps: dict[str, list[int]] = {}
        for i, c in enumerate(caps):
            body_caps.setdefault(c.body, []).append(i)
        self._env = scenario.environment
        col = scenario.collision
        self.pairs = tuple(col.robot_environment) + tuple(col.self_pairs)
        self._pair_prims = []
        for a, b in self.pairs:
            if b in self._env:
                self._pair_prims.append([(i, b) for i in body_caps[a]])
            else:
                self._pair_prims.append([(i, j) for i in body_caps[a] for j in body_caps[b]])

    def lower_bounds(self, H: np.ndarray) -> np.ndarray:
        """Lower bounds of every pair's signed distance [m], shape (n, n_pairs); ``H`` (n, n_links, 4, 4)."""
        k = self.pieces
        Hc = H[:, self._cap_link]                                           # (n, nc, 4, 4)
        R, p = Hc[..., :3, :3], Hc[..., :3, 3]
        a = np.einsum("ncij,cj->nci", R, self._p0) + p                      # (n, nc, 3) world
        b = np.einsum("ncij,cj->nci", R, self._p1) + p
        s = np.linspace(0.0, 1.0, k + 1)
        ends = a[:, :, None] + s[None, None, :, None] * (b - a)[:, :, None]  # (n, nc, k+1, 3)
        centres = 0.5 * (ends[:, :, 1:] + ends[:, :, :-1])                  # (n, nc, k, 3)
        half_piece = 0.5 * self._L / k                                      # (nc,)
        out = np.empty((H.shape[0], len(self.pairs)))
        for n_pair, prims in enumerate(self._pair_prims):
            best = None
            for i, other in prims:
                if isinstance(other, str):
                    env = self._env[other]
                    Re, pe = env.pose.rotation(), env.pose.translation()
                    x = (ends[:, i] - pe) @ Re                              # (n, k+1, 3) body frame
                    f = _environment_sd(env, x)                             # (n, k+1)
                    lb = (0.5 * (f[:, 1:] + f[:, :-1]) - half_piece[i]).min(axis=1) - self._r[i]
                else:
                    j = other
                    dc = np.linalg.norm(centres[:, i, :, None] - centres[:, j, None, :], axis=-1)   # (n, k, k)
                    lb = dc.min(axis=(1, 2)) - half_piece[i] - half_piece[j] - self._r[i] - self._r[j]
                best = lb if best is None else np.minimum(best, lb)
            out[:, n_pair] = best
        return out


def _pair_distance_models(spec, scenario, full):
    """One :class:`FclDistance` per pair (its bodies' capsules only) and the indices of its links in
    ``full.link_names``: python-fcl on one pair without placing every capsule."""
    from pipeline.collision.fcl_distance import FclDistance

    models = []
    for a, b in full.pairs:
        sub_spec = dataclasses.replace(spec, capsules=tuple(c for c in spec.capsules if c.body in (a, b)))
        env_pair = b in scenario.environment
        col = dataclasses.replace(scenario.collision, robot_environment=((a, b),) if env_pair else (),
                                  self_pairs=() if env_pair else ((a, b),))
        fd = FclDistance(sub_spec, dataclasses.replace(scenario, collision=col))
        models.append((fd, np.array([full.link_names.index(n) for n in fd.link_names])))
    return models


def required_margins(scenario, samples: Samples, phase_start, durations, intervals_per_phase: int, pairs,
                     transition_window: float | None = None) -> np.ndarray:
    """Margin each pair must keep at each sample [m], shape (n, n_pairs); NaN where the pair is not checked.

    ``pairs``: the (a, b) body pairs, robot-environment then self; each needs its margin
    (:meth:`pipeline.scenario.schema.CollisionSettings.pair_margin`: its own or ``collision.margin``).
    A robot-environment pair checked in phase k but not in k-1 (lift-off) or k+1 (touch-down) needs only 0
    within ``transition_window`` [s] (default one spline interval of phase k) of that boundary.
    """
    K = scenario.num_phases
    checked = np.zeros((K, len(pairs)), dtype=bool)
    n_env = len(scenario.collision.robot_environment)
    for k in range(K):
        env_k = set(scenario.robot_environment_pairs(k))
        checked[k, :n_env] = [p in env_k for p in pairs[:n_env]]
        checked[k, n_env:] = True
    pair_margin = np.array([scenario.collision.pair_margin(a, b) for a, b in pairs], dtype=float)   # (n_pairs,)
    req = np.where(checked[samples.phase], pair_margin, np.nan)                  # (n, n_pairs)
    for k in range(K):
        w = durations[k] / intervals_per_phase if transition_window is None else float(transition_window)
        in_k = samples.phase == k
        for p in range(n_env):
            if not checked[k, p]:
                continue
            near = np.zeros(samples.t.size, dtype=bool)
            if k > 0 and not checked[k - 1, p]:
                near |= samples.t <= phase_start[k] + w
            if k < K - 1 and not checked[k + 1, p]:
                near |= samples.t >= phase_start[k + 1] - w
            req[in_k & near, p] = 0.0
    return req


# ------------------------------------------------------------------------------------------------- summary
def summarize(series: Series, samples: Samples) -> FamilySummary:
    """Worst margins and time in violation of one family (see :class:`FamilySummary`)."""
    M = series.margin
    n, m = M.shape
    valid = ~np.isnan(M)
    viol = valid & (np.where(valid, M, 0.0) < -series.tolerance)              # (n, m)
    cons = []
    for j in range(m):
        if not valid[:, j].any():
            cons.append(ConstraintSummary(series.names[j], None, None, None, 0.0))
            continue
        i = int(np.nanargmin(M[:, j]))
        exact = True if series.exact is None else bool(series.exact[i, j])
        cons.append(ConstraintSummary(series.names[j], float(M[i, j]), float(samples.t[i]),
                                      int(samples.phase[i]), float(samples.weight[viol[:, j]].sum()), exact))
    worst = [c for c in cons if c.worst_margin is not None]
    w = min(worst, key=lambda c: c.worst_margin) if worst else None
    return FamilySummary(exact=w.exact if w else True,
        family=series.family, unit=series.unit, tolerance=series.tolerance, passed=not viol.any(),
        worst_margin=w.worst_margin if w else None, worst_constraint=w.name if w else None,
        t_worst=w.t_worst if w else None, phase_worst=w.phase_worst if w else None,
        time_in_violation_s=float(samples.weight[viol.any(axis=1)].sum()), n_constraints=m,
        n_violated=int(viol.any(axis=0).sum()), constraints=tuple(cons))


def violation_stretches(series: Series, samples: Samples, layout, grid_times: np.ndarray) -> list[Violation]:
    """Every contiguous stretch of violating samples of every named constraint of ``series``."""
    M = series.margin
    valid = ~np.isnan(M)
    viol = valid & (np.where(valid, M, 0.0) < -series.tolerance)
    out = []
    for j in np.flatnonzero(viol.any(axis=0)):
        v = viol[:, j].astype(np.int8)
        edges = np.diff(np.concatenate(([0], v, [0])))
        for s0, s1 in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            i = s0 + int(np.argmin(M[s0:s1, j]))
            ti = float(samples.t[i])
            m_int = layout.intervals_per_phase
            jj = int(samples.phase[i]) * m_int + min(int(samples.tau[i] * m_int), m_int - 1)
            tj = samples.tau[i] * m_int - (jj - int(samples.phase[i]) * m_int)   # in the sample's own phase
            t0, t1 = float(samples.t[s0]), float(samples.t[s1 - 1])
            gap = float(np.min(np.abs(grid_times - ti))) if grid_times.size else float("nan")
            eps = 1e-9 * max(1.0, layout.total_time)
            on_grid = bool(np.any((grid_times >= t0 - eps) & (grid_times <= t1 + eps)))
            out.append(Violation(series.family, series.names[j], t0, t1, float(samples.weight[s0:s1].sum()),
                                 float(M[i, j]), ti, int(samples.phase[i]), int(jj), float(tj), gap, on_grid))
    return out


# ------------------------------------------------------------------------------------------------ the audit
def audit_plan(plan: Plan, scenario: Scenario, robot: RobotModel, *, rate: float = 1000.0,
               tolerances: Tolerances | None = None,
               exact_distances: bool = False, distance_slack: float = 0.02,
               transition_window: float | None = None, force_jump_limit: float = FORCE_JUMP_LIMIT,
               gating: dict | None = None) -> AuditResult:
    """Evaluate ``plan`` (:class:`pipeline.trajectory.plan.Plan`) of ``scenario`` for ``robot`` (ZYX-root
    :class:`~pipeline.model.robot.RobotModel`) at ``rate`` [Hz]; see the module docstring.

    ``exact_distances``: python-fcl on every pair at every sample instead of the prefilter.
    ``distance_slack`` [m] > 0: with the prefilter, a pair whose distance bound exceeds its required margin by
    more than this is not evaluated at that sample (it cannot be in violation there).
    ``transition_window`` [s]: see :func:`required_margins`.
    ``force_jump_limit`` [-]: largest force jump of a contact at a phase boundary, fraction of m g.
    ``gating``: family -> whether it decides the verdict (default :func:`default_gating`; missing families gate).
    Raises :class:`ArtifactError` if the plan does not fit the scenario.
    """
    from pipeline.collision.fcl_distance import FclDistance

    t_start = time.perf_counter()
    if robot.root != "zyx":
        raise ValueError(f"the audit needs the 'zyx' root model, got {robot.root!r}")
    if not distance_slack > 0:
        raise ValueError(f"distance_slack must be > 0 [m], got {distance_slack!r}")
    tol = tolerances or Tolerances()
    check_plan(plan, scenario, robot)
    layout = plan.layout()
    mass = float(sum(i.mass for i in robot.model.inertias))
    abs_tol = tol.absolute(mass * GRAVITY)
    S = dense_samples(plan, rate)
    fd = FclDistance(robot.spec, scenario)
    t_dyn = time.perf_counter()
    dyn = _dynamics(plan, scenario, robot, S, fd.link_names)
    t_dist = time.perf_counter()

    out = _joint_series(scenario, robot, S, dyn["tau"], abs_tol)
    contact, details = _contact_series(plan, scenario, S, dyn, abs_tol, mass=mass, force_jump_limit=force_jump_limit)
    out.update(contact)
    out["collision"], req, dist, exact, n_fcl = _collision_series(
        plan, scenario, robot, S, fd, dyn["H"], abs_tol, transition_window=transition_window,
        exact_distances=exact_distances, distance_slack=distance_slack)
    checked = ~np.isnan(req)
    t_sum = time.perf_counter()

    out["task_pose"], task_samples, details["task_pose"] = _task_poses(plan, scenario, robot, abs_tol)
    # a force jump lasts no time, a task is an instant: their samples weigh 0 s
    own = {"force_jump": S._replace(weight=np.zeros_like(S.weight)), "task_pose": task_samples}
    families = {f: summarize(out[f], own.get(f, S)) for f in FAMILIES}
    grid_times, grid_source = _constraint_grid(plan, layout)
    violations = [v for f in FAMILIES for v in violation_stretches(out[f], own.get(f, S), layout, grid_times)]
    n_env = len(scenario.collision.robot_environment)
    t_end = time.perf_counter()
    diagnostics = {
        "base_wrench_residual": dyn["base_residual"],
        "robot_weight_N": mass * GRAVITY,
        "n_samples": int(S.t.size),
        "distance": {"prefilter": not exact_distances, "slack_m": float(distance_slack),
                     "bound_pieces": BOUND_PIECES, "checked_entries": int(checked.sum()),
                     "fcl_evaluations": int(n_fcl)},
        "wall_time_s": {"total": t_end - t_start, "samples": t_dyn - t_start, "dynamics": t_dist - t_dyn,
                        "distances": t_sum - t_dist, "summary": t_end - t_sum},
    }
    return AuditResult(
        scenario=scenario.name, rate=float(rate), samples=S, phase_start=plan.phase_start, tolerances=tol,
        families=families, series=out, violations=violations, grid_times=grid_times, grid_source=grid_source,
        joint_names=tuple(robot.joint_names), torque=dyn["tau"],
        torque_limit=np.asarray(robot.torque_limit, dtype=float),
        point_names=dyn["point_names"], point_surface=dyn["point_surface"], forces=dyn["forces"],
        force_active=dyn["active"], pair_names=tuple(fd.names), pair_is_self=np.arange(len(fd.pairs)) >= n_env,
        distance=dist, distance_exact=exact, required_margin=req, diagnostics=diagnostics,
        gating={f: bool((default_gating(scenario) if gating is None else gating).get(f, True)) for f in FAMILIES},
        details=details)


def _series(family: str, names, margin: np.ndarray, abs_tol: dict[str, float],
            exact: np.ndarray | None = None) -> Series:
    """The :class:`Series` of ``family``: its unit (:data:`FAMILY_UNITS`) and its tolerance in that unit
    (``abs_tol``, :meth:`Tolerances.absolute`)."""
    return Series(family, tuple(names), margin, FAMILY_UNITS[family], abs_tol[family], exact)


def _joint_series(scenario: Scenario, robot: RobotModel, S: Samples, tau: np.ndarray,
                  abs_tol: dict[str, float]) -> dict[str, Series]:
    """The joint families over the samples, one column per actuated joint: ``joint_position`` ``min(q - lower,
    upper - q)`` [rad] (the scenario's limits: the robot's, tightened by joint_bounds), ``joint_velocity``
    ``1 - |dq/dt| / velocity_limit`` [-] and ``torque`` ``1 - |tau| / torque_limit`` [-] (``tau`` (n, 30) [N.m]
    from :func:`_dynamics`)."""
    jn = tuple(robot.joint_names)
    qa, va = S.q[:, robot.q_index], S.v[:, robot.v_index]
    q_lower, q_upper = scenario.joint_limits(robot)                   # the robot's, tightened by joint_bounds
    return {
        "joint_position": _series("joint_position", jn, np.minimum(qa - q_lower, q_upper - qa), abs_tol),
        "joint_velocity": _series("joint_velocity", jn, 1.0 - np.abs(va) / robot.velocity_limit, abs_tol),
        "torque": _series("torque", jn, 1.0 - np.abs(tau) / robot.torque_limit, abs_tol),
    }


def _contact_series(plan: Plan, scenario: Scenario, S: Samples, dyn: dict, abs_tol: dict[str, float], *, mass: float,
                    force_jump_limit: float) -> tuple[dict[str, Series], dict]:
    """The contact families over the samples: ``friction``, ``contact_position``, ``contact_orientation``,
    ``contact_region``, ``contact_velocity`` and ``force_jump`` (limit ``force_jump_limit`` x m g, ``mass``
    [kg]), from the forces and surface placements of :func:`_dynamics`; and the ``details`` of
    :class:`AuditResult`: the contact-velocity and force-jump limits and figures per contact."""
    drift_pos, drift_rot = _contact_drift(scenario, S, dyn["surface_R"], dyn["surface_p"])
    out = {
        "friction": _series("friction", dyn["friction_names"], dyn["friction"], abs_tol),
        "contact_position": _series("contact_position", *drift_pos, abs_tol),
        "contact_orientation": _series("contact_orientation", *drift_rot, abs_tol),
        "contact_region": _series("contact_region", *_contact_region(scenario, S, dyn["surface_p"]), abs_tol),
    }
    vel_names, vel_margin, vel_details = _contact_velocity(scenario, S, dyn["surface_R"], dyn["surface_p"],
                                                           dyn["surface_v"], abs_tol["contact_velocity"])
    out["contact_velocity"] = _series("contact_velocity", vel_names, vel_margin, abs_tol)
    jump_limit = float(force_jump_limit) * mass * GRAVITY
    jump_names, jump_margin, jump_details = _force_jumps(scenario, S, plan.phase_start, dyn, jump_limit,
                                                         mass * GRAVITY, abs_tol["force_jump"])
    out["force_jump"] = _series("force_jump", jump_names, jump_margin, abs_tol)
    details = {"contact_velocity": {"limit": {"linear_m_s": float(scenario.contact_velocity_limit[0]),
                                              "angular_rad_s": float(scenario.contact_velocity_limit[1])},
                                    "contacts": vel_details},
               "force_jump": {"limit_N": jump_limit, "limit_fraction_of_weight": float(force_jump_limit),
                              "contacts": jump_details}}
    return out, details


def _collision_series(plan: Plan, scenario: Scenario, robot: RobotModel, S: Samples, fd: FclDistance, H: np.ndarray,
                      abs_tol: dict[str, float], *,
                      transition_window: float | None, exact_distances: bool,
                      distance_slack: float) -> tuple[Series, np.ndarray, np.ndarray, np.ndarray, int]:
    """The ``collision`` family: ``d - margin_required`` [m] of every pair of ``fd`` (robot-environment, then
    self) at every sample where it is checked (:func:`required_margins`), distances by :func:`_distances` from
    the link placements ``H``. Returns the series, the required margins (n, n_pairs) [m] (NaN: unchecked), the
    distances (n, n_pairs) [m], where they are exact (n, n_pairs) and the number of fcl pair evaluations."""
    req = required_margins(scenario, S, plan.phase_start, plan.durations, plan.intervals_per_phase, fd.pairs,
                           transition_window)
    dist, exact, n_fcl = _distances(robot.spec, scenario, fd, H, req, exact=exact_distances,
                                    slack=distance_slack)
    checked = ~np.isnan(req)
    series = _series("collision", fd.names, np.where(checked, dist - np.nan_to_num(req), np.nan), abs_tol,
                     exact=exact | ~checked)
    return series, req, dist, exact, n_fcl


def _task_poses(plan: Plan, scenario: Scenario, robot: RobotModel,
                abs_tol: dict[str, float]) -> tuple[Series, Samples, dict]:
    """The ``task_pose`` family (module docstring): its series over its own samples, one per pose task at the
    task's instant (margin (nt, 3 nt) [m], task i's x, y, z in columns 3 i .. 3 i + 2, NaN elsewhere), those
    samples (weight 0 s) and the per-task details."""
    tasks = scenario.tasks
    n = len(tasks)
    t = np.array([task.time(plan.durations) for task in tasks], dtype=float)
    S = samples_at(plan, t, np.array([task.phase for task in tasks], dtype=int), np.zeros(n))
    q = S.q.reshape(n, plan.ctrl.shape[1])
    margin = np.full((n, 3 * n), np.nan)
    data, names, details = robot.model.createData(), [], {}
    for i, task in enumerate(tasks):
        pin.framesForwardKinematics(robot.model, data, q[i])
        p = np.array(data.oMf[robot.frame_id(task.frame)].translation)
        err = np.abs(p - np.asarray(task.position, dtype=float))                 # (3,) [m]
        margin[i, 3 * i: 3 * i + 3] = task.tolerance - err
        names += [f"{task.name}.{a}" for a in "xyz"]
        a = int(np.argmax(err))
        details[task.name] = {"frame": task.frame, "t": round(float(t[i]), 6), "phase": task.phase,
                              "fraction": task.fraction, "target": [float(x) for x in task.position],
                              "position": [round(float(x), 6) for x in p], "worst_error_m": round(float(err[a]), 9),
                              "axis": "xyz"[a], "tolerance_m": task.tolerance,
                              "pass": bool(err[a] <= task.tolerance + abs_tol["task_pose"])}
    return _series("task_pose", names, margin, abs_tol), S, {"tasks": details}


def _constraint_grid(plan: Plan, layout) -> tuple[np.ndarray, str]:
    """The times [s] at which the plan's own constraints were imposed, to say whether a violation is on them or
    between them, and where that came from: the plan's ``constraint_grid`` (a grid transcription), else its knots."""
    grid = plan.meta.get("constraint_grid") if isinstance(plan.meta, dict) else None
    if grid is not None:
        return np.asarray(grid, dtype=float).reshape(-1), "plan.meta"
    return np.concatenate((layout.interval_start, [layout.total_time])), "knots"


def _dynamics(plan, scenario, robot, S: Samples, link_names) -> dict:
    """Pinocchio pass (one loop over the samples of each phase) and the Appendix A forces, in numpy.

    Returns ``tau`` (n, 30) [N.m] SoT order; ``forces`` (n, P, 3) [N] world and ``active`` (n, P) for every
    (contact, point) of the scenario (``point_names``, ``point_surface``); ``friction`` (n, 2 P) margins
    [N] named ``friction_names``; ``surface_R`` / ``surface_p``: contact -> (n, 3, 3) / (n, 3) surface frame
    placements, NaN outside its phases; ``surface_v``: contact -> (n, 6) its frame's velocity ``J v``
    (LOCAL_WORLD_ALIGNED: origin velocity [m/s], angular velocity [rad/s], world), NaN outside its phases;
    ``H`` (n, n_links, 4, 4) placements of ``link_names``;
    ``base_residual``: max |rnea - sum J^T F| over the six root DoFs [N, N.m].
    """
    model, data = robot.model, robot.model.createData()
    mass = float(sum(i.mass for i in model.inertias))
    g_vec = np.array(model.gravity.linear, dtype=float)
    vi = np.asarray(robot.v_index)
    link_ids = [model.getFrameId(nm) for nm in link_names]
    out = _dynamics_arrays(scenario, S.t.size, vi.size, len(link_ids))
    point_col = {nm: i for i, nm in enumerate(out["point_names"])}
    for k in range(plan.num_phases):
        sel = np.flatnonzero(S.phase == k)
        if sel.size == 0:
            continue
        pcs = scenario.phase_contacts(k)
        kin = _phase_kinematics(robot, data, S, sel, pcs, link_ids, out["H"])
        for i, c in enumerate(pcs):
            out["surface_R"][c.name][sel], out["surface_p"][c.name][sel] = kin.Rs[:, i], kin.ps[:, i]
            out["surface_v"][c.name][sel] = kin.Vs[:, i]
        F, Re, mu = _phase_contact_forces(plan, scenario, S, sel, k, pcs, kin, mass, g_vec)
        tau_full = kin.D - np.einsum("npiv,npi->nv", kin.J, F)             # (m_k, nv) rnea - sum J^T F
        out["tau"][sel] = tau_full[:, vi]
        out["base_residual"] = max(out["base_residual"], float(np.abs(tau_full[:, :6]).max()))
        cols = [point_col[f"{c.name}.{p}"] for c in pcs for p in c.points]
        out["forces"][np.ix_(sel, cols)] = F
        out["active"][np.ix_(sel, cols)] = True
        Fl = np.einsum("pji,npj->npi", Re, F)                              # (m_k, np, 3) R_e^T F
        out["friction"][np.ix_(sel, [2 * c for c in cols])] = Fl[..., 2]
        out["friction"][np.ix_(sel, [2 * c + 1 for c in cols])] = mu * Fl[..., 2] - np.hypot(Fl[..., 0],
                                                                                               Fl[..., 1])
    return out


def _dynamics_arrays(scenario: Scenario, n: int, n_act: int, n_links: int) -> dict:
    """The arrays :func:`_dynamics` fills, over ``n`` samples: ``tau`` (n, ``n_act``), ``forces`` (n, P, 3) zero
    and ``active`` (n, P) False where a point is not in contact, ``friction`` (n, 2 P) and the surface frames
    NaN outside their phases, ``H`` (n, ``n_links``, 4, 4); with the names of the P (contact, point) pairs
    (``"LF0.l_sole_p0"``), their surfaces and the friction margins (``<point>.normal``, ``<point>.cone``)."""
    contacts = list(scenario.contacts.values())
    point_names = tuple(f"{c.name}.{p}" for c in contacts for p in c.points)
    friction_names = tuple(f"{nm}.{tag}" for nm in point_names for tag in ("normal", "cone"))
    return {
        "tau": np.empty((n, n_act)), "forces": np.zeros((n, len(point_names), 3)),
        "active": np.zeros((n, len(point_names)), dtype=bool), "point_names": point_names,
        "point_surface": tuple(c.surface for c in contacts for _ in c.points),
        "friction_names": friction_names, "friction": np.full((n, len(friction_names)), np.nan),
        "surface_R": {c.name: np.full((n, 3, 3), np.nan) for c in contacts},
        "surface_p": {c.name: np.full((n, 3), np.nan) for c in contacts},
        "surface_v": {c.name: np.full((n, 6), np.nan) for c in contacts},
        "H": np.empty((n, n_links, 4, 4)), "base_residual": 0.0,
    }


class _PhaseKinematics(NamedTuple):
    """Pinocchio's figures at the m samples of one phase, world frame (np: the phase's contact points, ns: its
    contacts' surface frames)."""

    D: np.ndarray      # (m, nv) rnea(q, v, a) [N, N.m]
    dh: np.ndarray     # (m, 6) d/dt [m c' ; L_G] [N, N.m]
    com: np.ndarray    # (m, 3) centre of mass [m]
    P: np.ndarray      # (m, np, 3) contact points [m]
    J: np.ndarray      # (m, np, 3, nv) their LOCAL_WORLD_ALIGNED Jacobians
    Rs: np.ndarray     # (m, ns, 3, 3) surface frame rotations
    ps: np.ndarray     # (m, ns, 3) surface frame origins [m]
    Vs: np.ndarray     # (m, ns, 6) surface frame velocities J v [m/s, rad/s]


def _phase_kinematics(robot: RobotModel, data: pin.Data, S: Samples, sel: np.ndarray, pcs: tuple[Contact, ...],
                      link_ids: list[int], H: np.ndarray) -> _PhaseKinematics:
    """One Pinocchio pass over the samples ``sel`` of a phase whose contacts are ``pcs``: RNEA, centroidal momentum
    rate, frame placements and Jacobians (:class:`_PhaseKinematics`); the placements of the links ``link_ids`` go
    into ``H[sel]`` (n, n_links, 4, 4)."""
    model, nv = robot.model, robot.nv
    pids = [robot.frame_id(p) for c in pcs for p in c.points]
    sids = [robot.frame_id(c.surface) for c in pcs]
    m_k, npt = sel.size, len(pids)
    D = np.empty((m_k, nv))
    dh = np.empty((m_k, 6))                                            # d/dt [m c' ; L_G], world
    com = np.empty((m_k, 3))
    P = np.empty((m_k, npt, 3))                                        # contact points, world
    J = np.empty((m_k, npt, 3, nv))                                    # their LOCAL_WORLD_ALIGNED Jacobians
    Rs = np.empty((m_k, len(sids), 3, 3))
    ps = np.empty((m_k, len(sids), 3))
    Vs = np.empty((m_k, len(sids), 6))                                 # surface frame velocities J v
    rnea, ctv = pin.rnea, pin.computeCentroidalMomentumTimeVariation
    jacobians, frames, frame_jac = pin.computeJointJacobians, pin.updateFramePlacements, pin.getFrameJacobian
    for r, s in enumerate(sel):
        qs, vs, as_ = S.q[s], S.v[s], S.a[s]
        D[r] = rnea(model, data, qs, vs, as_)
        ctv(model, data, qs, vs, as_)
        dh[r, :3], dh[r, 3:] = data.dhg.linear, data.dhg.angular
        com[r] = data.com[0]
        jacobians(model, data, qs)
        frames(model, data)
        oMf = data.oMf
        for i, f in enumerate(link_ids):
            H[s, i] = oMf[f].homogeneous
        for i, f in enumerate(sids):
            Rs[r, i], ps[r, i] = oMf[f].rotation, oMf[f].translation
            Vs[r, i] = frame_jac(model, data, f, _LWA) @ vs
        for i, f in enumerate(pids):
            P[r, i] = oMf[f].translation
            J[r, i] = frame_jac(model, data, f, _LWA)[:3]
    return _PhaseKinematics(D, dh, com, P, J, Rs, ps, Vs)


def _phase_contact_forces(plan: Plan, scenario: Scenario, S: Samples, sel: np.ndarray, k: int,
                          pcs: tuple[Contact, ...], kin: _PhaseKinematics, mass: float,
                          g_vec: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Appendix A about the centre of mass at the samples ``sel`` of phase ``k``: the wrench the contacts
    ``pcs`` must supply, ``w = [m (c'' - g) ; dL_G/dt]`` (``mass`` [kg], ``g_vec`` (3,) [m/s^2]), shared by
    the plan's contact weights (:func:`_point_forces`). Returns the point forces F (m, np, 3) [N] world, each
    point's environment frame ``R_e`` (np, 3, 3) (z: the contact normal) and friction coefficient (np,)."""
    gamma = share_weights(plan.beta_at(k, S.tau[sel]), plan_share(scenario))[0]   # (m_k, nc) weights
    point_c = np.repeat(np.arange(len(pcs)), [len(c.points) for c in pcs])
    Re = np.array([c.target.rotation() for c in pcs])[point_c]         # (np, 3, 3) z = contact normal
    mu = np.array([c.friction for c in pcs])[point_c]
    w = np.concatenate((kin.dh[:, :3] - mass * g_vec, kin.dh[:, 3:]), axis=1)  # (m_k, 6) wrench about c, world
    F = _point_forces(pcs, gamma[:, point_c], Re, kin.P - kin.com[:, None, :], w, phase=k)
    return F, Re, mu


def _point_forces(pcs, gamma: np.ndarray, Re: np.ndarray, r: np.ndarray, w: np.ndarray, *, phase: int) -> np.ndarray:
    """The contact point forces of Appendix A, re-derived for the audit (no code shared with the planner's
    kernel): F = W^-1 G^T Psi^-1 w, Psi = sum_i G_i W_i^-1 G_i^T, G_i = [I ; [r_i]x], W_i^-1 = gamma_c R_e diag(1 /
    alpha, 1 / alpha, 1) R_e^T, about the centre of mass. ``pcs`` the phase's contacts, ``gamma`` (m, np) each
    point's contact weight, ``Re`` (np, 3, 3) each point's environment frame (z: the contact normal), ``r`` (m,
    np, 3) the points relative to the centre of mass [m], ``w`` (m, 6) the wrench the contacts must supply about
    it [N, N.m], world. Returns F (m, np, 3) [N], world."""
    npt = Re.shape[0]
    point_c = np.repeat(np.arange(len(pcs)), [len(c.points) for c in pcs])
    alpha = np.array([c.alpha for c in pcs])[point_c]
    diag = np.stack((1.0 / alpha, 1.0 / alpha, np.ones(npt)), axis=-1)   # (np, 3)
    Winv = np.einsum("pij,pj,pkj->pik", Re, diag, Re)[None] * gamma[:, :, None, None]  # (m, np, 3, 3)
    G = np.zeros((r.shape[0], npt, 6, 3))                              # G_i = [I ; [r_i]x]
    G[:, :, :3, :] = np.eye(3)
    G[:, :, 3:, :] = _skew(r)
    GW = G @ Winv                                                      # (m, np, 6, 3)
    Psi = np.einsum("npij,npkj->nik", GW, G)                           # (m, 6, 6)
    try:
        lam = np.linalg.solve(Psi, w[..., None])[..., 0]               # (m, 6)
    except np.linalg.LinAlgError:
        raise InfeasibleError(f"phase {phase}: the contacts {[c.name for c in pcs]} cannot carry an arbitrary "
                              f"wrench (singular Psi)") from None
    return np.einsum("npij,ni->npj", GW, lam)                          # (m, np, 3) = W^-1 G^T lambda


def _distances(spec, scenario, fd, H, req, *, exact: bool, slack: float):
    """Signed distances [m] of every pair at every sample where it is checked (``req`` not NaN).

    Returns ``dist`` (n, n_pairs): python-fcl where ``is_exact``, else the prefilter's lower bound (then
    ``> req + slack``; NaN where unchecked), ``is_exact`` (n, n_pairs) and the number of fcl pair evaluations.
    With the prefilter, a sample needing more than a fifth of the pairs gets one all-pairs call (cheaper).
    """
    n, n_pairs = req.shape
    checked = ~np.isnan(req)
    dist = np.full((n, n_pairs), np.nan)
    is_exact = np.zeros((n, n_pairs), dtype=bool)
    if n_pairs == 0:
        return dist, is_exact, 0
    if exact:
        rows = np.flatnonzero(checked.any(axis=1))
        for s in rows:
            dist[s] = fd.distances(H[s])
        is_exact[rows] = True
        dist[~checked] = np.nan
        return dist, is_exact & checked, rows.size * n_pairs
    bounds = DistanceBounds(spec, scenario, fd.link_names).lower_bounds(H)    # (n, n_pairs)
    need = checked & (bounds - np.nan_to_num(req) <= slack)
    dist[checked] = bounds[checked]
    n_fcl = 0
    per_pair = _pair_distance_models(spec, scenario, fd)
    many = need.sum(axis=1) * 5 >= n_pairs
    for s in np.flatnonzero(many):
        dist[s, checked[s]] = fd.distances(H[s])[checked[s]]
        is_exact[s] = checked[s]
        n_fcl += n_pairs
    for p, (sub, links) in enumerate(per_pair):
        for s in np.flatnonzero(need[:, p] & ~many):
            dist[s, p] = sub.distances(H[s][links])[0]
            is_exact[s, p] = True
            n_fcl += 1
    return dist, is_exact, n_fcl


def _skew(w: np.ndarray) -> np.ndarray:
    """[w]x of vectors (..., 3), shape (..., 3, 3)."""
    z = np.zeros(w.shape[:-1])
    return np.stack((np.stack((z, -w[..., 2], w[..., 1]), -1),
                     np.stack((w[..., 2], z, -w[..., 0]), -1),
                     np.stack((-w[..., 1], w[..., 0], z), -1)), -2)


def _contact_region(scenario, S: Samples, surf_p):
    """Margins [m] of every partially defined contact's surface frame inside its environment face
    (:func:`pipeline.scenario.region.contact_regions`) over the contact's span: (names ``<contact>.u``/``.v``, (n,
    m))."""
    from pipeline.scenario.region import contact_regions

    names, cols = [], []
    n = S.t.size
    spans = scenario.contact_spans()
    for name, reg in contact_regions(scenario).items():
        k0, k1 = spans[name]
        idx = np.flatnonzero((S.phase >= k0) & (S.phase <= k1))
        marg = reg.margins(surf_p[name][idx])                              # (m, 2)
        for a in range(2):
            col = np.full(n, np.nan)
            col[idx] = marg[:, a]
            names.append(f"{name}.{'uv'[a]}")
            cols.append(col)
    return names, np.column_stack(cols) if cols else np.zeros((n, 0))


def _contact_drift(scenario, S: Samples, surf_R, surf_p):
    """Drift margins of every contact over its span (fixed: against the target; constant: against its value at
    the contact's creation): (names, (n, m) margins) for the translations [m], then the rotations [rad]."""
    pos, rot = ([], []), ([], [])
    n = S.t.size
    for name, (k0, k1) in scenario.contact_spans().items():
        c = scenario.contacts[name]
        idx = np.flatnonzero((S.phase >= k0) & (S.phase <= k1))         # idx[0]: start of phase k0, in k0
        Rt, pt = c.target.rotation(), c.target.translation()
        e = np.empty((idx.size, 6))
        e[:, :3] = (surf_p[name][idx] - pt) @ Rt                          # R_t^T (p - p_t) [m]
        e[:, 3:] = [pin.log3(Rt.T @ R) for R in surf_R[name][idx]]        # log3(R_t^T R) [rad]
        for i, comp in enumerate(POSE_COMPONENTS):
            if comp in c.fixed:
                err = np.abs(e[:, i])
            elif comp in c.constant:
                err = np.abs(e[:, i] - e[0, i])
            else:
                continue
            col = np.full(n, np.nan)
            col[idx] = -err
            names, cols = pos if i < 3 else rot
            names.append(f"{name}.{comp}")
            cols.append(col)
    return tuple((names, np.column_stack(cols) if cols else np.zeros((n, 0))) for names, cols in (pos, rot))


def _contact_velocity(scenario, S: Samples, surf_R, surf_p, surf_v, tolerance: float):
    """Contact-velocity margins ``1 - |de_i/dt| / limit`` of every fixed and constant component of every contact
    over its span (module docstring): (names ``<contact>.<component>``, (n, m) margins, per-contact details;
    a detail passes like the family: ``|rate| <= limit (1 + tolerance)``)."""
    lin_lim, ang_lim = (float(x) for x in scenario.contact_velocity_limit)
    names, cols, details = [], [], {}
    n = S.t.size
    for name, (k0, k1) in scenario.contact_spans().items():
        c = scenario.contacts[name]
        idx = np.flatnonzero((S.phase >= k0) & (S.phase <= k1))          # idx[0]: the touchdown sample
        Rt = c.target.rotation()
        rate = np.empty((idx.size, 6))
        rate[:, :3] = surf_v[name][idx, :3] @ Rt                           # R_t^T p' [m/s]
        for r, (R, w) in enumerate(zip(surf_R[name][idx], surf_v[name][idx, 3:])):
            rate[r, 3:] = pin.Jlog3(Rt.T @ R) @ (R.T @ w)                  # d/dt log3(R_t^T R) [rad/s]
        checked = c.fixed_mask() | c.constant_mask()
        entry = {"t_start": round(float(S.t[idx[0]]), 4), "phase_start": int(S.phase[idx[0]])}
        for part, comps, lim in (("linear", range(3), lin_lim), ("angular", range(3, 6), ang_lim)):
            comps = [i for i in comps if checked[i]]
            unit = "m_s" if part == "linear" else "rad_s"
            if not comps:
                entry[part] = None
                continue
            speed = np.abs(rate[:, comps])                                 # (m, nc)
            r, j = np.unravel_index(int(np.argmax(speed)), speed.shape)
            entry[part] = {f"worst_{unit}": round(float(speed[r, j]), 7), "component": POSE_COMPONENTS[comps[j]],
                           "t": round(float(S.t[idx[r]]), 4), "phase": int(S.phase[idx[r]]),
                           "surface_xyz": [round(float(x), 5) for x in surf_p[name][idx[r]]],
                           f"at_creation_{unit}": round(float(speed[0].max()), 7),
                           "limit": lim, "pass": bool(speed[r, j] <= lim * (1.0 + tolerance))}
            for i in comps:
                col = np.full(n, np.nan)
                col[idx] = 1.0 - np.abs(rate[:, i]) / lim
                names.append(f"{name}.{POSE_COMPONENTS[i]}")
                cols.append(col)
        details[name] = entry
    return names, (np.column_stack(cols) if cols else np.zeros((n, 0))), details


def _force_jumps(scenario, S: Samples, phase_start, dyn: dict, limit: float, weight: float, tolerance: float):
    """Force-jump margins ``limit - |F(t_b+) - F(t_b-)|`` [N] of every contact at every phase boundary where it
    is active on either side, on the boundary sample of the phase after (module docstring): (names, (n, m)
    margins, per-contact details with the largest jump; it passes like the family: ``jump <= limit + tolerance``
    [N])."""
    n = S.t.size
    point_names = dyn["point_names"]
    forces = dyn["forces"]                                                  # (n, P, 3) world, 0 where inactive
    K = scenario.num_phases
    eps = 1e-9 * max(1.0, float(phase_start[-1]))

    def at(tb, k):
        hit = np.flatnonzero((np.abs(S.t - tb) <= eps) & (S.phase == k))
        return int(hit[0]) if hit.size else None

    names, cols, details = [], [], {}
    for name, c in scenario.contacts.items():
        pcols = [point_names.index(f"{name}.{p}") for p in c.points]
        normal = c.target.rotation()[:, 2]
        col = np.full(n, np.nan)
        worst, worst_jump = None, 0.0
        for b in range(1, K):
            before = name in scenario.phases[b - 1].contacts
            after = name in scenario.phases[b].contacts
            if not (before or after):
                continue
            tb = float(phase_start[b])
            s0, s1 = at(tb, b - 1), at(tb, b)
            if s0 is None or s1 is None:        # dense_samples puts both sides of every boundary on the grid
                raise ValueError(f"no samples on both sides of phase boundary {b} (t = {tb} s)")
            F0, F1 = forces[s0, pcols].sum(axis=0), forces[s1, pcols].sum(axis=0)
            jump = float(np.linalg.norm(F1 - F0))
            col[s1] = limit - jump
            if worst is None or jump > worst_jump:
                worst_jump = jump
                kind = "created" if not before else "released" if not after else "held"
                worst = {"jump_N": round(jump, 3), "jump_fraction_of_weight": round(jump / weight, 4), "boundary": b,
                         "t": round(tb, 4), "kind": kind, "normal_before_N": round(float(F0 @ normal), 3),
                         "normal_after_N": round(float(F1 @ normal), 3),
                         "pass": bool(jump <= limit + tolerance)}
        if worst is None:
            continue
        names.append(name)
        cols.append(col)
        details[name] = worst
    return names, (np.column_stack(cols) if cols else np.zeros((n, 0))), details
