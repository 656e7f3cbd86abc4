"""Simulate the optimized plan in MuJoCo under joint PD tracking, with flexible and with rigid ankles.

Stage 4 (issue 8). Reads ``trajectory.npz`` (the optimize stage's, or ``--plan-dir``), runs the plan open-loop
as on HRP-2 in Lengagne et al. 2013, Section 6.3 (joint PD on the planned positions and velocities, no torque
feedforward unless ``--feedforward``, free floating base from the plan's first state; ``--controller admittance``
adds the contact-force admittance of :mod:`pipeline.sim.admittance`, and the verdicts name the controller), once with
the flexible ankle bushes of FACTS.md and once with them welded (``--flexible-ankles`` / ``--rigid-ankles`` select one), and
writes in ``runs/<scenario>/simulate/``:

- ``flexible.npz``, ``rigid.npz``: the 1 kHz recordings (:class:`pipeline.sim.simulation.Recording`: waist pose,
  joint positions and velocities, actuator torques, bush deflections, the contact wrench on each robot
  contact surface, unplanned contact forces of the collision bodies, penetration, MuJoCo qpos; with
  ``--controller admittance`` the controller's per-surface ``offsets``);
- ``reference.npz``: the planned series the replays tracked, on the simulation grid (:func:`_reference_arrays`),
  written first;
- ``simulate.json``: settings (``controller``: the replay controller, the scenario's ``replay`` unless
  ``--controller`` / ``--feedforward`` override it, with its gains);
  ``fidelity``: the verdict of the flexible-ankle replay (the default one: joint PD,
  flexible ankles, as on the robot) on the four criteria of :mod:`pipeline.sim.fidelity` (foot force RMS, no
  unplanned load, contacts carry load, no foot hop), pass / fail per criterion with the measured figures, and
  whether it gates; per run the same verdict (``runs.<ankles>.fidelity``: the rigid one is reported, never
  gated) and the metrics of :func:`pipeline.sim.simulation.evaluate` (fall, tracking,
  planned vs simulated contact forces, knee torques, contact events against the plan: timing, missing and
  extra contacts, foot hops, contacts released while planned, the state at the end, and the verdicts
  ``seated`` and ``ended_in_planned_contacts`` on the final phase's contacts), ``plan_contacts`` (whether each
  planned contact's pad touches the environment at the planned states: contacts planned in the air are
  ``unreachable`` and explain a fall); with both runs,
  ``differences``: what differs between them, one sentence each;
- ``video_<ankles>.mp4`` (if an ffmpeg encoder is installed) or ``.gif``: the motion from the ``side`` camera,
  at most :data:`pipeline.report.plots.MAX_FRAMES` frames of 480x360;
- ``forces.png``: planned vs simulated vertical force of each foot (the paper's Fig. 5) and knee torques
  (Fig. 6); the video and this plot are drawn by :mod:`pipeline.report.plots`.

When the flexible-ankle replay's fidelity verdict fails, the stage raises :class:`pipeline.errors.FidelityError`
(exit code 5) after writing everything, unless the gate is off (:data:`pipeline.sim.fidelity.GATE`, the one switch,
or ``--no-fidelity-gate`` for one run). A rigid-only run (``--rigid-ankles``) has no gated verdict.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pipeline.errors import McsipError
from pipeline.report.plots import plot_forces, render_video
from pipeline.sim.admittance import CONTROLLERS
from stages.common import bounded, option, trajectory_path

if TYPE_CHECKING:
    from pipeline.runner import StageContext

HELP = ("simulate the optimized plan in MuJoCo (joint PD tracking, optionally with contact-force admittance; "
        "flexible and rigid ankles); exits 5 if the "
        "flexible-ankle replay does not execute the plan as planned")
DEPENDS = ("optimize",)

#: Longest --hold [s] (the recording holds every 1 ms step in memory).
MAX_HOLD = 60.0

#: Runs, in the order they are simulated.
ANKLES = ("flexible", "rigid")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--rigid-ankles", action="store_true", help="only the run with the ankle bushes welded")
    which.add_argument("--flexible-ankles", action="store_true",
                       help="only the run with the flexible ankle bushes (without either flag: both runs)")
    parser.add_argument("--feedforward", action=argparse.BooleanOptionalAction, default=None,
                        help="add the planned joint torques to the PD law (default: the scenario's replay.feedforward, "
                             "else off)")
    parser.add_argument("--controller", choices=tuple(CONTROLLERS), default=None,
                        help="replay controller: pd (joint PD only, as in the paper) or admittance (joint PD "
                             "+ contact-force admittance on the limbs in contact, pipeline/sim/admittance.py); default: "
                             "the scenario's replay.controller, else pd")
    parser.add_argument("--plan-dir", default=None,
                        help="directory holding the trajectory.npz to simulate, or the file itself "
                             "(None: the optimize stage's output)")
    parser.add_argument("--hold", type=bounded(float, minimum=0.0, maximum=MAX_HOLD, unit="s"), default=1.0,
                        help="seconds simulated after the plan's end, tracking its final state [s]")
    parser.add_argument("--no-video", action="store_true", help="do not render the videos")
    parser.add_argument("--no-fidelity-gate", action="store_true",
                        help="report the fidelity verdict but exit 0 when it fails (default: exit 5)")



def run(ctx: StageContext) -> dict:
    from pipeline.sim.mjscene import default_gl_backend

    default_gl_backend()     # before MuJoCo is imported: the videos render offscreen
    from pipeline.sim.admittance import AdmittanceGains
    from pipeline.artifacts import atomic_write_json, atomic_write_npz
    from pipeline.sim.mjscene import ContactSettings
    from pipeline.sim.replay import replay_plan
    from pipeline.sim.simulation import Bounds, load_reference
    from robots import robot_spec
    from robots.mjcf import TIMESTEP

    hold = float(option(ctx, "hold", 1.0))
    if not 0.0 <= hold <= MAX_HOLD:               # the option's parser checks it too; this is for direct callers
        raise McsipError(f"--hold must be a duration in [0, {MAX_HOLD:g}] s, got {hold!r}")
    runs = (("rigid",) if option(ctx, "rigid_ankles", False) else
            ("flexible",) if option(ctx, "flexible_ankles", False) else ANKLES)
    controller, feedforward = controller_choice(ctx)
    gains = AdmittanceGains() if controller == "admittance" else None
    controller_name = CONTROLLERS[controller] + (" + planned torque feed-forward" if feedforward else "")
    scenario, out = ctx.scenario, Path(ctx.out_dir)
    spec = robot_spec(scenario.robot)
    source = trajectory_path(ctx)
    ref = load_reference(source, spec, dt=TIMESTEP, hold=hold, scenario=scenario)
    bounds, contact = Bounds(), ContactSettings()
    # before the runs: a diverged run's recording has its reference next to it
    atomic_write_npz(out / "reference.npz", **_reference_arrays(ref, hold=hold, bounds=bounds))

    replay = replay_plan(scenario, spec, ref, runs=runs, controller=controller, controller_name=controller_name,
                         feedforward=feedforward, gains=gains, bounds=bounds, contact=contact, timestep=TIMESTEP,
                         hold=hold, save=lambda a, rec: atomic_write_npz(out / f"{a}.npz", **rec.arrays()),
                         echo=lambda line: print(f"[simulate] {line}", flush=True))
    results = {a: r.metrics for a, r in replay.runs.items()}

    artifacts = _write_media(ctx, out, ref, replay, runs, spec)
    doc = _simulate_doc(ctx, scenario, source, ref, replay, results, artifacts, hold=hold, feedforward=feedforward,
                        controller=controller, controller_name=controller_name, gains=gains, bounds=bounds,
                        contact=contact)
    if len(results) == 2:
        for line in doc["differences"]:
            print(f"[simulate] {line}")
    atomic_write_json(out / "simulate.json", doc)
    fid = doc["fidelity"]
    _gate(fid, out)
    return {"runs": {a: _summary(m) for a, m in results.items()}, "differences": doc.get("differences", []),
            "fidelity": {"run": fid["run"], "pass": fid["pass"], "failing": fid["failing"], "gated": fid["gated"]}}


def controller_choice(ctx: StageContext) -> tuple[str, bool]:
    """``(controller, feedforward)`` of the replay: ``--controller`` / ``--feedforward`` if given, else the
    scenario's ``replay`` setting (:class:`pipeline.scenario.schema.ReplaySettings`). An unknown controller is a
    :class:`~pipeline.errors.McsipError` naming the valid ones."""
    from pipeline.sim.admittance import check_controller

    chosen = ctx.scenario.replay
    feedforward = option(ctx, "feedforward", None)
    return (check_controller(option(ctx, "controller", None) or chosen.controller),
            chosen.feedforward if feedforward is None else bool(feedforward))


def _write_media(ctx: StageContext, out: Path, ref, replay, runs: tuple[str, ...], spec) -> dict[str, str]:
    """The videos (unless ``--no-video``) and ``forces.png``; returns ``simulate.json``'s ``artifacts``: file
    names by role, the recordings included."""
    artifacts = {"reference": "reference.npz"} | {ankles: f"{ankles}.npz" for ankles in runs}
    if not option(ctx, "no_video", False):
        for ankles, r in replay.runs.items():
            video = render_video(r.model, r.recording, out / f"video_{ankles}")
            artifacts[f"video_{ankles}"] = video.name if isinstance(video, Path) else video
    artifacts["plot"] = plot_forces(out / "forces.png", ref, {a: r.recording for a, r in replay.runs.items()},
                                    spec).name
    return artifacts


def _simulate_doc(ctx: StageContext, scenario, source: Path, ref, replay, results: dict, artifacts: dict, *,
                  hold: float, feedforward: bool, controller: str, controller_name: str, gains, bounds,
                  contact) -> dict:
    """``simulate.json`` (the module docstring lists its keys)."""
    from pipeline.sim.fidelity import GATE
    from pipeline.sim.simulation import compare_runs, settings_dict
    from robots.mjcf import TIMESTEP

    doc = {
        "scenario": scenario.name,
        "trajectory": str(source),
        "plan_duration_s": round(ref.duration, 4),
        "hold_s": hold,
        "timestep_s": TIMESTEP,
        "feedforward": feedforward,
        "controller": {"name": controller, "description": controller_name,
                       "gains": None if gains is None else gains.as_dict()},
        "contact": dict(contact.as_dict(),
                        friction={name: b.friction for name, b in scenario.environment.items()},
                        # MuJoCo takes mu per geom: a contact's own mu, if it differs from its body's, is not used
                        friction_not_simulated={c.name: c.friction for c in scenario.contacts.values()
                                                if c.friction != scenario.environment[c.env].friction}),
        "bounds": settings_dict(bounds),
        "plan_contacts": replay.placement,
        "robot_mass_kg": round(replay.total_mass, 4),
        "artifacts": artifacts,
        "fidelity": _fidelity_section(results, gated=GATE and not option(ctx, "no_fidelity_gate", False)),
        "runs": results,
    }
    if len(results) == 2:
        doc["differences"] = compare_runs(results["flexible"], results["rigid"])
    return doc


def _gate(fid: dict, out: Path) -> None:
    """:class:`pipeline.errors.FidelityError` (exit 5) if the flexible-ankle verdict ``fid`` fails and gates; a
    warning if it fails with the gate off."""
    from pipeline.errors import FidelityError
    from pipeline.sim.fidelity import failure_summary

    if fid["run"] is not None and not fid["pass"]:
        msg = (f"the {fid['run']}-ankle replay ({fid['controller']}) does not execute the plan as planned: "
               f"{failure_summary(fid)}; details in {out / 'simulate.json'} (fidelity)")
        if fid["gated"]:
            raise FidelityError(msg, fid)
        print(f"[simulate] WARNING (fidelity gate off): {msg}", flush=True)


def _reference_arrays(ref, *, hold: float, bounds) -> dict[str, np.ndarray]:
    """``reference.npz``: the planned series the replays tracked (:class:`pipeline.sim.simulation.Reference`), for the
    readers of the simulation's artifacts (the compare stage): ``t`` (n,) [s] every timestep, the final state held
    after ``duration`` [s]; ``force`` (n, ns, 3) [N] planned force on the robot per surface (world), ``active``
    (n, ns) a contact of the surface planned; ``tau`` (n, nj) [N.m] planned joint torques; ``surfaces`` (ns,),
    ``joint_names`` (nj,) robot (SoT) order; ``phase_start`` (K+1,) [s]; ``meta`` (JSON): the trajectory read
    (``trajectory``), ``timestep_s``, ``hold_s`` and ``contact_force_N``, the normal force above which the
    evaluation counts a surface in contact."""
    import json

    meta = {"trajectory": str(ref.source), "timestep_s": ref.dt, "hold_s": hold,
            "contact_force_N": bounds.contact_force}
    return {"t": ref.t, "duration": np.array(ref.duration), "force": ref.force, "active": ref.active,
            "tau": ref.tau, "surfaces": np.array(ref.surfaces), "joint_names": np.array(ref.joint_names),
            "phase_start": ref.phase_start, "meta": np.array(json.dumps(meta))}


def _fidelity_section(results: dict, *, gated: bool) -> dict:
    """``simulate.json`` ``fidelity``: the flexible-ankle run's verdict (the default replay), ``run`` naming it
    (None without a flexible run: nothing gates) and ``gated``; the rigid run's verdict stays in its run."""
    if "flexible" not in results:
        return {"run": None, "pass": None, "failing": [], "gated": False,
                "note": "no flexible-ankle replay: the verdict that gates was not computed"}
    return {"run": "flexible", "gated": bool(gated), **results["flexible"]["fidelity"]}


def _summary(m: dict) -> dict:
    """The manifest's short version of one run's metrics."""
    ev = m["events"]
    return {"fell": m["fell"], "fall_time_s": m["fall_time_s"], "seated": m["seated"],
            "ended_in_planned_contacts": m["ended_in_planned_contacts"],
            "final_contacts_released": [r["surface"] for r in m["final_contacts"]["released"]],
            "real_time_factor": m["real_time_factor"],
            "joint_rms_rad": m["tracking"]["joint_rms_rad"],
            "fz_rms_error_N": {s: f["fz_rms_error_N"] for s, f in m["contact_forces"].items()},
            "events_missing": len(ev["missing"]), "events_extra": len(ev["extra"]),
            "hops": sum(h["hops"] for h in ev["hops"]),
            "released_while_planned": [r["surface"] for r in ev["released_while_planned"]]}
