"""MJCF writer: a :class:`~robots.params.RobotSpec` as a MuJoCo model.

- Same bodies, joint origins and axes as the URDF (link frames parallel in the zero configuration), a free
  joint ``root`` on the waist, a ``half_sitting`` keyframe.
- The ankle bush: three passive joints per foot between the ankle link and its sole plate (``*_BUSH_Z`` slide,
  ``*_BUSH_ROLL`` and ``*_BUSH_PITCH`` hinges) with the stiffness and damping of the parameter file
  (FACTS.md S6/S7); ``rigid_ankles=True`` welds the plate instead.
- Tracking actuators: one MuJoCo ``position`` actuator per joint with gains kp [N.m/rad] and kv [N.m.s/rad]
  from ``pd_gains`` and force range = the torque limit. Its force is kp (ctrl - q) - kv qdot, so the control
  ``ctrl = q_ref + (kv qdot_ref + tau_ff) / kp`` is exactly the PD law kp (q_ref - q) + kv (qdot_ref - qdot)
  + tau_ff, with the damping handled implicitly by the ``implicitfast`` integrator (see
  :func:`pd_control`).
- Geometry: the collision capsules (colliding with the environment, never with the robot: contype 1,
  conaffinity 0), except the foot capsules, which the sole boxes replace for contact; contact pads on every
  surface (planar: a 20 mm box under the surface frame; point: the pad sphere).
- Joint armature: 0.01 kg.m^2 on actuated joints (estimated, numerical: keeps kp up to 8000 N.m/rad stable at
  1 ms; FACTS.md flags the published rotor inertias as doubtful). Set ``armature=0`` for inverse-dynamics
  comparisons with Pinocchio.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from robots import GRAVITY
from robots.params import AXES, Inertial, RobotSpec

TIMESTEP = 0.001       # [s]
PAD_THICKNESS = 0.02   # [m] planar contact pads (sole plates, seat)
ARMATURE = 0.01        # [kg.m^2]


def _fmt(v) -> str:
    return " ".join(f"{float(x):.10g}" for x in v)


def _inertial(body: ET.Element, i: Inertial) -> None:
    ET.SubElement(body, "inertial", pos=_fmt(i.com), mass=f"{i.mass:.10g}", diaginertia=_fmt(i.diag))


def bush_joint_names(side: str) -> tuple[str, str, str]:
    """Names of the passive bush joints of a foot (``side`` is "r" or "l"): z slide, roll, pitch."""
    p = "RLEG" if side == "r" else "LLEG"
    return (f"{p}_BUSH_Z", f"{p}_BUSH_ROLL", f"{p}_BUSH_PITCH")


def mjcf_string(spec: RobotSpec, *, rigid_ankles: bool = False, armature: float = ARMATURE) -> str:
    """Return the MJCF document of ``spec`` (no floor: scenes add the environment)."""
    root = ET.Element("mujoco", model=spec.name)
    root.append(ET.Comment(f" generated from {spec.source.name} by robots/mjcf.py: do not edit "))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(root, "option", timestep=f"{TIMESTEP}", integrator="implicitfast", gravity=f"0 0 {-GRAVITY}")
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom", contype="1", conaffinity="0", condim="3", rgba="0.7 0.7 0.75 1")
    ET.SubElement(default, "site", size="0.006", rgba="1 0.3 0.1 1", group="4")
    world = ET.SubElement(root, "worldbody")
    bodies = _body_tree(world, spec, rigid_ankles=rigid_ankles, armature=armature)
    _geometry(bodies, spec)
    act = ET.SubElement(root, "actuator")
    for j in spec.joints:
        ET.SubElement(act, "position", name=j.name, joint=j.name, kp=f"{spec.pd_kp[j.name]:.10g}",
                      kv=f"{spec.pd_kv[j.name]:.10g}", forcerange=f"{-j.torque:.10g} {j.torque:.10g}")
    _half_sitting_key(root, spec, rigid_ankles)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def _body_tree(world: ET.Element, spec: RobotSpec, *, rigid_ankles: bool, armature: float) -> dict[str, ET.Element]:
    """The bodies under ``world``: the waist on a free joint at the half-sitting waist height, one body per
    actuated joint (its hinge with the joint's range [rad] and ``armature`` [kg.m^2]), then the sole plates on
    their three bush joints (z slide, roll and pitch hinges with the bush's stiffness and damping; none with
    ``rigid_ankles``). Returns link name -> its body element."""
    bodies: dict[str, ET.Element] = {}
    waist = ET.SubElement(world, "body", name=spec.root_link, pos=f"0 0 {spec.half_sitting_waist_height:.10g}")
    ET.SubElement(waist, "freejoint", name="root")
    _inertial(waist, spec.root_inertial)
    bodies[spec.root_link] = waist
    for j in spec.joints:
        b = ET.SubElement(bodies[j.parent], "body", name=j.child, pos=_fmt(j.xyz))
        _inertial(b, j.inertial)
        ET.SubElement(b, "joint", name=j.name, type="hinge", axis=_fmt(AXES[j.axis]),
                      range=f"{j.lower:.10g} {j.upper:.10g}", armature=f"{armature:.10g}")
        bodies[j.child] = b
    for bush in spec.bushes:
        b = ET.SubElement(bodies[bush.parent], "body", name=bush.child, pos=_fmt(bush.xyz))
        _inertial(b, bush.inertial)
        if not rigid_ankles:
            jz, jr, jp = bush_joint_names(bush.side)
            ET.SubElement(b, "joint", name=jz, type="slide", axis="0 0 1", stiffness=f"{bush.stiffness_linear:.10g}",
                          damping=f"{bush.damping_linear:.10g}", range=_fmt(bush.range_linear))
            for name, axis in ((jr, "1 0 0"), (jp, "0 1 0")):
                ET.SubElement(b, "joint", name=name, type="hinge", axis=axis,
                              stiffness=f"{bush.stiffness_angular:.10g}", damping=f"{bush.damping_angular:.10g}",
                              range=_fmt(bush.range_angular))
        bodies[bush.child] = b
    return bodies


def _geometry(bodies: dict[str, ET.Element], spec: RobotSpec) -> None:
    """The geoms and sites of every link: the collision capsules ``<body>_<k>`` (a foot's, or one standing for a
    pad, make no contact), a contact pad ``<surface>_pad`` per surface (planar: a box of :data:`PAD_THICKNESS`
    under the surface frame; point: the pad sphere), a site per surface, per planar surface's corner point and
    per named frame."""
    counts: dict[str, int] = {}
    for cap in spec.capsules:
        k = counts.get(cap.body, 0)
        counts[cap.body] = k + 1
        attrs = dict(name=f"{cap.body}_{k}", type="capsule", fromto=_fmt(tuple(cap.p_from) + tuple(cap.p_to)),
                     size=f"{cap.radius:.10g}")
        if cap.body.endswith("_foot") or cap.pad is not None:
            attrs.update(contype="0", conaffinity="0", group="1")   # the pad (the sole box) makes the contacts
        ET.SubElement(bodies[cap.link], "geom", **attrs)
    for s in spec.surfaces:
        body = bodies[s.link]
        if s.kind == "planar":
            centre = np.add(s.xyz, (0.0, 0.0, PAD_THICKNESS / 2))
            ET.SubElement(body, "geom", name=f"{s.name}_pad", type="box", pos=_fmt(centre),
                          size=_fmt((s.size[0] / 2, s.size[1] / 2, PAD_THICKNESS / 2)), rgba="0.3 0.3 0.35 1")
        else:
            ET.SubElement(body, "geom", name=f"{s.name}_pad", type="sphere", pos=_fmt(s.xyz),
                          size=f"{s.radius:.10g}", rgba="0.3 0.3 0.35 1")
        ET.SubElement(body, "site", name=s.name, pos=_fmt(s.xyz))
        if s.kind == "planar":
            for p in s.points:
                ET.SubElement(body, "site", name=p.name, pos=_fmt(p.xyz))
    for f in spec.frames:
        ET.SubElement(bodies[f.link], "site", name=f.name, pos=_fmt(f.xyz))


def _half_sitting_key(root: ET.Element, spec: RobotSpec, rigid_ankles: bool) -> None:
    """The ``half_sitting`` keyframe: qpos in MuJoCo's depth-first order (root, then the joints, the bushes' 3
    after each ankle) and ctrl = the actuated joints' half-sitting angles [rad]."""
    qpos = [0.0, 0.0, spec.half_sitting_waist_height, 1.0, 0.0, 0.0, 0.0]
    qpos += [spec.half_sitting[j.name] for j in spec.joints]
    n_bush = 0 if rigid_ankles else 6
    # joint order in qpos: root, then the depth-first body order; the bushes come after each ankle roll joint
    qpos_by_body = _depth_first_qpos(spec, rigid_ankles)
    key = ET.SubElement(root, "keyframe")
    ET.SubElement(key, "key", name="half_sitting", qpos=_fmt(qpos_by_body),
                  ctrl=_fmt([spec.half_sitting[j.name] for j in spec.joints]))
    assert len(qpos_by_body) == len(qpos) + n_bush


def _depth_first_qpos(spec: RobotSpec, rigid_ankles: bool) -> list[float]:
    """Half-sitting qpos in MuJoCo's order (depth-first over bodies as written)."""
    children: dict[str, list[tuple[str, list[float]]]] = {}
    for j in spec.joints:
        children.setdefault(j.parent, []).append((j.child, [spec.half_sitting[j.name]]))
    for b in spec.bushes:
        children.setdefault(b.parent, []).append((b.child, [] if rigid_ankles else [0.0, 0.0, 0.0]))
    out = [0.0, 0.0, spec.half_sitting_waist_height, 1.0, 0.0, 0.0, 0.0]

    def visit(link: str) -> None:
        for child, q in children.get(link, []):
            out.extend(q)
            visit(child)

    visit(spec.root_link)
    return out


def pd_control(q_ref, v_ref, kp, kv, tau_ff=None):
    """Position-actuator controls that realise kp (q_ref - q) + kv (v_ref - v) + tau_ff (see module doc).

    All arguments have shape (nu,) in actuator order (units rad, rad/s, N.m/rad, N.m.s/rad, N.m).
    """
    ctrl = np.asarray(q_ref, dtype=float) + np.asarray(kv) * np.asarray(v_ref) / np.asarray(kp)
    if tau_ff is not None:
        ctrl = ctrl + np.asarray(tau_ff) / np.asarray(kp)
    return ctrl
