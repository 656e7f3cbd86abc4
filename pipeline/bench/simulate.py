"""Speed of the simulation stage (real-time factor of the PD-tracking rollout), and the plans it runs.

Until the optimizer writes plans, the simulation is checked on plans built here (the tests use them too):

- :func:`standing_plan`: the scenario's initial posture held, on its first stance;
- :func:`sway_plan`: both feet planted, the CoM to the left foot and back;
- :func:`weight_shift_plan`: the ``shift_weight`` motion, quasi-static: the CoM moves over the left foot, the
  right foot lifts and is put back, the CoM comes back;
- :func:`reach_plan`: ``sit_on_chair``'s first two phases: the left wrist is put on the table and stays.

Joint angles come from a Pinocchio IK at 100 Hz (sole frames, CoM, waist height and orientation; the wrist
position), B-spline control points are least-squares fitted to them, at rest at both ends.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

#: Joints of the arm that :func:`reach_plan`'s IK moves, from the shoulder: the shoulder's three and the elbow.
REACH_ARM_JOINTS = 4


def first_stance(scenario, duration: float):
    """``scenario`` reduced to one phase of ``duration`` [s] holding the contacts of its first phase."""
    from pipeline.scenario.schema import Phase

    phase = Phase(index=0, contacts=scenario.phases[0].contacts, duration=duration)
    return dataclasses.replace(scenario, phases=(phase,))


def initial_configuration(robot, scenario) -> np.ndarray:
    """The scenario's initial posture (half-sitting plus its overrides), soles on the floor (z = 0)."""
    import pinocchio as pin

    q = robot.configuration(scenario.initial_posture)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    q[2] = -robot.data.oMf[robot.frame_id(robot.spec.feet[0].sole)].translation[2]
    return q


def standing_plan(robot, scenario, *, duration: float = 1.5):
    """A plan holding the scenario's initial posture for ``duration`` [s] on ``first_stance(scenario, duration)``.

    Returns ``(plan, scenario)`` (the one-phase scenario the plan belongs to)."""
    from pipeline.trajectory.bspline import SplineLayout, hold_constant
    from pipeline.trajectory.plan import Plan

    sc = first_stance(scenario, duration)
    layout = SplineLayout([duration], 3)
    return Plan(scenario=scenario.name, robot=robot.spec.name, durations=np.array([duration]), intervals_per_phase=3,
                ctrl=hold_constant(layout, initial_configuration(robot, scenario)), dof_names=_dof_names(robot),
                beta=[np.ones((len(sc.phases[0].contacts), 2))], meta={"stage": "bench.simulate"}), sc


def _dof_names(robot) -> tuple[str, ...]:
    return tuple(robot.model.names[j] for j in range(1, robot.model.njoints))


def _min_jerk(s):
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s ** 2)


def _solve_ik(robot, q, soles, com_xy, base_z, free, *, iters: int = 30, tol: float = 1e-11):
    """Newton iterations on the DoFs ``free`` (v indices of the ZYX model): sole frames on their SE3 targets,
    CoM xy, waist height, waist yaw = pitch = roll = 0. Returns q (nq,)."""
    import pinocchio as pin

    model, data = robot.model, robot.data
    q = q.copy()
    for _ in range(iters):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        errs, jacs = [], []
        for fid, target in soles:
            iMd = data.oMf[fid].actInv(target)
            errs.append(pin.log6(iMd).vector)
            J = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
            jacs.append(-pin.Jlog6(iMd.inverse()) @ J)
        Jc = pin.jacobianCenterOfMass(model, data, q)
        errs.append(data.com[0][:2] - com_xy)
        jacs.append(Jc[:2])
        errs.append(np.array([q[2] - base_z, q[3], q[4], q[5]]))
        jacs.append(np.eye(model.nv)[2:6])
        e, J = np.concatenate(errs), np.vstack(jacs)
        if e @ e < tol:
            break
        dq = np.linalg.lstsq(J[:, free], -e, rcond=None)[0]
        q[free] += dq
    return q


def _ik_plan(robot, scenario, durations, com_offset, swing_lift, *, stance: str, intervals: int, rate: float,
             beta, meta):
    """Plan of a scenario whose first phase holds both feet, the one of sole ``stance`` throughout: IK at ``rate``
    [Hz] for the CoM xy = the initial posture's + ``com_offset(t)`` [m] (2,), the other foot's first contact
    target raised by ``swing_lift(t)`` [m], the initial waist height and orientation; control points
    least-squares fitted on ``intervals`` intervals per phase, at rest at both ends."""
    import pinocchio as pin

    swing = next(f.sole for f in robot.spec.feet if f.sole != stance)
    first = [scenario.contacts[c] for c in scenario.phases[0].contacts]
    held = next(c for c in first if c.surface == stance)
    lifted = next(c for c in first if c.surface == swing)
    q0 = initial_configuration(robot, scenario)
    pin.centerOfMass(robot.model, robot.data, q0)
    com0 = robot.data.com[0][:2].copy()
    T = float(np.sum(durations))
    t = np.arange(0.0, T + 0.5 / rate, 1.0 / rate)
    legs = [robot.v_index[robot.joint_index(n)] for n in robot.spec.leg_joints]
    free = np.r_[0:6, legs]
    f_held, f_lifted = robot.frame_id(held.surface), robot.frame_id(lifted.surface)
    M_held = pin.SE3(held.target.rotation(), held.target.translation())
    Q = np.empty((t.size, robot.nv))                                         # (n, nv)
    q = q0.copy()
    for i, ti in enumerate(t):
        M_lifted = pin.SE3(lifted.target.rotation(), lifted.target.translation() + [0.0, 0.0, swing_lift(ti)])
        q = _solve_ik(robot, q, [(f_held, M_held), (f_lifted, M_lifted)], com0 + com_offset(ti), q0[2], free)
        Q[i] = q
    return _fit_plan(robot, scenario, durations, t, Q, intervals=intervals, beta=beta, meta=meta)


def _fit_plan(robot, scenario, durations, t, Q, *, intervals: int, beta, meta):
    """The Plan whose spline (``intervals`` per phase, at rest at both ends) fits the samples Q (n, nv) at t.

    ``beta``: per phase (nc_k, 2), the paper's beta (W^-1 ~ 1 / beta). For a scenario with continuous load transfer
    (:func:`pipeline.trajectory.plan.plan_share` "gamma") they become the weights gamma = 1 / beta, with gamma = 0 where
    a contact is created or released (:func:`pipeline.trajectory.plan.initial_shares`), so the plan's forces are
    continuous."""
    from pipeline.trajectory.bspline import SplineLayout
    from pipeline.trajectory.plan import Plan, initial_shares, plan_share

    if plan_share(scenario) == "gamma":
        beta = [np.where(z == 0.0, 0.0, 1.0 / np.asarray(b, dtype=float)) for b, z in zip(beta, initial_shares(scenario))]

    layout = SplineLayout(np.array(durations, dtype=float), intervals)
    B = layout.evaluate(np.eye(layout.n_ctrl), np.minimum(t, layout.total_time), order=0)[0]   # (n, n_ctrl)
    # at rest at both ends: the first three and the last three control points are equal
    E = np.zeros((layout.n_ctrl, layout.n_ctrl - 4))                                            # ctrl = E x
    E[:3, 0] = E[-3:, -1] = 1.0
    E[3:-3, 1:-1] = np.eye(layout.n_ctrl - 6)
    ctrl = E @ np.linalg.lstsq(B @ E, Q, rcond=None)[0]                                         # (n_ctrl, nv)
    return Plan(scenario=scenario.name, robot=robot.spec.name, durations=np.array(durations, dtype=float),
                intervals_per_phase=intervals, ctrl=ctrl, dof_names=_dof_names(robot), beta=beta,
                meta=dict(meta, stage="bench.simulate", fit_max_rad=float(np.abs(B @ ctrl - Q).max())))


def sway_plan(robot, scenario, *, amplitude: float = 0.03, duration: float = 3.0, intervals: int = 6,
              rate: float = 100.0):
    """Both feet planted, the CoM moves ``amplitude`` [m] toward the left foot and back (min-jerk there and
    back) in ``duration`` [s]. Returns ``(plan, first_stance(scenario, duration))``."""
    sc = first_stance(scenario, duration)

    def com(t):
        return np.array([0.0, amplitude * (_min_jerk(2 * t / duration) - _min_jerk(2 * t / duration - 1))])

    plan = _ik_plan(robot, sc, [duration], com, lambda t: 0.0, stance=robot.spec.foot("l").sole,
                    intervals=intervals, rate=rate, beta=[np.ones((len(sc.phases[0].contacts), 2))],
                    meta={"motion": "sway"})
    return plan, sc


def weight_shift_plan(robot, scenario, *, durations=(2.0, 1.2, 2.0), shift: float | None = None,
                      lift: float = 0.03, intervals: int = 8, unload_beta: float = 20.0, rate: float = 100.0):
    """A quasi-static plan of ``shift_weight`` (3 phases: both feet, the left foot only, both feet).

    Phase 0: the CoM moves ``shift`` [m] toward the left foot (min-jerk; default: over the left ankle, where
    the stance foot's ankle torque vanishes), the right foot's beta rises to ``unload_beta`` (it unloads);
    phase 1: the right sole rises ``lift`` [m] and comes back (a bump with zero velocity and acceleration at
    both ends); phase 2: the CoM comes back, the right foot reloads. Returns the Plan.
    """
    import pinocchio as pin

    names = [tuple(p.contacts) for p in scenario.phases]
    stance = scenario.contacts[names[1][0]].surface if len(names) == 3 and len(names[1]) == 1 else None
    if stance != robot.spec.foot("l").sole:
        raise ValueError(f"weight_shift_plan needs shift_weight's 3 phases (both feet, left, both), got {names}")
    if shift is None:
        q0 = robot.half_sitting()
        pin.framesForwardKinematics(robot.model, robot.data, q0)
        ankle = robot.data.oMf[robot.frame_id(robot.spec.foot(stance).ankle)].translation[1]
        shift = float(ankle - pin.centerOfMass(robot.model, robot.data, q0)[1])
    T0, T1, T2 = durations

    def com(t):
        return np.array([0.0, shift * (_min_jerk(t / T0) - _min_jerk((t - T0 - T1) / T2))])

    def lift_of(t):
        s = np.clip((t - T0) / T1, 0.0, 1.0)
        return lift * 64.0 * s ** 3 * (1.0 - s) ** 3

    b = unload_beta
    order = [[c == names[1][0] for c in p] for p in (names[0], names[2])]     # which row is the stance foot
    beta = [np.array([[1.0, 1.0] if st else [1.0, b] for st in order[0]]), np.ones((1, 2)),
            np.array([[1.0, 1.0] if st else [b, 1.0] for st in order[1]])]
    return _ik_plan(robot, scenario, durations, com, lift_of, stance=stance, intervals=intervals, rate=rate,
                    beta=beta, meta={"motion": "weight_shift", "shift_m": shift, "lift_m": lift})


def reach_plan(robot, scenario, *, durations=(2.5, 1.5), clearance: float = 0.06, intervals: int = 12,
               rate: float = 100.0):
    """``sit_on_chair``'s first two phases: in phase 0 the left wrist rises to ``clearance`` [m] above its
    contact target, moves over it, then down onto the table top (three min-jerk segments); it stays there in
    phase 1.

    Only the shoulder and elbow joints of the wrist's arm (its first :data:`REACH_ARM_JOINTS`) move (IK on the
    wrist pad centre); beta 1 for the feet, 5 for the wrist. Returns ``(plan, scenario reduced to its first two
    phases)``."""
    import pinocchio as pin

    sc = dataclasses.replace(scenario, phases=tuple(dataclasses.replace(p, duration=d)
                                                    for p, d in zip(scenario.phases[:2], durations)))
    created = [c for c in sc.phases[1].contacts if c not in sc.phases[0].contacts]
    surfaces = {s.name: s for s in robot.spec.surfaces}
    wrist = surfaces.get(sc.contacts[created[0]].surface) if len(created) == 1 else None
    arm = ([j for j in robot.spec.joints_to(wrist.link) if j.chain == "arm"]
           if wrist is not None and wrist.kind == "point" else [])
    if not arm:
        raise ValueError(f"reach_plan needs a second phase adding a wrist contact (a point surface on an arm), "
                         f"got {sc.phases[1].contacts}")
    target = sc.contacts[created[0]].target.translation()
    q = initial_configuration(robot, sc)
    fid = robot.frame_id(wrist.name)
    free = np.array([robot.v_index[robot.joint_index(j.name)] for j in arm[:REACH_ARM_JOINTS]])
    pin.framesForwardKinematics(robot.model, robot.data, q)
    p0 = robot.data.oMf[fid].translation.copy()
    above = target + [0.0, 0.0, clearance]
    up = np.array([p0[0], p0[1], above[2]])          # rise first: the hands stay behind the table's edge
    T0 = durations[0]
    t = np.arange(0.0, sum(durations) + 0.5 / rate, 1.0 / rate)
    Q = np.empty((t.size, robot.nv))                                         # (n, nv)
    for i, ti in enumerate(t):
        s1, s2, s3 = (_min_jerk((ti - a * T0) / ((b - a) * T0)) for a, b in ((0.0, 0.35), (0.35, 0.75), (0.75, 1.0)))
        goal = p0 + (up - p0) * s1 + (above - up) * s2 + (target - above) * s3
        for _ in range(30):
            pin.computeJointJacobians(robot.model, robot.data, q)
            pin.updateFramePlacements(robot.model, robot.data)
            e = robot.data.oMf[fid].translation - goal
            if e @ e < 1e-14:
                break
            J = pin.getFrameJacobian(robot.model, robot.data, fid, pin.LOCAL_WORLD_ALIGNED)[:3, free]
            q[free] -= np.linalg.lstsq(J, e, rcond=None)[0]
        Q[i] = q
    beta = [np.ones((2, 2)), np.array([[5.0, 5.0] if c == created[0] else [1.0, 1.0] for c in sc.phases[1].contacts])]
    return _fit_plan(robot, sc, durations, t, Q, intervals=intervals, beta=beta, meta={"motion": "reach"}), sc


def write_trajectory(plan, scenario, robot, path: Path) -> Path:
    """Export ``plan`` at 1 kHz to ``path`` (the optimizer's ``trajectory.npz`` format)."""
    from pipeline.artifacts import atomic_write_npz
    from pipeline.trajectory.plan import export_trajectory

    return atomic_write_npz(Path(path), **export_trajectory(plan, scenario, robot))


def bench_simulate() -> dict:
    """Real-time factor of :func:`pipeline.simulation.simulate` (recorded time / wall time of the whole call:
    initial state, 0.5 s pre-settling, rollout with recording, assembly), and one bare ``mj_step`` [us], on
    built plans with both ankle models:

    - ``sway``: ``shift_weight``'s floor, the CoM 3 cm toward the left foot and back in 3 s (double support);
    - ``step``: the quasi-static ``shift_weight`` motion (5.2 s, the right foot lifted and put back; with the
      flexible ankles the robot falls and the rollout stops 0.5 s later, see the simulate stage's report);
    - ``chair``: half-sitting held for 3 s in the ``sit_on_chair`` scene (table and chair, 13 bodies).
    """
    import tempfile

    import mujoco

    from pipeline.sim.mjscene import build_scene
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sim.simulation import load_reference, simulate

    robot = load_robot("hrp2")
    shift = load_scenario("shift_weight")
    cases = {"sway": sway_plan(robot, shift), "step": (weight_shift_plan(robot, shift), shift),
             "chair": standing_plan(robot, load_scenario("sit_on_chair"), duration=3.0)}
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for case, (plan, sc) in cases.items():
            path = write_trajectory(plan, sc, robot, Path(tmp) / f"{case}.npz")
            for rigid in (False, True):
                model, index = build_scene(sc, rigid_ankles=rigid)
                ref = load_reference(path, robot.spec, dt=model.opt.timestep)
                if not out:
                    simulate(model, index, ref)                # warm-up (first calls, caches)
                t0 = time.perf_counter()
                rec = simulate(model, index, ref)              # initial state, pre-settling, rollout, assembly
                wall = time.perf_counter() - t0
                name = f"{case}_{'rigid' if rigid else 'flexible'}"
                out[f"{name}_simulated_s"] = round(float(rec.t[-1]), 3)
                out[f"{name}_rtf"] = round(float(rec.t[-1]) / wall, 1)
                d = mujoco.MjData(model)
                d.qpos[:] = rec.qpos[0]
                d.ctrl[:] = rec.qpos[0][index.joint_qpos]
                t0 = time.perf_counter()
                for _ in range(1000):
                    mujoco.mj_step(model, d)
                out[f"{name}_mj_step_us"] = round(1e3 * (time.perf_counter() - t0), 1)
    rtf = [v for k, v in out.items() if k.endswith("_rtf")]
    out["min_rtf"] = min(rtf)
    out["target_rtf"] = 10.0
    return out
