"""The initial trajectory: stance postures joined by motions that hold each phase's contacts.

Joining the boundary postures by a smooth joint-space interpolation
(:func:`pipeline.trajectory.bspline.interpolate_waypoints`) breaks every contact in between (a wrist leaves the table
mid-phase), and IPOPT starts far from feasible, in its restoration phase (docs/decisions.md). Here, per phase:

1. the reference is the interpolation through the postures, at rest at every boundary (a quasi-static guess:
   each posture is statically balanced, so stopping there is consistent, and a contact created or released at a
   boundary then starts or ends at zero velocity, which a C2 spline can reproduce); this needs at least 4
   intervals per phase (3 control points per phase and DoF stay free), with fewer only the ends are at rest;
2. samples of the reference inside the phase are projected onto the phase's contacts (:func:`project`: damped
   Gauss-Newton on the contact residuals, minimum-norm correction so the posture stays near the reference);
3. the control points are refitted to the projected samples, still through the postures and at rest there
   (:func:`pipeline.trajectory.bspline.interpolate_waypoints` with ``data``).

A contact is held at the pose of its surface frame in the first stance that has it: its fixed components are on
target there, and its ``constant`` components (a wrist anywhere on the table) take the value that stance chose,
as the optimizer's constant-velocity residuals then keep it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin

from pipeline.trajectory.bspline import SplineLayout, interpolate_waypoints
from pipeline.model.contact import PhaseContacts
from pipeline.model.dynamics import DynamicsKernel
from pipeline.trajectory.plan import Plan, initial_shares
from pipeline.initial.stance import held_contact

if TYPE_CHECKING:
    from pipeline.scenario.schema import Scenario
    from pipeline.model.robot import RobotModel


class GuessReport(NamedTuple):
    """How well the initial trajectory holds its contacts."""

    max_residual_reference: float     # [m or rad] max contact residual of the plain interpolation at the samples
    max_residual_projected: float     # ... of the projected samples (the IK's own accuracy)
    max_residual_fitted: float        # ... of the refitted spline, at samples between the projected ones


def held_contacts(robot, scenario, postures: np.ndarray) -> list[PhaseContacts]:
    """Per phase, its contacts as fully fixed residuals at the pose they have in the first stance holding them.

    ``postures``: (K+1, nv) boundary postures (ZYX root). Only the components the scenario constrains (fixed or
    constant) are held; the free ones (a wrist pad's orientation on the table) are left free.
    """
    decided: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    K = scenario.num_phases
    for b in range(K + 1):
        names = [c for k in (b - 1, b) if 0 <= k < K for c in scenario.phases[k].contacts]
        pin.framesForwardKinematics(robot.model, robot.data, postures[b])
        for c in names:
            if c not in decided:
                oMf = robot.data.oMf[robot.frame_id(scenario.contacts[c].surface)]
                decided[c] = (oMf.translation.copy(), oMf.rotation.copy())
    return [PhaseContacts(tuple(held_contact(robot, scenario.contacts[c], decided) for c in phase.contacts))
            for phase in scenario.phases]


def project(kernel: DynamicsKernel, q_ref: np.ndarray, free: np.ndarray, lower: np.ndarray, upper: np.ndarray, *,
            iterations: int = 30, tol: float = 1e-10, damping: float = 1e-8) -> tuple[np.ndarray, np.ndarray]:
    """Project postures onto the contacts of ``kernel`` (all residuals fixed, see :func:`held_contacts`).

    q_ref (n, nv); free (nv,) bool: the coordinates that may move; lower, upper (nv,) bounds (clipped to).
    Each Gauss-Newton step is the minimum-norm correction dq = -J^T (J J^T + damping I)^-1 r. Returns the
    projected postures (n, nv) and the max |residual| per sample (n,) [m or rad].
    """
    q = np.array(q_ref, dtype=float)
    zeros = np.zeros_like(q)
    ones = np.ones((q.shape[0], kernel.nc))
    for _ in range(iterations):
        ev = kernel.evaluate(q, zeros, zeros, ones)
        r, J = ev.contact.value, ev.contact.dq[:, :, free]           # (n, nr), (n, nr, nf)
        err = np.max(np.abs(r), axis=1)
        todo = err > tol
        if not np.any(todo):
            break
        Jt = J[todo]
        A = Jt @ Jt.transpose(0, 2, 1) + damping * np.eye(r.shape[1])
        y = np.linalg.solve(A, r[todo][..., None])
        step = (Jt.transpose(0, 2, 1) @ y)[..., 0]
        qf = q[todo]
        qf[:, free] -= step
        q[todo] = np.clip(qf, lower, upper)
    ev = kernel.evaluate(q, zeros, zeros, ones)
    return q, np.max(np.abs(ev.contact.value), axis=1)


def contact_consistent_ctrl(robot, scenario, layout: SplineLayout, postures: np.ndarray, *,
                            samples_per_interval: int = 3,
                            bumps: np.ndarray | None = None) -> tuple[np.ndarray, GuessReport]:
    """Control points (n_ctrl, nv) through ``postures`` (K+1, nv) at rest at every boundary, holding each phase's
    contacts (see the module docstring), and the :class:`GuessReport` of the result.

    ``bumps`` (K, nv), optional: the reference of phase k is offset by ``bumps[k] sin^2(pi s)`` before the
    projection, s = (t - t_k) / T_k in [0, 1] (zero value and velocity at both boundaries, so the postures and the
    rest conditions stay); units of the coordinates [m, rad]. :func:`perturbed_start` uses it."""
    K, m = scenario.num_phases, layout.intervals_per_phase
    rest = m >= 4
    ctrl_ref = interpolate_waypoints(layout, postures, rest_at_waypoints=rest)
    kernels = [DynamicsKernel(robot, pc) for pc in held_contacts(robot, scenario, postures)]
    free = np.ones(robot.nv, dtype=bool)
    free[[robot.v_index[robot.joint_index(j)] for j in scenario.constant_joints]] = False
    lower, upper = np.full(robot.nv, -np.inf), np.full(robot.nv, np.inf)
    lower[robot.v_index], upper[robot.v_index] = scenario.joint_limits(robot)   # tightened by joint_bounds

    def samples(offset):
        tau = (np.arange(samples_per_interval) + offset) / samples_per_interval
        t, ph = [], []
        for j in range(layout.n_intervals):
            tt = layout.interval_start[j] + tau * layout.interval_length[j]
            keep = tt > layout.interval_start[j] + 1e-9 if j % m == 0 else np.ones(tau.size, dtype=bool)
            t.append(tt[keep])
            ph.append(np.full(int(keep.sum()), j // m))
        return np.concatenate(t), np.concatenate(ph)

    def residuals(ctrl, t, ph):
        q = layout.evaluate(ctrl, t, order=0)[0]
        out = np.empty(t.size)
        zeros = np.zeros_like(q)
        for k in range(K):
            sel = ph == k
            ev = kernels[k].evaluate(q[sel], zeros[sel], zeros[sel], np.ones((int(sel.sum()), kernels[k].nc)))
            out[sel] = np.max(np.abs(ev.contact.value), axis=1)
        return out

    t, ph = samples(0.0)
    q_ref = layout.evaluate(ctrl_ref, t, order=0)[0]
    if bumps is not None:
        s = (t - layout.phase_start[ph]) / np.diff(layout.phase_start)[ph]
        q_ref = q_ref + np.sin(np.pi * s)[:, None] ** 2 * np.asarray(bumps, dtype=float)[ph] * free
    q_proj = np.empty_like(q_ref)
    res_proj = np.empty(t.size)
    for k in range(K):
        sel = ph == k
        q_proj[sel], res_proj[sel] = project(kernels[k], q_ref[sel], free, lower, upper)
    ctrl = interpolate_waypoints(layout, postures, rest_at_waypoints=rest, data=(t, q_proj))
    t_mid, ph_mid = samples(0.5)
    report = GuessReport(max_residual_reference=float(residuals(ctrl_ref, t, ph).max()),
                         max_residual_projected=float(res_proj.max()),
                         max_residual_fitted=float(residuals(ctrl, t_mid, ph_mid).max()))
    return ctrl, report


@dataclass(frozen=True)
class GuessSettings:
    """How the import stage times the motion (``mcsip import`` options of the same names)."""

    safety_factor: float = 2.0          # durations = TOPP-RA minimum time x this
    acceleration_limit: float = 4.0     # joint acceleration limit for the timing [rad/s^2]
    base_speed: float = 0.4             # base translation speed limit [m/s] (rotation: twice, in rad/s)
    min_duration: float = 0.5           # floor of the durations [s] (within the scenario's duration_bounds)


class InitialGuess(NamedTuple):
    plan: Plan
    stances: list                       # pipeline.initial.stance.Stance, one per boundary
    timing: object                      # pipeline.trajectory.timing.PhaseTiming
    report: GuessReport


def velocity_and_acceleration_limits(robot, settings: GuessSettings) -> tuple[np.ndarray, np.ndarray]:
    """(nv,) limits for TOPP-RA in the ZYX-root coordinates: base [m/s, rad/s], joints [rad/s]."""
    vel = np.empty(robot.nv)
    acc = np.empty(robot.nv)
    vel[:3], vel[3:6] = settings.base_speed, 2.0 * settings.base_speed
    acc[:3], acc[3:6] = 0.25 * settings.acceleration_limit, 0.5 * settings.acceleration_limit
    vel[robot.v_index] = robot.velocity_limit
    acc[robot.v_index] = settings.acceleration_limit
    return vel, acc


@dataclass(frozen=True)
class StartPerturbation:
    """A random start near the import plan (``mcsip bench solve --starts N``, :func:`perturbed_start`), after the
    random starts over which RAPTOR (Zhang & Vasudevan 2024) reports its solve times: the same stance postures,
    each phase duration scaled by U(``duration_scale``) (then clipped to the scenario's ``duration_bounds``), and
    each phase's reference offset by a smooth bump of N(0, sigma^2) amplitude per coordinate (sigma
    ``joint_sigma`` [rad] for the joints, ``base_sigma`` [m, rad] for the floating base) that vanishes with its
    velocity at the boundaries; then the import's own projection onto the contacts and refit
    (:func:`contact_consistent_ctrl`). ``seed`` seeds numpy's default generator. The projected samples hold the
    contacts exactly; the refitted spline between them less tightly than the import's (on shift_weight, 3
    intervals per phase: up to about 1 mm at these sigmas, the import's own 0.03 mm), which the SIP's first
    iterations absorb."""

    seed: int
    duration_scale: tuple[float, float] = (0.8, 1.25)
    joint_sigma: float = 0.01
    base_sigma: float = 0.005


def perturbed_start(robot, scenario, plan: Plan, perturbation: StartPerturbation) -> Plan:
    """``plan`` (the import stage's, whose boundary postures are the stance postures) perturbed as
    :class:`StartPerturbation` says: a new :class:`~pipeline.trajectory.plan.Plan` (``meta["start_seed"]``)."""
    rng = np.random.default_rng(perturbation.seed)
    sc = scenario
    K = sc.num_phases
    layout = SplineLayout(plan.durations, plan.intervals_per_phase)
    Q = layout.evaluate(plan.ctrl, layout.phase_start, order=0)[0]                  # (K+1, nv) stance postures
    lo, hi = sc.duration_bounds
    scale = rng.uniform(*perturbation.duration_scale, size=K)
    fixed = np.array([p.duration is not None for p in sc.phases])
    durations = np.where(fixed, plan.durations, np.clip(plan.durations * scale, lo, hi))
    sigma = np.full(robot.nv, perturbation.base_sigma)
    sigma[robot.v_index] = perturbation.joint_sigma
    bumps = rng.normal(size=(K, robot.nv)) * sigma
    new_layout = SplineLayout(durations, plan.intervals_per_phase)
    ctrl, _ = contact_consistent_ctrl(robot, sc, new_layout, Q, bumps=bumps)
    return Plan(scenario=plan.scenario, robot=plan.robot, durations=durations,
                intervals_per_phase=plan.intervals_per_phase, ctrl=ctrl, dof_names=plan.dof_names,
                beta=initial_shares(sc), meta=dict(plan.meta, start_seed=perturbation.seed))


def initial_plan(robot: RobotModel, scenario: Scenario, settings: GuessSettings | None = None, *,
                 progress=None) -> InitialGuess:
    """The import stage's plan: stance postures (:func:`pipeline.initial.stance.solve_stances`), TOPP-RA durations
    (:func:`pipeline.trajectory.timing.initial_durations`; a duration given in the scenario wins), contact-consistent
    control points (:func:`contact_consistent_ctrl`), beta = 1."""
    from pipeline.collision.distance import CollisionModel
    from pipeline.initial.stance import solve_stances
    from pipeline.trajectory.timing import initial_durations

    settings = settings or GuessSettings()
    sc = scenario
    kwargs = {} if progress is None else {"progress": progress}
    stances = solve_stances(robot, sc, CollisionModel(robot, sc), **kwargs)
    Q = np.array([s.q for s in stances])                                    # (K+1, nv)
    vel, acc = velocity_and_acceleration_limits(robot, settings)
    lo, hi = sc.duration_bounds
    timing = initial_durations(Q, vel, acc, safety_factor=settings.safety_factor,
                               min_duration=max(lo, settings.min_duration),
                               fixed={p.index: p.duration for p in sc.phases if p.duration is not None})
    durations = np.clip(timing.durations, lo, hi)
    layout = SplineLayout(durations, sc.sip.intervals_per_phase)
    ctrl, report = contact_consistent_ctrl(robot, sc, layout, Q)
    plan = Plan(scenario=sc.name, robot=sc.robot, durations=durations, intervals_per_phase=sc.sip.intervals_per_phase,
                ctrl=ctrl, dof_names=tuple(robot.model.names[j] for j in range(1, robot.model.njoints)),
                beta=initial_shares(sc), meta={"stage": "import"})
    return InitialGuess(plan, stances, timing, report)
