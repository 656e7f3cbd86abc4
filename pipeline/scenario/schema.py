"""The scenario: environment, contact sequence, collision pairs and SIP settings of one motion, from YAML.

A scenario is a YAML file in ``scenarios/`` (see ``scenarios/sit_on_chair.yaml`` for every field, commented).
:func:`load_scenario` turns it into a frozen, validated :class:`Scenario`; every mistake in the file (unknown key,
wrong type, unknown robot surface or environment body, inconsistent phase sequence) is ONE
:class:`~pipeline.errors.ScenarioError` whose message names the file, the line, the field path
(``phases[3].contacts[1]``), the bad value (an excerpt of at most 60 characters) and what would be valid.

The file is read by :func:`pipeline.scenario.yaml_io.read_yaml`, as is a momentumopt contact plan it refers to
(``contact_plan: {file: ...}``, see :mod:`pipeline.scenario.momentumopt`): UTF-8 text of at most 1 MiB
(``MAX_FILE_BYTES``), no aliases (``*name``), lists and mappings nested at most 20 deep (``MAX_DEPTH``), at most
50,000 values (``MAX_NODES``), integers within +-2**63; a file outside these limits gets one error naming it
(and the line and column). The scenario ``name`` is its directory under
``--runs-dir``: a letter, then letters, digits, ``_`` or ``-`` (:data:`_NAME_RE`, the rule of every
user-chosen name), at most :data:`MAX_NAME_LENGTH` characters.

Conventions (Lengagne et al. 2013, Section 3):

- Poses are ``xyz`` [m] and ``rpy`` [rad] in the world frame (z up, the floor top at z = 0), with
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
- A contact vector has the six components ``x, y, z, roll, pitch, yaw`` (:data:`POSE_COMPONENTS`). Each
  component of a contact is *fixed* at its target (kappa = 1 in eq. 3.2), *constant* (kappa = 0: unknown, found by
  the optimizer, but constant while the contact holds: the planner holds it within the same tolerance as a fixed
  one, about a value it chooses, ``Plan.holds``) or, only for the rotations of point contacts, *free*.
- Phases are numbered from 0. Phase boundary ``k`` (0 <= k <= num_phases) is the instant between phase ``k - 1``
  and phase ``k``; boundary 0 is the start and boundary ``num_phases`` the end of the motion.

Limits (the counts that multiply the problem's size; generous for real motions, the paper's sitting motion has 13
phases of 6 intervals, order 5 and 70 collision pairs): at most 100 phases (:data:`MAX_PHASES`), 100 environment
bodies, 500 collision pairs (contacts need no bound of their own: each is used in a phase, a phase holds at most one
per robot surface); ``sip.intervals_per_phase`` 1..50, ``sip.poly_order`` 1..12, ``sip.equality_order``
0..poly_order, ``sip.collision_samples`` 2..50; ``duration_bounds`` within (0, 60] s. Within them, the size of the
optimizer's problem (variables, rows, Jacobian nonzeros, memory: :mod:`pipeline.scenario.problem_size`) must fit in 75 %
of the memory the process may use: ``mcsip check`` prints the estimate and refuses above it, as do the import and
optimize stages before allocating anything.

Physical executability:

- ``contact_velocity_limit: [linear, angular]`` (top level, optional, default ``[0.001, 0.001]``: 1 mm/s and
  1 mrad/s): while a contact holds, the velocity of its surface in each fixed and constant component
  (``R_target^T pdot`` [m/s] for x, y, z and ``R_target^T omega`` [rad/s] for roll, pitch, yaw: near the held pose
  the rates of ``R_target^T (p - p_target)`` and ``log3(R_target^T R)``) is bounded by this over every interval
  (Bernstein coefficients, as the other continuous constraints; :class:`pipeline.sip.problem.SipProblem`), touchdowns
  included: the spline is C2, so a contact's first interval starting at rest in its components means the
  previous phase ends there at rest, and a touchdown is not an impact the rigid-contact plan does not model. The
  audit's ``contact_velocity`` family checks the true rate at 1 kHz against it, with the polynomial's
  approximation error allowed on top (:class:`pipeline.audit.checks.AuditTolerances`), as it does for the position
  tolerance.
- ``sip.load_transfer``: ``continuous`` (default) or ``free``. ``continuous``: the planned contact forces are
  continuous in time, across phase boundaries too: each contact's weight in the force distribution of Appendix A
  is continuous and zero where the contact is created or released (:mod:`pipeline.sip.problem`), so a new contact starts
  with no load and picks it up over its first phase, and a released contact hands its load over during its last
  phase. ``free``: the paper's formulation (Appendix A), beta free in each phase, the forces may jump at a
  boundary. ``continuous`` is the default because a robot cannot switch a load between two contacts in no time:
  a load that jumps at a boundary is a step in the ground reaction its controller cannot follow (at a touchdown,
  an impact); the audit's ``force_jump`` family checks it. With ``continuous`` every two consecutive phases must
  hold a contact in common (the load has to go through it). ``linear``: ``continuous`` with every contact's share
  of the load linear in time over each phase (the weights' sum constant, :mod:`pipeline.sip.problem`): ``continuous``
  alone does not bound how fast a share moves inside a phase. With ``continuous`` or ``linear``, a contact created
  at a boundary carries nothing there, so the robot must be balanced at that instant on the contacts held across
  it: the import stage warns where no such posture exists with its margins (``touchdowns_not_quasi_static`` in its
  summary, :func:`pipeline.initial.stance.unloaded_touchdown`), a touchdown the optimizer can reach only
  dynamically, where it may stall.

- Per-pair collision margins: a collision pair may carry its own margin, ``[a, b, margin]`` (``margin`` [m] >= 0;
  a pair ``[a, b]`` keeps ``collision.margin``): e.g. ``[r_foot, floor, 0.03]`` keeps a swing foot 3 cm above the
  floor, more than the ankle bush's compression and the body's sag under the load (the bush's ``m g / k``,
  ``/work/shared/hrp2/FACTS.md``), which the rigid-body plan does not see. Every consumer uses the pair's margin
  (:meth:`CollisionSettings.pair_margin`): the optimizer's ``collision`` and ``collision_knot`` rows (each
  ground-split end-sphere row takes its capsule pair's margin; the transition intervals keep their own bound),
  the import stage's stance postures, the audit's required margin. ``sip.activation_distance`` must exceed the
  largest margin.
- ``joint_bounds: {JOINT: [lower, upper]}`` (top level, optional; [rad], ``null`` keeps the robot's limit): the
  scenario's bounds of a joint, tightening the robot's limits (they must lie within them, lower < upper, and
  hold the initial posture): e.g. ``{RLEG_JOINT3: [0.2, null]}`` keeps the right knee bent 0.2 rad or more, off
  the straight leg, a singular posture where no joint offset of a controller can lengthen or shorten the leg.
  The optimizer's control points, the stance postures and the initial guess keep within them
  (:meth:`Scenario.joint_limits`), and the audit's ``joint_position`` family checks them.
- ``replay: {controller: pd | admittance, feedforward: false | true}`` (top level, optional; default joint PD, no
  feed-forward): the controller of the scenario's MuJoCo replay and so of its fidelity verdict (``mcsip simulate``;
  its ``--controller`` and ``--feedforward / --no-feedforward`` override it). ``pd`` is the paper's open-loop joint PD;
  ``admittance`` adds the contact-force admittance of :mod:`pipeline.sim.admittance`; ``feedforward`` adds the planned
  joint torques to the PD law. The simulator itself (contact softness, gains, the ankle bushes) is the same for every
  scenario; only the controller is the scenario's choice, and the verdict names it.

- ``tasks: {NAME: {frame, at, position, tolerance}}`` (top level, optional; issue 20's "a robot frame reaches a
  target"): pose tasks, each a robot frame reaching a target position at one instant. ``frame``: a robot surface or
  frame of the robot description (the names of :attr:`robots.RobotInfo.frames`, e.g. ``r_wrist``, ``r_hand``);
  ``at: {phase: k, fraction: f}``: the instant, phase k's start plus f times its duration (k 0-based, f in [0, 1];
  f = 1 is the end of phase k, moving with the phase durations the optimizer chooses); ``position: [x, y, z]``
  [m], the target in the world frame; ``tolerance`` [m] > 0 (default :data:`TASK_TOLERANCE`, 5 mm): each
  coordinate of the frame origin within +- tolerance of the target. The optimizer's ``task`` rows
  (:mod:`pipeline.sip.tasks`) impose it, the audit's ``task_pose`` family checks it (:class:`PoseTask`).

Geometry: a contact's *fixed* target components must put it on its environment body's surface within 1 mm
(:func:`pipeline.scenario.region.target_off_surface`): a planar contact's points on the face its target's z axis is the
outward normal of (roll and pitch fixed: the face's plane, every point), a point contact's pad (radius) touching
it, the target inside the face's edges when x and y are fixed. Constant components are found by the optimizer and
not checked. Contacts held together (one phase, or the stance between two) with fixed positions must be within the
robot's reach of each other (:func:`pipeline.scenario.region.separation_bound`: the link lengths between the two
surfaces, a bound no posture exceeds; a finer reach test would need the joint limits and is left to the import stage).

Environment bodies (``environment: {NAME: {shape, pose, friction, ...}}``; :data:`SHAPES`): each is a rigid convex
primitive, ``pose`` its centre, with the keys of its shape only (any other size key is refused):

- ``box``: ``size: [x, y, z]``, full extents [m] along the body frame's axes, each > 0;
- ``cylinder``: ``radius`` [m] > 0 and ``length`` [m] > 0, along the body frame's z axis;
- ``sphere``: ``radius`` [m] > 0 (a ball; its ``rpy`` changes nothing). Collision pairs name it like any body.
  A contact on a sphere must be a ``point`` contact (a flat sole or an edge would touch it at one point only) with
  x, y and z fixed: its target touches the ball and its z axis is radial there (the friction cone's normal); a
  position left to the optimizer would need a region on the ball's surface, and regions are box faces
  (:mod:`pipeline.scenario.region`).

Only a level box at least :data:`GROUND_EXTENT` wide is a *ground* (:meth:`EnvironmentBody.is_ground`).

"""

from __future__ import annotations

import difflib
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np

from pipeline import REPO_ROOT
from pipeline.errors import ScenarioError, unknown_name_message
from pipeline.scenario.yaml_io import display_path, read_yaml, short_repr

if TYPE_CHECKING:
    from robots import RobotInfo, SurfaceInfo

#: Directory of the shipped scenarios; a bare name ``foo`` means ``SCENARIOS_DIR / "foo.yaml"``.
SCENARIOS_DIR = REPO_ROOT / "scenarios"

#: The six components of a contact vector X = [x, y, z, theta_x, theta_y, theta_z] (paper eq. 3.1), in order.
POSE_COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")
_TRANSLATIONS = POSE_COMPONENTS[:3]
_ROTATIONS = POSE_COMPONENTS[3:]

#: Environment primitive shapes -> the size keys each takes (``environment.<body>``; see the module docstring).
SHAPE_KEYS = {"box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",)}
#: Environment primitive shapes.
SHAPES = tuple(SHAPE_KEYS)

#: Contact types: planar (all surface points), edge (two surface points), point (one point, a sphere pad).
CONTACT_TYPES = ("planar", "edge", "point")

#: Minimum width [m] of a level box that is a *ground* (:meth:`EnvironmentBody.is_ground`; HRP-2 is 1.54 m tall: on a
#: slab this wide, its capsules are always above the top face's interior, where the face is a plane for them).
GROUND_EXTENT = 2.0

#: Upper bounds of the counts that multiply the size of the problem, generous for real motions (the paper's sitting
#: motion: 13 phases of 6 intervals, order 5, 70 collision pairs, phases of about 1 s); the memory estimate of
#: their product (:mod:`pipeline.scenario.problem_size`) is checked on top of them. Polynomial orders above 12 lose
#: digits in the Bernstein map (the Vandermonde matrix of the Lobatto nodes has condition ~ 10^(0.7 n)).
MAX_PHASES = 100
MAX_INTERVALS_PER_PHASE = 50
MAX_POLY_ORDER = 12
#: Values of ``sip.load_transfer`` (see the module docstring).
LOAD_TRANSFERS = ("continuous", "linear", "free")
MAX_COLLISION_SAMPLES = 50
MAX_ENVIRONMENT_BODIES = 100
MAX_COLLISION_PAIRS = 500
#: Upper bound of ``duration_bounds`` [s] (every phase of a motion may last that long: the 1 kHz exports grow with it).
MAX_PHASE_DURATION = 60.0

#: Default ``tolerance`` of a pose task (``tasks.<name>.tolerance``) [m]: each coordinate within +- this.
TASK_TOLERANCE = 0.005

#: Accepted values of ``initial_posture`` when it is a string.
NAMED_POSTURES = ("half_sitting",)

#: User-chosen names (scenario, environment bodies, contacts): a letter, then letters, digits, '_' or '-'.
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*$")

#: Longest scenario name [characters]; the name is a directory name under ``--runs-dir``.
MAX_NAME_LENGTH = 64


# ----------------------------------------------------------------------------------------------------------------
# Typed scenario
# ----------------------------------------------------------------------------------------------------------------


def rpy_to_rotation(rpy) -> np.ndarray:
    """Return R = Rz(yaw) @ Ry(pitch) @ Rx(roll), shape (3, 3), for ``rpy`` = (roll, pitch, yaw) [rad]."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass(frozen=True, kw_only=True)
class Pose:
    """A frame's pose in the world: the transform from the frame to the world."""

    # Position of the frame origin in the world [m].
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Orientation as (roll, pitch, yaw) [rad], R = Rz(yaw) Ry(pitch) Rx(roll).
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def translation(self) -> np.ndarray:
        """Frame origin in the world [m], shape (3,)."""
        return np.array(self.xyz, dtype=float)

    def rotation(self) -> np.ndarray:
        """Rotation from the frame to the world, shape (3, 3)."""
        return rpy_to_rotation(self.rpy)

    def transform(self) -> np.ndarray:
        """Homogeneous transform from the frame to the world, shape (4, 4)."""
        T = np.eye(4)
        T[:3, :3] = self.rotation()
        T[:3, 3] = self.translation()
        return T

    def component(self, name: str) -> float:
        """Value of one contact-vector component (one of :data:`POSE_COMPONENTS`) [m or rad]."""
        return (self.xyz + self.rpy)[POSE_COMPONENTS.index(name)]


@dataclass(frozen=True, kw_only=True)
class EnvironmentBody:
    """A rigid primitive of the environment (floor, table top, chair leg, ball, ...)."""

    # Name the contacts and collision pairs refer to.
    name: str
    # Primitive shape, one of SHAPES.
    shape: str
    # Box only: full extents along the body frame's x, y, z [m]; None for a cylinder or a sphere.
    size: tuple[float, float, float] | None = None
    # Cylinder and sphere: radius [m]; None for a box.
    radius: float | None = None
    # Cylinder only: length along the body frame's z axis [m]; None for a box or a sphere.
    length: float | None = None
    # Pose of the body frame (the primitive's centre) in the world.
    pose: Pose
    # Coulomb friction coefficient mu of the body's surface [-]; default of the contacts on it.
    friction: float = 0.7

    def half_extents(self) -> np.ndarray:
        """Half extents of the primitive's bounding box in its own frame [m], shape (3,)."""
        if self.shape == "box":
            return 0.5 * np.array(self.size, dtype=float)
        if self.shape == "cylinder":
            return np.array([self.radius, self.radius, 0.5 * self.length], dtype=float)
        if self.shape == "sphere":
            return np.full(3, float(self.radius))
        raise ScenarioError(unknown_name_message("environment shape", self.shape, SHAPES))

    def top_height(self) -> float:
        """Highest z of the body in the world [m] (a sphere: centre + radius; otherwise from its bounding box
        corners, exact for a level box or cylinder)."""
        if self.shape == "sphere":
            return float(self.pose.xyz[2] + self.radius)
        h = self.half_extents()
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h  # (8, 3)
        return float(np.max(corners @ self.pose.rotation().T[:, 2] + self.pose.xyz[2]))

    def is_ground(self) -> bool:
        """True for a level box (no rotation) at least :data:`GROUND_EXTENT` wide in x and y: a floor (never a
        cylinder or a sphere)."""
        return (self.shape == "box" and min(self.size[0], self.size[1]) >= GROUND_EXTENT
                and bool(np.allclose(self.pose.rotation(), np.eye(3), atol=1e-9)))


@dataclass(frozen=True, kw_only=True)
class Contact:
    """One physical contact between a robot surface and an environment body (held over consecutive phases)."""

    # Name the phases refer to (one name = one contact; touching again later needs another name).
    name: str
    # Robot contact surface (robots.robot_info(robot).surfaces), e.g. 'r_sole', 'l_wrist', 'seat'.
    surface: str
    # Robot link carrying the surface (from the robot description).
    link: str
    # Environment body touched.
    env: str
    # Target pose of the surface frame in the world; only the `fixed` components are imposed.
    target: Pose
    # Components held at their target value (kappa = 1, eq. 3.2), in POSE_COMPONENTS order.
    fixed: tuple[str, ...]
    # Components unknown but constant while the contact holds (kappa = 0, eq. 3.2), in POSE_COMPONENTS order.
    constant: tuple[str, ...]
    # Coulomb friction coefficient mu [-] (default: the environment body's).
    friction: float
    # Contact type, one of CONTACT_TYPES (default: the surface's kind).
    type: str
    # Frames of the surface's contact points that carry forces (planar: all, edge: two, point: one).
    points: tuple[str, ...]
    # Weight alpha of the tangential force components (Appendix A of the paper) [-].
    alpha: float = 1000.0

    @property
    def free(self) -> tuple[str, ...]:
        """Components left unconstrained (only rotations of point contacts), in POSE_COMPONENTS order."""
        return tuple(c for c in POSE_COMPONENTS if c not in self.fixed and c not in self.constant)

    def fixed_mask(self) -> np.ndarray:
        """Booleans, shape (6,), True where the component is fixed (kappa = 1), in POSE_COMPONENTS order."""
        return np.array([c in self.fixed for c in POSE_COMPONENTS])

    def constant_mask(self) -> np.ndarray:
        """Booleans, shape (6,), True where the component is constant (kappa = 0), in POSE_COMPONENTS order."""
        return np.array([c in self.constant for c in POSE_COMPONENTS])

    def is_fully_defined(self) -> bool:
        """True if every component is fixed (the paper's feet and waist contacts)."""
        return len(self.fixed) == 6


@dataclass(frozen=True, kw_only=True)
class Phase:
    """A time span during which the same contacts hold (no creation or release)."""

    # Position in the sequence, from 0.
    index: int
    # Names of the contacts holding during the phase, as written in the file.
    contacts: tuple[str, ...]
    # Duration [s]: the initial guess (it wins over the import stage's TOPP-RA timing), or the imposed value if
    # fixed_duration; None when not given (the import stage computes it).
    duration: float | None
    # True if the duration is not an optimization variable.
    fixed_duration: bool = False


@dataclass(frozen=True, kw_only=True)
class CollisionSettings:
    """Collision and self-collision avoidance: the distance between each pair stays above the margin.

    A robot-environment pair (body, env) is skipped in the phases where a contact of a surface carried by that
    robot body holds with that environment body: r_foot-floor while r_sole touches the floor, waist-chair_seat
    while sitting (see :meth:`Scenario.robot_environment_pairs` and :attr:`Scenario.surface_bodies`). The
    hand-table pairs always hold (HRP-2's wrist pads have bodies of their own). In the phase just before a contact
    is created (or just after it is released) the pair is checked, and its distance tends to 0 at that boundary.
    """

    # Safety margin epsilon [m]: every checked distance must stay >= margin.
    margin: float = 0.01
    # (robot collision body, environment body) pairs.
    robot_environment: tuple[tuple[str, str], ...] = ()
    # (robot collision body, robot collision body) pairs, never adjacent ones (robot_info.adjacent_pairs).
    self_pairs: tuple[tuple[str, str], ...] = ()
    # Pairs with their own margin [m] (a pair's third element in the file), as ((a, b), margin); the other
    # pairs keep ``margin``. Keyed by the pair, so a copy with a subset of the pairs keeps their margins.
    pair_margins: tuple[tuple[tuple[str, str], float], ...] = ()

    @property
    def num_pairs(self) -> int:
        """Number of pairs of both kinds."""
        return len(self.robot_environment) + len(self.self_pairs)

    def pair_margin(self, a: str, b: str) -> float:
        """Margin [m] of the pair (a, b): its own if it has one, else ``margin`` (in either order: robot and
        environment bodies have distinct names, and a self pair is unordered)."""
        for pair, value in self.pair_margins:
            if frozenset(pair) == frozenset((a, b)):
                return value
        return self.margin

    def margins(self) -> np.ndarray:
        """Margin [m] of every pair, shape (num_pairs,), robot-environment pairs then self pairs."""
        return np.array([self.pair_margin(a, b) for a, b in self.robot_environment + self.self_pairs], dtype=float)

    @property
    def max_margin(self) -> float:
        """Largest margin of any pair and ``margin`` [m] (``sip.activation_distance`` must exceed it)."""
        return max([self.margin] + [value for _, value in self.pair_margins])


@dataclass(frozen=True, kw_only=True)
class SipSettings:
    """Discretization of the semi-infinite program (Sections 4 and 5 of the paper)."""

    # Time intervals per phase (6 in the paper).
    intervals_per_phase: int = 6
    # Order n of the polynomial approximation of the constraints over an interval (5 in the paper).
    poly_order: int = 5
    # Order Ne of the polynomial approximation of the equality (contact) constraints.
    equality_order: int = 2
    # Coarse samples per interval before the golden-section search of the distance minima.
    collision_samples: int = 5
    # Distance below which a collision pair becomes an active constraint [m].
    activation_distance: float = 0.05
    # Contact forces across phase boundaries, one of LOAD_TRANSFERS: "continuous" or "free" (module docstring).
    load_transfer: str = "continuous"


@dataclass(frozen=True, kw_only=True)
class CostWeights:
    """Weights of the cost C = a int sum tau^2 dt + b int sum jerk^2 dt + c T (paper eq. 6.1)."""

    # a: weight of the squared joint torques [1/(N.m)^2/s].
    torque: float = 1e-2
    # b: weight of the squared joint jerks [1/(rad/s^3)^2/s].
    jerk: float = 1e-5
    # c: weight of the total duration T [1/s].
    duration: float = 4.0


#: Replay controllers a scenario may name (``replay.controller``; :data:`pipeline.sim.admittance.CONTROLLERS`).
REPLAY_CONTROLLERS = ("pd", "admittance")


@dataclass(frozen=True, kw_only=True)
class ReplaySettings:
    """The controller of the scenario's MuJoCo replay (module docstring, ``replay``)."""

    # One of REPLAY_CONTROLLERS.
    controller: str = "pd"
    # Add the planned joint torques to the PD law.
    feedforward: bool = False


@dataclass(frozen=True, kw_only=True)
class PoseTask:
    """A robot frame reaches a target position at one instant (``tasks`` of the module docstring)."""

    # Task name (the file's key; the rows and reports say ``task/<name>.x``).
    name: str
    # Robot surface or frame (robots.robot_info(robot).frames), e.g. 'r_wrist'.
    frame: str
    # Phase of the instant, 0-based.
    phase: int
    # Fraction of that phase's duration at the instant, in [0, 1] (1: the phase's end).
    fraction: float
    # Target position of the frame origin in the world [m], (x, y, z).
    position: tuple[float, float, float]
    # Each coordinate within +- tolerance of the target [m], > 0.
    tolerance: float = TASK_TOLERANCE

    def time(self, durations) -> float:
        """The instant [s] for phase durations ``durations`` (K,) [s]: sum(T[:phase]) + fraction T[phase]."""
        T = np.asarray(durations, dtype=float)
        return float(T[:self.phase].sum() + self.fraction * T[self.phase])

    def interval(self, intervals_per_phase: int) -> tuple[int, float]:
        """(j, tau): the spline interval holding the instant and its normalized time there, for m =
        ``intervals_per_phase`` uniform intervals per phase: j = phase m + min(floor(f m), m - 1),
        tau = f m - (j - phase m) (f = 1: the phase's last interval, tau = 1). Fixed as the durations change."""
        m = int(intervals_per_phase)
        i = min(int(math.floor(self.fraction * m)), m - 1)
        return self.phase * m + i, float(self.fraction * m - i)


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A validated multi-contact motion problem (read-only; the dicts must not be modified)."""

    # Scenario name (from the file).
    name: str
    # One-paragraph description.
    description: str
    # Robot name, one of robots.robot_names().
    robot: str
    # Environment bodies by name, in file order.
    environment: dict[str, EnvironmentBody]
    # Contact definitions by name, in file order.
    contacts: dict[str, Contact]
    # The phases, in time order.
    phases: tuple[Phase, ...]
    # Posture at the start, every actuated joint -> angle [rad] (half-sitting plus the file's overrides).
    initial_posture: dict[str, float]
    # Collision avoidance settings.
    collision: CollisionSettings
    # SIP discretization.
    sip: SipSettings
    # Cost weights of eq. 6.1.
    cost: CostWeights
    # Joints held at their initial value over the whole motion, in the robot's joint order.
    constant_joints: tuple[str, ...] = ()
    # Joint -> (lower, upper) [rad]: the scenario's bounds of a joint, within the robot's limits (a null of the file
    # is the robot's limit), in the robot's joint order; see :meth:`joint_limits`.
    joint_bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    # (min, max) bounds of every phase duration [s].
    duration_bounds: tuple[float, float] = (0.2, 5.0)
    # (linear [m/s], angular [rad/s]) bound of the rate of every fixed and constant component of an active
    # contact (see the module docstring).
    contact_velocity_limit: tuple[float, float] = (1e-3, 1e-3)
    # The replay's controller (``mcsip simulate``'s default for this scenario).
    replay: ReplaySettings = field(default_factory=ReplaySettings)
    # Pose tasks (a robot frame reaches a target position at an instant), in file order.
    tasks: tuple[PoseTask, ...] = ()
    # Robot surface -> the robot collision bodies carrying it (derived from the robot description).
    surface_bodies: dict[str, tuple[str, ...]] = field(default_factory=dict)
    # File the scenario was loaded from (None if built in code).
    source: Path | None = field(default=None, compare=False)

    @property
    def num_phases(self) -> int:
        """Number of phases."""
        return len(self.phases)

    def total_duration(self) -> float:
        """Sum of the given phase durations [s] (phases without one count as 0)."""
        return float(sum(p.duration or 0.0 for p in self.phases))

    def duration_guesses(self, default: float = 1.0) -> np.ndarray:
        """Phase durations [s], shape (num_phases,): the given ones, ``default`` elsewhere (tests, benchmarks;
        the pipeline takes the import stage's durations)."""
        return np.array([p.duration if p.duration is not None else default for p in self.phases], dtype=float)

    def phase_contacts(self, k: int) -> tuple[Contact, ...]:
        """Contacts holding during phase ``k`` (0-based), in the file's order."""
        return tuple(self.contacts[c] for c in self._phase(k).contacts)

    def contact_spans(self) -> dict[str, tuple[int, int]]:
        """Contact name -> (first phase, last phase) where it holds, both inclusive, in order of appearance."""
        spans: dict[str, tuple[int, int]] = {}
        for phase in self.phases:
            for c in phase.contacts:
                first = spans.get(c, (phase.index, phase.index))[0]
                spans[c] = (first, phase.index)
        return spans

    def stances(self) -> tuple[tuple[str, ...], ...]:
        """Contact names holding at each phase boundary, ``num_phases + 1`` of them.

        Boundary 0 holds phase 0's contacts, boundary ``num_phases`` the last phase's, and boundary ``k`` in
        between the contacts common to phases ``k - 1`` and ``k`` (in phase ``k - 1``'s order).
        """
        out = [self.phases[0].contacts]
        for prev, nxt in zip(self.phases[:-1], self.phases[1:]):
            out.append(tuple(c for c in prev.contacts if c in nxt.contacts))
        out.append(self.phases[-1].contacts)
        return tuple(out)

    def boundary_changes(self, k: int) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """(created, released) contact names at boundary ``k`` (1 <= k < num_phases), between phases k-1 and k."""
        if not 1 <= k < self.num_phases:
            raise ScenarioError(f"boundary {k} has no changes; inner boundaries are 1..{self.num_phases - 1}")
        prev, nxt = self.phases[k - 1].contacts, self.phases[k].contacts
        return tuple(c for c in nxt if c not in prev), tuple(c for c in prev if c not in nxt)

    def contact_bodies(self, contact: str) -> tuple[str, ...]:
        """Robot collision bodies carrying a contact's surface (e.g. LF0 -> ('l_foot',); a wrist pad -> ())."""
        return self.surface_bodies.get(self.contacts[contact].surface, ())

    def robot_environment_pairs(self, k: int) -> tuple[tuple[str, str], ...]:
        """Robot-environment pairs checked in phase ``k``: all but those of a body in contact with that env body."""
        in_contact = {(b, c.env) for c in self.phase_contacts(k) for b in self.contact_bodies(c.name)}
        return tuple(p for p in self.collision.robot_environment if p not in in_contact)

    def joint_limits(self, robot) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) [rad], each shape (len(robot.joint_names),): the robot's joint limits (``robot.lower``,
        ``robot.upper`` of a :class:`pipeline.model.robot.RobotModel`) tightened by :attr:`joint_bounds`."""
        lower, upper = np.array(robot.lower, dtype=float), np.array(robot.upper, dtype=float)
        for joint, (lo, hi) in self.joint_bounds.items():
            i = robot.joint_index(joint)
            lower[i], upper[i] = max(lower[i], lo), min(upper[i], hi)
        return lower, upper

    def body(self, name: str) -> EnvironmentBody:
        """Environment body by name."""
        try:
            return self.environment[name]
        except KeyError:
            raise ScenarioError(unknown_name_message("environment body", name, self.environment)) from None

    def summary(self) -> str:
        """A few human-readable lines: robot, bodies, contacts, phases, pairs, settings."""
        first = self.description.strip().splitlines()[0] if self.description.strip() else "(no description)"
        lines = [f"scenario {self.name!r} (robot {self.robot}): {first}"]
        bodies = ", ".join(f"{b.name} ({b.shape})" for b in self.environment.values())
        lines.append(f"environment: {len(self.environment)} bodies: {bodies}")
        lines.append(f"contacts: {len(self.contacts)}")
        for c in self.contacts.values():
            comps = f"fixed [{' '.join(c.fixed)}]"
            if c.constant:
                comps += f", constant [{' '.join(c.constant)}]"
            lines.append(f"  {c.name:6s} {c.surface} on {c.env}, {c.type}, mu {c.friction:g}, {comps}")
        lines.append(
            f"phases: {self.num_phases}, given durations total {self.total_duration():.2f} s, "
            f"bounds [{self.duration_bounds[0]:g}, {self.duration_bounds[1]:g}] s per phase"
        )
        for p in self.phases:
            change = ""
            if p.index > 0:
                created, released = self.boundary_changes(p.index)
                change = "  " + " ".join([f"+{c}" for c in created] + [f"-{c}" for c in released])
            fixed = " (fixed)" if p.fixed_duration else ""
            dur = f"{p.duration:.2f} s" if p.duration is not None else "auto  "
            lines.append(f"  phase {p.index:2d}  {dur}{fixed}  [{' '.join(p.contacts)}]{change}")
        col = self.collision
        lines.append(
            f"collision: margin {col.margin:g} m, {col.num_pairs} pairs "
            f"({len(col.robot_environment)} robot-environment, {len(col.self_pairs)} self)"
            + "".join(f", [{a}, {b}] {m:g} m" for (a, b), m in col.pair_margins)
        )
        s = self.sip
        lines.append(
            f"sip: {s.intervals_per_phase} intervals/phase, n = {s.poly_order}, Ne = {s.equality_order}, "
            f"{s.collision_samples} collision samples/interval, activation {s.activation_distance:g} m"
        )
        lin, ang = self.contact_velocity_limit
        lines.append(f"physical: load transfer {s.load_transfer}, held contact surfaces slower than {1000 * lin:g} mm/s "
                     f"and {1000 * ang:g} mrad/s")
        lines.append(f"cost: a = {self.cost.torque:g}, b = {self.cost.jerk:g}, c = {self.cost.duration:g}")
        lines.append(f"constant joints: {', '.join(self.constant_joints) if self.constant_joints else 'none'}")
        if self.joint_bounds:
            lines.append("joint bounds: " + ", ".join(f"{j} [{lo:.4g}, {hi:.4g}] rad"
                                                      for j, (lo, hi) in self.joint_bounds.items()))
        for task in self.tasks:
            lines.append(f"task {task.name}: {task.frame} at phase {task.phase} + {task.fraction:g} of its duration "
                         f"reaches [{' '.join(f'{x:g}' for x in task.position)}] m within {task.tolerance:g} m")
        if self.replay != ReplaySettings():
            lines.append(f"replay: {self.replay.controller}"
                         + (", planned torques fed forward" if self.replay.feedforward else ""))
        from pipeline.scenario.problem_size import estimate_problem_size, memory_limit

        limit, how = memory_limit()
        lines.append(f"problem (mcsip optimize defaults): {estimate_problem_size(self).describe()} (limit "
                     f"{limit / 2**30:.1f} GiB, {how})")
        return "\n".join(lines)

    def _phase(self, k: int) -> Phase:
        if not isinstance(k, (int, np.integer)) or not 0 <= k < self.num_phases:
            raise ScenarioError(f"phase {k!r} out of range; phases are 0..{self.num_phases - 1}")
        return self.phases[k]


# ----------------------------------------------------------------------------------------------------------------
# Typed access to the YAML document, with line numbers and strict keys
# ----------------------------------------------------------------------------------------------------------------


def _unknown(kind: str, name: Any, valid, *, of: str = "") -> str:
    """unknown_name_message, with the valid set's owner (``of``) and the closest valid name if there is one."""
    if isinstance(name, str) and len(name) > 48:
        name = name[:45] + "..."                      # the message shows an excerpt of a long name
    msg = unknown_name_message(kind, name, valid)
    if of:
        msg = msg.replace("; valid: ", f"; valid ({of}): ", 1)
    close = difflib.get_close_matches(str(name), [str(v) for v in valid], n=1, cutoff=0.6)
    return msg + (f" (did you mean {close[0]!r}?)" if close else "")


def _type_name(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return type(value).__name__


def _show(value: Any) -> str:
    """The bad value as a message shows it: its repr, cut to 60 characters without building the whole repr."""
    return short_repr(value, 60)


@dataclass(frozen=True)
class _Node:
    """A value of the YAML document with its field path and line, and typed accessors that raise on misuse."""

    value: Any
    path: str
    line: int | None
    where: str

    def fail(self, message: str) -> NoReturn:
        loc = f"{self.where}:{self.line}" if self.line else self.where
        raise ScenarioError(f"{loc}: {self.path}: {message}" if self.path else f"{loc}: {message}")

    def _got(self) -> str:
        if self.value is None:
            return "got null"
        return f"got {_type_name(self.value)} {_show(self.value)}"

    def _child(self, key: str) -> _Node:
        lines = getattr(self.value, "key_lines", {})
        shown = key if isinstance(key, str) and len(key) <= 48 else _show(key)  # a path shows a long key cut
        path = f"{self.path}.{shown}" if self.path else str(shown)
        return _Node(self.value[key], path, lines.get(key, self.line), self.where)

    def mapping(self, *, required: tuple[str, ...] = (), optional: tuple[str, ...] = ()) -> dict[str, _Node]:
        """Fields of a mapping with exactly these keys allowed; missing or unknown keys are errors."""
        allowed = required + optional
        if not isinstance(self.value, dict):
            self.fail(f"expected a mapping with keys {', '.join(allowed)}; {self._got()}")
        for key in self.value:
            if key not in allowed:
                kid = self._child(key)
                close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                kid.fail(f"unknown key {_show(key)}; allowed keys here: {', '.join(allowed)}{hint}")
        for key in required:
            if key not in self.value:
                self.fail(f"missing required key {key!r} (required: {', '.join(required)})")
        return {k: self._child(k) for k in self.value}

    def named_mapping(self, kind: str) -> dict[str, _Node]:
        """A mapping of user-chosen names (``[A-Za-z][A-Za-z0-9_-]*``) to values."""
        if not isinstance(self.value, dict):
            self.fail(f"expected a mapping of {kind} names to {kind} definitions; {self._got()}")
        out = {}
        for key in self.value:
            kid = self._child(key)
            if not isinstance(key, str) or not _NAME_RE.fullmatch(key):
                kid.fail(f"invalid {kind} name {_show(key)}: expected letters, digits, '_' or '-', starting with a "
                         f"letter")
            out[key] = kid
        return out

    def items(self, *, length: int | None = None, what: str = "values") -> list[_Node]:
        """Items of a list (of ``length`` items if given)."""
        if not isinstance(self.value, list):
            n = f"{length} " if length is not None else ""
            self.fail(f"expected a list of {n}{what}; {self._got()}")
        if length is not None and len(self.value) != length:
            self.fail(f"expected a list of {length} {what}; got {len(self.value)} items {_show(self.value)}")
        lines = getattr(self.value, "item_lines", [self.line] * len(self.value))
        return [_Node(v, f"{self.path}[{i}]", lines[i], self.where) for i, v in enumerate(self.value)]

    def string(self) -> str:
        if not isinstance(self.value, str):
            self.fail(f"expected a string; {self._got()}")
        return self.value

    def boolean(self) -> bool:
        if not isinstance(self.value, bool):
            self.fail(f"expected true or false; {self._got()}")
        return self.value

    def integer(self, *, minimum: int | None = None) -> int:
        if isinstance(self.value, bool) or not isinstance(self.value, int):
            self.fail(f"expected an integer; {self._got()}")
        if minimum is not None and self.value < minimum:
            self.fail(f"expected an integer >= {minimum}; got {self.value}")
        return int(self.value)

    def number(self, *, unit: str = "", positive: bool = False, nonnegative: bool = False) -> float:
        u = f" [{unit}]" if unit else ""
        if isinstance(self.value, bool) or not isinstance(self.value, (int, float)):
            self.fail(f"expected a number{u}; {self._got()}")
        x = float(self.value)
        if not math.isfinite(x):
            self.fail(f"expected a finite number{u}; got {self.value!r}")
        if positive and x <= 0:
            self.fail(f"expected a number > 0{u}; got {self.value!r}")
        if nonnegative and x < 0:
            self.fail(f"expected a number >= 0{u}; got {self.value!r}")
        return x

    def vector(self, length: int, *, unit: str = "") -> tuple[float, ...]:
        u = f" [{unit}]" if unit else ""
        return tuple(n.number(unit=unit) for n in self.items(length=length, what=f"numbers{u}"))

    def name_list(self, kind: str, valid, *, allow_empty: bool = True, of: str = "") -> tuple[str, ...]:
        """A list of distinct names, each in ``valid`` (``of`` says whose names they are)."""
        nodes = self.items(what=f"{kind} names")
        if not nodes and not allow_empty:
            self.fail(f"expected at least one {kind}; valid: {', '.join(valid)}")
        seen: list[str] = []
        for n in nodes:
            name = n.string()
            if name not in valid:
                n.fail(_unknown(kind, name, valid, of=of))
            if name in seen:
                n.fail(f"{kind} {name!r} listed twice")
            seen.append(name)
        return tuple(seen)


# ----------------------------------------------------------------------------------------------------------------
# Loading
# ----------------------------------------------------------------------------------------------------------------


def available_scenarios() -> list[str]:
    """Names of the shipped scenarios (the YAML files of ``scenarios/``)."""
    return sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml"))


def resolve_scenario_path(name_or_path: str | os.PathLike) -> Path:
    """Path of a scenario given by a bare name (``sit_on_chair``) or a path to a YAML file."""
    text = os.fspath(name_or_path)
    bare_name = not isinstance(name_or_path, Path) and "/" not in text and os.sep not in text
    if bare_name and not text.endswith((".yaml", ".yml")):
        path = SCENARIOS_DIR / f"{text}.yaml"
        if not path.is_file():
            raise ScenarioError(
                _unknown("scenario", text, available_scenarios(), of=f"{SCENARIOS_DIR}/*.yaml")
                + "; or give a path to a YAML file"
            )
        return path
    path = Path(text)
    if not path.is_file():
        what = ("is a directory, not a file" if path.is_dir() else
                "is not a regular file" if path.exists() else "not found")
        raise ScenarioError(f"scenario file {text!r} {what}; shipped scenarios: {', '.join(available_scenarios())}")
    return path


def load_scenario(name_or_path: str | os.PathLike) -> Scenario:
    """Load and validate a scenario: a bare name of ``scenarios/<name>.yaml`` or a path to a YAML file.

    The file is read by :func:`pipeline.scenario.yaml_io.read_yaml`, within its limits (size, nesting, no aliases).
    Raises ScenarioError (one message, with file, line, field path, bad value and valid options) on any problem.
    """
    path = resolve_scenario_path(name_or_path)
    where = display_path(path)
    data = read_yaml(path, what="scenario file", where=where)
    if data is None:
        raise ScenarioError(f"{where}: the scenario file is empty")
    if isinstance(data, dict) and "contact_plan" in data:
        from pipeline.scenario.momentumopt import expand_contact_plan

        data = expand_contact_plan(data, path, where)
    return scenario_from_data(data, where=where, source=path)


def scenario_from_data(data: Any, *, where: str = "<scenario>", source: Path | None = None) -> Scenario:
    """Validate a parsed YAML document (plain dicts and lists) and return the Scenario; ``where`` names it."""
    root = _Node(data, "", getattr(data, "line", None), where)
    top = root.mapping(
        required=("name", "robot", "environment", "contacts", "phases"),
        optional=(
            "description",
            "initial_posture",
            "collision",
            "sip",
            "cost",
            "constant_joints",
            "duration_bounds",
            "contact_velocity_limit",
            "joint_bounds",
            "replay",
            "tasks",
        ),
    )
    name = _parse_name(top["name"])
    description = top["description"].string() if "description" in top else ""
    robot, info = _parse_robot(top["robot"])

    environment = _parse_environment(top["environment"])
    contact_nodes = top["contacts"].named_mapping("contact")
    contacts = {n: _parse_contact(node, n, info, environment) for n, node in contact_nodes.items()}
    if not contacts:
        top["contacts"].fail("expected at least one contact definition")
    duration_bounds = _parse_duration_bounds(top["duration_bounds"]) if "duration_bounds" in top else (0.2, 5.0)
    phases = _parse_phases(top["phases"], contacts, duration_bounds, robot=robot)
    contact_velocity_limit = (_parse_contact_velocity_limit(top["contact_velocity_limit"])
                              if "contact_velocity_limit" in top else Scenario.contact_velocity_limit)
    _check_contacts_used(contact_nodes, phases)
    initial, joint_bounds, constant_joints = _parse_joint_settings(top, robot, info)
    surface_bodies = _surface_bodies(robot, info)
    collision, sip = _parse_collision_and_sip(top, root, info, environment)
    _check_load_transfer(top["phases"], phases, sip)
    cost = _parse_cost(top.get("cost"))
    replay = _parse_replay(top["replay"]) if "replay" in top else ReplaySettings()
    tasks = _parse_tasks(top["tasks"], info, len(phases)) if "tasks" in top else ()

    return Scenario(
        name=name,
        description=description,
        robot=robot,
        environment=environment,
        contacts=contacts,
        phases=phases,
        initial_posture=initial,
        collision=collision,
        sip=sip,
        cost=cost,
        constant_joints=constant_joints,
        joint_bounds=joint_bounds,
        duration_bounds=duration_bounds,
        contact_velocity_limit=contact_velocity_limit,
        replay=replay,
        tasks=tasks,
        source=source,
        surface_bodies=surface_bodies,
    )


def _parse_name(node: _Node) -> str:
    """``name``: the scenario's directory under ``--runs-dir`` (:data:`_NAME_RE`, at most :data:`MAX_NAME_LENGTH`
    characters)."""
    name = node.string()
    if not _NAME_RE.fullmatch(name) or len(name) > MAX_NAME_LENGTH:
        node.fail(
            f"invalid scenario name {_show(name)}: the name is the scenario's directory under --runs-dir; "
            f"expected 1 to {MAX_NAME_LENGTH} letters, digits, '_' or '-', starting with a letter"
        )
    return name


def _parse_robot(node: _Node) -> tuple[str, RobotInfo]:
    """``robot``: one of the robots of ``robots/``; returns its name and its :func:`robots.robot_info`."""
    from robots import robot_info, robot_names

    robot = node.string()
    names = tuple(robot_names())
    if robot not in names:
        node.fail(_unknown("robot", robot, names))
    return robot, robot_info(robot)


def _check_contacts_used(contact_nodes: dict[str, _Node], phases: tuple[Phase, ...]) -> None:
    """Every contact defined under ``contacts`` is held in at least one phase."""
    used = {c for p in phases for c in p.contacts}
    for cname, cnode in contact_nodes.items():
        if cname not in used:
            cnode.fail(f"contact {cname!r} is defined but used in no phase; remove it or list it in a phase")


def _parse_joint_settings(top: dict[str, _Node], robot: str,
                          info: RobotInfo) -> tuple[dict[str, float], dict[str, tuple[float, float]], tuple[str, ...]]:
    """The scenario's joint settings: ``initial_posture`` (joint -> angle [rad]), ``joint_bounds`` (joint ->
    [lower, upper] [rad], holding that posture) and ``constant_joints`` (in the robot's joint order)."""
    joint_names = tuple(info.joint_names)
    initial = _parse_initial_posture(top.get("initial_posture"), robot, info)

    joint_bounds = _parse_joint_bounds(top["joint_bounds"], robot, initial) if "joint_bounds" in top else {}

    constant_joints: tuple[str, ...] = ()
    if "constant_joints" in top:
        given = set(top["constant_joints"].name_list("joint", joint_names))
        constant_joints = tuple(j for j in joint_names if j in given)
    return initial, joint_bounds, constant_joints


def _parse_collision_and_sip(top: dict[str, _Node], root: _Node, info: RobotInfo,
                             environment: dict[str, EnvironmentBody]) -> tuple[CollisionSettings, SipSettings]:
    """``collision`` and ``sip``: the SIP settings are checked against the largest collision margin [m] (its
    ``activation_distance`` must exceed it), named in their messages as ``collision.margin`` or as the pair
    that carries it."""
    collision = _parse_collision(top.get("collision"), info, environment)
    margin_name = "collision.margin"
    if collision.max_margin > collision.margin:
        (a, b), _ = max(collision.pair_margins, key=lambda pm: pm[1])
        margin_name = f"the margin of collision pair [{a}, {b}]"
    sip = _parse_sip(top.get("sip"), margin=collision.max_margin, root=root, margin_name=margin_name)
    return collision, sip


def _check_load_transfer(node: _Node, phases: tuple[Phase, ...], sip: SipSettings) -> None:
    """Unless ``sip.load_transfer`` is ``free``, every two consecutive phases hold a contact in common (the load
    moves through it); ``node``: the ``phases`` list, named in the message."""
    if sip.load_transfer != "free":
        for b in range(1, len(phases)):
            if not set(phases[b - 1].contacts) & set(phases[b].contacts):
                node.fail(f"phases {b} and {b + 1} hold no contact in common: with sip.load_transfer "
                          f"continuous (the default) the load cannot move from one set to the other; hold "
                          f"a contact across the boundary or set sip.load_transfer: free")


def _parse_duration_bounds(node: _Node) -> tuple[float, float]:
    """``duration_bounds``: [min, max] of every phase's duration [s], 0 < min < max <= MAX_PHASE_DURATION."""
    lo, hi = node.vector(2, unit="s")
    if not 0 < lo < hi <= MAX_PHASE_DURATION:
        node.fail(f"expected [min, max] with 0 < min < max <= {MAX_PHASE_DURATION:g} [s]; got {_show(node.value)}")
    return lo, hi


def _parse_replay(node: _Node) -> ReplaySettings:
    """``replay``: ``controller`` (one of :data:`REPLAY_CONTROLLERS`) and ``feedforward`` (boolean), both optional."""
    f = node.mapping(optional=("controller", "feedforward"))
    d = ReplaySettings()
    controller = f["controller"].string() if "controller" in f else d.controller
    if controller not in REPLAY_CONTROLLERS:
        f["controller"].fail(f"unknown replay controller {_show(controller)}; valid: {', '.join(REPLAY_CONTROLLERS)}")
    return ReplaySettings(controller=controller,
                          feedforward=f["feedforward"].boolean() if "feedforward" in f else d.feedforward)


def _parse_tasks(node: _Node, info: RobotInfo, num_phases: int) -> tuple[PoseTask, ...]:
    """``tasks``: task name -> :class:`PoseTask` (module docstring): ``frame`` one of the robot's surfaces or frames,
    ``at: {phase, fraction}`` with 0 <= phase < ``num_phases`` and 0 <= fraction <= 1, ``position`` 3 numbers [m],
    ``tolerance`` > 0 [m] (default :data:`TASK_TOLERANCE`)."""
    frames = tuple(dict.fromkeys(tuple(info.surfaces) + tuple(info.frames)))
    out = []
    for name, tn in node.named_mapping("task").items():
        f = tn.mapping(required=("frame", "at", "position"), optional=("tolerance",))
        frame = f["frame"].string()
        if frame not in frames:
            f["frame"].fail(_unknown("robot frame", frame, frames, of=f"surfaces and frames of {info.name}"))
        at = f["at"].mapping(required=("phase", "fraction"))
        phase = at["phase"].integer(minimum=0)
        if phase >= num_phases:
            at["phase"].fail(f"phase {phase} out of range; phases are 0..{num_phases - 1}")
        fraction = at["fraction"].number()
        if not 0.0 <= fraction <= 1.0:
            at["fraction"].fail(f"expected a fraction of the phase in [0, 1]; got {fraction!r}")
        position = f["position"].vector(3, unit="m")
        tolerance = f["tolerance"].number(unit="m", positive=True) if "tolerance" in f else TASK_TOLERANCE
        out.append(PoseTask(name=name, frame=frame, phase=phase, fraction=fraction, position=position,
                            tolerance=tolerance))
    return tuple(out)


def _parse_contact_velocity_limit(node: _Node) -> tuple[float, float]:
    """``contact_velocity_limit``: [linear, angular] > 0 [m/s, rad/s]."""
    lin, ang = node.vector(2, unit="m/s, rad/s")
    if not (lin > 0 and ang > 0):
        node.fail(f"expected [linear, angular] > 0 [m/s, rad/s]; got {_show(node.value)}")
    return lin, ang


def _parse_initial_posture(node: _Node | None, robot: str, info) -> dict[str, float]:
    """``initial_posture``: joint -> angle [rad]; a named posture (:data:`NAMED_POSTURES`), or a mapping of joints
    overriding it, each within the joint's limits. Absent (None): the robot's half-sitting posture."""
    joint_names = tuple(info.joint_names)
    initial = {j: float(info.half_sitting.get(j, 0.0)) for j in joint_names}
    if node is None:
        return initial
    if isinstance(node.value, str):
        if node.value not in NAMED_POSTURES:
            node.fail(_unknown("posture", node.value, NAMED_POSTURES) + "; or give a mapping joint -> angle [rad]")
    elif isinstance(node.value, dict):
        from robots import robot_spec

        spec = robot_spec(robot)
        for joint, jn in node.mapping(optional=joint_names).items():
            value = jn.number(unit="rad")
            lo, hi = spec.joint(joint).lower, spec.joint(joint).upper
            if not lo <= value <= hi:
                jn.fail(f"{joint} = {value:g} rad is outside its limits [{lo:.4g}, {hi:.4g}] rad")
            initial[joint] = value
    else:
        node.fail(
            f"expected {' or '.join(NAMED_POSTURES)} or a mapping joint -> angle [rad] overriding it; {node._got()}"
        )
    return initial


def _parse_joint_bounds(node: _Node, robot: str, initial: dict[str, float]) -> dict[str, tuple[float, float]]:
    """``joint_bounds``: joint -> [lower, upper] [rad] (null: the robot's limit), within the robot's limits, lower <
    upper, holding the initial posture; returned resolved (nulls replaced), in the robot's joint order."""
    from robots import robot_spec

    spec = robot_spec(robot)
    names = tuple(initial)
    out: dict[str, tuple[float, float]] = {}
    for joint, jn in node.mapping(optional=names).items():
        lo_node, hi_node = jn.items(length=2, what="bounds [lower, upper] [rad] (null: the robot's limit)")
        limit = spec.joint(joint)
        lo = limit.lower if lo_node.value is None else lo_node.number(unit="rad")
        hi = limit.upper if hi_node.value is None else hi_node.number(unit="rad")
        if not limit.lower <= lo < hi <= limit.upper:
            jn.fail(f"expected lower < upper within the robot's limits [{limit.lower:.4g}, {limit.upper:.4g}] rad "
                    f"of {joint} (null: the robot's limit); got {_show(jn.value)}")
        if not lo <= initial[joint] <= hi:
            jn.fail(f"the initial posture has {joint} = {initial[joint]:.4g} rad, outside these bounds "
                    f"[{lo:.4g}, {hi:.4g}] rad; widen them or set initial_posture")
        out[joint] = (lo, hi)
    return {j: out[j] for j in names if j in out}


def _surface_bodies(robot: str, info) -> dict[str, tuple[str, ...]]:
    """Robot surface -> the collision bodies that carry it: those with a primitive on the surface's link.

    Their pairs with the touched environment body are skipped while the contact holds. A surface on a link
    without primitives has none: every pair stays checked. ``SurfaceInfo.bodies`` takes
    precedence if the robot description provides it.
    """
    out: dict[str, tuple[str, ...]] = {}
    link_bodies: dict[str, tuple[str, ...]] | None = None
    for s in info.surfaces.values():
        bodies = getattr(s, "bodies", None)
        if bodies is not None:
            out[s.name] = tuple(bodies)
            continue
        if link_bodies is None:
            from robots import robot_spec

            per_link: dict[str, list[str]] = {}
            for cap in robot_spec(robot).capsules:
                names = per_link.setdefault(cap.link, [])
                if cap.body not in names:
                    names.append(cap.body)
            link_bodies = {k: tuple(v) for k, v in per_link.items()}
        out[s.name] = link_bodies.get(s.link, ())
    return out


def _parse_pose(node: _Node) -> Pose:
    f = node.mapping(required=("xyz",), optional=("rpy",))
    xyz = f["xyz"].vector(3, unit="m")
    rpy = f["rpy"].vector(3, unit="rad") if "rpy" in f else (0.0, 0.0, 0.0)
    return Pose(xyz=xyz, rpy=rpy)


def _parse_environment(node: _Node) -> dict[str, EnvironmentBody]:
    """``environment``: body name -> :class:`EnvironmentBody`, each with the size keys of its shape only
    (:data:`SHAPE_KEYS`), every size > 0 [m]."""
    bodies = {}
    keys = SHAPE_KEYS
    for name, bn in node.named_mapping("environment body").items():
        f = bn.mapping(required=("shape", "pose"), optional=("size", "radius", "length", "friction"))
        shape = f["shape"].string()
        if shape not in SHAPES:
            f["shape"].fail(_unknown("shape", shape, SHAPES))
        for key in ("size", "radius", "length"):
            if key in f and key not in keys[shape]:
                f[key].fail(f"key {key!r} is not valid for shape {shape!r}; {shape} takes: {', '.join(keys[shape])}")
        for key in keys[shape]:
            if key not in f:
                bn.fail(f"missing required key {key!r} for shape {shape!r} (takes: {', '.join(keys[shape])})")
        size = radius = length = None
        if shape == "box":
            size = f["size"].vector(3, unit="m")
            if min(size) <= 0:
                f["size"].fail(f"expected 3 full extents > 0 [m]; got {_show(f['size'].value)}")
        elif shape == "cylinder":
            radius = f["radius"].number(unit="m", positive=True)
            length = f["length"].number(unit="m", positive=True)
        elif shape == "sphere":
            radius = f["radius"].number(unit="m", positive=True)
        friction = f["friction"].number(positive=True) if "friction" in f else 0.7
        bodies[name] = EnvironmentBody(
            name=name, shape=shape, size=size, radius=radius, length=length, pose=_parse_pose(f["pose"]),
            friction=friction,
        )
    if not bodies:
        node.fail("expected at least one environment body (e.g. the floor)")
    if len(bodies) > MAX_ENVIRONMENT_BODIES:
        node.fail(f"{len(bodies)} environment bodies; at most {MAX_ENVIRONMENT_BODIES} (sit_on_chair has 12)")
    return bodies


def _components(node: _Node) -> tuple[str, ...]:
    given = node.name_list("pose component", POSE_COMPONENTS)
    return tuple(c for c in POSE_COMPONENTS if c in given)


def _parse_contact(node: _Node, name: str, info, environment: dict[str, EnvironmentBody]) -> Contact:
    f = node.mapping(
        required=("surface", "env", "target"),
        optional=("fixed", "constant", "friction", "type", "points", "alpha"),
    )
    surface = f["surface"].string()
    if surface not in info.surfaces:
        f["surface"].fail(_unknown("robot surface", surface, info.surfaces, of=f"surfaces of {info.name}"))
    s_info = info.surfaces[surface]
    env = f["env"].string()
    if env not in environment:
        f["env"].fail(_unknown("environment body", env, environment))
    target = _parse_pose(f["target"])
    ctype = _contact_type(f, surface, s_info)
    points = _contact_points(f, surface, tuple(s_info.points), ctype)
    fixed, constant = _contact_components(node, f, ctype)
    if environment[env].shape == "sphere":
        _check_contact_on_sphere(node, f, env, surface, ctype, fixed)
    friction = f["friction"].number(positive=True) if "friction" in f else environment[env].friction
    alpha = f["alpha"].number(positive=True) if "alpha" in f else 1000.0
    contact = Contact(
        name=name, surface=surface, link=s_info.link, env=env, target=target, fixed=fixed, constant=constant,
        friction=friction, type=ctype, points=points, alpha=alpha,
    )
    _check_target_on_surface(f["target"], contact, environment[env], info)
    return contact


def _contact_type(f: dict[str, _Node], surface: str, s_info: SurfaceInfo) -> str:
    """The contact's ``type`` (:data:`CONTACT_TYPES`; default: its surface's kind): planar or edge on a planar
    surface, point on a point surface."""
    ctype = s_info.kind
    if "type" in f:
        ctype = f["type"].string()
        if ctype not in CONTACT_TYPES:
            f["type"].fail(_unknown("contact type", ctype, CONTACT_TYPES))
    allowed_types = ("planar", "edge") if s_info.kind == "planar" else ("point",)
    if ctype not in allowed_types:
        (f.get("type") or f["surface"]).fail(
            f"a {ctype} contact needs a different surface: {surface!r} is a {s_info.kind} surface, "
            f"which allows types: {', '.join(allowed_types)}"
        )
    return ctype


def _contact_points(f: dict[str, _Node], surface: str, surface_points: tuple[str, ...], ctype: str) -> tuple[str, ...]:
    """The surface's contact points the contact uses: an edge contact's two (``points``, default the surface's
    first two), every point of the surface otherwise."""
    if "points" in f:
        if ctype != "edge":
            f["points"].fail(f"'points' is only for edge contacts (this contact is {ctype})")
        points = f["points"].name_list("contact point", surface_points, of=f"points of {surface!r}")
        if len(points) != 2:
            f["points"].fail(
                f"an edge contact takes 2 points of {surface!r} ({', '.join(surface_points)}); got {len(points)}"
            )
    elif ctype == "edge":
        if len(surface_points) < 2:
            f["surface"].fail(f"an edge contact needs 2 points; surface {surface!r} has {len(surface_points)}")
        points = surface_points[:2]
    else:
        points = surface_points
    return points


def _contact_components(node: _Node, f: dict[str, _Node], ctype: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The contact's ``fixed`` and ``constant`` pose components (:data:`POSE_COMPONENTS` order; default: all fixed,
    the translations only for a point contact); none in both, and only a point contact's rotations left free."""
    if "fixed" in f or "constant" in f:
        fixed = _components(f["fixed"]) if "fixed" in f else ()
        constant = _components(f["constant"]) if "constant" in f else ()
        both = [c for c in fixed if c in constant]
        if both:
            f["constant"].fail(f"component(s) {', '.join(both)} both fixed and constant; choose one")
    else:
        fixed = POSE_COMPONENTS if ctype != "point" else _TRANSLATIONS
        constant = ()
    unconstrained = [c for c in POSE_COMPONENTS if c not in fixed and c not in constant]
    allowed_free = _ROTATIONS if ctype == "point" else ()
    bad = [c for c in unconstrained if c not in allowed_free]
    if bad:
        node.fail(
            f"component(s) {', '.join(bad)} of a {ctype} contact are neither fixed nor constant; "
            f"only the rotations of point contacts may be left free: list them in 'fixed' or 'constant'"
        )
    return fixed, constant


def _check_contact_on_sphere(node: _Node, f: dict[str, _Node], env: str, surface: str, ctype: str,
                             fixed: tuple[str, ...]) -> None:
    """A contact on the sphere ``env`` is a point contact (a planar or edge contact would touch the ball at one point)
    with x, y and z fixed (a position left to the optimizer would need a region on the ball; regions are box
    faces, :func:`pipeline.scenario.region.contact_regions`)."""
    if ctype != "point":
        (f.get("type") or f["surface"]).fail(
            f"a {ctype} contact ({surface!r}) on sphere {env!r} would touch it at one point only; a contact on a "
            f"sphere must be a point contact (a point surface, e.g. a wrist pad)")
    loose = [c for c in _TRANSLATIONS if c not in fixed]
    if loose:
        (f.get("fixed") or node).fail(
            f"a contact on sphere {env!r} needs x, y and z fixed (not fixed: {', '.join(loose)}): a position found "
            f"by the optimizer would need a contact region on the sphere, and regions are box faces")


def _check_target_on_surface(node: _Node, contact: Contact, body: EnvironmentBody, info: RobotInfo) -> None:
    """The contact's fixed target components put its robot surface on the environment ``body``'s surface, within
    :data:`pipeline.scenario.region.SURFACE_TOLERANCE` (:func:`pipeline.scenario.region.target_off_surface`);
    ``node``: the ``target`` field, named in the message."""
    from pipeline.scenario.region import SURFACE_TOLERANCE, target_off_surface
    from robots import robot_spec

    geometry = next(s for s in robot_spec(info.name).surfaces if s.name == contact.surface)
    problem = target_off_surface(contact, body, geometry)
    if problem:
        node.fail(f"{problem}; a target must lie on the body's surface within {SURFACE_TOLERANCE * 1e3:g} mm "
                  f"(its fixed components: {' '.join(contact.fixed)})")


def _check_reach(node: _Node, k: int, held: list[Contact], robot: str) -> None:
    """The contacts held together at the start of phase k (those of phases k - 1 and k: the stance there holds
    them all) whose positions are fixed must be within the robot's reach of each other
    (:func:`pipeline.scenario.region.separation_bound`, a bound no posture exceeds)."""
    from pipeline.scenario.region import SURFACE_TOLERANCE, separation_bound

    placed = [c for c in held if {"x", "y", "z"} <= set(c.fixed)]
    for i, a in enumerate(placed):
        for b in placed[i + 1:]:
            dist = float(np.linalg.norm(a.target.translation() - b.target.translation()))
            bound = 0.0 if a.surface == b.surface else separation_bound(robot, a.surface, b.surface)
            if dist > bound + SURFACE_TOLERANCE:
                when = f"in phase {k}" if k == 0 else f"at the start of phase {k} (the stance after phase {k - 1})"
                node.fail(f"contacts {a.name} and {b.name} are held together {when} but their targets are "
                          f"{dist:.3f} m apart; {robot} cannot place {a.surface} and {b.surface} more than "
                          f"{bound:.3f} m apart (the lengths of the links between them)")


def _parse_phases(node: _Node, contacts: dict[str, Contact], bounds: tuple[float, float], *,
                  robot: str | None = None) -> tuple[Phase, ...]:
    nodes = node.items(what="phases")
    if not nodes:
        node.fail("expected at least one phase")
    if len(nodes) > MAX_PHASES:
        node.fail(f"{len(nodes)} phases; at most {MAX_PHASES} (the paper's sitting motion has 13)")
    phases: list[Phase] = []
    last_seen: dict[str, int] = {}
    for k, pn in enumerate(nodes):
        f = pn.mapping(required=("contacts",), optional=("duration", "fixed_duration"))
        names = f["contacts"].name_list("contact", tuple(contacts), allow_empty=False)
        surfaces: dict[str, str] = {}
        for i, c in enumerate(names):
            s = contacts[c].surface
            if s in surfaces:
                f["contacts"].items()[i].fail(
                    f"contacts {surfaces[s]!r} and {c!r} both use surface {s!r} in the same phase"
                )
            surfaces[s] = c
            if c in last_seen and last_seen[c] != k - 1:
                f["contacts"].items()[i].fail(
                    f"contact {c!r} was released after phase {last_seen[c]} and cannot hold again in phase {k}: "
                    f"a contact name is one physical contact over consecutive phases; define a new contact "
                    f"(same surface and env) for touching again"
                )
            last_seen[c] = k
        duration = f["duration"].number(unit="s", positive=True) if "duration" in f else None
        lo, hi = bounds
        if duration is not None and not lo <= duration <= hi:
            f["duration"].fail(f"duration {duration:g} s is outside duration_bounds [{lo:g}, {hi:g}] s")
        fixed_duration = f["fixed_duration"].boolean() if "fixed_duration" in f else False
        if fixed_duration and duration is None:
            f["fixed_duration"].fail("fixed_duration: true needs a duration [s] in the same phase")
        if phases and set(phases[-1].contacts) == set(names):
            f["contacts"].fail(
                f"same contacts as phases[{k - 1}] ({', '.join(names)}): consecutive phases must differ by at "
                f"least one created or released contact; merge them"
            )
        if robot is not None:
            held = dict.fromkeys((phases[-1].contacts if phases else ()) + names)
            _check_reach(f["contacts"], k, [contacts[c] for c in held], robot)
        phases.append(Phase(index=k, contacts=names, duration=duration, fixed_duration=fixed_duration))
    return tuple(phases)


def _parse_pairs(node: _Node, *, first_kind: str, first_valid, second_kind: str, second_valid, unordered: bool):
    pairs: list[tuple[str, str]] = []
    margins: list[tuple[tuple[str, str], float]] = []
    keys: dict = {}
    for pn in node.items(what=f"[{first_kind}, {second_kind}] pairs"):
        if isinstance(pn.value, list) and len(pn.value) == 3:       # [a, b, margin]: the pair's own margin
            a_node, b_node, m_node = pn.items(length=3)
            margins.append(((a_node.string(), b_node.string()), m_node.number(unit="m", nonnegative=True)))
        else:
            a_node, b_node = pn.items(length=2, what=f"names [{first_kind}, {second_kind}] (or [{first_kind}, "
                                                     f"{second_kind}, margin [m]])")
        a, b = a_node.string(), b_node.string()
        if a not in first_valid:
            a_node.fail(_unknown(first_kind, a, first_valid))
        if b not in second_valid:
            b_node.fail(_unknown(second_kind, b, second_valid))
        key = frozenset((a, b)) if unordered else (a, b)
        if unordered and a == b:
            pn.fail(f"pair of {a!r} with itself")
        if key in keys:
            pn.fail(f"duplicate pair [{a}, {b}] (already at {keys[key]})")
        keys[key] = pn.path
        pairs.append((a, b))
    return tuple(pairs), tuple(margins)


def _parse_collision(node: _Node | None, info, environment) -> CollisionSettings:
    if node is None:
        return CollisionSettings()
    f = node.mapping(optional=("margin", "pairs"))
    margin = f["margin"].number(unit="m", nonnegative=True) if "margin" in f else 0.01
    robot_env: tuple = ()
    self_pairs: tuple = ()
    env_margins: tuple = ()
    self_margins: tuple = ()
    if "pairs" in f:
        p = f["pairs"].mapping(optional=("robot_environment", "self"))
        given = {k: len(p[k].value) for k in ("robot_environment", "self") if k in p and isinstance(p[k].value, list)}
        if sum(given.values()) > MAX_COLLISION_PAIRS:
            f["pairs"].fail(f"{' + '.join(f'{n} {k}' for k, n in given.items())} pairs; at most "
                            f"{MAX_COLLISION_PAIRS} in all (sit_on_chair has 70)")
        bodies = tuple(info.collision_bodies)
        if "robot_environment" in p:
            robot_env, env_margins = _parse_pairs(
                p["robot_environment"], first_kind="robot collision body", first_valid=bodies,
                second_kind="environment body", second_valid=tuple(environment), unordered=False,
            )
        if "self" in p:
            self_pairs, self_margins = _parse_pairs(
                p["self"], first_kind="robot collision body", first_valid=bodies,
                second_kind="robot collision body", second_valid=bodies, unordered=True,
            )
            adjacent = {frozenset(a) for a in info.adjacent_pairs}
            for i, (a, b) in enumerate(self_pairs):
                if frozenset((a, b)) in adjacent:
                    p["self"].items()[i].fail(
                        f"[{a}, {b}] are adjacent bodies of {info.name}, excluded from self-collision "
                        f"(they overlap by construction); adjacent pairs: "
                        + ", ".join(sorted("-".join(sorted(x)) for x in adjacent))
                    )
    return CollisionSettings(margin=margin, robot_environment=robot_env, self_pairs=self_pairs,
                             pair_margins=env_margins + self_margins)


def _bounded(f: dict[str, _Node], key: str, default: int, lo: int, hi: int, typical: str) -> int:
    """The integer field ``key`` of the mapping ``f`` (``default`` if absent), within [lo, hi]."""
    if key not in f:
        return default
    value = f[key].integer(minimum=lo)
    if value > hi:
        f[key].fail(f"expected an integer in {lo}..{hi} ({typical}); got {value}")
    return value


def _parse_sip(node: _Node | None, *, margin: float, root: _Node,
               margin_name: str = "collision.margin") -> SipSettings:
    """``margin``: the largest margin of any pair [m], ``margin_name`` the field that sets it (for the message)."""
    if node is None:
        if SipSettings().activation_distance <= margin:
            root.fail(f"{margin_name} {margin:g} m must be below the default sip.activation_distance "
                      f"{SipSettings().activation_distance:g} m; set sip.activation_distance")
        return SipSettings()
    f = node.mapping(
        optional=("intervals_per_phase", "poly_order", "equality_order", "collision_samples", "activation_distance",
                  "load_transfer")
    )
    d = SipSettings()
    poly_order = _bounded(f, "poly_order", d.poly_order, 1, MAX_POLY_ORDER, "the paper: 5")
    equality_order = _bounded(f, "equality_order", d.equality_order, 0, MAX_POLY_ORDER, "the paper: 2")
    if equality_order > poly_order:
        f["equality_order"].fail(f"equality_order ({equality_order}) must not exceed poly_order ({poly_order})")
    activation = d.activation_distance
    if "activation_distance" in f:
        activation = f["activation_distance"].number(unit="m", positive=True)
    if activation <= margin:
        (f.get("activation_distance") or node).fail(
            f"activation_distance {activation:g} m must exceed {margin_name} {margin:g} m"
        )
    intervals = _bounded(f, "intervals_per_phase", d.intervals_per_phase, 1, MAX_INTERVALS_PER_PHASE,
                         "the paper: 6")
    samples = _bounded(f, "collision_samples", d.collision_samples, 2, MAX_COLLISION_SAMPLES, "default 5")
    transfer = d.load_transfer
    if "load_transfer" in f:
        transfer = f["load_transfer"].string()
        if transfer not in LOAD_TRANSFERS:
            f["load_transfer"].fail(_unknown("load_transfer", transfer, LOAD_TRANSFERS))
    return SipSettings(
        intervals_per_phase=intervals,
        poly_order=poly_order,
        equality_order=equality_order,
        collision_samples=samples,
        activation_distance=activation,
        load_transfer=transfer,
    )


def _parse_cost(node: _Node | None) -> CostWeights:
    if node is None:
        return CostWeights()
    f = node.mapping(optional=("torque", "jerk", "duration"))
    d = CostWeights()
    return CostWeights(
        torque=f["torque"].number(nonnegative=True) if "torque" in f else d.torque,
        jerk=f["jerk"].number(nonnegative=True) if "jerk" in f else d.jerk,
        duration=f["duration"].number(nonnegative=True) if "duration" in f else d.duration,
    )
