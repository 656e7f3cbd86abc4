"""Rerun recording of a plan against its simulations: ``plan_vs_sim.rrd``, written without a viewer.

Contents (timeline ``time``, a duration [s] from the start of the plan; world frame z up):

- ``world/environment/<body>``: the scenario's boxes, cylinders and spheres (static);
- ``world/<motion>/robot``: the collision capsules of :attr:`robots.params.RobotSpec.capsules`, placed by
  Pinocchio forward kinematics of the motion's free-flyer configurations;
  ``world/<motion>/forces``: contact force arrows, :data:`FORCE_SCALE` [m/N], from the application point:
  per active contact point for the plan, per surface in contact (normal force > ``contact_force``) for a
  simulation (origin: the surface frame; its torque is not drawn). ``<motion>`` is ``plan``, ``flexible``,
  ``rigid``;
- ``legend``: what the colours and arrows mean; a default blueprint (3-D view, one plot per surface and knee);
- ``plots/fz/<surface>/<motion>``: vertical contact force on the robot per surface [N], ``plots/fz/total``,
  and ``plots/knee/<joint>/<motion>``: knee torques [N.m] (the paper's Figs. 5 and 6), every sample, sent
  column-wise (``rr.send_columns``).

The caller downsamples the 3-D part (:func:`sample_indices`, :data:`RATE_3D`) so that the file stays small.

Pure data preparation (:func:`capsule_poses`, :func:`series`) is separate from the writer
(:func:`write_recording`) and the PNG of the same series (:func:`plot_series`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.errors import ScenarioError, unknown_name_message
from pipeline.scenario.schema import SHAPES

#: Arrow length per newton [m/N] (HRP-2's weight, 558 N, is a 0.56 m arrow).
FORCE_SCALE = 1e-3

#: Rate of the 3-D part [Hz] (the time series keep every sample).
RATE_3D = 50.0

#: Colours (RGBA) of the motions.
COLORS = {"plan": (130, 130, 130, 120), "flexible": (31, 119, 180, 255), "rigid": (255, 127, 14, 255)}
ENV_COLOR = (170, 160, 140, 255)
FLOOR_COLOR = (90, 90, 90, 255)


@dataclass(frozen=True)
class Motion:
    """One motion to show: its series (every sample) and its 3-D part (already downsampled)."""

    name: str                      # "plan", "flexible" or "rigid"
    t: np.ndarray                  # (n,) [s] times of the series
    fz: dict                       # surface -> (n,) [N] vertical force on the robot
    knee_tau: dict                 # knee joint -> (n,) [N.m]
    t3: np.ndarray                 # (m,) [s] times of the 3-D part
    q3: np.ndarray                 # (m, nq) Pinocchio free-flyer configurations (xyz, quaternion xyzw, joints)
    bush3: np.ndarray | None       # (m, 6) r z, roll, pitch, l z, roll, pitch [m, rad] ankle bushes, or None
    arrow_origins: list            # m arrays (k_i, 3) [m], world
    arrow_forces: list             # m arrays (k_i, 3) [N], world, force on the robot


def _quat_z_to(d: np.ndarray) -> np.ndarray:
    """Rotation matrix taking +z to the unit vector ``d`` (3,)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, d))
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(z, d)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def _bush_transform(z: float, roll: float, pitch: float):
    """Sole plate in its rest frame for a bush deflection (MuJoCo's joint order: z slide, x hinge, y hinge)."""
    import pinocchio as pin

    R = pin.utils.rotate("x", roll) @ pin.utils.rotate("y", pitch)
    return pin.SE3(R, np.array([0.0, 0.0, z]))


def capsule_poses(ff, spec, Q: np.ndarray, bush: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World placement of every capsule of ``spec`` at the free-flyer configurations ``Q`` (n, nq).

    Returns ``(translations (n, C, 3) [m], quaternions (n, C, 4) xyzw)`` in Rerun's capsule convention (the
    segment from the translation along the rotated +z, of length :attr:`CapsuleSpec.length`). ``bush``
    (n, 6) deflects the sole plates as MuJoCo does (flexible ankles)."""
    import pinocchio as pin

    model, data = ff.model, ff.model.createData()
    caps = spec.capsules
    frames = [model.getFrameId(c.link) for c in caps]
    R_local, p_local = [], []
    for c in caps:
        d = np.subtract(c.p_to, c.p_from)
        n = np.linalg.norm(d)
        R_local.append(_quat_z_to(d / n) if n > 1e-12 else np.eye(3))
        p_local.append(np.asarray(c.p_from, dtype=float))
    plate = {b.child: 3 * i for i, b in enumerate(spec.bushes)}     # sole link -> column of its deflection
    n = Q.shape[0]
    trans = np.zeros((n, len(caps), 3))                               # (n, C, 3)
    quats = np.zeros((n, len(caps), 4))                               # (n, C, 4) xyzw
    for k in range(n):
        pin.framesForwardKinematics(model, data, Q[k])
        for i, (c, f) in enumerate(zip(caps, frames)):
            T = data.oMf[f]
            if bush is not None and bush.shape[1] == 6 and c.link in plate:
                j = plate[c.link]
                T = T * _bush_transform(*bush[k, j:j + 3])
            trans[k, i] = T.rotation @ p_local[i] + T.translation
            quats[k, i] = pin.Quaternion(T.rotation @ R_local[i]).coeffs()
    return trans, quats


def point_positions(ff, Q: np.ndarray, frames: list[str]) -> np.ndarray:
    """World positions (n, len(frames), 3) [m] of Pinocchio frames at configurations ``Q`` (n, nq)."""
    import pinocchio as pin

    model, data = ff.model, ff.model.createData()
    ids = [model.getFrameId(f) for f in frames]
    out = np.zeros((Q.shape[0], len(ids), 3))
    for k in range(Q.shape[0]):
        pin.framesForwardKinematics(model, data, Q[k])
        for i, f in enumerate(ids):
            out[k, i] = data.oMf[f].translation
    return out


def sample_indices(t: np.ndarray, rate: float) -> np.ndarray:
    """Indices of the samples of ``t`` (increasing, [s]) nearest to a ``rate`` [Hz] grid from t[0] to t[-1]."""
    if t.size == 0:
        return np.zeros(0, dtype=int)
    grid = np.arange(t[0], t[-1] + 0.5 / rate, 1.0 / rate)
    idx = np.clip(np.searchsorted(t, grid), 0, t.size - 1)
    prev = np.clip(idx - 1, 0, t.size - 1)
    idx = np.where(np.abs(t[prev] - grid) <= np.abs(t[idx] - grid), prev, idx)
    return np.unique(idx)


# ----------------------------------------------------------------------------------------------------------------
# Writer
# ----------------------------------------------------------------------------------------------------------------


def _log_environment(rec, scenario) -> None:
    import rerun as rr
    import pinocchio as pin

    for name, body in scenario.environment.items():
        R = body.pose.rotation()
        quat = pin.Quaternion(np.asarray(R, dtype=float)).coeffs()
        color = FLOOR_COLOR if name == "floor" else ENV_COLOR
        if body.shape == "box":
            arch = rr.Boxes3D(half_sizes=[0.5 * np.asarray(body.size)], centers=[body.pose.xyz], quaternions=[quat],
                              colors=[color], fill_mode="solid")
        elif body.shape == "cylinder":
            arch = rr.Cylinders3D(lengths=[body.length], radii=[body.radius], centers=[body.pose.xyz],
                                  quaternions=[quat], colors=[color], fill_mode="solid")
        elif body.shape == "sphere":
            arch = rr.Ellipsoids3D(radii=[body.radius], centers=[body.pose.xyz], quaternions=[quat], colors=[color],
                                   fill_mode="solid")
        else:
            raise ScenarioError(unknown_name_message("environment shape", body.shape, SHAPES))
        rec.log(f"world/environment/{name}", arch, static=True)


def _log_motion_3d(rec, motion: Motion, ff, spec) -> None:
    import rerun as rr

    color = COLORS.get(motion.name, (200, 200, 200, 255))
    C, m = len(spec.capsules), motion.t3.size
    trans, quats = capsule_poses(ff, spec, motion.q3, motion.bush3)      # (m, C, 3), (m, C, 4)
    path = f"world/{motion.name}"
    rec.log(f"{path}/robot", rr.Capsules3D(lengths=[c.length for c in spec.capsules],
                                           radii=[c.radius for c in spec.capsules], colors=[color] * C), static=True)
    times = rr.TimeColumn("time", duration=motion.t3)
    rec.send_columns(f"{path}/robot", indexes=[times],
                     columns=rr.Capsules3D.columns(translations=trans.reshape(-1, 3),
                                                   quaternions=quats.reshape(-1, 4)).partition([C] * m))
    origins = [np.asarray(o, dtype=float).reshape(-1, 3) for o in motion.arrow_origins]
    vectors = [FORCE_SCALE * np.asarray(f, dtype=float).reshape(-1, 3) for f in motion.arrow_forces]
    lengths = [o.shape[0] for o in origins]
    rec.log(f"{path}/forces", rr.Arrows3D.from_fields(colors=[color[:3]], radii=[0.006]), static=True)
    cat = (lambda arrays: np.concatenate(arrays)) if m else (lambda arrays: np.zeros((0, 3)))
    rec.send_columns(f"{path}/forces", indexes=[times],
                     columns=rr.Arrows3D.columns(origins=cat(origins), vectors=cat(vectors)).partition(lengths))


def _log_series(rec, entity: str, t: np.ndarray, y: np.ndarray, motion: str) -> None:
    import rerun as rr

    color = COLORS.get(motion, (200, 200, 200, 255))
    rec.log(entity, rr.SeriesLines(colors=[color[:3]], names=[motion], widths=[1.5 if motion == "plan" else 1.0]),
            static=True)
    rec.send_columns(entity, indexes=[rr.TimeColumn("time", duration=t)],
                     columns=rr.Scalars.columns(scalars=np.asarray(y, dtype=float)))


def blueprint(surfaces, knees):
    """The default layout: the 3-D scene left, one time-series view per surface (and the total) and per knee
    right."""
    import rerun.blueprint as rrb

    series = [rrb.TimeSeriesView(origin=f"/plots/fz/{s}", name=f"{s} Fz [N]") for s in list(surfaces) + ["total"]]
    series += [rrb.TimeSeriesView(origin=f"/plots/knee/{j}", name=f"{j} torque [N.m]") for j in knees]
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(rrb.Spatial3DView(origin="/world", name="plan vs simulation"),
                                    rrb.TextDocumentView(origin="/legend", name="legend"), row_shares=[5, 1]),
                       rrb.Grid(*series, grid_columns=2), column_shares=[3, 2]),
        collapse_panels=True)


def legend_text(motions) -> str:
    """The recording's legend (Markdown)."""
    names = {"plan": "planned (grey, translucent)", "flexible": "simulated, flexible ankles (blue)",
             "rigid": "simulated, rigid ankles (orange)"}
    lines = ["Motions: " + "; ".join(names.get(m.name, m.name) for m in motions) + ".",
             f"Arrows: contact force on the robot, {1e3 * FORCE_SCALE:g} mm per N (planned: per contact point; "
             "simulated: per contact surface, at its frame).",
             "Plots: vertical contact force per surface [N] and knee torques [N.m], planned vs simulated."]
    return "\n\n".join(lines)


def write_recording(path: Path, *, scenario, spec, ff, motions: list[Motion], application_id: str = "mcsip") -> Path:
    """Write ``motions`` (plan first, then the simulations) with the environment to the .rrd ``path``.

    Written to a temporary file, finalized (footer), then renamed: an interrupted run leaves no half file."""
    import rerun as rr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.tmp"
    rec = rr.RecordingStream(application_id, recording_id=f"{scenario.name}-plan-vs-sim")
    try:
        surfaces = list(dict.fromkeys(x for m in motions for x in m.fz))
        knees = list(dict.fromkeys(j for m in motions for j in m.knee_tau))
        rec.save(tmp, default_blueprint=blueprint(surfaces, knees))
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("legend", rr.TextDocument(legend_text(motions), media_type="text/markdown"), static=True)
        _log_environment(rec, scenario)
        for m in motions:
            _log_motion_3d(rec, m, ff, spec)
            for surface, fz in m.fz.items():
                _log_series(rec, f"plots/fz/{surface}/{m.name}", m.t, fz, m.name)
            if m.fz:
                _log_series(rec, f"plots/fz/total/{m.name}", m.t, np.sum(list(m.fz.values()), axis=0), m.name)
            for joint, tau in m.knee_tau.items():
                _log_series(rec, f"plots/knee/{joint}/{m.name}", m.t, tau, m.name)
        rec.flush()
    finally:
        rec.disconnect()
    os.replace(tmp, path)
    return path


# ----------------------------------------------------------------------------------------------------------------
# PNG of the same series
# ----------------------------------------------------------------------------------------------------------------


def plot_series(path: Path, motions: list[Motion], *, title: str = "", phase_start=(), quiet: float = 1.0) -> Path:
    """Planned vs simulated vertical force per surface, their total and the knee torques, to a PNG.

    Surfaces whose force never exceeds ``quiet`` [N] in any motion get no panel (named in the title)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    every = list(dict.fromkeys(s for m in motions for s in m.fz))
    surfaces = [s for s in every if any(np.abs(m.fz[s]).max(initial=0.0) > quiet for m in motions if s in m.fz)]
    idle = [s for s in every if s not in surfaces]
    surfaces.append("total")
    knees = list(dict.fromkeys(j for m in motions for j in m.knee_tau))
    ncols = 2
    panels = [("fz", s) for s in surfaces]
    panels += [None] * (-len(panels) % ncols) + [("knee", j) for j in knees]     # the knees on a row of their own
    nrows = max(1, -(-len(panels) // ncols))
    fig = Figure(figsize=(12, 2.6 * nrows), layout="constrained")
    canvas = FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(nrows, ncols, sharex=True, squeeze=False)).ravel()
    for ax, panel in zip(axes, panels):
        if panel is None:
            ax.set_visible(False)
            continue
        kind, name = panel
        for m in motions:
            if kind == "fz":
                y = np.sum(list(m.fz.values()), axis=0) if name == "total" and m.fz else m.fz.get(name)
            else:
                y = m.knee_tau.get(name)
            if y is None:
                continue
            c = np.array(COLORS.get(m.name, (0, 0, 0, 255))[:3]) / 255.0
            planned = m.name == "plan"
            ax.plot(m.t, y, "--" if planned else "-", color="k" if planned else c, lw=1.2 if planned else 0.9,
                    label="planned" if planned else f"simulated, {m.name}")
        for tb in list(phase_start)[1:-1]:
            ax.axvline(tb, color="0.8", lw=0.6, zorder=0)
        ax.set_title(f"{name}: vertical contact force" if kind == "fz" else f"{name} torque (knee)", fontsize=9)
        ax.set_ylabel("force [N]" if kind == "fz" else "torque [N.m]")
        ax.grid(alpha=0.3)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    for ax in axes[max(0, len(panels) - ncols):len(panels)]:
        ax.set_xlabel("time [s]")
    axes[0].legend(loc="best", fontsize=8)
    if idle:
        title = f"{title}{'; ' if title else ''}no force planned or simulated on: {', '.join(idle)}"
    if title:
        fig.suptitle(title)
    path = Path(path)
    tmp = path.parent / f".{path.name}.tmp.png"
    canvas.print_png(str(tmp))
    os.replace(tmp, path)
    return path
