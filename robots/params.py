"""Typed view of a robot parameter file (``robots/<name>/params.yaml``), with the left limbs mirrored.

This is the one place that interprets the parameter file; the URDF and MJCF writers and
:func:`robots.robot_info` all read a :class:`RobotSpec`. Lengths [m], angles [rad], masses [kg].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from robots.errors import ModelError

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class Inertial:
    """Mass properties of a link, in the link frame."""

    mass: float                      # [kg]
    com: tuple[float, float, float]  # centre of mass [m]
    diag: tuple[float, float, float]  # principal moments about the CoM, axes of the link frame [kg.m^2]


@dataclass(frozen=True)
class JointSpec:
    """An actuated revolute joint and its child link."""

    name: str
    parent: str                       # parent link
    child: str                        # child link
    xyz: tuple[float, float, float]   # joint origin in the parent link frame [m]
    axis: str                         # "x", "y" or "z" of the (parallel) joint frame
    lower: float                      # position limit [rad]
    upper: float                      # [rad]
    velocity: float                   # velocity limit [rad/s]
    torque: float                     # torque limit [N.m] (estimated, see params.yaml)
    gear: float                       # gear ratio [-]
    chain: str                        # "leg", "arm", "chest" or "head"
    index_in_chain: int               # 0-based
    inertial: Inertial


@dataclass(frozen=True)
class BushSpec:
    """The sole plate behind the ankle's rubber bush (3 passive joints: z slide, x and y hinges)."""

    parent: str                       # ankle link
    child: str                        # sole plate link
    xyz: tuple[float, float, float]   # bush origin in the ankle link [m]
    inertial: Inertial
    stiffness_linear: float           # [N/m]
    damping_linear: float             # [N.s/m]
    stiffness_angular: float          # [N.m/rad]
    damping_angular: float            # [N.m.s/rad]
    range_linear: tuple[float, float]   # [m]
    range_angular: tuple[float, float]  # [rad]
    side: str                         # "r" or "l"


@dataclass(frozen=True)
class FrameSpec:
    """A named frame fixed on a link, parallel to it."""

    name: str
    link: str
    xyz: tuple[float, float, float]   # origin in the link frame [m]


@dataclass(frozen=True)
class SurfaceSpec:
    """A contact surface: a frame (z into the robot) and its contact points."""

    name: str
    link: str
    kind: str                         # "planar" or "point"
    xyz: tuple[float, float, float]   # frame origin in the link frame [m]
    size: tuple[float, float] | None  # planar: extents along x and y [m]
    radius: float | None              # point: radius of the pad sphere centred on the frame [m]
    points: tuple[FrameSpec, ...]     # contact points (planar: 4 corners p0..p3; point: the frame itself)


@dataclass(frozen=True)
class FootSpec:
    """The parts of one leg that generic code refers to by role (``leg`` in the parameter file)."""

    side: str                         # "r" or "l"
    sole: str                         # the foot's contact surface
    ankle: str                        # frame on the ankle axes
    knee: str                         # the knee joint


@dataclass(frozen=True)
class CapsuleSpec:
    """A collision capsule between two points of a link frame."""

    body: str                         # collision body name (scenarios refer to it)
    link: str
    p_from: tuple[float, float, float]  # [m], link frame
    p_to: tuple[float, float, float]    # [m], link frame
    radius: float                     # [m]
    pad: str | None = None            # the contact surface whose pad this capsule stands for in the planner's
                                      # collision model (MuJoCo has the pad itself: the capsule makes no contact)

    @property
    def length(self) -> float:
        """Length of the segment (without the caps) [m]."""
        return float(np.linalg.norm(np.subtract(self.p_to, self.p_from)))


@dataclass(frozen=True)
class RobotSpec:
    """Everything the generators need, left limbs included."""

    name: str
    root_link: str
    root_inertial: Inertial
    joints: tuple[JointSpec, ...]     # Stack-of-Tasks order
    bushes: tuple[BushSpec, ...]      # right, left
    surfaces: tuple[SurfaceSpec, ...]
    frames: tuple[FrameSpec, ...]
    capsules: tuple[CapsuleSpec, ...]
    adjacent: frozenset[frozenset[str]]
    half_sitting: dict[str, float]    # joint -> [rad]
    half_sitting_waist_height: float  # [m]
    pd_kp: dict[str, float]           # joint -> [N.m/rad]
    pd_kv: dict[str, float]           # joint -> [N.m.s/rad]
    total_mass_published: float       # [kg]
    height_published: float           # [m]
    feet: tuple[FootSpec, ...] = ()   # right, left
    seat_surfaces: tuple[str, ...] = ()  # surfaces a seated robot rests on
    source: Path = field(compare=False, default=Path())

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def knee_joints(self) -> tuple[str, ...]:
        """The knee joints, right then left (the paper's Fig. 6 plots their torques)."""
        return tuple(f.knee for f in self.feet)

    @property
    def leg_joints(self) -> tuple[str, ...]:
        """The joints of both legs, Stack-of-Tasks order."""
        return tuple(j.name for j in self.joints if j.chain == "leg")

    def foot(self, side_or_sole: str) -> FootSpec:
        """The foot of ``side_or_sole``: a side ("r", "l") or a sole surface name."""
        for f in self.feet:
            if side_or_sole in (f.side, f.sole):
                return f
        from robots.errors import unknown_name_message

        raise ModelError(unknown_name_message("foot", side_or_sole, tuple(f.sole for f in self.feet)))

    def joints_to(self, link: str) -> tuple[JointSpec, ...]:
        """The joints from the root to ``link`` (the last one moves ``link``), root first."""
        by_child = {j.child: j for j in self.joints}
        by_child.update({b.child: None for b in self.bushes})     # the sole plates: passive, skipped
        path: list[JointSpec] = []
        while link != self.root_link:
            if link not in by_child:
                raise ModelError(f"robot {self.name}: no link {link!r}")
            j = by_child[link]
            if j is None:
                link = next(b.parent for b in self.bushes if b.child == link)
                continue
            path.append(j)
            link = j.parent
        return tuple(reversed(path))

    @property
    def link_names(self) -> tuple[str, ...]:
        """Every link with mass: root, joint children, then the sole plates."""
        return (self.root_link,) + tuple(j.child for j in self.joints) + tuple(b.child for b in self.bushes)

    def joint(self, name: str) -> JointSpec:
        for j in self.joints:
            if j.name == name:
                return j
        from robots.errors import unknown_name_message

        raise ModelError(unknown_name_message("joint", name, self.joint_names))


def _inertial(mass: float, com, shape: dict, where: str) -> Inertial:
    if "box" in shape:
        sx, sy, sz = (float(v) for v in shape["box"])
        diag = (mass * (sy**2 + sz**2) / 12, mass * (sx**2 + sz**2) / 12, mass * (sx**2 + sy**2) / 12)
    elif "cylinder" in shape:
        r, h = (float(v) for v in shape["cylinder"])
        ixx = mass * (3 * r**2 + h**2) / 12
        diag = (ixx, ixx, mass * r**2 / 2)
    else:
        raise ModelError(f"{where}: inertia must be {{box: [sx, sy, sz]}} or {{cylinder: [r, l]}}, got {shape!r}")
    return Inertial(float(mass), tuple(float(c) for c in com), diag)


def _mirror_name(name: str) -> str:
    for a, b in (("RLEG", "LLEG"), ("RARM", "LARM")):
        if name.startswith(a):
            return b + name[len(a):]
    if name.startswith("r_"):
        return "l_" + name[2:]
    return name


def _my(v) -> tuple[float, float, float]:
    return (float(v[0]), -float(v[1]), float(v[2]))


def _mirror_inertial(i: Inertial) -> Inertial:
    return Inertial(i.mass, _my(i.com), i.diag)


def _mirror_joint(j: JointSpec) -> JointSpec:
    lower, upper = (-j.upper, -j.lower) if j.axis in ("x", "z") else (j.lower, j.upper)
    return JointSpec(
        name=_mirror_name(j.name), parent=_mirror_name(j.parent), child=_mirror_name(j.child),
        xyz=_my(j.xyz), axis=j.axis, lower=lower, upper=upper, velocity=j.velocity, torque=j.torque,
        gear=j.gear, chain=j.chain, index_in_chain=j.index_in_chain, inertial=_mirror_inertial(j.inertial))


def _surface(name: str, link: str, kind: str, xyz, size, radius) -> SurfaceSpec:
    xyz = tuple(float(v) for v in xyz)
    if kind == "planar":
        hx, hy = size[0] / 2, size[1] / 2
        corners = [(hx, hy), (hx, -hy), (-hx, -hy), (-hx, hy)]  # p0 front left, p1 front right, p2 back right, p3 back left
        points = tuple(FrameSpec(f"{name}_p{k}", link, (xyz[0] + cx, xyz[1] + cy, xyz[2]))
                       for k, (cx, cy) in enumerate(corners))
        return SurfaceSpec(name, link, kind, xyz, (float(size[0]), float(size[1])), None, points)
    if kind == "point":
        return SurfaceSpec(name, link, kind, xyz, None, float(radius), (FrameSpec(name, link, xyz),))
    raise ModelError(f"surface {name!r}: kind must be 'planar' or 'point', got {kind!r}")


#: Chain of the parameter file -> the ``chain`` of its joints (:attr:`JointSpec.chain`).
_CHAIN_KIND = {"right_leg": "leg", "left_leg": "leg", "chest": "chest", "head": "head",
               "right_arm": "arm", "left_arm": "arm"}


def _chain_joints(raw: dict, path: Path) -> list[JointSpec]:
    """The actuated joints of ``chains``, each chain's mirror right after it when it has ``mirror``: the
    Stack-of-Tasks order RLEG, LLEG, CHEST, HEAD, RARM, LARM. Limits in degrees (``limits``) or radians
    (``limits_rad``), velocity limits in deg/s, all returned in rad and rad/s."""
    joints: list[JointSpec] = []
    for chain in raw["chains"]:
        kind = _CHAIN_KIND[chain["name"]]
        own: list[JointSpec] = []
        for k, e in enumerate(chain["joints"]):
            where = f"{path}: chains.{chain['name']}.{e['joint']}"
            if "limits_rad" in e:
                lower, upper = (float(v) for v in e["limits_rad"])
            else:
                lower, upper = (math.radians(float(v)) for v in e["limits"])
            if e["axis"] not in AXES:
                raise ModelError(f"{where}: axis must be one of x, y, z, got {e['axis']!r}")
            own.append(JointSpec(
                name=e["joint"], parent=e["parent"], child=e["link"], xyz=tuple(float(v) for v in e["xyz"]),
                axis=e["axis"], lower=lower, upper=upper, velocity=math.radians(float(e["velocity"])),
                torque=float(e["torque"]), gear=float(e["gear"]), chain=kind, index_in_chain=k,
                inertial=_inertial(float(e["mass"]), e["com"], e["inertia"], where)))
        joints.extend(own)
        if chain.get("mirror"):
            joints_m = [_mirror_joint(j) for j in own]
            # keep the Stack-of-Tasks order: RLEG, LLEG, CHEST, HEAD, RARM, LARM (mirrors follow their source)
            joints.extend(joints_m)
    return joints


def _bushes(raw: dict, path: Path) -> tuple[BushSpec, BushSpec]:
    """The right ankle bush of ``bush`` (angular range given in degrees, returned in rad) and its mirror."""
    b = raw["bush"]
    bush_inertial = _inertial(float(b["mass"]), b["com"], b["inertia"], f"{path}: bush")
    rng_ang = tuple(math.radians(float(v)) for v in b["range_angular_deg"])
    bush_r = BushSpec(parent=b["parent"], child=b["link"], xyz=tuple(float(v) for v in b["xyz"]),
                      inertial=bush_inertial, stiffness_linear=float(b["stiffness_linear"]),
                      damping_linear=float(b["damping_linear"]), stiffness_angular=float(b["stiffness_angular"]),
                      damping_angular=float(b["damping_angular"]),
                      range_linear=tuple(float(v) for v in b["range_linear"]), range_angular=rng_ang, side="r")
    bush_l = BushSpec(parent=_mirror_name(bush_r.parent), child=_mirror_name(bush_r.child), xyz=_my(bush_r.xyz),
                      inertial=_mirror_inertial(bush_inertial), stiffness_linear=bush_r.stiffness_linear,
                      damping_linear=bush_r.damping_linear, stiffness_angular=bush_r.stiffness_angular,
                      damping_angular=bush_r.damping_angular, range_linear=bush_r.range_linear,
                      range_angular=rng_ang, side="l")
    return bush_r, bush_l


def _surfaces(raw: dict) -> list[SurfaceSpec]:
    """The contact surfaces of ``surfaces``, each right one (``r_*``) followed by its mirror."""
    surfaces: list[SurfaceSpec] = []
    for s in raw["surfaces"]:
        surf = _surface(s["name"], s["link"], s["kind"], s["xyz"], s.get("size"), s.get("radius"))
        surfaces.append(surf)
        if s["name"].startswith("r_"):
            surfaces.append(_surface(_mirror_name(s["name"]), _mirror_name(s["link"]), s["kind"], _my(s["xyz"]),
                                     s.get("size"), s.get("radius")))
    return surfaces


def _frames(raw: dict) -> list[FrameSpec]:
    """The named frames of ``frames`` (optional), each right one (``r_*``) followed by its mirror."""
    frames: list[FrameSpec] = []
    for f in raw.get("frames", []):
        fr = FrameSpec(f["name"], f["link"], tuple(float(v) for v in f["xyz"]))
        frames.append(fr)
        if fr.name.startswith("r_"):
            frames.append(FrameSpec(_mirror_name(fr.name), _mirror_name(fr.link), _my(fr.xyz)))
    return frames


def _capsules(raw: dict) -> list[CapsuleSpec]:
    """The collision capsules of ``collision``, each right body's (``r_*``) followed by its mirror (its pad
    surface mirrored too)."""
    capsules: list[CapsuleSpec] = []
    for c in raw["collision"]:
        cap = c["capsule"]
        cs = CapsuleSpec(c["body"], c["link"], tuple(float(v) for v in cap["from"]),
                         tuple(float(v) for v in cap["to"]), float(cap["radius"]), c.get("pad"))
        capsules.append(cs)
        if cs.body.startswith("r_"):
            capsules.append(CapsuleSpec(_mirror_name(cs.body), _mirror_name(cs.link), _my(cs.p_from),
                                        _my(cs.p_to), cs.radius, None if cs.pad is None else _mirror_name(cs.pad)))
    return capsules


def _adjacent(raw: dict) -> frozenset[frozenset[str]]:
    """The body pairs of ``adjacent`` (never checked for collision) and their mirrors."""
    adjacent: set[frozenset[str]] = set()
    for a, b2 in raw["adjacent"]:
        adjacent.add(frozenset((a, b2)))
        adjacent.add(frozenset((_mirror_name(a), _mirror_name(b2))))
    return frozenset(adjacent)


def _half_sitting(raw: dict, joints: list[JointSpec]) -> tuple[dict[str, float], float]:
    """The half-sitting posture, joint -> angle [rad], and the waist height [m]. A key ``J`` of ``half_sitting`` is
    in degrees, ``J_rad`` in radians; a joint it omits is at 0; a right limb's angle is copied to its left mirror,
    negated for a joint about x or z."""
    hs_raw = dict(raw["half_sitting"])
    waist_height = float(hs_raw.pop("waist_height"))
    half_sitting = {j.name: 0.0 for j in joints}
    for key, val in hs_raw.items():
        name, value = (key[:-4], float(val)) if key.endswith("_rad") else (key, math.radians(float(val)))
        half_sitting[name] = value
        if name.startswith(("RLEG", "RARM")):
            mj = _mirror_joint(next(j for j in joints if j.name == name))
            half_sitting[mj.name] = -value if mj.axis in ("x", "z") else value
    return half_sitting, waist_height


def _pd_gains(raw: dict, joints: list[JointSpec]) -> tuple[dict[str, float], dict[str, float]]:
    """Joint -> kp [N.m/rad] and joint -> kv [N.m.s/rad], from the ``pd_gains`` lists of each joint's chain kind
    (indexed by the joint's place in its chain)."""
    kp: dict[str, float] = {}
    kv: dict[str, float] = {}
    for j in joints:
        g = raw["pd_gains"][j.chain]
        kp[j.name] = float(g["kp"][j.index_in_chain])
        kv[j.name] = float(g["kv"][j.index_in_chain])
    return kp, kv


def _feet_and_seats(raw: dict, path: Path, surfaces: list[SurfaceSpec], frames: list[FrameSpec],
                    joints: list[JointSpec]) -> tuple[tuple[FootSpec, FootSpec], tuple[str, ...]]:
    """The two feet of ``leg`` (right, then its mirror) and the ``seat_surfaces``; a sole, ankle frame, knee joint
    or seat the robot does not have is a :class:`ModelError` naming the entry."""
    leg = raw["leg"]
    feet = (FootSpec("r", leg["sole"], leg["ankle"], leg["knee"]),
            FootSpec("l", _mirror_name(leg["sole"]), _mirror_name(leg["ankle"]), _mirror_name(leg["knee"])))
    seats = tuple(str(s) for s in raw.get("seat_surfaces", ()))
    surface_names = {s.name for s in surfaces}
    for f in feet:
        for key, name, kind, known in (("sole", f.sole, "contact surface", surface_names),
                                       ("ankle", f.ankle, "frame", {fr.name for fr in frames}),
                                       ("knee", f.knee, "joint", {j.name for j in joints})):
            if name not in known:
                raise ModelError(f"{path}: leg.{key}: {name!r} is not a {kind} of the robot")
    for s in seats:
        if s not in surface_names:
            raise ModelError(f"{path}: seat_surfaces: {s!r} is not a contact surface of the robot")
    return feet, seats


def load_spec(path: Path) -> RobotSpec:
    """Read and mirror a parameter file; raise :class:`ModelError` naming the bad entry."""
    try:
        raw = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ModelError(f"cannot read robot parameter file {path}: {exc}") from None
    joints = _chain_joints(raw, path)
    bushes = _bushes(raw, path)
    surfaces = _surfaces(raw)
    frames = _frames(raw)
    capsules = _capsules(raw)
    adjacent = _adjacent(raw)
    half_sitting, waist_height = _half_sitting(raw, joints)
    kp, kv = _pd_gains(raw, joints)
    feet, seats = _feet_and_seats(raw, path, surfaces, frames, joints)

    r = raw["root"]
    return RobotSpec(
        name=raw["name"], root_link=r["link"],
        root_inertial=_inertial(float(r["mass"]), r["com"], r["inertia"], f"{path}: root"),
        joints=tuple(joints), bushes=bushes, surfaces=tuple(surfaces), frames=tuple(frames),
        capsules=tuple(capsules), adjacent=adjacent, half_sitting=half_sitting,
        half_sitting_waist_height=waist_height, pd_kp=kp, pd_kv=kv,
        total_mass_published=float(raw["total_mass_published"]), height_published=float(raw["height_published"]),
        feet=feet, seat_surfaces=seats, source=Path(path))
