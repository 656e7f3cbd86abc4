"""Quasi-static stance postures at the phase boundaries of a contact sequence (the import stage's NLP).

At boundary b (between phases b-1 and b) the posture must satisfy the contacts of *both* phases
kinematically (a contact created at b touches at b; one released at b still touches), and be statically
balanced on the contacts of the phase it starts (phase b; the last boundary: the last phase). So a contact
released at b carries nothing (the weight is shifted off a foot before it lifts), while a contact created at
b may carry load: requiring the weight off it too would make some stances impossible quasi-statically (the
waist touching the chair while the feet and a wrist still carry the robot puts the CoM behind the feet; the
real motion gets there dynamically, which the optimizer plans).
Each posture solves, with IPOPT (:mod:`pipeline.sip.ipopt`), warm-started from the previous one:

    min  |q - q_prev|^2_w + w_hs |q_joints - q_initial|^2
    s.t. contact residuals = 0          fixed components at their targets; "constant" components at the
                                        value the first stance holding the contact chose (eq. 3.2)
         Fn_i >= f_min,  |Ft_i| <= s mu Fn_i   static forces of the optimizer's distribution (Appendix A,
                                        beta = 1) inside a tightened friction cone (s < 1) at every point
         d_pair >= margin_pair          collision pairs checked in both adjacent phases (each pair's margin)
         |a (p - c)| <= h - margin      a partially defined contact lands inside its surface (pipeline.scenario.region)
         joint limits (bounds: the robot's, tightened by the scenario's joint_bounds), constant joints at their
         initial value.

The first boundary's posture is the scenario's initial posture projected onto its contacts.

Unloaded touchdowns (:func:`unloaded_touchdown`). With a continuous load transfer (``sip.load_transfer`` not
``free``) a contact created at b carries nothing at b, so the planned motion must be balanced there on the
contacts held across b alone, with the new contact touching (its surface, arriving at rest by the contact-velocity
rows, can take no momentum either). Where the stance NLP with the weight on the held contacts has no solution, the
touchdown is not quasi-statically reachable: the optimizer can only get there dynamically (upper-body accelerations
balancing the robot for an instant), a thin feasible set on which IPOPT's multipliers grow without bound and the
solve stalls. The import reports such a boundary (:attr:`Stance.unloaded`) so that the contact plan can be changed
before a long solve. The check is sufficient, not necessary: it uses the stance NLP's static distribution
(beta = 1, the tightened cone), not the optimizer's free shares and accelerations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pipeline import GRAVITY
from pipeline.model.contact import ContactModel, PhaseContacts
from pipeline.model.dynamics import DynamicsKernel
from pipeline.errors import InfeasibleError, Interrupted
from pipeline.sip.ipopt import solve
from pipeline.scenario.region import REGION_MARGIN, contact_regions

#: Joint-limit margin kept by stance postures [rad].
LIMIT_MARGIN = np.radians(1.0)


@dataclass(frozen=True)
class StanceSettings:
    """Tolerances and weights of the stance NLP."""

    min_normal_force: float = 5.0       # f_min [N] per contact point
    cone_scale: float = 0.8             # s: tangential force within s mu Fn
    regularization: float = 1e-2        # w_hs on the distance to the initial joint posture [1/rad^2]
    base_weight: float = 1.0            # weight of the base coordinates in |q - q_prev|^2
    residual_tol: float = 1e-8          # contact residuals [m, rad] accepted as satisfied
    distance_slack: float = 1e-4        # stance distances are kept >= margin + slack [m], so >= margin holds strictly


@dataclass
class Stance:
    """One solved boundary posture and its checks."""

    boundary: int
    q: np.ndarray                        # (nv,) ZYX-root configuration
    kinematic_contacts: tuple[str, ...]
    balance_contacts: tuple[str, ...]
    contact_residual: float              # max |residual| [m or rad]
    friction_margin: float               # min over the weight-bearing points of friction_margins() [N]
    min_distance: float                  # min over checked pairs [m] (inf if none)
    worst_pair: str
    iterations: int
    status: str
    forces: np.ndarray                   # (np, 3) static contact forces [N], world
    # a boundary where a contact is created with a continuous load transfer: "" if a posture balanced on the
    # contacts held across it alone exists, else the violated constraints of that NLP (unloaded_touchdown);
    # None elsewhere
    unloaded: str | None = None


def friction_margins(F: np.ndarray, normals: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Per point min(Fn, mu Fn - |Ft|) [N] (>= 0 inside the cone). F, normals (np, 3); mu (np,)."""
    fn = np.einsum("pi,pi->p", F, normals)
    ft = np.linalg.norm(F - fn[:, None] * normals, axis=1)
    return np.minimum(fn, mu * fn - ft)


class StanceProblem:
    """The NLP of one boundary (see the module docstring), in :class:`pipeline.sip.ipopt.NlpProblem` form."""

    def __init__(self, robot, kin: PhaseContacts, bal: PhaseContacts, collision, pair_mask: np.ndarray,
                 margin, q_prev: np.ndarray, q_initial: np.ndarray, free: np.ndarray,
                 settings: StanceSettings, regions=(), joint_limits=None):
        """``margin`` [m]: one for every pair, or each pair's, shape (collision.n_pairs,); ``joint_limits``:
        (lower, upper) [rad] of the joints, shape (len(robot.joint_names),) each (None: the robot's limits)."""
        self.robot, self.settings = robot, settings
        self.kin_kernel = DynamicsKernel(robot, kin)
        self.bal_kernel = DynamicsKernel(robot, bal)
        self.collision, self.pair_mask, self.margin = collision, pair_mask, margin
        self.q_prev, self.q_initial = q_prev, q_initial
        self.free = free                                        # (nv,) bool: optimized coordinates
        nv = robot.nv
        self.n = int(free.sum())
        self.n_res = len(self.kin_kernel.contact_rows)
        self.n_pts = bal.n_points
        self.n_pairs = int(pair_mask.sum())
        self.regions = tuple(regions)                                      # pipeline.scenario.region.ContactRegion
        self._region_frames = [robot.frame_id(kin.contacts[[c.name for c in kin.contacts].index(r.contact)].frame)
                               for r in self.regions]
        self.m = self.n_res + 2 * self.n_pts + self.n_pairs + 2 * len(self.regions)
        self.normals = bal.env_rotation[bal.point_contact][:, :, 2]      # (np, 3)
        self.mu = bal.friction[bal.point_contact]                         # (np,)
        lower, upper = (robot.lower, robot.upper) if joint_limits is None else joint_limits
        lo = lower + LIMIT_MARGIN
        hi = upper - LIMIT_MARGIN
        x_lb, x_ub = np.full(nv, -np.inf), np.full(nv, np.inf)
        x_lb[robot.v_index], x_ub[robot.v_index] = lo, hi
        x_lb[:6] = [-np.inf] * 3 + [-np.pi, -1.2, -1.2]
        x_ub[:6] = [np.inf] * 3 + [np.pi, 1.2, 1.2]
        self.x_lb, self.x_ub = x_lb[free], x_ub[free]
        reg = np.concatenate([r.half - REGION_MARGIN for r in self.regions]) if self.regions else np.zeros(0)
        self.g_lb = np.concatenate([np.zeros(self.n_res), np.zeros(2 * self.n_pts),
                                    np.broadcast_to(margin, pair_mask.shape)[pair_mask] + settings.distance_slack,
                                    -reg])
        self.g_ub = np.concatenate([np.zeros(self.n_res), np.full(2 * self.n_pts, np.inf),
                                    np.full(self.n_pairs, np.inf), reg])
        w = np.ones(nv)
        w[:6] = settings.base_weight
        self.w = w
        self._cache_key = None

    def full(self, x: np.ndarray) -> np.ndarray:
        q = self.q_prev.copy()
        q[self.free] = x
        return q

    def _evaluate(self, x):
        key = x.tobytes()
        if key == self._cache_key:
            return self._cache
        q = self.full(x)[None]
        zeros = np.zeros_like(q)
        kin = self.kin_kernel.evaluate(q, zeros, zeros, np.ones((1, self.kin_kernel.nc)))
        bal = self.bal_kernel.evaluate(q, zeros, zeros, np.ones((1, self.bal_kernel.nc)))
        F = bal.forces[0]                                          # (np, 3)
        dF = bal.force.dq[0].reshape(self.n_pts, 3, -1)            # (np, 3, nv)
        n, mu, s = self.normals, self.mu, self.settings.cone_scale
        fn = np.einsum("pi,pi->p", F, n)
        dfn = np.einsum("pi,piv->pv", n, dF)
        Ft = F - fn[:, None] * n
        dFt = dF - n[:, :, None] * dfn[:, None, :]
        # smooth tightened cone: (s mu)^2 Fn^2 - |Ft|^2 >= 0 [N^2], scaled by 1/(m g) to Newtons
        scale = 1.0 / (self.robot.total_mass * GRAVITY)
        cone = ((s * mu * fn) ** 2 - np.sum(Ft**2, axis=1)) * scale
        dcone = (2 * ((s * mu) ** 2 * fn)[:, None] * dfn - 2 * np.einsum("pi,piv->pv", Ft, dFt)) * scale
        normal = fn - self.settings.min_normal_force
        g = [kin.contact.value[0], normal, cone]
        J = [kin.contact.dq[0], dfn, dcone]
        if self.n_pairs:
            pd = self.collision.pair_distances(q[0], gradients=True)
            g.append(pd.value[self.pair_mask])
            J.append(pd.gradient[self.pair_mask])
        if self.regions:
            model, data = self.robot.model, self.robot.data
            pin.computeJointJacobians(model, data, q[0])
            pin.updateFramePlacements(model, data)
            for r, fid in zip(self.regions, self._region_frames):
                g.append(r.coordinates(data.oMf[fid].translation))
                J.append(r.axes @ pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3])
        self._cache = (np.concatenate(g), np.vstack(J)[:, self.free], F)
        self._cache_key = key
        return self._cache

    def objective(self, x):
        q = self.full(x)
        dq = (q - self.q_prev) * np.sqrt(self.w)
        dj = q[self.robot.v_index] - self.q_initial[self.robot.v_index]
        return float(dq @ dq + self.settings.regularization * dj @ dj)

    def gradient(self, x):
        q = self.full(x)
        grad = 2 * self.w * (q - self.q_prev)
        grad[self.robot.v_index] += 2 * self.settings.regularization * (q[self.robot.v_index]
                                                                        - self.q_initial[self.robot.v_index])
        return grad[self.free]

    def constraints(self, x):
        return self._evaluate(x)[0]

    def jacobian_structure(self):
        r, c = np.meshgrid(np.arange(self.m), np.arange(self.n), indexing="ij")
        return r.ravel(), c.ravel()

    def jacobian_values(self, x):
        return self._evaluate(x)[1].ravel()


def held_contact(robot, contact, decided: dict) -> ContactModel:
    """The contact as a stance constraint: fixed components at their targets, constant ones at their
    decided value if an earlier stance already chose it (else left free)."""
    if contact.name in decided:
        p, R = decided[contact.name]
        fixed = tuple(c for c in ("x", "y", "z", "roll", "pitch", "yaw") if c in contact.fixed or c in contact.constant)
        return ContactModel.create(robot, contact.name, contact.surface, target_position=p, target_rotation=R,
                                   fixed=fixed, constant=(), friction=contact.friction, alpha=contact.alpha,
                                   points=contact.points, env_rotation=contact.target.rotation())
    return ContactModel.create(robot, contact.name, contact.surface, target_position=contact.target.translation(),
                               target_rotation=contact.target.rotation(), fixed=contact.fixed, constant=(),
                               friction=contact.friction, alpha=contact.alpha, points=contact.points)


def solve_stances(robot, scenario, collision, *, settings: StanceSettings | None = None, progress=print):
    """Solve every boundary posture of ``scenario``; returns a list of :class:`Stance` (num_phases + 1).

    Raises :class:`InfeasibleError` naming the boundary, its contacts and the violated constraints when a
    stance cannot be found.
    """
    settings = settings or StanceSettings()
    K = scenario.num_phases
    q_initial = robot.configuration(scenario.initial_posture)
    # start from the initial posture with the base placed by the first phase's feet (half-sitting height)
    q0 = robot.half_sitting()
    q0[robot.v_index] = q_initial[robot.v_index]
    q_prev = q0
    constant = np.zeros(robot.nv, dtype=bool)
    constant[[robot.v_index[robot.joint_index(j)] for j in scenario.constant_joints]] = True
    free = ~constant
    decided: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    regions = contact_regions(scenario)
    pair_margins = (scenario.collision.margins()[collision.parent] if collision is not None
                    else scenario.collision.margin)                     # [m] each pair's margin
    joint_limits = scenario.joint_limits(robot)
    out: list[Stance] = []
    for b in range(K + 1):
        phases = [k for k in (b - 1, b) if 0 <= k < K]
        kin_names = tuple(dict.fromkeys(c for k in phases for c in scenario.phases[k].contacts))
        bal_names = scenario.phases[min(b, K - 1)].contacts
        kin = PhaseContacts(tuple(held_contact(robot, scenario.contacts[c], decided) for c in kin_names))
        bal = PhaseContacts(tuple(ContactModel.from_scenario(robot, scenario.contacts[c]) for c in bal_names))
        mask = np.all(collision.checked[phases], axis=0) if collision is not None else np.zeros(0, dtype=bool)
        def problem_of(bal, q_start, kin=kin, kin_names=kin_names, mask=mask):
            return StanceProblem(robot, kin, bal, collision, mask, pair_margins, q_start, q_initial, free,
                                 settings, regions=[regions[c] for c in kin_names if c in regions],
                                 joint_limits=joint_limits)

        problem = problem_of(bal, q_prev)
        res = solve(problem, q_prev[free], options=STANCE_IPOPT)
        if res.stopped_by == "interrupt":
            raise Interrupted(f"interrupted while solving the stance posture at boundary {b} of {K}; nothing "
                              "written (the import stage writes its artifacts at the end)")
        q = problem.full(res.x)
        g, _, F = problem._evaluate(res.x)
        residual = float(np.max(np.abs(g[: problem.n_res]), initial=0.0))
        margins = friction_margins(F, problem.normals, problem.mu)
        dists = g[problem.n_res + 2 * problem.n_pts: problem.n_res + 2 * problem.n_pts + problem.n_pairs]
        names = [n for n, m_ in zip(collision.names, mask) if m_] if collision is not None else []
        worst = int(np.argmin(dists)) if len(dists) else -1
        stance = Stance(boundary=b, q=q, kinematic_contacts=kin_names, balance_contacts=bal_names,
                        contact_residual=residual, friction_margin=float(margins.min()),
                        min_distance=float(dists.min()) if len(dists) else float("inf"),
                        worst_pair=names[worst] if worst >= 0 else "", iterations=res.iterations, status=res.status,
                        forces=F, unloaded=unloaded_touchdown(robot, scenario, b, q, problem_of, names))
        if not res.success or residual > settings.residual_tol:
            bad = _violations(problem, g, names)
            raise InfeasibleError(
                f"no stance posture at boundary {b} (contacts {' '.join(kin_names)}, weight on "
                f"{' '.join(bal_names)}): IPOPT {res.status}; worst: {bad}")
        _report(progress, scenario, stance)
        out.append(stance)
        # decide the constant components of the contacts that first appear here
        pin.framesForwardKinematics(robot.model, robot.data, q)
        for c in kin_names:
            if c not in decided:
                fid = robot.frame_id(scenario.contacts[c].surface)
                oMf = robot.data.oMf[fid]
                decided[c] = (oMf.translation.copy(), oMf.rotation.copy())
        q_prev = q
    return out


def _report(progress, scenario, stance: Stance) -> None:
    """The progress line of a solved stance, and a warning line if its touchdown is not quasi-static."""
    b = stance.boundary
    progress(f"  stance {b:2d}: contacts {' '.join(stance.kinematic_contacts):<22s} residual "
             f"{stance.contact_residual:.1e} m, friction margin {stance.friction_margin:6.1f} N, min distance "
             f"{stance.min_distance:.3f} m ({stance.worst_pair.removeprefix('collision/')}), {stance.iterations} it")
    if stance.unloaded:
        progress(f"  stance {b:2d}: warning: {unloaded_message(scenario, stance)}")


#: IPOPT options of a stance NLP.
STANCE_IPOPT = {"max_iter": 500, "tol": 1e-9}


def created_contacts(scenario, b: int) -> tuple[str, ...]:
    """The contacts created at boundary ``b`` (in phase b, not in phase b - 1); () at the first and last."""
    if not 0 < b < scenario.num_phases:
        return ()
    before = set(scenario.phases[b - 1].contacts)
    return tuple(c for c in scenario.phases[b].contacts if c not in before)


def held_contacts(scenario, b: int) -> list[str]:
    """The contacts held across boundary ``b`` (0 < b < number of phases): in phase b - 1 and in phase b."""
    after = scenario.phases[b].contacts
    return [c for c in scenario.phases[b - 1].contacts if c in after]


def unloaded_touchdown(robot, scenario, b: int, q: np.ndarray, problem_of, pair_names) -> str | None:
    """Whether boundary ``b``'s touchdown is quasi-statically reachable (see the module docstring): None if no
    contact is created at b or the load transfer is ``free``; else "" when the stance NLP with the weight on the
    contacts held across b (in both phases) has a solution, started from the boundary's stance ``q`` (nv,), else
    its three worst violated constraints. ``problem_of(bal, q_start)``: the boundary's :class:`StanceProblem`
    with the balance contacts ``bal`` (:class:`~pipeline.model.contact.PhaseContacts`)."""
    if scenario.sip.load_transfer == "free" or not created_contacts(scenario, b):
        return None
    bal = PhaseContacts(tuple(ContactModel.from_scenario(robot, scenario.contacts[c])
                              for c in held_contacts(scenario, b)))
    problem = problem_of(bal, q)
    res = solve(problem, q[problem.free], options=STANCE_IPOPT)
    if res.stopped_by == "interrupt":
        raise Interrupted(f"interrupted while checking the touchdown at boundary {b}; nothing written (the import "
                          "stage writes its artifacts at the end)")
    g = res.g
    residual = float(np.max(np.abs(g[: problem.n_res]), initial=0.0))
    if res.success and residual <= problem.settings.residual_tol:
        return ""
    return _violations(problem, g, pair_names)


def unloaded_message(scenario, stance: Stance) -> str:
    """One line on a boundary whose touchdown is not quasi-statically reachable (:func:`unloaded_touchdown`)."""
    b = stance.boundary
    held = held_contacts(scenario, b)
    return (f"no posture with {' '.join(created_contacts(scenario, b))} touching and unloaded, balanced on "
            f"{' '.join(held)} (sip.load_transfer {scenario.sip.load_transfer}: a created contact starts with no "
            f"load); worst: {stance.unloaded}. The optimizer can reach this touchdown only dynamically, where it "
            "may converge slowly or not at all; a contact plan balanced there (other placements) avoids it, as does "
            "sip.load_transfer: free (the forces may then jump at the boundary)")


def _violations(problem: StanceProblem, g: np.ndarray, pair_names) -> str:
    """The three worst violated constraints of a stance problem, named."""
    names = ([f"contact {r}" for r in problem.kin_kernel.contact_rows]
             + [f"normal force {p}" for p in problem.bal_kernel.contacts.point_names()]
             + [f"friction {p}" for p in problem.bal_kernel.contacts.point_names()]
             + [f"distance {n.removeprefix('collision/')}" for n in pair_names]
             + [f"{r.contact} inside {r.env} ({a})" for r in problem.regions for a in ("u", "v")])
    viol = np.maximum(problem.g_lb - g, 0) + np.maximum(g - problem.g_ub, 0)
    order = np.argsort(-viol)[:3]
    return ", ".join(f"{names[i]} by {viol[i]:.3g}" for i in order if viol[i] > 1e-9) or "none (not converged)"
