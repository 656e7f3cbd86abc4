"""Collision avoidance constraints: signed distances of robot capsules and environment primitives, their
minimum over every time interval of the motion, and the gradients the optimizer needs.

Geometry (coal through Pinocchio's ``GeometryModel``). Every robot collision body is one or more true coal
capsules from the robot description (``spec.capsules``: centre at the midpoint of ``p_from``-``p_to``, z axis
along the segment, full length), on the parent joint of its link's body frame; every environment body of the
scenario is a coal ``Box``, ``Cylinder`` or ``Sphere`` on the universe joint. A body pair of the scenario is expanded to
its primitive pairs and its distance is the minimum over them.

Constrained quantity. The paper constrains delta = sign(d) d^2 (eq. 3.12f) because its STP-BV distance
algorithm returns squared distances. Here the constraint is the signed distance d itself (negative in
penetration, coal's ``enable_signed_distance``): d >= margin. Its gradient n^T (J_b - J_a) has unit-norm
direction at contact, where the gradient of d^2 vanishes (2 d grad d = 0 at d = 0): with delta the constraint
Jacobian degenerates exactly where the constraint matters (no constraint qualification at contact, and
Newton steps stall); d is also in metres, like the margin.

Interval minimum (paper Section 5.3). For interval j and pair p, min over tau in [0, 1] of d(q(j, tau)):

1. coarse sampling at ``sip.collision_samples`` equally spaced tau (interval ends included, each shared with
   the neighbouring interval, so evaluated once), one batched ``computeDistances`` per sample;
2. an entry is *active* if its coarse minimum is below ``sip.activation_distance``. Only active entries are
   refined and carry gradients; the others are returned with ``active == False``, their coarse minimum as
   value (an upper bound of the true minimum, >= activation_distance > margin) and zero gradients: the NLP
   drops them (they are not constraints of this iterate);
3. golden-section search in the bracket [tau_{i-1}, tau_{i+1}] around the coarse argmin tau_i (clipped at
   the interval ends), all active entries in lock step, every probe configuration evaluated once;
4. a-posteriori check: the refined minimum must not exceed the coarse samples. If it does, the distance is
   not unimodal in the bracket: the best sample is kept (``fallback`` flags this when the coarse argmin was
   interior; at an interval end the sample itself is the expected answer), and each half bracket on either
   side of it is searched again, the best of the three being returned (two minima straddling the sample,
   the common failure, are then both seen; more wiggles than that in half an interval are not).

Gradients (Danskin's theorem). At the argmin tau* with witness points p_a, p_b and unit normal n from body a
to body b, d d / d q = n^T (J_b(p_b) - J_a(p_a)), J the point Jacobians (LOCAL_WORLD_ALIGNED joint Jacobians
translated to the witness points; here v = dq/dt, see :mod:`pipeline.model.robot`). Chain rule: d value /
d P[j + c, i] = N_c(tau*) (dd/dq)_i for the 4 active control points, and d value / d T_k =
(dd/dq) . dq/dT_k at fixed (j, tau*). The motion of tau* with the parameters does not contribute: at an
interior minimum dd/dtau = 0, at an interval end tau* stays put (Danskin holds on the compact [0, 1]).
Capsules and boxes are not strictly convex, so d is only piecewise C1 (a witness point jumps between
parallel features); the paper used STP-BV volumes for that reason.

Curvature (for the optimizer's exact Hessian). :meth:`CollisionModel.core_hessian`: the Hessian in q of a pair's
distance, exact where its witnesses stay on their features: the core points fixed in their bodies, the normal's
turning, and the witnesses' sliding on a segment's interior or a box's face or edge (envelope theorem). The
argmin's own motion with the parameters (an interior interval minimum) is added by
:meth:`pipeline.sip.problem.SipProblem._collision_hessian` from :meth:`CollisionModel.distance_gradients` at tau* +- h.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import coal
import numpy as np
import pinocchio as pin

from pipeline.trajectory.bspline import SplineLayout
from pipeline.errors import ModelError, ScenarioError, unknown_name_message
from pipeline.scenario.schema import SHAPES

if TYPE_CHECKING:
    from pipeline.scenario.schema import Scenario
    from pipeline.model.robot import RobotModel

#: Prefix of every collision constraint name, e.g. "collision/r_thigh-chair_seat".
NAME_PREFIX = "collision/"

_INVPHI = (np.sqrt(5.0) - 1.0) / 2.0  # golden ratio conjugate 0.618...
_TAU4 = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])  # nodes to recover the cubic coefficients on an interval
_V4_INV = np.linalg.inv(_TAU4[:, None] ** np.arange(4))  # (4 powers, 4 nodes)


class PairDistances(NamedTuple):
    """Distances of every body pair at one configuration (minimum over its primitive pairs).

    ``value``: signed distance [m], negative in penetration, shape (n_pairs,).
    ``witness_a``, ``witness_b``: nearest points on body a and body b, world frame [m], shape (n_pairs, 3).
    ``normal``: unit normal from body a to body b (moving b along it increases d), shape (n_pairs, 3).
    ``gradient``: d value / d q, shape (n_pairs, nv) [m/rad or m/m]; None unless asked for.
    """

    value: np.ndarray
    witness_a: np.ndarray
    witness_b: np.ndarray
    normal: np.ndarray
    gradient: np.ndarray | None
    joint_a: np.ndarray | None = None   # (n_pairs,) Pinocchio joint carrying each witness point (0: environment)
    joint_b: np.ndarray | None = None
    radius_a: np.ndarray | None = None  # (n_pairs,) radius of the witness primitive (capsule, sphere; box: 0) [m]
    radius_b: np.ndarray | None = None
    prim: np.ndarray | None = None      # primitive pair of the minimum (CollisionModel.core_hessian); -1 if none


class IntervalMinima(NamedTuple):
    """Minimum distance of every checked (interval, pair) entry over its interval, with gradients.

    One entry per interval j and pair p checked in the phase of j (robot-environment pairs of a body in
    contact with that environment body are not checked), interval-major. n = number of entries.

    ``names``: constraint name of each pair, "collision/<body a>-<body b>", shape (n_pairs,).
    ``interval``, ``pair``: interval index and index into ``names`` of each entry, shape (n,).
    ``value``: minimum signed distance over the interval [m], shape (n,); for inactive entries the coarse
      minimum (an upper bound, >= activation distance).
    ``tau``, ``t``: argmin, normalized in [0, 1] and absolute [s], shape (n,).
    ``active``: coarse minimum < activation distance: refined, a constraint of this iterate, shape (n,).
    ``fallback``: the a-posteriori check rejected the golden-section result at an interior coarse argmin
      (not unimodal in the bracket): the value is the best of that sample and of a search of each half
      bracket, shape (n,).
    ``transition``: the interval touches a phase boundary where this robot-environment pair starts or stops
      being in contact (a swing foot and the floor at lift-off and touch-down): the distance is ~0 at that end
      by construction, so a bound value >= margin cannot hold there, shape (n,).
    ``ctrl``: indices of the 4 control points the gradient block refers to (j .. j+3), shape (n, 4).
    ``grad_ctrl``: d value / d P[ctrl[e, c], i], shape (n, 4, nv); zero for inactive entries.
    ``grad_durations``: d value / d T_k [m/s], shape (n, n_phases); zero for inactive entries.
    ``witness_a``, ``witness_b``, ``normal``: at the argmin, world frame, shape (n, 3); NaN if inactive.
    ``stats``: counters of this evaluation, see :class:`CollisionStats`.
    """

    names: tuple[str, ...]
    interval: np.ndarray
    pair: np.ndarray
    value: np.ndarray
    tau: np.ndarray
    t: np.ndarray
    active: np.ndarray
    fallback: np.ndarray
    transition: np.ndarray
    ctrl: np.ndarray
    grad_ctrl: np.ndarray
    grad_durations: np.ndarray
    witness_a: np.ndarray
    witness_b: np.ndarray
    normal: np.ndarray
    stats: "CollisionStats"
    joint_a: np.ndarray | None = None   # (n,) Pinocchio joint of each witness point (0: environment; -1: inactive)
    joint_b: np.ndarray | None = None
    radius_a: np.ndarray | None = None  # (n,) radius of the witness primitive [m]
    radius_b: np.ndarray | None = None
    prim: np.ndarray | None = None      # primitive pair of the minimum (CollisionModel.core_hessian); -1 if none

    def entry_name(self, e: int) -> str:
        """Name of entry ``e`` with its interval, e.g. "collision/r_thigh-chair_seat[j=12]"."""
        return f"{self.names[self.pair[e]]}[j={int(self.interval[e])}]"


class CollisionStats(NamedTuple):
    """Work done by one :meth:`CollisionModel.interval_minima` call."""

    n_entries: int             # checked (interval, pair) entries
    n_refined: int             # active entries refined by golden-section search
    n_fallback: int            # entries failing the a-posteriori check (then searched in half brackets)
    n_configurations: int      # forward-kinematics evaluations (coarse samples + unique probes + argmins)
    n_distance_calls: int      # primitive-pair distance computations
    n_golden_iterations: int   # lock-step golden-section iterations (both passes)


def golden_section(f, lo, hi, tol: float):
    """Golden-section search of min f on [lo, hi], vectorized over independent problems, in lock step.

    ``f(idx, x)``: values at points ``x`` (m,) of the problems ``idx`` (m,) (indices into lo/hi), one new point
    per unfinished problem per iteration. ``lo``, ``hi``: brackets, shape (n,); ``tol``: final bracket width.
    Returns ``(x_best, f_best, iterations)``: the best final probe of each problem, whose value is <= every
    probe of that problem (only the worse interior point is ever discarded); for a function that is not
    unimodal in the bracket it can still exceed the function's minimum there, see :func:`a_posteriori`.
    """
    lo = np.array(lo, dtype=float)
    hi = np.array(hi, dtype=float)
    n = lo.size
    if n == 0:
        return np.zeros(0), np.zeros(0), 0
    width = hi - lo
    with np.errstate(divide="ignore"):
        n_iter = np.where(width > tol, np.ceil(np.log(tol / np.maximum(width, 1e-300)) / np.log(_INVPHI)), 0)
    n_iter = n_iter.astype(int)
    a, b = lo.copy(), hi.copy()
    c = b - _INVPHI * (b - a)
    d = a + _INVPHI * (b - a)
    idx = np.arange(n)
    both = f(np.concatenate((idx, idx)), np.concatenate((c, d)))
    fc, fd = both[:n].copy(), both[n:].copy()
    it = 0
    while True:
        run = n_iter > it
        if not run.any():
            break
        left = run & (fc < fd)  # minimum in [a, d]: drop (d, b]
        right = run & ~left  # minimum in [c, b]: drop [a, c)
        b[left], d[left], fd[left] = d[left], c[left], fc[left]
        c[left] = b[left] - _INVPHI * (b[left] - a[left])
        a[right], c[right], fc[right] = c[right], d[right], fd[right]
        d[right] = a[right] + _INVPHI * (b[right] - a[right])
        ri = np.nonzero(run)[0]
        x_new = np.where(left[ri], c[ri], d[ri])
        f_new = f(ri, x_new)
        li = left[ri]
        fc[ri[li]] = f_new[li]
        fd[ri[~li]] = f_new[~li]
        it += 1
    take_c = fc <= fd
    return np.where(take_c, c, d), np.where(take_c, fc, fd), it


def a_posteriori(x_refined, f_refined, x_sample, f_sample, interior, atol: float = 1e-9):
    """The a-posteriori check of the refined minima (paper Section 5.3).

    The refined minimum must not exceed the best coarse sample ``f_sample``; where it does, the function is
    not unimodal in the bracket and the sample is kept. All arguments shape (n,); ``interior``: the coarse
    argmin is not an interval end. Returns ``(x, f, fallback)`` with ``f = min(f_refined, f_sample)``;
    ``fallback`` is True where an interior sample beat the refinement by more than ``atol`` [m] (a flat
    distance, e.g. two bodies that do not move relative to each other, ties up to round-off and GJK noise
    on curved shapes, ~1e-11 m: not flagged).
    """
    keep_sample = f_refined > f_sample
    x = np.where(keep_sample, x_sample, x_refined)
    f = np.where(keep_sample, f_sample, f_refined)
    return x, f, keep_sample & interior & (f_refined - f_sample > atol)


def is_ground(env) -> bool:
    """True for a ground plane treated by ``split_ground``: :meth:`pipeline.scenario.schema.EnvironmentBody.is_ground`
    (a level box at least :data:`pipeline.scenario.schema.GROUND_EXTENT` wide in x and y, a floor)."""
    return env.is_ground()


def _segment_frame(p_from, p_to) -> pin.SE3:
    """Placement of a capsule in its link frame: centre at the midpoint, z axis along the segment."""
    a, b = np.asarray(p_from, dtype=float), np.asarray(p_to, dtype=float)
    axis = b - a
    length = np.linalg.norm(axis)
    if length < 1e-12:
        return pin.SE3(np.eye(3), 0.5 * (a + b))
    z = axis / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return pin.SE3(np.column_stack((x, np.cross(z, x), z)), 0.5 * (a + b))


class CollisionModel:
    """Coal collision geometry of a robot in a scenario and the interval minima of the scenario's pairs.

    ``robot``: :class:`~pipeline.model.robot.RobotModel` (its Pinocchio model; this object keeps its own Data).
    ``scenario``: :class:`~pipeline.scenario.schema.Scenario` with the environment, the pairs, ``sip`` settings.
    ``samples``, ``activation_distance`` [m]: override ``scenario.sip.collision_samples`` /
    ``activation_distance`` (e.g. ``activation_distance=np.inf`` refines every entry).
    ``tau_tolerance``: final golden-section bracket in normalized time (1e-6 of the interval). What sets it is the
    gradient, not the value: the value's error is second order in the argmin's, ~ 0.5 d''(t) (tau_tolerance h)^2,
    but the gradient taken at the found argmin (Danskin) is off by d^2 d / dx dtau times the argmin's error, first
    order. That error is a floor under IPOPT's dual infeasibility and makes the rows' Jacobian inconsistent with
    their values from one evaluation to the next (the measurements: docs/decisions.md, 2026-12-25 session 15).
    ``gjk_tolerance``, ``epa_tolerance``: coal's convergence thresholds; tighter than coal's 1e-6 default
    because capsule-cylinder distances converge linearly and the value error is of that order.
    ``split_ground``: a robot body against a *ground* (:func:`is_ground`: a level box at least
    :data:`pipeline.scenario.schema.GROUND_EXTENT` wide, the floor) becomes one pair per end sphere of its capsules,
    named ``collision/<body>-<env>#<i>``. A capsule's distance to a plane is the smaller of its end spheres'
    distances, so these rows say exactly what the capsule row says; but a level foot (pitch 0, where a planned
    swing foot sits) is at the kink of that minimum, where IPOPT's iterates zigzag, while each sphere's distance
    is smooth. The optimizer uses it; :attr:`parent` maps each pair to the scenario's body pair.
    """

    def __init__(self, robot: RobotModel, scenario: Scenario, *, samples: int | None = None,
                 activation_distance: float | None = None,
                 tau_tolerance: float = 1e-6, gjk_tolerance: float = 1e-11, epa_tolerance: float = 1e-9,
                 split_ground: bool = False):
        if scenario.robot != robot.spec.name:
            raise ScenarioError(f"scenario {scenario.name!r} is for robot {scenario.robot!r}, not {robot.spec.name!r}")
        self.robot = robot
        self.scenario = scenario
        self.model = robot.model
        self.data = robot.model.createData()
        self.samples = int(scenario.sip.collision_samples if samples is None else samples)
        if self.samples < 2:
            raise ValueError(f"samples must be >= 2 (both interval ends), got {self.samples}")
        self.activation_distance = float(
            scenario.sip.activation_distance if activation_distance is None else activation_distance)
        if not 0.0 < tau_tolerance < 1.0:
            raise ValueError(f"tau_tolerance must be in (0, 1), got {tau_tolerance!r}")
        self.tau_tolerance = float(tau_tolerance)

        gm = pin.GeometryModel()
        body_geoms = self._robot_geometry(gm)
        robot_bodies = tuple(body_geoms)
        self._environment_geometry(gm, body_geoms)
        starts, geom_a, geom_b, pairs, names, parent = self._primitive_pairs(gm, body_geoms, robot_bodies,
                                                                             split_ground)
        self.geometry_model = gm
        self.geometry_data = pin.GeometryData(gm)
        for req in self.geometry_data.distanceRequests:
            req.enable_signed_distance = True
            req.gjk_tolerance = gjk_tolerance
            req.epa_tolerance = epa_tolerance
        self._results = list(self.geometry_data.distanceResults)  # proxies: ~0.1 us per read instead of 0.3

        #: Body pairs (a, b) in constraint order: robot-environment pairs, then self pairs (a body pair against a
        #: ground appears once per end sphere with ``split_ground``).
        self.pairs: tuple[tuple[str, str], ...] = pairs
        #: Constraint name of each pair.
        self.names: tuple[str, ...] = tuple(names)
        #: Index of each pair's body pair in the scenario's (robot_environment + self) order.
        self.parent = np.array(parent, dtype=int)
        self.n_pairs = len(pairs)
        self.n_primitive_pairs = len(gm.collisionPairs)
        self._start = np.array(starts)  # primitive pairs of body pair p: start[p] .. start[p+1]-1
        self._prims = [list(range(starts[p], starts[p + 1])) for p in range(self.n_pairs)]
        self._primitive_tables(gm, geom_a, geom_b)
        # (n_phases, n_pairs): pair checked in phase k.
        self.checked = self._checked_body_pairs()[:, self.parent]
        self._active_now = np.ones(self.n_primitive_pairs, dtype=bool)
        self._prim_to_pair = np.repeat(np.arange(self.n_pairs), np.diff(self._start))

    def _primitive_pairs(self, gm, body_geoms: dict[str, list[int]], robot_bodies: tuple[str, ...],
                         split_ground: bool) -> tuple[list[int], list[int], list[int], tuple[tuple[str, str], ...],
                                                      list[str], list[int]]:
        """Add the scenario's body pairs (robot-environment, then self pairs) to ``gm`` as collision pairs of their
        primitives; with ``split_ground`` a robot body against a ground becomes one pair per end sphere of its
        capsules (the spheres added to ``gm`` once per body). Returns ``(starts, geom_a, geom_b, pairs, names,
        parent)``: pair p's primitive pairs are ``starts[p] .. starts[p + 1] - 1``; ``geom_a``, ``geom_b`` the
        geometry ids of body a's and body b's primitive in each primitive pair; per pair its body pair (a, b), its
        constraint name and the index of its body pair in the scenario's order."""
        scenario, col = self.scenario, self.scenario.collision
        body_pairs = tuple(col.robot_environment) + tuple(col.self_pairs)
        n_env = len(col.robot_environment)
        starts, geom_a, geom_b = [0], [], []
        pairs, names, parent = [], [], []
        spheres: dict[str, list[int]] = {}
        for idx, (a, b) in enumerate(body_pairs):
            for body, valid in ((a, robot_bodies), (b, tuple(body_geoms))):
                if body not in body_geoms:
                    raise ModelError(unknown_name_message(f"collision body of {self.robot.spec.name}", body, valid))
            split = split_ground and idx < n_env and is_ground(scenario.environment[b])
            if split:
                if a not in spheres:
                    spheres[a] = self._end_spheres(gm, a)
                groups = [[g] for g in spheres[a]]
            else:
                groups = [body_geoms[a]]
            for i, ga_list in enumerate(groups):
                for ga in ga_list:
                    for gb in body_geoms[b]:
                        gm.addCollisionPair(pin.CollisionPair(ga, gb))
                        geom_a.append(ga)
                        geom_b.append(gb)
                starts.append(len(gm.collisionPairs))
                pairs.append((a, b))
                names.append(f"{NAME_PREFIX}{a}-{b}" + (f"#{i}" if split else ""))
                parent.append(idx)
        return starts, geom_a, geom_b, tuple(pairs), names, parent

    def _primitive_tables(self, gm, geom_a: list[int], geom_b: list[int]) -> None:
        """Per primitive pair, from the geometry ids ``geom_a``, ``geom_b`` of its body a's and body b's primitive:
        whether coal stores it as (b, a) (``_swapped``: its results run from the pair's first to its second
        geometry), the ids (``_geom_a``, ``_geom_b``), the joints carrying them (``_joint_a``, ``_joint_b``) and
        their radii [m] (``_radius_a``, ``_radius_b``: capsules, spheres; 0 for boxes)."""
        self._swapped = np.array([cp.first != ga for cp, ga in zip(gm.collisionPairs, geom_a)])
        self._geom_a, self._geom_b = np.array(geom_a, dtype=int), np.array(geom_b, dtype=int)
        self._joint_a = np.array([gm.geometryObjects[g].parentJoint for g in geom_a])  # joint of body a's primitive
        self._joint_b = np.array([gm.geometryObjects[g].parentJoint for g in geom_b])
        # witness point = core point + radius * normal: a capsule's segment and a sphere's centre are inflated by
        # their radius; a box and a cylinder are their own cores (a coal Cylinder has a ``radius`` too: not this one)
        def inflation(g: int) -> float:
            shape = gm.geometryObjects[g].geometry
            return float(shape.radius) if isinstance(shape, (coal.Capsule, coal.Sphere)) else 0.0

        self._radius_a = np.array([inflation(g) for g in geom_a])
        self._radius_b = np.array([inflation(g) for g in geom_b])

    def _checked_body_pairs(self) -> np.ndarray:
        """(n_phases, n_body_pairs) bool, in the scenario's (robot_environment + self) order: the body pair is
        checked in phase k (a robot-environment pair if :meth:`Scenario.robot_environment_pairs` keeps it there,
        a self pair always)."""
        scenario, col = self.scenario, self.scenario.collision
        n_env = len(col.robot_environment)
        checked = np.ones((scenario.num_phases, n_env + len(col.self_pairs)), dtype=bool)
        for k in range(scenario.num_phases):
            kept = set(scenario.robot_environment_pairs(k))
            checked[k, :n_env] = [p in kept for p in col.robot_environment]
        return checked

    def _robot_geometry(self, gm) -> dict[str, list[int]]:
        """Add the robot's collision capsules (the robot file's, each on its link's frame, its segment along the
        local z axis) to ``gm``; returns body -> geometry ids."""
        body_geoms: dict[str, list[int]] = {}
        for cap in self.robot.spec.capsules:
            fid = self.robot.frame_id(cap.link)
            frame = self.model.frames[fid]
            local = _segment_frame(cap.p_from, cap.p_to)
            geoms = body_geoms.setdefault(cap.body, [])
            obj = pin.GeometryObject(f"{cap.body}/{len(geoms)}", frame.parentJoint, fid, frame.placement * local,
                                     coal.Capsule(cap.radius, cap.length))
            geoms.append(gm.addGeometryObject(obj))
        return body_geoms

    def _environment_geometry(self, gm, body_geoms: dict[str, list[int]]) -> None:
        """Add the scenario's environment bodies (boxes, cylinders, spheres, fixed in the world) to ``gm`` and
        ``body_geoms``. A sphere is a coal ``Sphere``: a point core inflated by its radius, like a capsule's end
        (:meth:`core_hessian`; exact closed-form distances to a capsule)."""
        for name, env in self.scenario.environment.items():
            if name in body_geoms:
                raise ScenarioError(f"environment body {name!r} has the name of a robot collision body")
            if env.shape == "box":
                shape = coal.Box(*env.size)
            elif env.shape == "cylinder":
                shape = coal.Cylinder(env.radius, env.length)
            elif env.shape == "sphere":
                shape = coal.Sphere(env.radius)
            else:
                raise ScenarioError(unknown_name_message("environment shape", env.shape, SHAPES))
            obj = pin.GeometryObject(f"{name}/0", 0, 0, pin.SE3(env.pose.rotation(), env.pose.translation()), shape)
            body_geoms[name] = [gm.addGeometryObject(obj)]

    def _end_spheres(self, gm, body: str) -> list[int]:
        """Add a sphere at each end of ``body``'s capsules (their radius) to ``gm``: a body against the ground
        checked end by end (``split_ground``); returns their geometry ids."""
        ids: list[int] = []
        for cap in (c for c in self.robot.spec.capsules if c.body == body):
            fid = self.robot.frame_id(cap.link)
            frame = self.model.frames[fid]
            for end in (cap.p_from, cap.p_to):
                obj = pin.GeometryObject(f"{body}/end{len(ids)}", frame.parentJoint, fid,
                                         frame.placement * pin.SE3(np.eye(3), np.array(end, dtype=float)),
                                         coal.Sphere(cap.radius))
                ids.append(gm.addGeometryObject(obj))
        return ids

    # ------------------------------------------------------------------ one configuration
    def pair_distances(self, q, *, gradients: bool = False) -> PairDistances:
        """Distances of all body pairs at configuration ``q`` (nq,), see :class:`PairDistances`."""
        q = np.asarray(q, dtype=float)
        self._set_active(np.ones(self.n_primitive_pairs, dtype=bool))
        pin.computeDistances(self.model, self.data, self.geometry_model, self.geometry_data, q)
        dp = np.fromiter((r.min_distance for r in self._results), float, self.n_primitive_pairs)
        off = np.zeros(self.n_pairs, dtype=int)
        for p, prims in enumerate(self._prims):
            if len(prims) > 1:
                off[p] = int(np.argmin(dp[prims]))
        best = self._start[:-1] + off
        w = _Witnesses(self, self.n_pairs, gradients)
        if gradients:
            pin.computeJointJacobians(self.model, self.data, q)
        cache: dict = {}
        for i, k in enumerate(best):
            w.record(i, int(k), cache)
        return PairDistances(dp[best], w.pa, w.pb, w.normal, w.gradient() if gradients else None, w.ja, w.jb,
                             w.ra, w.rb, w.prim)

    def distance_gradients(self, qs, pairs, *, gradients: bool = True):
        """Distance of pair ``pairs[i]`` at configuration ``qs[i]`` and its gradient in q (Danskin), for m items:
        ``qs`` (m, nq), ``pairs`` (m,) indices into :attr:`names`. Returns ``(value (m,), gradient (m, nv) or
        None)``. The pair's primitives only (not every pair, as :meth:`pair_distances` does)."""
        model, gm, gd = self.model, self.geometry_model, self.geometry_data
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        pairs = np.asarray(pairs, dtype=int)
        value = np.empty(pairs.size)
        w = _Witnesses(self, pairs.size, gradients)
        for i, (q, p) in enumerate(zip(qs, pairs.tolist())):
            if gradients:
                pin.computeJointJacobians(model, self.data, q)   # also the joint placements
                pin.updateGeometryPlacements(model, self.data, gm, gd)
            else:
                pin.updateGeometryPlacements(model, self.data, gm, gd, q)
            dk = [pin.computeDistance(gm, gd, k).min_distance for k in self._prims[p]]
            best = int(np.argmin(dk))
            value[i] = dk[best]
            if gradients:
                w.record(i, self._prims[p][best], {})
        return value, w.gradient() if gradients else None

    def core_hessian(self, q, prim: int, witness_a, witness_b, normal, point_hessian,
                     *, feature_tol: float = 1e-7) -> np.ndarray:
        """Hessian in q (nv, nv) of the distance of primitive pair ``prim`` at ``q``, given its witnesses and
        normal there (from :meth:`pair_distances` or :meth:`interval_minima`).

        Every primitive is a core (a point: a sphere's centre; a segment, a box, a cylinder) inflated by its radius,
        so d = D - r_a - r_b with D = min over the core points y of |c_b(q, y) - c_a(q, y)|. With the core points
        fixed in their bodies, D's curvature is n . (Hess c_b - Hess c_a) (``point_hessian``:
        :class:`pipeline.sip.second_order.PointHessian`) plus the normal's turning G^T (I - n n^T) G / D, G = J_b - J_a
        the core points' Jacobians. The core points then slide on their features (a segment's interior, a box's
        face or edge, a cylinder's cap or side, found from the witness within ``feature_tol`` [m] of the feature
        bounds): the envelope theorem subtracts F_xy F_yy^+ F_yx, with y the features' free coordinates,
        F_yy = T^T (I - n n^T) T / D and F_yx = T^T (I - n n^T) G / D + (t x n)^T J_w (a feature direction t turns with
        its body), T the free directions (signed: a's minus). A cylinder's side is its axis inflated by its radius
        (the core point on the axis, sliding along it: :meth:`_side_inflation`), which carries the side's
        circumferential curvature. Exact where the witness features do not change (a cylinder's rim: its curvature
        is left out)."""
        model, data, gm = self.model, self.data, self.geometry_model
        q = np.asarray(q, dtype=float)
        n = np.asarray(normal, dtype=float)
        nv = model.nv
        pin.computeJointJacobians(model, data, q)        # also the joint placements
        side_a = self._side_inflation(int(self._geom_a[prim]), int(self._joint_a[prim]), witness_a, feature_tol)
        side_b = self._side_inflation(int(self._geom_b[prim]), int(self._joint_b[prim]), witness_b, feature_tol)
        ca = np.asarray(witness_a, dtype=float) - (self._radius_a[prim] + side_a) * n
        cb = np.asarray(witness_b, dtype=float) + (self._radius_b[prim] + side_b) * n
        D = float(np.linalg.norm(cb - ca))
        H = np.zeros((nv, nv))
        G = np.zeros((3, nv))
        T, F_rot = [], []
        for geom, joint, c, sgn, side in ((self._geom_a[prim], self._joint_a[prim], ca, -1.0, side_a),
                                          (self._geom_b[prim], self._joint_b[prim], cb, 1.0, side_b)):
            joint = int(joint)
            go = gm.geometryObjects[int(geom)]
            Jw = np.zeros((3, nv))
            if joint > 0:
                Mj = data.oMi[joint]
                J = pin.getJointJacobian(model, data, joint, pin.LOCAL_WORLD_ALIGNED)
                Jw = J[3:]
                G += sgn * (J[:3] + np.cross(J[3:].T, c - Mj.translation).T)   # v_c = v_o + w x (c - o)
                H += sgn * point_hessian(joint, q, Mj.actInv(c), n)
                M = Mj * go.placement
            else:
                M = go.placement
            loc = M.actInv(c)
            shape = go.geometry
            free: list[int] = []    # stays empty for a coal.Sphere (a capsule's end, an environment ball): a point
            if isinstance(shape, coal.Capsule):
                if abs(loc[2]) < shape.halfLength - feature_tol:
                    free = [2]
            elif isinstance(shape, coal.Box):
                free = [i for i in range(3) if abs(loc[i]) < shape.halfSide[i] - feature_tol]
            elif isinstance(shape, coal.Cylinder):
                if side > 0.0:                            # on the side: c is on the axis (_side_inflation)
                    free = [2]
                elif abs(loc[2]) >= shape.halfLength - feature_tol and np.hypot(loc[0], loc[1]) < shape.radius:
                    free = [0, 1]                         # on a cap face
            for i in free:
                t = M.rotation[:, i]
                T.append(sgn * t)
                F_rot.append(sgn * (np.cross(t, n) @ Jw))
        if D <= 1e-9:
            return 0.5 * (H + H.T)
        Pn = np.eye(3) - np.outer(n, n)
        H += G.T @ Pn @ G / D
        if T:
            Tm = np.array(T).T                                           # (3, ny)
            Fyy = Tm.T @ Pn @ Tm / D
            Fyx = Tm.T @ Pn @ G / D + np.array(F_rot)
            H -= Fyx.T @ np.linalg.pinv(Fyy, rcond=1e-9, hermitian=True) @ Fyx
        return 0.5 * (H + H.T)

    def _side_inflation(self, geom: int, joint: int, witness, feature_tol: float) -> float:
        """The radius [m] by which a cylinder's side is its axis inflated, when ``witness`` (3,) [m, world] lies on
        that side (not on a cap): the side is locally a capsule's, so its witness slides along the axis and around
        it, which the axis core with this inflation models exactly; 0 for any other primitive or feature (a box, a
        cap face, a rim). Needs the joint placements of the configuration (``data.oMi``)."""
        go = self.geometry_model.geometryObjects[geom]
        shape = go.geometry
        if not isinstance(shape, coal.Cylinder):
            return 0.0
        M = (self.data.oMi[joint] * go.placement) if joint > 0 else go.placement
        loc = M.actInv(np.asarray(witness, dtype=float))
        on_side = (np.hypot(loc[0], loc[1]) >= shape.radius - feature_tol
                   and abs(loc[2]) < shape.halfLength - feature_tol)
        return float(shape.radius) if on_side else 0.0

    def _set_active(self, mask: np.ndarray):
        """Activate exactly the primitive pairs of ``mask`` for ``computeDistances``."""
        gd = self.geometry_data
        for k in np.nonzero(mask != self._active_now)[0]:
            if mask[k]:
                gd.activateCollisionPair(int(k))
            else:
                gd.deactivateCollisionPair(int(k))
        self._active_now = mask.copy()

    # ------------------------------------------------------------------ interval minima
    def _coarse_minima(self, C: np.ndarray, jsel: np.ndarray, chk: np.ndarray):
        """The coarse pass of :meth:`interval_minima`: every checked pair's distance at ``samples`` equally spaced
        tau of each selected interval (each configuration placed once: an interval's end is the next one's start),
        ``C`` (J, 4, nv) the intervals' cubic coefficients in tau, ``jsel`` (Js,) the intervals, ``chk`` (Js,
        n_pairs) the pairs checked there. Returns ``(taus, d_min, i_min, n_calls, n_conf)``: the sample times
        (ns,), each (interval, pair)'s smallest sampled distance [m] and its sample index, (Js, n_pairs) each, and
        the distance calls and configurations placed."""
        model, gm, gd = self.model, self.geometry_model, self.geometry_data
        ns = self.samples
        taus = np.linspace(0.0, 1.0, ns)
        Vs = taus[:, None] ** np.arange(4)  # (ns, 4)
        gid = (jsel[:, None] * (ns - 1) + np.arange(ns)[None, :])  # (Js, ns) global sample ids
        uniq, inv = np.unique(gid, return_inverse=True)
        inv = inv.reshape(gid.shape)
        need_pair = np.zeros((uniq.size, self.n_pairs), dtype=bool)
        np.logical_or.at(need_pair, inv, chk[:, None, :])
        need_prim = need_pair[:, self._prim_to_pair]  # (U, n_prim)
        owner = np.zeros(uniq.size, dtype=int)  # a (row in jsel, sample) producing each unique sample
        owner_s = np.zeros(uniq.size, dtype=int)
        owner[inv.ravel()] = np.repeat(np.arange(jsel.size), ns)
        owner_s[inv.ravel()] = np.tile(np.arange(ns), jsel.size)
        q_u = np.einsum("up,upv->uv", Vs[owner_s], C[jsel[owner]])  # (U, nv)
        results, data, compute_all = self._results, self.data, pin.computeDistances
        changed = np.ones(uniq.size, dtype=bool)
        changed[1:] = (need_prim[1:] != need_prim[:-1]).any(axis=1)
        rows = []
        for u, qu in enumerate(q_u):
            if changed[u]:
                self._set_active(need_prim[u])
            compute_all(model, data, gm, gd, qu)
            rows.append([r.min_distance for r in results])
        Dp = np.array(rows).reshape(uniq.size, self.n_primitive_pairs)
        Dp[~need_prim] = np.inf
        Dbody = np.minimum.reduceat(Dp, self._start[:-1], axis=1)  # (U, n_pairs)
        Ds = Dbody[inv]  # (Js, ns, n_pairs)
        i_min = np.argmin(Ds, axis=1)  # (Js, n_pairs)
        d_min = np.take_along_axis(Ds, i_min[:, None, :], axis=1)[:, 0]  # (Js, n_pairs)
        return taus, d_min, i_min, int(need_prim.sum()), uniq.size

    def _distances_at(self, C: np.ndarray, aj: np.ndarray, ap: np.ndarray, idx: np.ndarray, x: np.ndarray):
        """The distances of entries ``idx`` (interval ``aj[idx]``, pair ``ap[idx]``) at normalized times ``x``,
        each (interval, tau) placed once; returns (values (len(idx),), distance calls, configurations)."""
        model, gm, gd, data = self.model, self.geometry_model, self.geometry_data, self.data
        place, distance, prims_of = pin.updateGeometryPlacements, pin.computeDistance, self._prims
        groups, qs = _group_configurations(aj[idx], x, C)
        pp = ap[idx].tolist()
        out = [0.0] * idx.size
        calls = 0
        for members, qu in zip(groups, qs):
            place(model, data, gm, gd, qu)
            for e in members:
                prims = prims_of[pp[e]]
                if len(prims) == 1:
                    out[e] = distance(gm, gd, prims[0]).min_distance
                    calls += 1
                else:
                    out[e] = min(distance(gm, gd, k).min_distance for k in prims)
                    calls += len(prims)
        return np.array(out), calls, len(groups)

    def _refine(self, C, aj, ap, lo, hi, tau0, value0, interior):
        """The golden-section pass of :meth:`interval_minima` on the active entries (interval ``aj``, pair ``ap``):
        each minimum searched in its bracket [``lo``, ``hi``] around the coarse argmin, then checked against the
        coarse sample (``tau0``, ``value0``; :func:`a_posteriori`, ``interior``: the coarse argmin is not at an
        interval end); an entry that fails the check (not unimodal) is searched in both half brackets. Returns
        ``(tau, value, fallback, iterations, distance calls, configurations)``."""
        counter = {"calls": 0, "conf": 0}

        def probe(idx, x):
            out, calls, conf = self._distances_at(C, aj, ap, idx, x)
            counter["calls"] += calls
            counter["conf"] += conf
            return out

        x_ref, f_ref, n_it = golden_section(probe, lo, hi, self.tau_tolerance)
        x_fin, f_fin, fb = a_posteriori(x_ref, f_ref, tau0, value0, interior)
        redo = np.nonzero(fb)[0]
        if redo.size:  # not unimodal: search each half bracket on both sides of the kept sample
            two = np.concatenate((redo, redo))
            x2, f2, it2 = golden_section(lambda i, x: probe(two[i], x), np.concatenate((lo[redo], x_fin[redo])),
                                         np.concatenate((x_fin[redo], hi[redo])), self.tau_tolerance)
            n_it += it2
            for i, e in enumerate(two):
                if f2[i] < f_fin[e]:
                    x_fin[e], f_fin[e] = x2[i], f2[i]
        return x_fin, f_fin, fb, n_it, counter["calls"], counter["conf"]

    def _witnesses_at(self, C, aj, ap, ta):
        """Witnesses and Danskin gradients dd/dq of entries (interval ``aj``, pair ``ap``) at their argmins ``ta``:
        returns (the :class:`_Witnesses`, gradients (m, nv), distance calls, configurations)."""
        model, gm, gd, data = self.model, self.geometry_model, self.geometry_data, self.data
        place, distance, prims_of = pin.updateGeometryPlacements, pin.computeDistance, self._prims
        groups, qs = _group_configurations(aj, ta, C)
        w = _Witnesses(self, ta.size, True)
        pp = ap.tolist()
        calls = 0
        for members, qu in zip(groups, qs):
            pin.computeJointJacobians(model, data, qu)  # also the joint placements
            place(model, data, gm, gd)
            cache: dict = {}
            for e in members:
                prims = prims_of[pp[e]]
                dk = [distance(gm, gd, k).min_distance for k in prims]
                calls += len(prims)
                w.record(e, prims[dk.index(min(dk))], cache)
        return w, w.gradient(), calls, len(groups)

    def interval_minima(self, P, layout: SplineLayout, *, intervals=None, pairs=None,
                        gradients: bool = True) -> IntervalMinima:
        """Minimum over each interval of every checked pair, see :class:`IntervalMinima` and the module doc.

        ``P``: control points (n_ctrl, nv), columns in Pinocchio v order (here q order, nq == nv).
        ``layout``: the spline layout (phase durations; its ``n_phases`` must be the scenario's).
        ``intervals``, ``pairs``: optional subsets of interval indices and of pair indices (into
        :attr:`names`) to evaluate; default all.
        """
        model = self.model
        nv = model.nv
        P = np.asarray(P, dtype=float)
        if P.shape != (layout.n_ctrl, nv):
            raise ValueError(f"control points must have shape ({layout.n_ctrl}, {nv}), got {P.shape}")
        if layout.n_phases != self.scenario.num_phases:
            raise ValueError(f"layout has {layout.n_phases} phases, scenario {self.scenario.name!r} has "
                             f"{self.scenario.num_phases}")
        if model.nq != nv:
            raise ModelError("interval minima need a model with nq == nv (root='zyx')")
        J_all, K, ns = layout.n_intervals, layout.n_phases, self.samples
        jsel = np.arange(J_all) if intervals is None else np.unique(np.asarray(intervals, dtype=int))
        if jsel.size and (jsel[0] < 0 or jsel[-1] >= J_all):
            raise ValueError(f"interval indices must be in 0..{J_all - 1}, got {intervals!r}")

        # per-interval cubic coefficients in tau: q(j, tau) = sum_p tau^p C[j, p], basis N(j, tau) = V(tau) M[j]
        M, dM, ctrl_all, C = _interval_cubics(layout, P)

        # ---- coarse sampling: unique sample times of the selected intervals
        phase = np.asarray(layout.phase_of_interval(jsel))
        chk = self.checked[phase].copy()  # (Js, n_pairs)
        if pairs is not None:
            psel = np.zeros(self.n_pairs, dtype=bool)
            psel[np.asarray(pairs, dtype=int)] = True
            chk &= psel[None, :]
        taus, d_min, i_min, n_calls, n_conf = self._coarse_minima(C, jsel, chk)

        # ---- entries
        er, ep = np.nonzero(chk)  # row in jsel, pair
        ej = jsel[er]
        n = ej.size
        value = d_min[er, ep].copy()
        i_s = i_min[er, ep]
        tau = taus[i_s].copy()
        active = value < self.activation_distance
        fallback = np.zeros(n, dtype=bool)
        transition = self._transitions(ej, ep, layout)

        # ---- golden-section refinement of the active entries
        act = np.nonzero(active)[0]
        aj, ap = ej[act], ep[act]
        lo = taus[np.maximum(i_s[act] - 1, 0)]
        hi = taus[np.minimum(i_s[act] + 1, ns - 1)]
        interior = (i_s[act] > 0) & (i_s[act] < ns - 1)
        x_fin, f_fin, fb, n_it, calls, conf = self._refine(C, aj, ap, lo, hi, tau[act], value[act], interior)
        tau[act], value[act], fallback[act] = x_fin, f_fin, fb
        n_calls += calls
        n_conf += conf

        # ---- gradients at the argmins (Danskin)
        derivatives, calls, conf = self._danskin_gradients(n, K, act, aj, ap, tau, (M, dM, ctrl_all, C), P,
                                                             gradients)
        n_calls += calls
        n_conf += conf

        t = layout.interval_start[ej] + tau * layout.interval_length[ej]
        stats = CollisionStats(n_entries=n, n_refined=int(act.size), n_fallback=int(fallback.sum()),
                               n_configurations=int(n_conf), n_distance_calls=int(n_calls),
                               n_golden_iterations=int(n_it))
        return IntervalMinima(self.names, ej, ep, value, tau, t, active, fallback, transition, ctrl_all[ej],
                              stats=stats, **derivatives)

    def _transitions(self, ej: np.ndarray, ep: np.ndarray, layout: SplineLayout) -> np.ndarray:
        """(n,) bool: entry (interval ``ej``, pair ``ep``) is the first interval of a phase whose previous phase
        does not check the pair, or the last of a phase whose next phase does not: the interval next to its
        contact's creation or release (:attr:`IntervalMinima.transition`)."""
        K, m_int = layout.n_phases, layout.intervals_per_phase
        k_e = ej // m_int
        first, last = ej % m_int == 0, ej % m_int == m_int - 1
        return (first & (k_e > 0) & ~self.checked[np.maximum(k_e - 1, 0), ep]) | (
            last & (k_e < K - 1) & ~self.checked[np.minimum(k_e + 1, K - 1), ep])

    def _danskin_gradients(self, n: int, K: int, act: np.ndarray, aj: np.ndarray, ap: np.ndarray, tau: np.ndarray,
                           cubic: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], P: np.ndarray,
                           gradients: bool) -> tuple[dict[str, np.ndarray], int, int]:
        """The derivatives and witnesses of :meth:`interval_minima`'s n entries (Danskin, the module docstring):
        if ``gradients``, at the argmins ``tau[act]`` of the active entries ``act`` (interval ``aj``, pair ``ap``),
        d value / d P[ctrl, i] = N_c(tau*) (dd/dq)_i and d value / d T_k = (dd/dq) . dq/dT_k; zero elsewhere
        (witnesses NaN, joints and primitives -1). ``cubic``: :func:`_interval_cubics` of the control points ``P``
        (n_ctrl, nv), K phases. Returns (the :class:`IntervalMinima` fields ``grad_ctrl`` (n, 4, nv),
        ``grad_durations`` (n, K), ``witness_a``, ``witness_b``, ``normal`` (n, 3), ``joint_a``, ``joint_b``,
        ``radius_a``, ``radius_b``, ``prim`` (n,); distance calls; configurations)."""
        M, dM, ctrl_all, C = cubic
        nv = self.model.nv
        grad_ctrl = np.zeros((n, 4, nv))
        grad_T = np.zeros((n, K))
        wa, wb, nrm = (np.full((n, 3), np.nan) for _ in range(3))
        ja, jb, prim = np.full(n, -1), np.full(n, -1), np.full(n, -1)
        ra, rb = np.zeros(n), np.zeros(n)
        calls = conf = 0
        if gradients and act.size:
            ta = tau[act]
            w, g, calls, conf = self._witnesses_at(C, aj, ap, ta)
            Va = ta[:, None] ** np.arange(4)  # (m, 4)
            N0 = np.einsum("mp,mpc->mc", Va, M[aj])  # (m, 4)
            dN0 = np.einsum("mp,mpck->mck", Va, dM[aj])  # (m, 4, K)
            grad_ctrl[act] = N0[:, :, None] * g[:, None, :]
            grad_T[act] = np.einsum("mck,mcv,mv->mk", dN0, P[ctrl_all[aj]], g)
            wa[act], wb[act], nrm[act] = w.pa, w.pb, w.normal
            ja[act], jb[act] = w.ja, w.jb
            ra[act], rb[act] = w.ra, w.rb
            prim[act] = w.prim
        return (dict(grad_ctrl=grad_ctrl, grad_durations=grad_T, witness_a=wa, witness_b=wb, normal=nrm, joint_a=ja,
                     joint_b=jb, radius_a=ra, radius_b=rb, prim=prim), calls, conf)


def _interval_cubics(layout: SplineLayout, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The per-interval cubic coefficients in tau of the spline of control points ``P`` (n_ctrl, nv): q(j, tau) =
    sum_p tau^p C[j, p], basis N(j, tau) = V(tau) M[j] with V(tau) = (1, tau, tau^2, tau^3), recovered from the
    basis at 4 nodes. Returns ``(M, dM, ctrl, C)``: M (J, 4 powers, 4 ctrl), dM (J, 4, 4, K) its derivatives in the
    phase durations [1/s], ctrl (J, 4) the active control points, C (J, 4, nv)."""
    b4 = layout.basis_all(_TAU4, 0)
    M = np.einsum("pt,jtc->jpc", _V4_INV, b4.N[0])  # (J, 4 powers, 4 ctrl)
    dM = np.einsum("pt,jtck->jpck", _V4_INV, b4.dN_dT[0])  # (J, 4, 4, K)
    ctrl_all = b4.ctrl  # (J, 4)
    C = np.einsum("jpc,jcv->jpv", M, P[ctrl_all])  # (J, 4, nv)
    return M, dM, ctrl_all, C


def _group_configurations(j: np.ndarray, tau: np.ndarray, C: np.ndarray):
    """Group items by configuration: items at the same (interval j, tau) share one forward kinematics.

    ``j``, ``tau``: (m,); ``C``: cubic coefficients (n_intervals, 4, nv). Returns ``(groups, qs)``: lists of
    item indices, one per distinct configuration, and those configurations (U, nv).
    """
    key = j * 2.0 + tau  # exact for tau in [0, 1] and small j; tau = 1 of j and tau = 0 of j + 1 stay distinct
    ukey, first, inv = np.unique(key, return_index=True, return_inverse=True)
    qs = np.einsum("up,upv->uv", tau[first, None] ** np.arange(4), C[j[first]])  # (U, nv)
    order = np.argsort(inv, kind="stable")
    cuts = np.searchsorted(inv[order], np.arange(1, ukey.size))
    return [g.tolist() for g in np.split(order, cuts)], qs


class _Witnesses:
    """Witness points, normals and joint Jacobians of m primitive-pair results, recorded one by one."""

    def __init__(self, owner: CollisionModel, m: int, jacobians: bool):
        self.owner = owner
        self.pa, self.pb, self.normal = np.full((m, 3), np.nan), np.full((m, 3), np.nan), np.full((m, 3), np.nan)
        nv = owner.model.nv if jacobians else 0
        self.Ja, self.Jb = np.zeros((m, 6, nv)), np.zeros((m, 6, nv))
        self.oa, self.ob = np.zeros((m, 3)), np.zeros((m, 3))
        self.ja, self.jb = np.zeros(m, dtype=int), np.zeros(m, dtype=int)
        self.ra, self.rb = np.zeros(m), np.zeros(m)
        self.prim = np.full(m, -1)
        self.jacobians = jacobians

    def record(self, i: int, prim: int, cache: dict):
        """Store item ``i`` from the current result of primitive pair ``prim`` and the current joint data."""
        o = self.owner
        r = o._results[prim]
        if o._swapped[prim]:
            self.pa[i], self.pb[i], self.normal[i] = r.getNearestPoint2(), r.getNearestPoint1(), -r.normal
        else:
            self.pa[i], self.pb[i], self.normal[i] = r.getNearestPoint1(), r.getNearestPoint2(), r.normal
        self.ja[i], self.jb[i] = int(o._joint_a[prim]), int(o._joint_b[prim])
        self.ra[i], self.rb[i] = o._radius_a[prim], o._radius_b[prim]
        self.prim[i] = prim
        if self.jacobians:
            for joint, J, org in ((o._joint_a[prim], self.Ja, self.oa), (o._joint_b[prim], self.Jb, self.ob)):
                if joint == 0:  # the universe: environment bodies do not move
                    continue
                got = cache.get(joint)
                if got is None:
                    got = cache[joint] = (pin.getJointJacobian(o.model, o.data, int(joint), pin.LOCAL_WORLD_ALIGNED),
                                          o.data.oMi[int(joint)].translation)
                J[i], org[i] = got

    def gradient(self) -> np.ndarray:
        """Danskin: n^T (J_b(p_b) - J_a(p_a)) with v_p = v_o + w x (p - o), shape (m, nv)."""
        Jpa = self.Ja[:, :3] + np.cross(self.Ja[:, 3:], (self.pa - self.oa)[:, :, None], axis=1)  # (m, 3, nv)
        Jpb = self.Jb[:, :3] + np.cross(self.Jb[:, 3:], (self.pb - self.ob)[:, :, None], axis=1)
        return np.einsum("mi,min->mn", self.normal, Jpb - Jpa)
