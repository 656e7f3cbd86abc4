"""Replay a plan in MuJoCo, once per ankle model, and judge each replay: the simulate stage's one library call.

:func:`replay_plan` builds the scene of each run (``"flexible"``: the ankle bushes of FACTS.md, as on the robot;
``"rigid"``: welded), checks that every planned contact's pad can reach its environment body
(:func:`pipeline.sim.simulation.plan_contact_gaps`, a property of the plan: computed once), simulates the reference
under the replay controller (:func:`pipeline.sim.simulation.simulate`), and evaluates it
(:func:`pipeline.sim.simulation.evaluate`) with its fidelity verdict (:func:`pipeline.sim.fidelity.fidelity_verdict`).
What it prints goes through ``echo``; what it writes goes through ``save`` (the stage owns the artifacts).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from pipeline import GRAVITY
from pipeline.errors import SimulationError


@dataclass
class ReplayRun:
    """One replay: its MuJoCo ``model``, the ``recording`` (:class:`pipeline.sim.simulation.Recording`) and its
    ``metrics`` (:func:`pipeline.sim.simulation.evaluate`'s, with ``fidelity`` added)."""

    model: object
    recording: object
    metrics: dict


@dataclass
class Replay:
    """The replays of one plan, by ankle model, in the order run; ``placement`` the planned contacts' reach
    (:func:`pipeline.sim.simulation.plan_contact_gaps`); ``total_mass`` [kg] the simulated robot's."""

    runs: dict
    placement: dict
    total_mass: float


def run_lines(ankles: str, m: dict) -> list[str]:
    """A replay's results in three lines: balance, final contacts, tracking; contact events and force errors; the
    fidelity verdict."""
    from pipeline.sim.fidelity import failure_summary
    from pipeline.sim.simulation import final_summary

    balance = f"FELL at {m['fall_time_s']:.2f} s" if m["fell"] else "stayed up"
    seated = {True: ", seated", False: ", NOT seated", None: ""}[m["seated"]]
    hops = sum(h["hops"] for h in m["events"]["hops"])
    released = ", ".join(f"{r['surface']} {r['t_release']:.2f} s" for r in m["events"]["released_while_planned"])
    forces = ", ".join(f"{k} {f['fz_rms_error_N']:.0f} N" for k, f in m["contact_forces"].items())
    fid = m["fidelity"]
    return [f"{ankles}: {balance}{seated}, final contacts held {final_summary(m)}, {m['real_time_factor']:.0f}x real "
            f"time, joint RMS error {1e3 * m['tracking']['joint_rms_rad']:.1f} mrad",
            f"{ankles}: hops at contact creation {hops}; released while planned: {released or 'none'}; vertical force "
            f"RMS error: {forces}",
            f"{ankles}: fidelity {'PASS' if fid['pass'] else 'FAIL'}"
            + ("" if fid["pass"] else f": {failure_summary(fid)}")]


def replay_plan(scenario, spec, ref, *, runs, controller: str, controller_name: str, feedforward: bool, gains,
                bounds, contact, timestep: float, hold: float, save: Callable[[str, object], Path],
                echo: Callable[[str], None] = print) -> Replay:
    """Replay ``ref`` (:class:`pipeline.sim.simulation.Reference`, the plan on the simulation grid, ``hold`` [s]
    held at its end) of ``scenario`` on robot ``spec`` once per entry of ``runs`` ("flexible", "rigid"), under
    ``controller`` (:data:`pipeline.sim.admittance.CONTROLLERS`, named ``controller_name`` in the verdicts;
    ``gains`` its admittance gains or None), with the planned torques as feed-forward if ``feedforward``, MuJoCo
    contact settings ``contact`` and step ``timestep`` [s], evaluation ``bounds``. ``save(ankles, recording)``
    writes a recording (also a diverged run's, before the :class:`~pipeline.errors.SimulationError` naming it)
    and returns its path."""
    from pipeline.sim.fidelity import fidelity_verdict
    from pipeline.sim.mjscene import build_scene
    from pipeline.sim.simulation import SimulationDiverged, evaluate, plan_contact_gaps, simulate

    torque_limit = np.array([spec.joint(j).torque for j in spec.joint_names])
    out: dict[str, ReplayRun] = {}
    placement, total_mass = None, float("nan")
    for ankles in runs:
        model, index = build_scene(scenario, rigid_ankles=ankles == "rigid", contact=contact, timestep=timestep)
        total_mass = float(model.body_subtreemass[model.body(spec.root_link).id])   # the robot only
        if placement is None:    # a property of the plan: the same in both scenes (bushes undeflected)
            placement = plan_contact_gaps(model, index, ref, bounds=bounds)
            for st in placement["unreachable"]:
                echo(f"WARNING plan: {st['surface']} planned in contact {st['t_start']:.2f}-{st['t_end']:.2f} s, but "
                     f"its pad is {st['max_gap_mm'] / 1e3:.3f} m from the nearest environment body ({st['nearest']}) "
                     f"at {st['t_worst']:.2f} s: the simulated robot cannot lean on it")
        echo(f"{ankles} ankles, {controller_name}: {ref.t[-1]:.2f} s ({ref.duration:.2f} s plan + {hold:g} s hold)")

        def progress(t, T, wall, _a=ankles):
            echo(f"  {_a}: {t:.1f} / {T:.1f} s ({t / max(wall, 1e-9):.0f}x real time)")

        try:
            rec = simulate(model, index, ref, feedforward=feedforward, bounds=bounds, progress=progress,
                           controller=controller, scenario=scenario, gains=gains)
        except SimulationDiverged as exc:
            kept = save(ankles, exc.recording)
            raise SimulationError(f"{ankles} ankles: {exc}; recording in {kept}") from None
        save(ankles, rec)
        m = evaluate(ref, rec, total_mass=total_mass, torque_limit=torque_limit, bounds=bounds)
        m["fidelity"] = fidelity_verdict(ref, rec, scenario, spec, weight=total_mass * GRAVITY,
                                         controller=controller_name)
        out[ankles] = ReplayRun(model, rec, m)
        for line in run_lines(ankles, m):
            echo(f"  {line}")
    return Replay(out, placement, total_mass)
