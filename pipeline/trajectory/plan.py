"""A planned motion, the contract between stages: B-spline control points, phase durations, force weights.

The import stage writes the initial plan, the optimizer the optimal one (``plan.npz`` in their directories);
the audit evaluates a plan on a dense grid; :func:`export_trajectory` samples it at 1 kHz for simulation and
comparison (``trajectory.npz``).

Plan contents (all SI):

- ``durations`` (K,) [s], ``intervals_per_phase`` m: the knot layout
  (:class:`pipeline.trajectory.bspline.SplineLayout`);
- ``ctrl`` (K m + 3, nv): control points of every DoF of the ZYX-root model (:func:`pipeline.model.robot.load_robot`),
  columns in Pinocchio's v order, named by ``dof_names``;
- ``beta``: per phase, (nc_k, 2) values of each active contact's share coefficient at the phase start and end
  (Appendix A; linear in time over the phase), contacts in the scenario's phase order. What they are depends on
  the scenario's ``sip.load_transfer`` (:func:`plan_share`): the paper's beta (``free``) or the weight
  gamma = 1 / beta (``continuous``: zero where a contact is created or released, the same value on both sides of
  a boundary for a contact held across it);
- ``holds`` (optional, (n_h,)): the values the held constant components keep while their contact lasts
  (:func:`held_components` gives their order: per contact life, its constant components; [m] for x, y, z, [rad]
  for roll, pitch, yaw, in the residual's coordinates ``R_t^T (p - p_t)``, ``log3(R_t^T R)``), the optimizer's
  variables; ``None`` in a plan that does not fix them (the import guess): :func:`hold_values` gives the values at
  each life's start.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.artifacts import atomic_write_npz, broken_artifact, read_npz
from pipeline.trajectory.bspline import SplineLayout
from pipeline.errors import ArtifactError

if TYPE_CHECKING:
    from pipeline.scenario.schema import Scenario
    from pipeline.model.robot import RobotModel


#: The arrays of a plan file (:meth:`Plan.save`).
PLAN_KEYS = ("durations", "ctrl", "beta", "beta_counts", "meta")


@dataclass
class Plan:
    """A motion of one scenario (see the module docstring)."""

    scenario: str                     # scenario name
    robot: str                        # robot name
    durations: np.ndarray             # (K,) [s]
    intervals_per_phase: int
    ctrl: np.ndarray                  # (K m + 3, nv)
    dof_names: tuple[str, ...]        # (nv,) Pinocchio v order of the ZYX-root model
    beta: list[np.ndarray]            # K arrays (nc_k, 2)
    meta: dict = field(default_factory=dict)   # free-form provenance (stage, status, ...)
    holds: np.ndarray | None = None   # (n_h,) held constant components (module docstring), or None

    @property
    def num_phases(self) -> int:
        return len(self.durations)

    def layout(self) -> SplineLayout:
        """The knot layout of these durations."""
        return SplineLayout(self.durations, self.intervals_per_phase)

    @property
    def phase_start(self) -> np.ndarray:
        """(K+1,) phase boundary times [s]."""
        return np.concatenate([[0.0], np.cumsum(self.durations)])

    def sample(self, t, order: int = 2) -> np.ndarray:
        """q and its time derivatives at times t (n,) [s]: shape (order+1, n, nv)."""
        return self.layout().evaluate(self.ctrl, np.asarray(t, dtype=float), order=order)

    def beta_at(self, k: int, tau) -> np.ndarray:
        """Beta of phase k's contacts at normalized phase times tau (n,) in [0, 1]: shape (n, nc_k)."""
        b = self.beta[k]
        tau = np.asarray(tau, dtype=float)[:, None]
        return b[None, :, 0] * (1.0 - tau) + b[None, :, 1] * tau

    def save(self, path: Path) -> Path:
        """Write the plan to ``path`` (.npz) atomically."""
        counts = np.array([len(b) for b in self.beta], dtype=int)
        beta = np.concatenate(self.beta) if counts.sum() else np.zeros((0, 2))
        meta = dict(self.meta, scenario=self.scenario, robot=self.robot, dof_names=list(self.dof_names),
                    intervals_per_phase=int(self.intervals_per_phase))
        extra = {} if self.holds is None else {"holds": np.asarray(self.holds, dtype=float)}
        return atomic_write_npz(Path(path), durations=self.durations, ctrl=self.ctrl, beta=beta, beta_counts=counts,
                                meta=np.array(json.dumps(meta)), **extra)

    @classmethod
    def load(cls, path: Path, *, producer: str | None = None) -> "Plan":
        """Read a plan written by :meth:`save` (:func:`pipeline.artifacts.read_npz`).

        :class:`ArtifactError` naming the file, what is wrong and ``producer`` (the command that writes it;
        default: from the path's stage directory) if it is missing, damaged or inconsistent (shapes).
        """
        path = Path(path)
        z = read_npz(path, PLAN_KEYS, what="plan", producer=producer)
        try:
            meta = json.loads(str(z["meta"]))
            scenario, robot = str(meta.pop("scenario")), str(meta.pop("robot"))
            m, dof_names = int(meta.pop("intervals_per_phase")), tuple(str(n) for n in meta.pop("dof_names"))
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise broken_artifact("plan", path, f"has unreadable metadata ({type(exc).__name__}: {exc})",
                                  producer=producer) from None
        durations, ctrl, counts = z["durations"], z["ctrl"], z["beta_counts"]
        K = durations.size
        problem = None
        if not all(np.issubdtype(z[k].dtype, np.number) for k in ("durations", "ctrl", "beta", "beta_counts")):
            problem = "non-numeric arrays"
        elif durations.ndim != 1 or K < 1 or m < 1:
            problem = f"{K} phases and {m} intervals per phase"
        elif not np.all(np.isfinite(durations) & (durations > 0)):
            problem = "durations that are not all finite and > 0"
        elif ctrl.shape != (K * m + 3, len(dof_names)):
            problem = f"control points of shape {ctrl.shape}, not ({K * m + 3}, {len(dof_names)})"
        elif counts.shape != (K,) or np.any(counts < 0) or z["beta"].shape != (int(counts.sum()), 2):
            problem = f"beta of shape {z['beta'].shape} for the per-phase counts {counts.tolist()}"
        elif "holds" in z and (z["holds"].ndim != 1 or not np.issubdtype(z["holds"].dtype, np.number)
                               or not np.all(np.isfinite(z["holds"]))):
            problem = f"holds that are not a vector of finite numbers (shape {z['holds'].shape})"
        if problem is not None:
            raise broken_artifact("plan", path, f"is inconsistent ({problem})", producer=producer)
        beta = np.split(z["beta"], np.cumsum(counts)[:-1])
        return cls(scenario=scenario, robot=robot, durations=durations.astype(float), intervals_per_phase=m,
                   ctrl=ctrl.astype(float), dof_names=dof_names, beta=[b.astype(float) for b in beta], meta=meta,
                   holds=z["holds"].astype(float) if "holds" in z else None)

    def check_fits(self, scenario, *, path: Path, producer: str) -> None:
        """:class:`ArtifactError` unless this plan (read from ``path``) has the phases, contacts and SIP intervals
        of ``scenario`` (:class:`pipeline.scenario.schema.Scenario`): a plan made before the scenario's ``sip`` or
        ``phases`` changed cannot start the optimizer; ``producer`` re-creates it."""
        counts = [len(b) for b in self.beta]
        expected = [len(scenario.phase_contacts(k)) for k in range(scenario.num_phases)]
        if self.num_phases != scenario.num_phases:
            problem = f"{self.num_phases} phases, the scenario has {scenario.num_phases}"
        elif self.intervals_per_phase != scenario.sip.intervals_per_phase:
            problem = (f"sip.intervals_per_phase {self.intervals_per_phase}, the scenario has "
                       f"{scenario.sip.intervals_per_phase}")
        elif counts != expected:
            problem = f"contacts per phase {counts}, the scenario has {expected}"
        else:
            return
        raise ArtifactError(f"plan {path} was made with other settings than scenario {scenario.name!r} ({problem}): "
                            f"rerun `{producer}`")


def phase_kernels(scenario: Scenario, robot: RobotModel, *, friction_form: str = "cone", fixed_rates: bool = False,
                  hold_constants: bool = False):
    """One :class:`~pipeline.model.dynamics.DynamicsKernel` per phase, with the scenario's contacts (``fixed_rates``:
    rate rows for their fixed components too, ``hold_constants``: position rows for their constant ones,
    :class:`~pipeline.model.contact.PhaseContacts`) and the share parametrization of its ``sip.load_transfer``
    (:func:`plan_share`)."""
    from pipeline.model.contact import ContactModel, PhaseContacts
    from pipeline.model.dynamics import DynamicsKernel

    kernels = []
    for k in range(scenario.num_phases):
        contacts = PhaseContacts(tuple(ContactModel.from_scenario(robot, c) for c in scenario.phase_contacts(k)),
                                 friction_form=friction_form, fixed_rates=fixed_rates,
                                 hold_constants=hold_constants)
        kernels.append(DynamicsKernel(robot, contacts, share=plan_share(scenario)))
    return kernels


def held_components(scenario) -> list[tuple[str, int, int, tuple[int, ...]]]:
    """The held constant components of a scenario, in the order of a plan's ``holds``: per contact life with
    constant components (:func:`share_boundaries` order), (contact name, first phase, last phase, the components'
    indices in :data:`pipeline.model.contact.POSE_COMPONENTS` order)."""
    from pipeline.model.contact import POSE_COMPONENTS

    out = []
    for name, first, last in share_boundaries(scenario):
        comps = tuple(i for i, c in enumerate(POSE_COMPONENTS) if c in scenario.contacts[name].constant)
        if comps:
            out.append((name, first, last, comps))
    return out


def hold_values(plan: "Plan", scenario, robot) -> np.ndarray:
    """(n_h,) the held constant components of ``plan`` at the start of each contact life (:func:`held_components`):
    ``R_t^T (p - p_t)`` [m] and ``log3(R_t^T R)`` [rad] of the contact's surface frame at the life's first phase
    start, with the ZYX-root ``robot``. Uses ``plan.holds`` where it has the right size."""
    import pinocchio as pin

    held = held_components(scenario)
    n = sum(len(c) for *_, c in held)
    if plan.holds is not None and np.size(plan.holds) == n:
        return np.asarray(plan.holds, dtype=float).copy()
    data = robot.model.createData()
    out = []
    for name, first, _, comps in held:
        q = plan.sample(np.array([plan.phase_start[first]]), order=0)[0, 0]
        pin.framesForwardKinematics(robot.model, data, q)
        M = data.oMf[robot.frame_id(scenario.contacts[name].surface)]
        target = scenario.contacts[name].target
        Rt = target.rotation()
        e = np.concatenate([Rt.T @ (M.translation - target.translation()), pin.log3(Rt.T @ M.rotation)])
        out.extend(e[list(comps)])
    return np.array(out, dtype=float)


def plan_share(scenario) -> str:
    """What a plan's ``beta`` arrays hold for this scenario (:data:`pipeline.model.contact.SHARE_OF_LOAD_TRANSFER`):
    "beta" (``sip.load_transfer: free``) or "gamma" (``continuous``)."""
    from pipeline.model.contact import SHARE_OF_LOAD_TRANSFER

    return SHARE_OF_LOAD_TRANSFER[scenario.sip.load_transfer]


def share_boundaries(scenario) -> list[tuple[str, int, int]]:
    """The contact lives of a scenario: (contact name, first phase, last phase) for every run of consecutive
    phases a contact is held in, in order of first phase then scenario phase order. With share "gamma" a
    life's weight is zero at its first phase's start unless that is phase 0 (created there) and at its last
    phase's end unless that is the last phase (released there)."""
    lives, open_ = [], {}
    K = scenario.num_phases
    for k in range(K + 1):
        names = scenario.phases[k].contacts if k < K else ()
        for c in list(open_):
            if c not in names:
                lives.append((c, open_.pop(c), k - 1))
        for c in names:
            open_.setdefault(c, k)
    return sorted(lives, key=lambda l: (l[1], scenario.phases[l[1]].contacts.index(l[0])))


def initial_shares(scenario) -> list[np.ndarray]:
    """The import guess's share coefficients, per phase (nc_k, 2): beta = 1 (share "beta"); gamma = 1, but 0 at a
    contact's creation (a phase start other than the motion's) and release (a phase end other than the
    motion's), so that the guess already satisfies the continuous load transfer (share "gamma"); with
    ``sip.load_transfer: linear`` the weights at each boundary split one total evenly over the contacts held across
    it (the rows of every phase's total hold too)."""
    K = scenario.num_phases
    out = [np.ones((len(p.contacts), 2)) for p in scenario.phases]
    if scenario.sip.load_transfer == "linear":
        # the same total weight at every phase boundary, split evenly over the contacts held across it (the
        # first contact's gamma at the start = 1: the total is the number of the first phase's contacts)
        total = float(len(scenario.phases[0].contacts))
        for b in range(K + 1):
            before = scenario.phases[b - 1].contacts if b > 0 else None
            after = scenario.phases[b].contacts if b < K else None
            held = [c for c in (after if after is not None else before) if before is None or after is None
                    or c in before]                                   # loaded at boundary b
            for k, end, names in ((b - 1, 1, before), (b, 0, after)):
                if names is not None:
                    out[k][:, end] = [total / len(held) if c in held else 0.0 for c in names]
        return out
    if plan_share(scenario) == "gamma":
        for name, first, last in share_boundaries(scenario):
            if first > 0:
                out[first][scenario.phases[first].contacts.index(name), 0] = 0.0
            if last < K - 1:
                out[last][scenario.phases[last].contacts.index(name), 1] = 0.0
    return out


def zyx_to_freeflyer(robot, ff_robot, q, v, a):
    """Configurations, velocities and accelerations of the ZYX-root model (n, nv) as the free-flyer model's.

    Returns q_ff (n, 7 + nj) [xyz, quaternion xyzw, joints], v_ff and a_ff (n, 6 + nj) in Pinocchio's
    free-flyer convention (base linear and angular velocity in the base frame; a = dv/dt of those coordinates).
    """
    import pinocchio as pin

    from pipeline.model.dynamics import euler_rate_matrix

    n = q.shape[0]
    angles = q[:, 3:6]                                           # yaw, pitch, roll
    E, dEy, dEp = euler_rate_matrix(angles)                      # (n, 3, 3)
    R = np.array([pin.rpy.rpyToMatrix(r, p, y) for y, p, r in angles])   # (n, 3, 3) base to world
    Rt = np.transpose(R, (0, 2, 1))
    pd, pdd = v[:, :3], a[:, :3]
    th_d, th_dd = v[:, 3:6], a[:, 3:6]
    v_lin = np.einsum("nij,nj->ni", Rt, pd)
    omega = np.einsum("nij,njk,nk->ni", Rt, E, th_d)
    Edot = dEy * th_d[:, 0, None, None] + dEp * th_d[:, 1, None, None]
    a_ang = np.einsum("nij,nj->ni", Rt, np.einsum("nij,nj->ni", Edot, th_d) + np.einsum("nij,nj->ni", E, th_dd))
    a_lin = np.einsum("nij,nj->ni", Rt, pdd) - np.cross(omega, v_lin)
    nj = len(robot.joint_names)
    q_ff = np.zeros((n, ff_robot.nq))
    v_ff = np.zeros((n, ff_robot.nv))
    a_ff = np.zeros((n, ff_robot.nv))
    q_ff[:, :3] = q[:, :3]
    q_ff[:, 3:7] = np.array([pin.Quaternion(Ri).coeffs() for Ri in R])
    v_ff[:, :3], v_ff[:, 3:6] = v_lin, omega
    a_ff[:, :3], a_ff[:, 3:6] = a_lin, a_ang
    for arr_ff, arr, idx_ff, idx in ((q_ff, q, ff_robot.q_index, robot.q_index),
                                     (v_ff, v, ff_robot.v_index, robot.v_index),
                                     (a_ff, a, ff_robot.v_index, robot.v_index)):
        arr_ff[:, idx_ff] = arr[:, idx]
    assert nj == len(ff_robot.joint_names)
    return q_ff, v_ff, a_ff


#: Samples per kernel evaluation in :func:`export_trajectory`: its memory does not grow with a phase's duration.
EXPORT_CHUNK = 1000


def export_trajectory(plan: Plan, scenario: Scenario, robot: RobotModel, *, rate: float = 1000.0) -> dict[str,
                      np.ndarray]:
    """Sample a plan at ``rate`` [Hz] with torques and contact forces (the ``trajectory.npz`` contents).

    Keys: ``t`` (N,) [s]; ``q`` (N, 37) free-flyer configuration of the written URDF (xyz + quaternion xyzw);
    ``v``, ``a`` (N, 36) Pinocchio free-flyer tangent convention; ``q_zyx``, ``v_zyx``, ``a_zyx`` (N, 36) the
    planner's coordinates; ``tau`` (N, 30) [N.m] in ``joint_names`` order; ``contact_forces`` (N, P, 3) [N]
    world frame, force on the robot, zero where inactive, for the P = all (contact, point) pairs of the
    scenario named ``contact_points`` ("LF0.l_sole_p0"); ``contact_active`` (N, P) bool; ``phase`` (N,) index;
    ``phase_start`` (K+1,) [s]; ``phase_contacts`` (JSON list of the contact names of each phase).
    """
    from pipeline.model.robot import freeflyer_model

    layout = plan.layout()
    T = layout.total_time
    t = np.arange(0.0, T + 0.5 / rate, 1.0 / rate)
    t = t[t <= T + 1e-12]
    q, v, a = layout.evaluate(plan.ctrl, np.minimum(t, T), order=2)
    kernels = phase_kernels(scenario, robot)
    names = [f"{c.name}.{p}" for c in scenario.contacts.values() for p in c.points]
    col = {n: i for i, n in enumerate(names)}
    N = len(t)
    tau = np.zeros((N, len(robot.joint_names)))
    forces = np.zeros((N, len(names), 3))
    active = np.zeros((N, len(names)), dtype=bool)
    starts = plan.phase_start
    phase = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, plan.num_phases - 1)
    for k, kernel in enumerate(kernels):
        cols = [col[n] for n in kernel.contacts.point_names()]
        in_phase = np.flatnonzero(phase == k)
        for start in range(0, in_phase.size, EXPORT_CHUNK):     # Jacobians: rows x (3 nv + nc) per sample
            sel = in_phase[start:start + EXPORT_CHUNK]
            tau_k = (t[sel] - starts[k]) / plan.durations[k]
            ev = kernel.evaluate(q[sel], v[sel], a[sel], plan.beta_at(k, tau_k))
            tau[sel] = ev.torque.value
            forces[np.ix_(sel, cols)] = ev.forces
            active[np.ix_(sel, cols)] = True
    ff = freeflyer_model(robot.spec.name)
    q_ff, v_ff, a_ff = zyx_to_freeflyer(robot, ff, q, v, a)
    return {
        "t": t, "q": q_ff, "v": v_ff, "a": a_ff, "q_zyx": q, "v_zyx": v, "a_zyx": a, "tau": tau,
        "contact_forces": forces, "contact_active": active, "contact_points": np.array(names),
        "joint_names": np.array(robot.joint_names), "phase": phase, "phase_start": starts,
        "phase_contacts": np.array(json.dumps([list(p.contacts) for p in scenario.phases])),
    }
