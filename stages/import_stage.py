"""Import stage: contact sequence -> stance postures -> phase durations -> initial B-spline trajectory.

1. the scenario's contact sequence (native YAML, or a momentumopt contact plan it points to);
2. one quasi-static posture per phase boundary (:mod:`pipeline.initial.stance`: contacts on target, static balance
   with the optimizer's force distribution inside tightened friction cones, joint limits, collision margin), and,
   with a continuous load transfer, whether each touchdown is reachable quasi-statically (a warning if not:
   :func:`pipeline.initial.stance.unloaded_touchdown`);
3. initial phase durations by TOPP-RA between consecutive postures, times a safety factor (a duration given
   in the scenario wins; :mod:`pipeline.trajectory.timing`);
4. control points of every DoF (base included) through the postures, at rest at each of them, holding each
   phase's contacts in between (:mod:`pipeline.initial.guess`), and beta = 1 for every contact.

Artifacts in ``runs/<scenario>/import/``: ``plan.npz`` (the initial :class:`~pipeline.trajectory.plan.Plan`),
``trajectory.npz`` (it, sampled at 1 kHz like the optimizer's, for ``mcsip simulate --plan-dir``),
``stances.npz`` (postures, durations), ``summary.json`` (per stance: ``contact_residual`` [m],
``friction_margin`` [N, >= 0 inside the cones], ``min_distance`` [m], ``unloaded_touchdown``: null where no
contact is created, "" where the touchdown is balanced on the held contacts, else why not;
``touchdowns_not_quasi_static``: those boundaries), ``stances.png``.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from pipeline.artifacts import atomic_write_json, atomic_write_npz
from stages.common import bounded, positive_float

if TYPE_CHECKING:
    from pipeline.runner import StageContext

HELP = "contact sequence -> stance postures, phase durations, initial trajectory"
DEPENDS: tuple[str, ...] = ()


def add_arguments(parser) -> None:
    parser.add_argument("--safety-factor", type=bounded(float, minimum=1.0), default=2.0,
                        help="initial durations = TOPP-RA minimum time x this factor (>= 1: below it the timing "
                             "breaks the limits it was computed for)")
    parser.add_argument("--acceleration-limit", type=positive_float("rad/s^2"), default=4.0,
                        help="joint acceleration limit for the initial timing [rad/s^2]")
    parser.add_argument("--base-speed", type=positive_float("m/s"), default=0.4,
                        help="base translation speed limit [m/s]")
    parser.add_argument("--min-duration", type=positive_float("s"), default=0.5,
                        help="floor of the initial durations [s] (within the scenario's duration_bounds)")
    parser.add_argument("--no-plot", action="store_true", help="skip stances.png")


def run(ctx: StageContext) -> dict:
    from pipeline.collision.distance import CollisionModel
    from pipeline.initial.guess import GuessSettings, initial_plan
    from pipeline.scenario.problem_size import check_problem_size
    from pipeline.model.robot import load_robot

    t0 = time.perf_counter()
    sc, opts = ctx.scenario, ctx.options
    check_problem_size(sc)                      # before any allocation: the plan, then the optimizer, must fit
    robot = load_robot(sc.robot)
    print(f"[import] {sc.num_phases} phases, {sc.num_phases + 1} stances, "
          f"{len(CollisionModel(robot, sc).names)} collision pairs")
    settings = GuessSettings(safety_factor=opts.safety_factor, acceleration_limit=opts.acceleration_limit,
                             base_speed=opts.base_speed, min_duration=opts.min_duration)
    guess = initial_plan(robot, sc, settings, progress=lambda s: print(f"[import] {s.strip()}", flush=True))
    plan, stances, timing = guess.plan, guess.stances, guess.timing
    Q = np.array([s.q for s in stances])                                    # (K+1, nv)
    durations = plan.durations
    print(f"[import] initial trajectory holds the contacts to {guess.report.max_residual_fitted:.1e} (plain "
          f"interpolation: {guess.report.max_residual_reference:.1e}) [m, rad]", flush=True)
    plan.save(ctx.out_dir / "plan.npz")
    from pipeline.trajectory.plan import export_trajectory

    atomic_write_npz(ctx.out_dir / "trajectory.npz", **export_trajectory(plan, sc, robot, rate=1000.0))
    Q_ff = np.array([robot.to_freeflyer(q) for q in Q])
    atomic_write_npz(ctx.out_dir / "stances.npz", postures=Q, postures_freeflyer=Q_ff, durations=durations,
                     topp_min=timing.topp_min, duration_source=np.array(timing.source))
    wall = time.perf_counter() - t0
    summary = {
        "scenario": sc.name,
        "n_stances": len(stances),
        "stances": [{"boundary": s.boundary, "contacts": list(s.kinematic_contacts),
                     "weight_on": list(s.balance_contacts), "contact_residual": s.contact_residual,
                     "friction_margin": s.friction_margin, "min_distance": s.min_distance,
                     "closest_pair": s.worst_pair, "ipopt_iterations": s.iterations,
                     "unloaded_touchdown": s.unloaded} for s in stances],
        "touchdowns_not_quasi_static": [s.boundary for s in stances if s.unloaded],
        "durations_s": durations.tolist(),
        "duration_source": list(timing.source),
        "total_duration_s": float(durations.sum()),
        "margin_m": sc.collision.margin,
        "max_contact_residual": max(s.contact_residual for s in stances),
        "trajectory_contact_residual": guess.report.max_residual_fitted,
        "min_friction_margin": min(s.friction_margin for s in stances),
        "min_distance": min(s.min_distance for s in stances),
        "wall_time_s": round(wall, 3),
    }
    atomic_write_json(ctx.out_dir / "summary.json", summary)
    if not opts.no_plot:
        from pipeline.report.render import plot_stances

        plot_stances(robot, sc, Q, ctx.out_dir / "stances.png")
    print(f"[import] durations {np.array2string(durations, precision=2)} s (total {durations.sum():.2f} s)")
    print(f"[import] max contact residual {summary['max_contact_residual']:.1e} m, min friction margin "
          f"{summary['min_friction_margin']:.1f} N, min distance {summary['min_distance']:.4f} m "
          f"(margin {sc.collision.margin} m); wall time {wall:.1f} s")
    return {k: summary[k] for k in ("n_stances", "total_duration_s", "max_contact_residual", "min_friction_margin",
                                    "min_distance", "wall_time_s")}
