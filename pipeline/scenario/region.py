"""Where on its environment surface a partially defined contact may land.

A contact whose in-plane position is not fixed (the wrists' ``fixed: [z]``, ``constant: [x, y]``: "anywhere on
the table top") is still only physical on the surface: the contact equations alone let the optimizer put a wrist
"on the table" 18 cm beside it, leaning on air (found by the simulation of such a plan). A
:class:`ContactRegion` is the face of the environment box the contact touches (the face whose outward normal is
the target's z axis), and the planner keeps the contact surface frame's origin inside it, ``margin`` [m] from
its edges, where the contact is created (:mod:`pipeline.initial.stance`, :mod:`pipeline.sip.problem`); the audit checks
it at every sample of the contact's span with margin 0 (:mod:`pipeline.audit.checks`).

Only box bodies have regions; contacts with x and y both fixed (their target is the region) have none. A cylinder's
contacts get none (its cap is a disc, its side curved); a sphere has no face a rectangle could describe, so a contact
on a sphere with x or y not fixed is an error (the loader refuses it first,
:func:`pipeline.scenario.schema.load_scenario`). The frame origin stands for the contact (for a point contact it is
the point; a planar contact with a free in-plane position would need its corners, none exists yet).

The faces (:func:`find_face`) also check a scenario's *fixed* targets when it is loaded
(:func:`target_off_surface`, run by :func:`pipeline.scenario.schema.load_scenario`): a contact must touch its body's
surface, within :data:`SURFACE_TOLERANCE`, so a sole target 5 cm inside the floor slab or a wrist pad 3 cm above
the table is refused by ``mcsip check`` instead of being planned. Only the fixed components are checked (a
constant one is found by the optimizer, inside its region); :func:`separation_bound` bounds how far apart two
surfaces of the robot can be, for targets held together that are farther apart than any posture reaches.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pipeline.errors import ScenarioError

#: Distance [m] the planner keeps a contact from the edges of its region.
REGION_MARGIN = 0.03

#: Minimum cosine between a target's z axis and the face normal for the face to be the contact's.
_FACE_ALIGNMENT = 0.99

#: Distance [m] within which a contact's fixed target must lie on its environment body's surface
#: (:func:`target_off_surface`), and by which two held targets may exceed :func:`separation_bound`.
SURFACE_TOLERANCE = 1e-3


class Face(NamedTuple):
    """A face of an environment primitive: a box face (``kind`` "rectangle"), a cylinder cap ("disc"), a
    cylinder's side ("side") or a sphere's surface ("sphere").

    Rectangle and disc: the plane through ``center`` (3,) [m] with outward unit ``normal`` (3,), in-plane unit
    ``axes`` (2, 3) and ``half`` extents (2,) [m] (a disc: its radius twice). Side: ``center`` is the cylinder's
    centre, ``axes[0]`` its axis, ``half`` = (radius, half length); ``normal`` is the outward normal at the point
    the face was found for. Sphere: ``center`` is the sphere's centre, ``normal`` the radial direction at the point
    the face was found for, ``axes`` (2, 3) two unit tangents there, ``half`` = (radius, radius); it has no edge."""

    env: str
    name: str                  # "top face", "-x face", "top cap", "side", ... (the body frame's axes)
    kind: str
    center: np.ndarray
    normal: np.ndarray
    axes: np.ndarray
    half: np.ndarray

    def offset(self, p: np.ndarray) -> np.ndarray:
        """Signed distance (...,) [m] of world points p (..., 3) from the face's surface along its normal
        (> 0 outside the body)."""
        d = np.asarray(p, dtype=float) - self.center
        if self.kind == "side":
            radial = d - (d @ self.axes[0])[..., None] * self.axes[0]
            return np.linalg.norm(radial, axis=-1) - self.half[0]
        if self.kind == "sphere":
            return np.linalg.norm(d, axis=-1) - self.half[0]
        return d @ self.normal

    def beyond_edge(self, p: np.ndarray) -> np.ndarray:
        """How far (...,) [m] world points p (..., 3), projected on the face, are outside its boundary (<= 0
        inside; a sphere's surface has no edge: -radius everywhere)."""
        d = np.asarray(p, dtype=float) - self.center
        if self.kind == "sphere":
            return np.full(d.shape[:-1], -self.half[0])
        if self.kind == "side":
            return np.abs(d @ self.axes[0]) - self.half[1]
        uv = d @ self.axes.T                                            # (..., 2)
        if self.kind == "disc":
            return np.linalg.norm(uv, axis=-1) - self.half[0]
        return np.max(np.abs(uv) - self.half, axis=-1)

    def describe(self) -> str:
        """Where the face is, for messages: "its top face at z = 0.720 m"."""
        if self.kind == "sphere":
            at = ", ".join(f"{v:.3f}" for v in self.center)
            return f"its surface, radius {self.half[0]:.3f} m about ({at}) m"
        if self.kind != "side":
            world = np.flatnonzero(np.abs(np.abs(self.normal) - 1.0) < 1e-9)
            if world.size:
                axis = int(world[0])
                return f"its {self.name} at {'xyz'[axis]} = {self.center[axis]:.3f} m"
        at = ", ".join(f"{v:.3f}" for v in self.center)
        if self.kind != "side":
            return f"its {self.name} through ({at}) m"
        return f"its side, radius {self.half[0]:.3f} m about the axis through ({at}) m"


def find_face(body, normal: np.ndarray, point: np.ndarray | None = None) -> tuple[Face | None, float]:
    """The face of ``body`` (a :class:`~pipeline.scenario.schema.EnvironmentBody`) whose outward normal is closest to
    the world direction ``normal`` (3,), and that cosine; ``None`` (and the best cosine) if it is below
    :data:`_FACE_ALIGNMENT`. A cylinder's side and a sphere need ``point`` (3,) [m], where their normal is radial
    (a sphere without it, or with the point at its centre: ``None`` and cosine 0)."""
    n = np.asarray(normal, dtype=float)
    if body.shape == "sphere":
        return _sphere_face(body, n, point)
    R, c, h = body.pose.rotation(), body.pose.translation(), body.half_extents()
    cos = R.T @ n                                                       # (3,) alignment with each body axis
    if body.shape == "box":
        i = int(np.argmax(np.abs(cos)))
        if abs(cos[i]) < _FACE_ALIGNMENT:
            return None, float(abs(cos[i]))
        sign = 1.0 if cos[i] > 0 else -1.0
        others = [a for a in range(3) if a != i]
        name = ("top face" if sign > 0 else "bottom face") if i == 2 else f"{'+' if sign > 0 else '-'}{'xyz'[i]} face"
        return Face(body.name, name, "rectangle", c + sign * h[i] * R[:, i], sign * R[:, i], R[:, others].T.copy(),
                    h[others].copy()), float(abs(cos[i]))
    axis = R[:, 2]
    if abs(cos[2]) >= _FACE_ALIGNMENT:
        sign = 1.0 if cos[2] > 0 else -1.0
        return Face(body.name, "top cap" if sign > 0 else "bottom cap", "disc", c + sign * h[2] * axis, sign * axis,
                    R[:, :2].T.copy(), np.array([body.radius, body.radius])), float(abs(cos[2]))
    best = float(abs(cos[2]))
    if point is not None:
        d = np.asarray(point, dtype=float) - c
        radial = d - (d @ axis) * axis
        if np.linalg.norm(radial) > 1e-9:
            radial = radial / np.linalg.norm(radial)
            side = float(radial @ n)
            if side >= _FACE_ALIGNMENT:
                return Face(body.name, "side", "side", c, radial, np.array([axis, np.cross(axis, radial)]),
                            np.array([body.radius, h[2]])), side
            best = max(best, side)
    return None, best


def _sphere_face(body, normal: np.ndarray, point: np.ndarray | None) -> tuple[Face | None, float]:
    """:func:`find_face` for a sphere: its surface, with the radial direction through ``point`` (3,) [m] as the
    normal if the world direction ``normal`` (3,) is within :data:`_FACE_ALIGNMENT` of it."""
    c = body.pose.translation()
    if point is None:
        return None, 0.0
    d = np.asarray(point, dtype=float) - c
    if np.linalg.norm(d) <= 1e-9:
        return None, 0.0
    radial = d / np.linalg.norm(d)
    cos = float(radial @ normal)
    if cos < _FACE_ALIGNMENT:
        return None, cos
    ref = np.array([0.0, 0.0, 1.0]) if abs(radial[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(ref, radial)
    u /= np.linalg.norm(u)
    r = float(body.radius)
    return Face(body.name, "surface", "sphere", c, radial, np.array([u, np.cross(radial, u)]), np.array([r, r])), cos


def _without_face(contact, body, z: np.ndarray, cos: float, tilt_fixed: bool) -> str | None:
    """Why a target of z axis ``z`` (3,), normal to no face of ``body`` (best cosine ``cos``), is off it; None where
    that is allowed: a point contact on a box or cylinder, a planar or edge contact whose roll or pitch is not fixed.
    On a sphere the target's z axis must be radial (the normal its force cone is about)."""
    axis = ", ".join(f"{v:.3f}" for v in z)
    if body.shape == "sphere":
        return (f"the target's z axis ({axis}) is not radial on sphere {body.name} at the target (cosine {cos:.3f} < "
                f"{_FACE_ALIGNMENT}): a contact on a sphere pushes along its radius, the target's z axis from the "
                f"centre through the target")
    if contact.type != "point" and tilt_fixed:
        return (f"the target's z axis ({axis}) is normal to no face of {body.name} (best cosine {cos:.3f} < "
                f"{_FACE_ALIGNMENT}): a {contact.type} contact lies flat on a face, its target's z axis along the "
                f"face's outward normal")
    return None


def target_off_surface(contact, body, surface) -> str | None:
    """Why the fixed components of ``contact``'s target put it off ``body``'s surface (None if they do not, or
    cannot tell), for a :class:`~pipeline.scenario.schema.Contact` on that
    :class:`~pipeline.scenario.schema.EnvironmentBody` with the robot's ``surface`` (:class:`robots.params.SurfaceSpec`:
    contact points, pad radius).

    The face is the one whose outward normal is the target's z axis (:func:`find_face`). Checked points: a point
    contact's pad bottom (frame origin - radius * normal); a planar or edge contact's contact points if roll and
    pitch are fixed (the surface's plane is then the target's), else a planar contact's frame origin. Their
    distance to the face's plane (if z is fixed) and beyond its edges (if x and y are fixed; the contact points
    only if every rotation is fixed) must be at most :data:`SURFACE_TOLERANCE`. A planar or edge contact with
    roll and pitch fixed needs a face: its surface must lie flat on one. A contact on a sphere needs its target's z
    axis radial at the target (the direction its force cone is about)."""
    fixed = set(contact.fixed)
    R, p = contact.target.rotation(), contact.target.translation()
    face, cos = find_face(body, R[:, 2], p)
    tilt_fixed = {"roll", "pitch"} <= fixed
    if face is None:
        return _without_face(contact, body, R[:, 2], cos, tilt_fixed)
    origin = surface.xyz
    if contact.type == "point":
        points = {f"the pad of {contact.surface} (radius {surface.radius:.3f} m)": p - surface.radius * face.normal}
        corners = points
    else:
        local = {pt.name: np.subtract(pt.xyz, origin) for pt in surface.points if pt.name in contact.points}
        corners = {f"point {k} of {contact.surface}": p + R @ v for k, v in local.items()}
        if tilt_fixed:
            points = corners
        elif contact.type == "planar":
            points = {contact.surface: p}
        else:
            points = {}
        if not {"roll", "pitch", "yaw"} <= fixed:
            corners = {contact.surface: p} if contact.type == "planar" else {}
    if "z" in fixed and points:
        names = list(points)
        d = face.offset(np.array([points[k] for k in names]))
        i = int(np.argmax(np.abs(d)))
        if abs(d[i]) > SURFACE_TOLERANCE:
            flat = np.ptp(d) <= 0.1 * SURFACE_TOLERANCE
            what = contact.surface if flat and contact.type != "point" else names[i]
            where = ("inside" if d[i] < 0 else "above" if face.normal[2] > _FACE_ALIGNMENT
                     else "below" if face.normal[2] < -_FACE_ALIGNMENT else "off")
            tilt = ("" if flat else f"; the target plane is tilted {np.degrees(np.arccos(min(cos, 1.0))):.1f} deg "
                    f"from the face")
            return f"{what} is {abs(d[i]) * 1e3:.1f} mm {where} {body.name} ({face.describe()}){tilt}"
    if {"x", "y"} <= fixed and corners:
        names = list(corners)
        e = face.beyond_edge(np.array([corners[k] for k in names]))
        i = int(np.argmax(e))
        if e[i] > SURFACE_TOLERANCE:
            extent = (f"radius {face.half[0]:.3f} m" if face.kind == "disc" else
                      f"half length {face.half[1]:.3f} m" if face.kind == "side" else
                      f"{2 * face.half[0]:.3f} x {2 * face.half[1]:.3f} m")
            return f"{names[i]} is {e[i] * 1e3:.1f} mm beyond the edge of {body.name}'s {face.name} ({extent})"
    return None


def separation_bound(robot: str, surface_a: str, surface_b: str) -> float:
    """An upper bound [m] of the distance between the frames of two contact surfaces of ``robot`` over every
    posture: the lengths of the link offsets on the kinematic path between them (through their common ancestor
    link), by the triangle inequality; joint limits and collisions ignored, so no reachable placement exceeds
    it."""
    from robots import robot_spec

    spec = robot_spec(robot)
    parent = {j.child: (j.parent, j.xyz) for j in spec.joints}
    parent.update({b.child: (b.parent, b.xyz) for b in spec.bushes})
    surfaces = {s.name: s for s in spec.surfaces}

    def chain(surface: str) -> dict[str, float]:
        s = surfaces[surface]
        length, link, out = float(np.linalg.norm(s.xyz)), s.link, {}
        out[link] = length
        while link in parent:
            link, xyz = parent[link]
            length += float(np.linalg.norm(xyz))
            out[link] = length
        return out

    a, b = chain(surface_a), chain(surface_b)
    return min(a[k] + b[k] for k in a if k in b)


class ContactRegion(NamedTuple):
    """A rectangle in the world: ``center`` (3,) [m], in-plane unit ``axes`` (2, 3), ``half`` extents (2,) [m]."""

    contact: str
    env: str
    center: np.ndarray
    axes: np.ndarray
    half: np.ndarray

    def coordinates(self, p: np.ndarray) -> np.ndarray:
        """In-plane coordinates (..., 2) [m] of world points p (..., 3) about the centre."""
        return (np.asarray(p, dtype=float) - self.center) @ self.axes.T

    def margins(self, p: np.ndarray) -> np.ndarray:
        """half - |coordinates| (..., 2) [m]: >= 0 inside the rectangle."""
        return self.half - np.abs(self.coordinates(p))


def contact_regions(scenario) -> dict[str, ContactRegion]:
    """Contact name -> its :class:`ContactRegion`, for the contacts of ``scenario`` whose target-frame x or y is
    not fixed and whose environment body is a box (a cylinder's have none). Raises :class:`ScenarioError` if no face
    of the box faces the target's z axis, or if the body is a sphere (no region: its x, y and z must be fixed)."""
    out = {}
    for name, c in scenario.contacts.items():
        if "x" in c.fixed and "y" in c.fixed:
            continue
        body = scenario.body(c.env)
        if body.shape == "sphere":
            raise ScenarioError(f"contact {name!r}: {c.env!r} is a sphere, which has no contact region (regions are "
                                f"box faces); fix the contact's x, y and z on the sphere")
        if body.shape == "cylinder":
            continue
        face, cos = find_face(body, c.target.rotation()[:, 2])
        if face is None:
            raise ScenarioError(f"contact {name!r}: no face of {c.env!r} is normal to the target's z axis "
                                f"(best alignment {cos:.3f}); rotate the target so z is a face normal")
        out[name] = ContactRegion(contact=name, env=c.env, center=face.center, axes=face.axes, half=face.half)
    return out
