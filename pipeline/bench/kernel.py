"""Benchmark of the dynamics kernel: every constraint value and Jacobian of one sample and of one phase.

:func:`bench_kernel` returns a dict of figures (the CLI ``mcsip bench kernel`` prints it). Setup: HRP-2,
3 contacts (both soles fully fixed, the right wrist with z fixed and x, y constant: 9 contact points),
one phase of 6 intervals with ns = 6 Chebyshev nodes each (36 samples), all Jacobians down to the spline
control points, the beta coefficients and the durations.
"""

from __future__ import annotations

import resource

import numpy as np

from pipeline.bench.common import best_time
import pinocchio as pin

#: What the NLP needs at every evaluation: the constraints and the cost integrands (no force, no jerk rows).
NLP_FAMILIES = ("torque", "friction", "contact", "cost_torque", "cost_jerk")


def _best(fn, repeat: int, number: int) -> float:
    return best_time(fn, repeat, number)


def _page_faults(fn) -> int:
    """Minor page faults of one call of ``fn`` (fresh memory the allocator had given back to the OS)."""
    r0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    fn()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - r0


def _setup(seed: int = 0):
    from pipeline.trajectory.bspline import SplineLayout
    from pipeline.model.contact import ContactModel, PhaseContacts
    from pipeline.model.dynamics import DynamicsKernel
    from pipeline.model.robot import load_robot

    robot = load_robot("hrp2")
    rng = np.random.default_rng(seed)
    q = robot.half_sitting()
    pin.framesForwardKinematics(robot.model, robot.data, q)
    contacts = []
    right, left = (f.sole for f in robot.spec.feet)
    hand = next(s.name for s in robot.spec.surfaces if s.kind == "point")    # the first point surface
    for name, surface, fixed, constant in (("RF", right, None, ()), ("LF", left, None, ()),
                                           ("RH", hand, ("z",), ("x", "y"))):
        M = robot.data.oMf[robot.frame_id(surface)]
        kw = {} if fixed is None else {"fixed": fixed}
        contacts.append(ContactModel.create(robot, name, surface, target_position=M.translation,
                                            target_rotation=np.eye(3), constant=constant, **kw))
    kernel = DynamicsKernel(robot, PhaseContacts(contacts))
    layout = SplineLayout([1.0, 1.0, 1.0], 6)
    P = q[None] + 0.02 * rng.standard_normal((layout.n_ctrl, robot.nv))
    beta_coef = rng.uniform(0.5, 2.0, (3, 2))
    ns = 6
    tau = 0.5 - 0.5 * np.cos(np.pi * (np.arange(ns) + 0.5) / ns)   # Chebyshev nodes on [0, 1]
    return kernel, layout, P, beta_coef, tau


def bench_kernel(*, repeat: int = 15, seed: int = 0) -> dict:
    """Timings of the kernel [us] and where one phase's time goes.

    Per sample, whole phase in one batched call (``DynamicsKernel.evaluate_intervals``):
    ``us_per_sample`` (every family), ``us_per_sample_nlp`` (:data:`NLP_FAMILIES` only),
    ``us_per_sample_by_interval`` (6 calls of ns = 6 instead of one). Breakdown, per sample:
    ``us_rnea_derivatives`` (Pinocchio's ``computeRNEADerivatives`` alone), ``us_pinocchio_pass`` (the
    per-sample loop: RNEA derivatives and the copies/gathers of its outputs), ``us_numpy_sample_level``
    (forces, torques, friction, residuals and their q/v/a/beta Jacobians, batched), ``us_interval_chain``
    (spline evaluation and chain rule to the parameters, every family). ``us_single_sample``: one
    sample-level call with n = 1 (per-call numpy overhead dominates). ``page_faults_per_phase``: fresh
    pages touched by one phase call (costly on some VMs; see the report). Plus the problem sizes.
    """
    kernel, layout, P, bc, tau = _setup(seed)
    js = list(range(6, 12))                                          # phase 1
    n = len(js) * tau.size
    ev = kernel.evaluate_intervals(layout, P, bc, js, tau)
    t = np.concatenate([layout.interval_start[j] + tau * layout.interval_length[j] for j in js])   # [s]
    q, v, a = layout.evaluate(P, t, 2)
    beta = ev.beta

    t_phase = _best(lambda: kernel.evaluate_intervals(layout, P, bc, js, tau), repeat, 3)
    t_nlp = _best(lambda: kernel.evaluate_intervals(layout, P, bc, js, tau, families=NLP_FAMILIES), repeat, 3)
    t_by_int = _best(lambda: [kernel.evaluate_interval(layout, P, bc, j, tau) for j in js], repeat, 3)
    t_sample = _best(lambda: kernel.evaluate(q, v, a, beta), repeat, 3)
    t_single = _best(lambda: kernel.evaluate(q[0], v[0], a[0], beta[0]), repeat, 20)
    t_pin = _best(lambda: kernel._pinocchio(q, v, a), repeat, 3)
    model, data = kernel.model, kernel.data
    t_rnead = _best(lambda: pin.computeRNEADerivatives(model, data, q[0], v[0], a[0]), repeat, 200)
    faults = _page_faults(lambda: kernel.evaluate_intervals(layout, P, bc, js, tau))
    us = 1e6
    return {
        "us_per_sample": round(t_phase / n * us, 1),
        "us_per_sample_nlp": round(t_nlp / n * us, 1),
        "us_per_sample_by_interval": round(t_by_int / n * us, 1),
        "us_phase": round(t_phase * us, 1),
        "us_rnea_derivatives": round(t_rnead * us, 1),
        "us_pinocchio_pass": round(t_pin / n * us, 1),
        "us_numpy_sample_level": round((t_sample - t_pin) / n * us, 1),
        "us_interval_chain": round((t_phase - t_sample) / n * us, 1),
        "us_single_sample": round(t_single * us, 1),
        "page_faults_per_phase": faults,
        "samples_per_phase": n,
        "contacts": kernel.nc,
        "contact_points": kernel.n_points,
        "rows": {f: getattr(ev, f).value.shape[1] for f in ("torque", "force", "friction", "contact", "jerk")},
    }


if __name__ == "__main__":  # pragma: no cover
    for key, val in bench_kernel().items():
        print(f"{key:28s} {val:.1f}" if isinstance(val, float) else f"{key:28s} {val}")
