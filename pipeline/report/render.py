"""Matplotlib drawings of postures: the robot's collision capsules and the environment's boxes, cylinders and spheres.

A light, GPU-free view (MuJoCo renders the videos): each capsule is drawn as a thick segment, each box as its
12 edges, each cylinder as two circles and 4 generators, each sphere as its 3 great circles in the world's
coordinate planes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from pipeline.errors import ScenarioError, unknown_name_message
from pipeline.scenario.schema import SHAPES


def _box_edges(body) -> list[np.ndarray]:
    h = body.half_extents()
    R, p = body.pose.rotation(), body.pose.translation()
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h @ R.T + p
    edges = []
    for i in range(8):
        for j in range(i + 1, 8):
            if bin(i ^ j).count("1") == 1:
                edges.append(corners[[i, j]])
    return edges


def _cylinder_edges(body) -> list[np.ndarray]:
    R, p = body.pose.rotation(), body.pose.translation()
    a = np.linspace(0, 2 * np.pi, 25)
    out = []
    for z in (-0.5 * body.length, 0.5 * body.length):
        ring = np.stack([body.radius * np.cos(a), body.radius * np.sin(a), np.full_like(a, z)], 1)
        out.append(ring @ R.T + p)
    for k in range(4):
        c, s = body.radius * np.cos(k * np.pi / 2), body.radius * np.sin(k * np.pi / 2)
        out.append(np.array([[c, s, -0.5 * body.length], [c, s, 0.5 * body.length]]) @ R.T + p)
    return out


def _sphere_edges(body) -> list[np.ndarray]:
    """The 3 great circles (25, 3) [m] of a sphere body in the world's xy, yz and zx planes."""
    p, r = body.pose.translation(), float(body.radius)
    a = np.linspace(0, 2 * np.pi, 25)
    c, s, z = r * np.cos(a), r * np.sin(a), np.zeros_like(a)
    return [np.stack(axes, 1) + p for axes in ((c, s, z), (z, c, s), (s, z, c))]


def _body_edges(body) -> list[np.ndarray]:
    """The polylines (m, 3) [m] that draw an environment body, by its shape."""
    if body.shape == "box":
        return _box_edges(body)
    if body.shape == "cylinder":
        return _cylinder_edges(body)
    if body.shape == "sphere":
        return _sphere_edges(body)
    raise ScenarioError(unknown_name_message("environment shape", body.shape, SHAPES))


def capsule_segments(robot, q) -> list[tuple[np.ndarray, float]]:
    """World endpoints (2, 3) [m] and radius [m] of every collision capsule at configuration q."""
    pin.framesForwardKinematics(robot.model, robot.data, q)
    out = []
    for cap in robot.spec.capsules:
        oMf = robot.data.oMf[robot.model.getFrameId(cap.link)]
        out.append((np.array([oMf.act(np.array(cap.p_from)), oMf.act(np.array(cap.p_to))]), cap.radius))
    return out


def draw_posture(ax, robot, scenario, q, *, color="tab:blue") -> None:
    """Draw the environment (grey, without the floor) and the robot's capsules on a 3D axis."""
    for body in scenario.environment.values():
        if body.name == "floor":
            continue
        for e in _body_edges(body):
            ax.plot(*e.T, color="0.6", lw=0.6)
    for seg, r in capsule_segments(robot, q):
        ax.plot(*seg.T, color=color, lw=max(1.0, 60 * r), solid_capstyle="round", alpha=0.85)


def plot_stances(robot, scenario, postures: np.ndarray, path: Path, *, columns: int = 5) -> Path:
    """Side-by-side 3D views of the stance postures (K+1, nv), titled with their contacts; saves a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.artifacts import atomic_write_bytes

    n = len(postures)
    rows = int(np.ceil(n / columns))
    fig = plt.figure(figsize=(3.2 * columns, 3.4 * rows))
    stances = [scenario.phases[0].contacts] + [scenario.phases[min(b, scenario.num_phases - 1)].contacts
                                               for b in range(1, n)]
    for b, q in enumerate(postures):
        ax = fig.add_subplot(rows, columns, b + 1, projection="3d")
        draw_posture(ax, robot, scenario, q)
        c = q[:3]
        ax.set_xlim(c[0] - 0.7, c[0] + 0.7)
        ax.set_ylim(c[1] - 0.7, c[1] + 0.7)
        ax.set_zlim(0.0, 1.4)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=15, azim=-60)
        ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])
        ax.set_title(f"stance {b}\n{' '.join(stances[b])}", fontsize=8)
    fig.suptitle(f"{scenario.name}: stance postures at the phase boundaries", fontsize=11)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return atomic_write_bytes(Path(path), buf.getvalue())
