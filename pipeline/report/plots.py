"""Drawings of a run's artifacts: the audit's PNG plots and the simulated replay's force plot and video.

Artifacts only: no computation of a stage depends on them. Matplotlib draws on an Agg canvas (no pyplot state),
imported when a plot is drawn, as MuJoCo's renderer is for a video.

- :func:`write_audit_plots`: the audit stage's ``torques.png``, ``friction.png``, ``distances.png`` (Fig. 7),
  ``contact_forces.png`` (Fig. 5) and ``knee_torques.png`` (Fig. 6), from a
  :class:`pipeline.audit.checks.AuditResult`;
- :func:`plot_forces`: the simulate stage's ``forces.png``: planned vs simulated vertical force of each foot (Fig. 5)
  and knee torques (Fig. 6);
- :func:`render_video`: the simulate stage's ``video_<ankles>.mp4`` (ffmpeg) or ``.gif`` (Pillow) from the ``side``
  camera, at most :data:`MAX_FRAMES` frames of :data:`VIDEO_SIZE`.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

#: Video frame size (width, height) [px], frame rate [1/s] and the frame budget (long motions get fewer fps).
VIDEO_SIZE = (480, 360)
VIDEO_FPS = 25.0
MAX_FRAMES = 300


# ---------------------------------------------------------------------------------------------------- audit
def _save(fig, path: Path) -> None:
    from pipeline.artifacts import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    atomic_write_bytes(path, buf.getvalue())


def _phases(ax, result) -> None:
    for tb in result.phase_start[1:-1]:
        ax.axvline(tb, color="0.8", lw=0.6, zorder=0)


def write_audit_plots(result, scenario, robot, out_dir: Path, *, title: str) -> list[Path]:
    """The five PNG plots of an audit (matplotlib, Agg canvas, no pyplot state); return their paths."""
    paths = []
    for name, plot in (("torques", _plot_torques), ("friction", _plot_friction), ("distances", _plot_distances),
                       ("contact_forces", _plot_contact_forces), ("knee_torques", _plot_knee_torques)):
        paths.append(out_dir / f"{name}.png")
        _save(plot(result, scenario, robot, result.samples.t, title), paths[-1])
    return paths


def _plot_torques(result, scenario, robot, t: np.ndarray, title: str):
    """Every joint's |tau| / tau_max over time, the six closest to their limit named."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 5))
    ax = fig.add_subplot()
    ratio = np.abs(result.torque) / result.torque_limit                  # (n, 30)
    top = np.argsort(-ratio.max(axis=0))[:6]
    for j in range(ratio.shape[1]):
        if j not in top:
            ax.plot(t, ratio[:, j], color="0.75", lw=0.6)
    for j in top:
        ax.plot(t, ratio[:, j], lw=1.1, label=result.joint_names[j])
    ax.axhline(1.0, color="k", ls="--", lw=1, label="limit")
    _phases(ax, result)
    ax.set(xlabel="t [s]", ylabel="|tau| / tau_max", title=f"Joint torques against their limits ({title})",
           ylim=(0, max(1.1, 1.05 * float(ratio.max()))))
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    return fig


def _plot_friction(result, scenario, robot, t: np.ndarray, title: str):
    """Per contact, the worst point's friction margin mu Fn - |Ft| and normal force Fn."""
    from matplotlib.figure import Figure

    fr = result.series["friction"]
    fig = Figure(figsize=(10, 6))
    ax1, ax2 = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2, sharex=None)
    for c in scenario.contacts:
        cone = [i for i, n in enumerate(fr.names) if n.startswith(c + ".") and n.endswith(".cone")]
        normal = [i for i, n in enumerate(fr.names) if n.startswith(c + ".") and n.endswith(".normal")]
        mc = np.fmin.reduce(fr.margin[:, cone], axis=1) if cone else None      # NaN where inactive
        mn = np.fmin.reduce(fr.margin[:, normal], axis=1) if normal else None
        if mc is not None and np.isfinite(mc).any():
            ax1.plot(t, mc, lw=1, label=c)
            ax2.plot(t, mn, lw=1, label=c)
    for ax, lab in ((ax1, "min mu Fn - |Ft| [N]"), (ax2, "min Fn [N]")):
        ax.axhline(0.0, color="k", ls="--", lw=1)
        _phases(ax, result)
        ax.set_ylabel(lab)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    ax1.set_title(f"Friction margins per contact, worst point ({title})")
    ax2.set_xlabel("t [s]")
    return fig


def _plot_distances(result, scenario, robot, t: np.ndarray, title: str):
    """The five closest robot-environment and self-collision pairs (paper Fig. 7), with their margins."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 7))
    margin = result.series["collision"].margin                           # (n, n_pairs), NaN where unchecked
    worst = np.array([np.nanmin(margin[:, p]) if np.isfinite(margin[:, p]).any() else np.inf
                      for p in range(margin.shape[1])])
    for row, (is_self, what) in enumerate(((False, "robot-environment"), (True, "self-collision"))):
        ax = fig.add_subplot(2, 1, row + 1)
        idx = [p for p in np.argsort(worst) if result.pair_is_self[p] == is_self and np.isfinite(worst[p])][:5]
        lo = 0.0
        for p in idx:
            d = result.distance[:, p]
            ex = np.where(result.distance_exact[:, p], d, np.nan)
            bd = np.where(~result.distance_exact[:, p], d, np.nan)
            line, = ax.plot(t, ex, lw=1.1, label=result.pair_names[p].removeprefix("collision/"))
            ax.plot(t, bd, lw=0.6, ls=":", color=line.get_color())
            own = np.nanmax(result.required_margin[:, p])                 # the pair's margin where it applies
            if np.isfinite(own) and own != scenario.collision.margin:      # a pair with its own margin
                ax.axhline(own, color=line.get_color(), ls="--", lw=0.8)
            if np.isfinite(ex).any():
                lo = min(lo, float(np.nanmin(ex)))
        ax.axhline(scenario.collision.margin, color="k", ls="--", lw=1, label="margin")
        _phases(ax, result)
        ax.set(ylabel="distance [m]", ylim=(lo - 0.005, 0.15),
               title=f"Closest {what} pairs ({title}); dotted: lower bound, fcl not needed")
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    fig.axes[-1].set_xlabel("t [s]")
    return fig


def _plot_contact_forces(result, scenario, robot, t: np.ndarray, title: str):
    """The world-frame force on each contact surface, summed over its points (paper Fig. 5)."""
    from matplotlib.figure import Figure

    surfaces = list(dict.fromkeys(result.point_surface))
    surfaces.sort(key=lambda s: (not s.endswith("sole"), s))
    fig = Figure(figsize=(10, 2.4 * max(1, len(surfaces))))
    for i, s in enumerate(surfaces):
        ax = fig.add_subplot(len(surfaces), 1, i + 1)
        cols = [j for j, ps in enumerate(result.point_surface) if ps == s]
        F = result.forces[:, cols].sum(axis=1)                          # (n, 3) world
        for a, lab in enumerate("xyz"):
            ax.plot(t, F[:, a], lw=1, label=f"F{lab}")
        _phases(ax, result)
        ax.set_ylabel(f"{s} [N]")
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    fig.axes[0].set_title(f"Contact forces per surface, world frame ({title})")
    fig.axes[-1].set_xlabel("t [s]")
    return fig


def _plot_knee_torques(result, scenario, robot, t: np.ndarray, title: str):
    """The knee torques with their limits (paper Fig. 6)."""
    from matplotlib.figure import Figure

    knees = [j for j in reversed(robot.spec.knee_joints) if j in result.joint_names]    # left, right
    fig = Figure(figsize=(10, 2.8 * max(1, len(knees))))
    for i, jname in enumerate(knees):
        ax = fig.add_subplot(len(knees), 1, i + 1)
        j = result.joint_names.index(jname)
        ax.plot(t, result.torque[:, j], lw=1.1, label=jname)
        for sgn in (1, -1):
            ax.axhline(sgn * result.torque_limit[j], color="k", ls="--", lw=1)
        _phases(ax, result)
        ax.set_ylabel(f"{jname} [N.m]")
    if fig.axes:
        fig.axes[0].set_title(f"Knee torques, limits dashed ({title})")
        fig.axes[-1].set_xlabel("t [s]")
    return fig


# ---------------------------------------------------------------------------------------------------- replay
def _ffmpeg() -> str | None:
    """An ffmpeg executable from the installed packages (imageio-ffmpeg) or the PATH, else None."""
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        return shutil.which("ffmpeg")


def _replace(tmp: Path, path: Path) -> Path:
    os.replace(tmp, path)
    return path


def render_video(model, rec, stem: Path, *, size=VIDEO_SIZE, fps: float = VIDEO_FPS,
                 max_frames: int = MAX_FRAMES) -> Path | str:
    """Render ``rec`` from the ``side`` camera to ``stem``.mp4 (ffmpeg) or ``stem``.gif (Pillow).

    Returns the file, or a one-line reason (str) if offscreen rendering is not available here."""
    import mujoco

    duration = float(rec.t[-1])
    n_frames = int(min(max_frames, np.floor(duration * fps) + 1))
    fps = min(fps, (n_frames - 1) / duration) if duration > 0 and n_frames > 1 else fps
    samples = np.round(np.linspace(0, rec.n - 1, n_frames)).astype(int)
    width, height = size
    t0 = time.perf_counter()
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:   # no GL context on this machine (MUJOCO_GL): the run's other artifacts stand
        print(f"[simulate] no video: offscreen rendering unavailable ({type(exc).__name__}: {exc}); "
              f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} (egl or osmesa render without a display)")
        return f"skipped: offscreen rendering unavailable ({type(exc).__name__})"
    d = mujoco.MjData(model)
    frames = []
    try:
        for k in samples:
            d.qpos[:] = rec.qpos[k]
            mujoco.mj_forward(model, d)
            renderer.update_scene(d, camera="side")
            frames.append(renderer.render().copy())          # (height, width, 3) uint8
    finally:
        renderer.close()
    stem = Path(stem)
    exe = _ffmpeg()
    if exe:
        path, tmp = stem.with_suffix(".mp4"), stem.parent / f".{stem.name}.tmp.mp4"
        cmd = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}",
               "-r", f"{fps:.4f}", "-i", "-", "-pix_fmt", "yuv420p", "-vcodec", "libx264", str(tmp)]
        subprocess.run(cmd, input=np.stack(frames).tobytes(), check=True)
    else:
        from PIL import Image

        path, tmp = stem.with_suffix(".gif"), stem.parent / f".{stem.name}.tmp.gif"
        images = [Image.fromarray(f).quantize(colors=128, method=Image.Quantize.FASTOCTREE) for f in frames]
        images[0].save(tmp, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    _replace(tmp, path)
    print(f"[simulate] wrote {path} ({n_frames} frames, {time.perf_counter() - t0:.1f} s)")
    return path


def plot_forces(path: Path, ref, recordings: dict, spec) -> Path:
    """Planned vs simulated vertical force of each foot (Fig. 5) and knee torques (Fig. 6), to a PNG: a
    column per foot of the robot ``spec`` (:class:`robots.params.RobotSpec`), left then right."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 7), layout="constrained")
    canvas = FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True)
    colors = {"flexible": "tab:blue", "rigid": "tab:orange"}
    side_name = {"l": "left", "r": "right"}
    for col, leg in enumerate(reversed(spec.feet)):                   # left, right
        surface, knee, side = leg.sole, leg.knee, side_name[leg.side]
        i = ref.surfaces.index(surface)
        j = ref.joint_names.index(knee)
        ax_f, ax_t = axes[0, col], axes[1, col]
        ax_f.plot(ref.t, ref.force[:, i, 2], "k--", lw=1.2, label="planned")
        ax_t.plot(ref.t, ref.tau[:, j], "k--", lw=1.2, label="planned")
        for ankles, rec in recordings.items():
            ax_f.plot(rec.t, rec.wrench[:, i, 2], color=colors.get(ankles), lw=0.9, label=f"simulated, {ankles}")
            ax_t.plot(rec.t, rec.tau[:, j], color=colors.get(ankles), lw=0.9, label=f"simulated, {ankles}")
        ax_f.set_title(f"{side} foot: vertical contact force (cf. Fig. 5)")
        ax_t.set_title(f"{side} knee ({knee}) torque (cf. Fig. 6)")
        ax_f.set_ylabel("force [N]")
        ax_t.set_ylabel("torque [N.m]")
        ax_t.set_xlabel("time [s]")
        for ax in (ax_f, ax_t):
            for tb in ref.phase_start[1:-1]:
                ax.axvline(tb, color="0.8", lw=0.6, zorder=0)
            if ref.duration < ref.t[-1]:
                ax.axvspan(ref.duration, ref.t[-1], color="0.93", zorder=0)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    tmp = path.parent / f".{path.name}.tmp.png"
    canvas.print_png(str(tmp))
    return _replace(tmp, path)
