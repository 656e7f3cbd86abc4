"""URDF writer: a :class:`~robots.params.RobotSpec` as a plain URDF (Pinocchio adds the free-flyer at load).

Named frames (contact surfaces and their points, extra frames) are massless links on fixed joints; the sole
plates are fixed (rigid ankles, as the planner assumes). URDF has no capsule primitive (urdfdom rejects
``<capsule>``), so each collision capsule is written as its exact union: a cylinder and two spheres, named
``<body>_<k>_{cyl,s0,s1}``. The planner itself builds true capsules from the same spec (pipeline.collision.distance).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from robots.params import AXES, CapsuleSpec, Inertial, RobotSpec


def _fmt(v) -> str:
    return " ".join(f"{float(x):.10g}" for x in v)


def capsule_rpy(p_from, p_to) -> tuple[float, float, float]:
    """Roll-pitch-yaw [rad] of a frame whose z axis points from ``p_from`` to ``p_to``."""
    d = np.subtract(p_to, p_from)
    d = d / np.linalg.norm(d)
    pitch = float(np.arctan2(np.hypot(d[0], d[1]), d[2]))
    yaw = float(np.arctan2(d[1], d[0])) if pitch > 1e-12 else 0.0
    return (0.0, pitch, yaw)


def _inertial(link: ET.Element, i: Inertial) -> None:
    el = ET.SubElement(link, "inertial")
    ET.SubElement(el, "origin", xyz=_fmt(i.com), rpy="0 0 0")
    ET.SubElement(el, "mass", value=f"{i.mass:.10g}")
    ET.SubElement(el, "inertia", ixx=f"{i.diag[0]:.10g}", ixy="0", ixz="0", iyy=f"{i.diag[1]:.10g}", iyz="0",
                  izz=f"{i.diag[2]:.10g}")


def _capsule_elements(link: ET.Element, cap: CapsuleSpec, k: int) -> None:
    mid = (np.add(cap.p_from, cap.p_to)) / 2
    for tag in ("collision", "visual"):
        c = ET.SubElement(link, tag, name=f"{cap.body}_{k}_cyl")
        ET.SubElement(c, "origin", xyz=_fmt(mid), rpy=_fmt(capsule_rpy(cap.p_from, cap.p_to)))
        g = ET.SubElement(c, "geometry")
        ET.SubElement(g, "cylinder", radius=f"{cap.radius:.10g}", length=f"{cap.length:.10g}")
        for e, p in enumerate((cap.p_from, cap.p_to)):
            s = ET.SubElement(link, tag, name=f"{cap.body}_{k}_s{e}")
            ET.SubElement(s, "origin", xyz=_fmt(p), rpy="0 0 0")
            ET.SubElement(ET.SubElement(s, "geometry"), "sphere", radius=f"{cap.radius:.10g}")


def _fixed_frame(robot: ET.Element, name: str, parent: str, xyz) -> None:
    ET.SubElement(robot, "link", name=name)
    j = ET.SubElement(robot, "joint", name=f"{name}_fixed", type="fixed")
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=name)
    ET.SubElement(j, "origin", xyz=_fmt(xyz), rpy="0 0 0")


def urdf_string(spec: RobotSpec) -> str:
    """Return the URDF document of ``spec``."""
    robot = ET.Element("robot", name=spec.name)
    robot.append(ET.Comment(f" generated from {spec.source.name} by robots/urdf.py: do not edit "))
    links: dict[str, ET.Element] = {}

    def add_link(name: str, inertial: Inertial) -> None:
        links[name] = ET.SubElement(robot, "link", name=name)
        _inertial(links[name], inertial)

    add_link(spec.root_link, spec.root_inertial)
    for j in spec.joints:
        add_link(j.child, j.inertial)
        el = ET.SubElement(robot, "joint", name=j.name, type="revolute")
        ET.SubElement(el, "parent", link=j.parent)
        ET.SubElement(el, "child", link=j.child)
        ET.SubElement(el, "origin", xyz=_fmt(j.xyz), rpy="0 0 0")
        ET.SubElement(el, "axis", xyz=_fmt(AXES[j.axis]))
        ET.SubElement(el, "limit", lower=f"{j.lower:.10g}", upper=f"{j.upper:.10g}", effort=f"{j.torque:.10g}",
                      velocity=f"{j.velocity:.10g}")
    for b in spec.bushes:
        add_link(b.child, b.inertial)
        el = ET.SubElement(robot, "joint", name=f"{b.child}_bush", type="fixed")
        ET.SubElement(el, "parent", link=b.parent)
        ET.SubElement(el, "child", link=b.child)
        ET.SubElement(el, "origin", xyz=_fmt(b.xyz), rpy="0 0 0")
    counts: dict[str, int] = {}
    for cap in spec.capsules:
        k = counts.get(cap.body, 0)
        counts[cap.body] = k + 1
        _capsule_elements(links[cap.link], cap, k)
    for s in spec.surfaces:
        _fixed_frame(robot, s.name, s.link, s.xyz)
        if s.kind == "planar":
            for p in s.points:
                _fixed_frame(robot, p.name, s.link, p.xyz)
    for f in spec.frames:
        _fixed_frame(robot, f.name, f.link, f.xyz)
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
