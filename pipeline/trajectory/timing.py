"""Initial phase durations by time-optimal path parameterization (TOPP-RA, the ``toppra`` package).

Each phase's motion is taken as the rest-to-rest joint-space path between its two stance postures; TOPP-RA
gives the shortest time that respects the velocity and acceleration limits of every DoF, and the initial
duration is that time times a safety factor (the optimizer then re-times the whole motion). A duration
fixed in the scenario wins.

TOPP-RA's reachability analysis is ill-conditioned on near-zero paths (postures a few mrad apart, e.g. a weight
shift with both hands on a table: "instance is not controllable"); there the per-DoF rest-to-rest bound
max_i max(2 sqrt(|dq_i| / a_i), |dq_i| / v_i) is used instead (source "bound"). Such phases then get the
minimum duration anyway.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pipeline.errors import InfeasibleError


class PhaseTiming(NamedTuple):
    """Initial durations and where they came from."""

    durations: np.ndarray      # (n_phases,) [s]
    topp_min: np.ndarray       # (n_phases,) time-optimal duration of each phase's path [s]
    source: tuple[str, ...]    # per phase: "toppra", "bound" (TOPP-RA failed, see module doc) or "scenario"


def topp_duration(q_start: np.ndarray, q_end: np.ndarray, velocity_limit: np.ndarray,
                  acceleration_limit: np.ndarray, *, gridpoints: int = 101) -> float:
    """Minimum time [s] of the rest-to-rest joint-space path from ``q_start`` to ``q_end`` (nv,) under
    symmetric velocity [unit/s] and acceleration [unit/s^2] limits (nv,)."""
    import logging

    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ta.setup_logging("ERROR")
    logging.getLogger("toppra").setLevel(logging.ERROR)
    q_start, q_end = np.asarray(q_start, float), np.asarray(q_end, float)
    if np.max(np.abs(q_end - q_start)) < 1e-9:
        return 0.0
    path = ta.SplineInterpolator([0.0, 1.0], np.vstack([q_start, q_end]), bc_type="clamped")
    vlim = np.column_stack([-velocity_limit, velocity_limit])
    alim = np.column_stack([-acceleration_limit, acceleration_limit])
    instance = algo.TOPPRA([constraint.JointVelocityConstraint(vlim), constraint.JointAccelerationConstraint(alim)],
                           path, parametrizer="ParametrizeConstAccel", gridpoints=np.linspace(0, 1, gridpoints))
    traj = instance.compute_trajectory(0.0, 0.0)
    if traj is None:
        raise InfeasibleError("TOPP-RA found no time parameterization between two stance postures")
    return float(traj.duration)


def rest_to_rest_bound(dq: np.ndarray, velocity_limit: np.ndarray, acceleration_limit: np.ndarray) -> float:
    """Lower bound [s] on the rest-to-rest time of a displacement dq (nv,) under per-DoF limits (bang-bang,
    or trapezoidal when the velocity limit is reached)."""
    d = np.abs(dq)
    t_acc = 2.0 * np.sqrt(d / acceleration_limit)
    t_vel = d / velocity_limit + velocity_limit / acceleration_limit
    reach = d > velocity_limit**2 / acceleration_limit
    return float(np.max(np.where(reach, t_vel, t_acc), initial=0.0))


def initial_durations(postures: np.ndarray, velocity_limit: np.ndarray, acceleration_limit: np.ndarray, *,
                      safety_factor: float = 2.0, min_duration: float = 0.3,
                      fixed: dict[int, float] | None = None) -> PhaseTiming:
    """Initial duration of every phase.

    postures: (n_phases+1, nv) stance postures at the phase boundaries; velocity_limit, acceleration_limit:
    (nv,); safety_factor multiplies the time-optimal durations; min_duration [s] is a floor; fixed maps
    phase index -> duration [s] given by the scenario (wins).
    """
    postures = np.asarray(postures, float)
    n = len(postures) - 1
    fixed = fixed or {}
    topp = np.zeros(n)
    source = []
    for k in range(n):
        if k in fixed:
            source.append("scenario")
            continue
        try:
            topp[k] = topp_duration(postures[k], postures[k + 1], velocity_limit, acceleration_limit)
            source.append("toppra")
        except InfeasibleError:
            topp[k] = rest_to_rest_bound(postures[k + 1] - postures[k], velocity_limit, acceleration_limit)
            source.append("bound")
    durations = np.maximum(safety_factor * topp, min_duration)
    for k, d in fixed.items():
        durations[k] = d
    return PhaseTiming(durations=durations, topp_min=topp, source=tuple(source))
