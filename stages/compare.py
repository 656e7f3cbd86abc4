"""Compare the plan with its simulations: a Rerun recording, a plot, and the run's report.md.

Stage 5 (issue 9). Reads only artifacts: the plan's ``trajectory.npz`` (the optimize stage's, or ``--plan-dir``:
the 3-D part of the planned motion), the simulate stage's ``reference.npz`` (the planned series the replays
tracked, on the simulation grid) and ``flexible.npz`` / ``rigid.npz``, and the stages' JSON files for report.md;
it writes:

- ``runs/<scenario>/compare/plan_vs_sim.rrd``: the planned and the simulated motions side by side
  (:mod:`pipeline.report.recording`: collision capsules, environment, contact force arrows at ``--rate`` Hz; planned
  vs simulated vertical force per surface and knee torques at every sample); open it with
  ``rerun runs/<scenario>/compare/plan_vs_sim.rrd``;
- ``plan_vs_sim.png``: the same time series, for readers without a viewer;
- ``runs/<scenario>/report.md``: the summary of every stage's artifacts
  (:func:`pipeline.report.run_report.build_report`), the SIP plan and the grid baseline side by side (solves, and per
  audit family the worst violation, its time and its worst stretch between grid points), written even when the recording
  cannot be (artifacts missing are reported as "not run"). It reads only the stages' JSON files, never runs a stage.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pipeline.errors import ArtifactError
from pipeline.artifacts import read_json, read_npz
from pipeline.report.run_report import ARTIFACTS
from stages.common import option, rate_type, stage_command, trajectory_path

if TYPE_CHECKING:
    from pipeline.runner import StageContext

HELP = "compare the plan with its simulations: Rerun recording, plot and the run's report.md"
DEPENDS = ("optimize", "audit", "simulate", "optimize-grid", "audit-grid")   # the audits and the grid for report.md

#: Simulated runs, in the order they are shown.
RUNS = ("flexible", "rigid")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plan-dir", default=None,
                        help="directory holding the trajectory.npz to compare, or the file itself "
                             "(None: the optimize stage's output)")
    parser.add_argument("--rate", type=rate_type(1000.0), default=50.0, metavar="HZ",
                        help="rate of the recording's 3-D part [Hz], at most the trajectory's 1 kHz (the time series "
                             "keep every sample)")
    parser.add_argument("--no-recording", action="store_true", help="only the plot and report.md, no .rrd")



def _freeflyer_q(ff, base_xyz: np.ndarray, base_quat: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Free-flyer configurations (n, nq) from waist position (n, 3), quaternion xyzw (n, 4), joints (n, nj) in
    robot (SoT) order."""
    import pinocchio as pin

    Q = np.tile(pin.neutral(ff.model), (base_xyz.shape[0], 1))        # (n, nq)
    Q[:, :3] = base_xyz
    Q[:, 3:7] = base_quat / np.linalg.norm(base_quat, axis=1, keepdims=True)
    Q[:, ff.q_index] = joints
    return Q


#: Arrays of the simulate stage's ``reference.npz`` that compare reads (see ``stages/simulate.py``).
REFERENCE_KEYS = ("t", "force", "tau", "surfaces", "joint_names", "phase_start", "meta")


def read_reference(path: Path, *, producer: str | None = None) -> dict:
    """The simulate stage's ``reference.npz`` (written by the command ``producer``): its arrays, ``surfaces`` and
    ``joint_names`` as tuples of str and ``meta`` as a dict; an :class:`~pipeline.errors.ArtifactError` names
    what is wrong with it."""
    import json

    from pipeline.artifacts import broken_artifact

    d = read_npz(path, REFERENCE_KEYS, what="simulation reference", producer=producer)
    try:
        meta = json.loads(str(d["meta"]))
        contact_force = float(meta["contact_force_N"])
    except (ValueError, KeyError, TypeError):
        raise broken_artifact("simulation reference", path, "has no readable meta (contact_force_N)",
                              producer=producer) from None
    n, ns, nj = d["t"].size, d["surfaces"].size, d["joint_names"].size
    if d["force"].shape != (n, ns, 3) or d["tau"].shape != (n, nj):
        raise broken_artifact("simulation reference", path, f"force {d['force'].shape} / tau {d['tau'].shape} do "
                              f"not match {n} samples, {ns} surfaces and {nj} joints", producer=producer)
    return dict(d, surfaces=tuple(str(s) for s in d["surfaces"]),
                joint_names=tuple(str(j) for j in d["joint_names"]), meta=meta, contact_force=contact_force)


def plan_motion(path: Path, ref: dict, ff, *, rate: float, knee_joints: tuple[str, ...]):
    """The planned motion (:class:`pipeline.report.recording.Motion`): series from the simulation's reference ``ref``
    (:func:`read_reference`: the plan on the simulation grid, held after its end; the torques of
    ``knee_joints``), 3-D part from ``trajectory.npz`` at ``rate`` [Hz] with one arrow per active point."""
    from pipeline.report.recording import Motion, point_positions, sample_indices

    z = read_npz(path, ("t", "q", "contact_forces", "contact_active", "contact_points"), what="trajectory")
    t, q = z["t"], z["q"]                                              # (N,), (N, nq)
    forces, active = z["contact_forces"], z["contact_active"]          # (N, P, 3), (N, P)
    points = [str(p).partition(".")[2] for p in z["contact_points"]]
    idx = sample_indices(t, rate)
    pos = point_positions(ff, q[idx], points)                          # (m, P, 3)
    origins = [pos[i][active[k]] for i, k in enumerate(idx)]
    arrows = [forces[k][active[k]] for k in idx]
    return Motion(name="plan", t=ref["t"], fz={s: ref["force"][:, i, 2] for i, s in enumerate(ref["surfaces"])},
                  knee_tau={j: ref["tau"][:, ref["joint_names"].index(j)] for j in knee_joints},
                  t3=t[idx], q3=q[idx], bush3=None, arrow_origins=origins, arrow_forces=arrows)


def sim_motion(name: str, path: Path, ff, spec, *, rate: float, contact_force: float, producer: str | None = None):
    """A simulated run (``flexible.npz`` / ``rigid.npz``, written by the command ``producer``) as a
    :class:`pipeline.report.recording.Motion`; an arrow per surface whose normal force exceeds ``contact_force`` [N]."""
    from pipeline.report.recording import Motion, sample_indices

    keys = ("t", "base_xyz", "base_quat", "joint_q", "tau", "wrench", "normal_force", "surface_xyz", "surfaces")
    d = read_npz(path, keys, what="simulation recording", producer=producer)
    surfaces = [str(s) for s in d["surfaces"]]
    t = d["t"]
    idx = sample_indices(t, rate)
    on = d["normal_force"][idx] > contact_force                        # (m, ns)
    bush = d.get("bush")
    bush3 = bush[idx] if bush is not None and bush.ndim == 2 and bush.shape[1] == 6 else None
    return Motion(name=name, t=t, fz={s: d["wrench"][:, i, 2] for i, s in enumerate(surfaces)},
                  knee_tau={j: d["tau"][:, spec.joint_names.index(j)] for j in spec.knee_joints},
                  t3=t[idx], q3=_freeflyer_q(ff, d["base_xyz"][idx], d["base_quat"][idx], d["joint_q"][idx]),
                  bush3=bush3, arrow_origins=[d["surface_xyz"][k][on[i]] for i, k in enumerate(idx)],
                  arrow_forces=[d["wrench"][k, on[i], :3] for i, k in enumerate(idx)])


def _write_report(ctx) -> Path:
    from pipeline.artifacts import atomic_write_text
    from pipeline.report.run_report import build_report

    path = Path(ctx.runs_dir) / ctx.scenario.name / "report.md"
    atomic_write_text(path, build_report(ctx.runs_dir, ctx.scenario.name))
    print(f"[compare] wrote {path}")
    return path


def run(ctx: StageContext) -> dict:
    from pipeline.report.recording import plot_series, write_recording
    from pipeline.model.robot import freeflyer_model
    from robots import robot_spec

    scenario, out = ctx.scenario, Path(ctx.out_dir)
    sim_dir = ctx.input_dir("simulate")
    runs = [a for a in RUNS if (sim_dir / f"{a}.npz").exists()]
    if not runs:
        _write_report(ctx)
        raise ArtifactError(f"no simulation in {sim_dir} (flexible.npz or rigid.npz): run "
                            f"`mcsip simulate {scenario.name}` first")
    base = Path(ctx.runs_dir) / scenario.name
    for rel in (a for a in ARTIFACTS if a.endswith(".json")):      # the report's inputs, checked before any work
        if (base / rel).exists():
            read_json(base / rel, what="stage summary", producer=stage_command(ctx, Path(rel).parts[0]))
    ref = read_reference(sim_dir / "reference.npz", producer=stage_command(ctx, "simulate"))
    rate = float(option(ctx, "rate", 50.0))
    spec = robot_spec(scenario.robot)
    ff = freeflyer_model(scenario.robot)
    source = trajectory_path(ctx)
    motions = [plan_motion(source, ref, ff, rate=rate, knee_joints=spec.knee_joints)]
    motions += [sim_motion(a, sim_dir / f"{a}.npz", ff, spec, rate=rate, contact_force=ref["contact_force"],
                           producer=stage_command(ctx, "simulate")) for a in runs]

    out.mkdir(parents=True, exist_ok=True)
    artifacts = {}
    if not option(ctx, "no_recording", False):
        rrd = write_recording(out / "plan_vs_sim.rrd", scenario=scenario, spec=spec, ff=ff, motions=motions)
        artifacts["recording"] = rrd.name
        print(f"[compare] wrote {rrd} ({rrd.stat().st_size / 1e6:.1f} MB); view it with `rerun {rrd}`")
    png = plot_series(out / "plan_vs_sim.png", motions, title=f"{scenario.name}: planned vs simulated",
                      phase_start=ref["phase_start"])
    artifacts["plot"] = png.name
    print(f"[compare] wrote {png}")
    report = _write_report(ctx)
    return {"trajectory": str(source), "runs": runs, "rate_3d_hz": rate, "artifacts": artifacts,
            "report": str(report)}
