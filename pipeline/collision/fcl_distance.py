"""Independent signed distances of the scenario's collision pairs with python-fcl, for the audit.

Built from the same geometry *descriptions* as :mod:`pipeline.collision.distance` (``spec.capsules`` and
``scenario.environment``) but sharing no code with it: own capsule placement, own pair expansion, python-fcl
(libfcl) instead of coal, and world placements of the links given by the caller.

Exactness (measured against coal and brute-force references):

- fcl's GJK stops at a fixed tolerance (not settable from python-fcl 0.7) and converges only linearly on
  curved supports: 1e-6 to 2e-4 m errors on capsule pairs. So a capsule is represented by its *segment* (a
  zero-radius fcl ``Capsule``) and its radius is subtracted afterwards. This is exact: a capsule is
  segment (+) ball(r), and the signed distance of A (+) ball(r) to a convex C is sd(A, C) - r, in penetration
  too. On polytope pairs (segment-segment, segment-box) fcl is then exact to 1e-16.
- fcl's *signed* path is wrong on exactly parallel segments (0.252 m instead of 0.21 m for the two feet at
  half-sitting) while its unsigned path is right: the unsigned distance is computed first, the signed one
  (EPA) only when the segment reaches the other primitive.
- A cylinder is curved: segment-cylinder distances are computed in closed form instead. The signed distance
  to a solid cylinder is a convex function of the point, hence of the segment parameter s, and its minimum
  over s in [0, 1] is found by golden-section search to 1e-12 in s. Only if that minimum is <= 0 (the segment
  itself enters the cylinder: a penetration deeper than the capsule radius) is fcl's EPA used, accurate to
  ~1e-6 m there (6e-7 m worst in 200 random configurations; coal matches a brute-force reference to 1e-10).
- A sphere is, like a capsule, its core inflated by its radius: a point (a zero-radius fcl ``Sphere`` at its
  centre) and its radius, subtracted afterwards. fcl's point-segment distance is exact, and so is
  ``|centre - segment| - r_capsule - r_sphere`` in penetration too (a segment's penetration into a ball is
  ``r - |centre - segment|``), where fcl's EPA on a full-radius ``Sphere`` is not. A point and a segment have no
  interior: when fcl reports them in collision (its unsigned query then returns -1) the centre is on the segment
  and their signed distance is 0; no EPA is run.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import fcl
import numpy as np

from pipeline.errors import ModelError, ScenarioError, unknown_name_message
from pipeline.scenario.schema import SHAPES

if TYPE_CHECKING:
    from pipeline.scenario.schema import Scenario
    from robots.params import RobotSpec

_INVPHI = (math.sqrt(5.0) - 1.0) / 2.0


def _frame_along(axis: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector ``axis`` (3,)."""
    z = axis / np.linalg.norm(axis)
    ref = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


def _point_cylinder(x: float, y: float, z: float, radius: float, half: float) -> float:
    """Signed distance of a point (cylinder frame) to a solid cylinder of axis z, centred at the origin [m]."""
    dr = math.hypot(x, y) - radius
    dz = abs(z) - half
    if dr <= 0.0 and dz <= 0.0:
        return max(dr, dz)
    return math.hypot(max(dr, 0.0), max(dz, 0.0))


def _segment_cylinder(a: np.ndarray, b: np.ndarray, radius: float, half: float, tol: float = 1e-12):
    """min over s in [0, 1] of the signed point-cylinder distance of a + s (b - a) (cylinder frame) [m]."""
    ax, ay, az = (float(v) for v in a)
    ux, uy, uz = (float(v) for v in (b - a))

    def f(s):
        return _point_cylinder(ax + s * ux, ay + s * uy, az + s * uz, radius, half)

    lo, hi = 0.0, 1.0
    c, d = hi - _INVPHI, _INVPHI
    fc, fd = f(c), f(d)
    while hi - lo > tol:
        if fc < fd:
            hi, d, fd = d, c, fc
            c = hi - _INVPHI * (hi - lo)
            fc = f(c)
        else:
            lo, c, fc = c, d, fd
            d = lo + _INVPHI * (hi - lo)
            fd = f(d)
    return min(fc, fd, f(0.0), f(1.0))


class FclDistance:
    """Signed distances [m] of every collision pair of a scenario, from world placements of the robot links.

    ``spec``: the robot description (:class:`robots.params.RobotSpec`); ``scenario``: the scenario (its
    environment bodies and ``collision`` pairs). Pairs are in the scenario's order, robot-environment first
    then self pairs, named like the optimizer's constraints ("collision/<a>-<b>").
    """

    def __init__(self, spec, scenario):
        if scenario.robot != spec.name:
            raise ScenarioError(f"scenario {scenario.name!r} is for robot {scenario.robot!r}, not {spec.name!r}")
        self._prims: dict[str, list[int]] = {}  # body -> primitive indices
        self._kind: list[str] = []  # "segment", "box", "cylinder", "sphere"
        self._radius: list[float] = []  # capsule or sphere radius, subtracted afterwards (0: box, cylinder)
        self._objects: list[fcl.CollisionObject] = []
        self._seg_link: list[int] = []  # for segments: index into link_names
        self._seg_local: list[tuple[np.ndarray, np.ndarray]] = []  # (rotation, centre) in the link frame
        self._seg_ends: list[tuple[np.ndarray, np.ndarray]] = []  # endpoints in the link frame
        self._env_pose: list[tuple[np.ndarray, np.ndarray] | None] = []  # (R, p) world, environment only
        self._env_dims: list[tuple[float, float] | None] = []  # cylinder (radius, half length)
        links = self._add_segments(spec)
        robot_bodies = tuple(self._prims)
        self._add_environment(scenario)

        #: Links whose world placements :meth:`distances` takes, in this order.
        self.link_names: tuple[str, ...] = tuple(links)
        col = scenario.collision
        self.pairs: tuple[tuple[str, str], ...] = tuple(col.robot_environment) + tuple(col.self_pairs)
        self.names: tuple[str, ...] = tuple(f"collision/{a}-{b}" for a, b in self.pairs)
        self._pair_prims: list[list[tuple[int, int]]] = []
        for a, b in self.pairs:
            for body in (a, b):
                if body not in self._prims:
                    raise ModelError(unknown_name_message(f"collision body of {spec.name}", body,
                                                          robot_bodies + tuple(scenario.environment)))
            self._pair_prims.append([(i, k) for i in self._prims[a] for k in self._prims[b]])
        self._unsigned = fcl.DistanceRequest(enable_signed_distance=False)
        self._signed = fcl.DistanceRequest(enable_signed_distance=True)
        self._result = fcl.DistanceResult()  # never read: fcl.distance returns this pair's distance
        self._n_segments = sum(k == "segment" for k in self._kind)

    def _add_segments(self, spec: RobotSpec) -> list[str]:
        """The robot's capsules as primitives, each its segment (a zero-radius fcl ``Capsule`` of the segment's
        length, along the z axis of a frame centred at its midpoint; the radius kept apart, see the module
        docstring) on its link. Returns the links carrying them, in the order of first appearance."""
        links: list[str] = []
        for cap in spec.capsules:
            if cap.link not in links:
                links.append(cap.link)
            p0, p1 = np.array(cap.p_from, dtype=float), np.array(cap.p_to, dtype=float)
            length = float(np.linalg.norm(p1 - p0))
            rot = _frame_along(p1 - p0) if length > 1e-12 else np.eye(3)
            i = len(self._kind)
            self._prims.setdefault(cap.body, []).append(i)
            self._kind.append("segment")
            self._radius.append(float(cap.radius))
            self._objects.append(fcl.CollisionObject(fcl.Capsule(0.0, length), fcl.Transform()))
            self._seg_link.append(links.index(cap.link))
            self._seg_local.append((rot, 0.5 * (p0 + p1)))
            self._seg_ends.append((p0, p1))
            self._env_pose.append(None)
            self._env_dims.append(None)
        return links

    def _add_environment(self, scenario: Scenario) -> None:
        """The scenario's environment bodies as primitives (a box, a cylinder or a sphere each, fixed at its world
        pose; a cylinder's radius and half length kept for the closed-form segment-cylinder distance; a sphere as its
        centre, a zero-radius fcl ``Sphere``, with its radius kept apart as a capsule's, see the module docstring)."""
        for name, env in scenario.environment.items():
            if name in self._prims:
                raise ScenarioError(f"environment body {name!r} has the name of a robot collision body")
            R, p = env.pose.rotation(), env.pose.translation()
            radius = 0.0
            if env.shape == "box":
                geom, dims = fcl.Box(*env.size), None
            elif env.shape == "cylinder":
                geom, dims = fcl.Cylinder(env.radius, env.length), (float(env.radius), 0.5 * float(env.length))
            elif env.shape == "sphere":
                geom, dims, radius = fcl.Sphere(0.0), None, float(env.radius)
            else:
                raise ScenarioError(unknown_name_message("environment shape", env.shape, SHAPES))
            i = len(self._kind)
            self._prims[name] = [i]
            self._kind.append(env.shape)
            self._radius.append(radius)
            self._objects.append(fcl.CollisionObject(geom, fcl.Transform(R, p)))
            self._seg_link.append(-1)
            self._seg_local.append((np.eye(3), np.zeros(3)))
            self._seg_ends.append((np.zeros(3), np.zeros(3)))
            self._env_pose.append((R, p))
            self._env_dims.append(dims)

    def placements_from_pinocchio(self, model, data) -> np.ndarray:
        """World placements of :attr:`link_names` from a Pinocchio ``data`` after ``framesForwardKinematics``,
        shape (n_links, 4, 4). The links are the Pinocchio BODY frames of the same name."""
        out = np.empty((len(self.link_names), 4, 4))
        for i, link in enumerate(self.link_names):
            if not model.existFrame(link):
                raise ModelError(unknown_name_message("frame", link, [f.name for f in model.frames]))
            out[i] = data.oMf[model.getFrameId(link)].homogeneous
        return out

    def distances(self, link_placements) -> np.ndarray:
        """Signed distance of every pair [m] (negative in penetration), shape (n_pairs,).

        ``link_placements``: world placement (4, 4) of each link of :attr:`link_names` (world from link), as an
        array (n_links, 4, 4) in that order or a mapping link name -> (4, 4).
        """
        T = self._as_array(link_placements)
        world_ends: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for i in range(self._n_segments):
            Tl = T[self._seg_link[i]]
            R, p = Tl[:3, :3], Tl[:3, 3]
            rot, centre = self._seg_local[i]
            self._objects[i].setTransform(fcl.Transform(R @ rot, R @ centre + p))
            e0, e1 = self._seg_ends[i]
            world_ends[i] = (R @ e0 + p, R @ e1 + p)
        out = np.empty(len(self.pairs))
        for n, prims in enumerate(self._pair_prims):
            out[n] = min(self._primitive_distance(i, k, world_ends) for i, k in prims)
        return out

    def _as_array(self, link_placements) -> np.ndarray:
        if isinstance(link_placements, Mapping):
            missing = [n for n in self.link_names if n not in link_placements]
            if missing:
                raise ModelError(
                    f"link placements missing for {', '.join(missing)}; needed: {', '.join(self.link_names)}")
            return np.array([np.asarray(link_placements[n], dtype=float) for n in self.link_names])
        T = np.asarray(link_placements, dtype=float)
        if T.shape != (len(self.link_names), 4, 4):
            raise ValueError(f"link placements must have shape ({len(self.link_names)}, 4, 4), got {T.shape}")
        return T

    def _primitive_distance(self, i: int, k: int, world_ends) -> float:
        """Signed distance of primitives i (a robot segment) and k [m], capsule and sphere radii subtracted."""
        radii = self._radius[i] + self._radius[k]
        if self._kind[k] == "cylinder":
            R, p = self._env_pose[k]
            a, b = world_ends[i]
            radius, half = self._env_dims[k]
            d_seg = _segment_cylinder(R.T @ (a - p), R.T @ (b - p), radius, half)
            if d_seg > 0.0:
                return d_seg - radii
        o1, o2 = self._objects[i], self._objects[k]
        d = fcl.distance(o1, o2, self._unsigned, self._result)
        if d <= 0.0 and self._kind[k] == "sphere":  # fcl's -1 "in collision": the centre on the segment, at 0
            d = 0.0
        elif d <= 0.0:  # the segment reaches the other primitive: penetration depth by EPA
            d = fcl.distance(o1, o2, self._signed, self._result)
        return float(d) - radii
