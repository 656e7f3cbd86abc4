"""Import stage: contact sequence -> stance postures -> phase durations -> initial B-spline trajectory.

1. the scenario's contact sequence (native YAML, or a momentumopt contact plan it points to);
2. one quasi-static posture per phase boundary (:mod:`pipeline.stance`: contacts on target, static balance
   with the optimizer's force distribution inside tightened friction cones, joint limits, collision margin);
3. initial phase durations by TOPP-RA between consecutive postures, times a safety factor (a duration given
   in the scenario wins; :mod:`pipeline.timing`);
4. control points of every DoF (base included) through the postures, at rest at each of them, holding each
   phase's contacts in between (:mod:`pipeline.guess`), and beta = 1 for every contact.

Artifacts in ``runs/<scenario>/import/``: ``plan.npz`` (the initial :class:`~pipeline.plan.Plan`),
``trajectory.npz`` (it, sampled at 1 kHz like the optimizer's, for ``mcsip simulate --plan-dir``),
``stances.npz`` (postures, durations), ``summary.json`` (per stance: ``contact_residual`` [m],
``friction_margin`` [N, >= 0 inside the cones], ``min_distance`` [m]), ``stances.png``.
"""

from __future__ import annotations

import time

import numpy as np

from pipeline.artifacts import atomic_write_json, atomic_write_npz

HELP = "contact sequence -> stance postures, phase durations, initial trajectory"
DEPENDS: tuple[str, ...] = ()


def add_arguments(parser) -> None:
    parser.add_argument("--safety-factor", type=float, default=2.0,
                        help="initial durations = TOPP-RA minimum time x this factor")
    parser.add_argument("--acceleration-limit", type=float, default=4.0,
                        help="joint acceleration limit for the initial timing [rad/s^2]")
    parser.add_argument("--base-speed", type=float, default=0.4, help="base translation speed limit [m/s]")
    parser.add_argument("--min-duration", type=float, default=0.5,
                        help="floor of the initial durations [s] (within the scenario's duration_bounds)")
    parser.add_argument("--no-plot", action="store_true", help="skip stances.png")


def velocity_and_acceleration_limits(robot, options) -> tuple[np.ndarray, np.ndarray]:
    """(nv,) limits for TOPP-RA in the ZYX-root coordinates: base [m/s, rad/s], joints [rad/s]."""
    vel = np.empty(robot.nv)
    acc = np.empty(robot.nv)
    vel[:3], vel[3:6] = options.base_speed, 2.0 * options.base_speed
    acc[:3], acc[3:6] = 0.25 * options.acceleration_limit, 0.5 * options.acceleration_limit
    vel[robot.v_index] = robot.velocity_limit
    acc[robot.v_index] = options.acceleration_limit
    return vel, acc


def run(ctx) -> dict:
    from pipeline.bspline import SplineLayout
    from pipeline.collision import CollisionModel
    from pipeline.guess import contact_consistent_ctrl
    from pipeline.plan import Plan
    from pipeline.robot import load_robot
    from pipeline.stance import solve_stances
    from pipeline.timing import initial_durations

    t0 = time.perf_counter()
    sc, opts = ctx.scenario, ctx.options
    robot = load_robot(sc.robot)
    collision = CollisionModel(robot, sc)
    print(f"[import] {sc.num_phases} phases, {sc.num_phases + 1} stances, {collision.names.__len__()} collision pairs")
    stances = solve_stances(robot, sc, collision, progress=lambda s: print(f"[import] {s.strip()}", flush=True))
    Q = np.array([s.q for s in stances])                                    # (K+1, nv)
    vel, acc = velocity_and_acceleration_limits(robot, opts)
    fixed = {p.index: p.duration for p in sc.phases if p.duration is not None}
    lo, hi = sc.duration_bounds
    timing = initial_durations(Q, vel, acc, safety_factor=opts.safety_factor, min_duration=max(lo, opts.min_duration),
                               fixed=fixed)
    durations = np.clip(timing.durations, lo, hi)
    layout = SplineLayout(durations, sc.sip.intervals_per_phase)
    ctrl, guess = contact_consistent_ctrl(robot, sc, layout, Q)
    print(f"[import] initial trajectory holds the contacts to {guess.max_residual_fitted:.1e} (plain interpolation: "
          f"{guess.max_residual_reference:.1e}) [m, rad]", flush=True)
    dof_names = tuple(robot.model.names[j] for j in range(1, robot.model.njoints))
    plan = Plan(scenario=sc.name, robot=sc.robot, durations=durations, intervals_per_phase=sc.sip.intervals_per_phase,
                ctrl=ctrl, dof_names=dof_names, beta=[np.ones((len(p.contacts), 2)) for p in sc.phases],
                meta={"stage": "import"})
    plan.save(ctx.out_dir / "plan.npz")
    from pipeline.plan import export_trajectory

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
                     "closest_pair": s.worst_pair, "ipopt_iterations": s.iterations} for s in stances],
        "durations_s": durations.tolist(),
        "duration_source": list(timing.source),
        "total_duration_s": float(durations.sum()),
        "margin_m": sc.collision.margin,
        "max_contact_residual": max(s.contact_residual for s in stances),
        "trajectory_contact_residual": guess.max_residual_fitted,
        "min_friction_margin": min(s.friction_margin for s in stances),
        "min_distance": min(s.min_distance for s in stances),
        "wall_time_s": round(wall, 3),
    }
    atomic_write_json(ctx.out_dir / "summary.json", summary)
    if not opts.no_plot:
        from pipeline.render import plot_stances

        plot_stances(robot, sc, Q, ctx.out_dir / "stances.png")
    print(f"[import] durations {np.array2string(durations, precision=2)} s (total {durations.sum():.2f} s)")
    print(f"[import] max contact residual {summary['max_contact_residual']:.1e} m, min friction margin "
          f"{summary['min_friction_margin']:.1f} N, min distance {summary['min_distance']:.4f} m "
          f"(margin {sc.collision.margin} m); wall time {wall:.1f} s")
    return {k: summary[k] for k in ("n_stances", "total_duration_s", "max_contact_residual", "min_friction_margin",
                                    "min_distance", "wall_time_s")}
