"""Contacts of one phase: the contact set, the friction constraints and the contact kinematic residuals.

Everything here is plain numpy on arrays with a leading sample axis ``n``; the Pinocchio side (frame
kinematics, dynamics) is :mod:`pipeline.model.dynamics`.

Conventions (Lengagne et al. 2013, Sections 3.1, 3.3, 3.4):

- ``F`` is the force the ENVIRONMENT applies on the robot at a contact point, world frame [N].
- Each contact has a target frame (``R_t``, ``p_t``, world) for its robot surface frame and an environment
  frame rotation ``R_e`` whose z axis is the outward normal of the environment surface (by default
  ``R_e = R_t``: the surface frame's z points into the robot, along the force).
- One weight per contact (all its points), ``alpha`` weights the tangential components (Appendix A): the
  paper's ``beta`` (``W^-1 ~ 1 / beta``) or its inverse ``gamma`` (:data:`SHARES`, :func:`share_weights`).

Friction (eq. 3.4). The paper's merged form (3.5) ``Fx^2 + Fy^2 - sign(Fz) mu^2 Fz^2`` has a second
derivative that jumps at ``Fz = 0``. :data:`FRICTION_FORMS`:

- ``"cone"`` (default): the exact cone as two smooth (polynomial) inequalities per point,
  ``g1 = -Fn <= 0`` [N] and ``g2 = |Ft|^2 - mu^2 Fn^2 <= 0`` [N^2] (local frame ``R_e``). Both are
  quadratic polynomials of F, so their time profiles are as smooth as F(t) and the per-interval
  polynomial approximation (Section 5) is as accurate as for F itself; ``g1`` removes the lower nappe
  that ``g2`` alone would admit. Caveat: at ``F = 0`` the gradient of ``g2`` vanishes.
- ``"pyramid"``: the inscribed 4-face pyramid ``+-Ft_x - mu' Fn <= 0``, ``+-Ft_y - mu' Fn <= 0``,
  ``mu' = mu / sqrt(2)`` [N]: linear in F (so the best-conditioned for the bounds), conservative by at
  most a factor sqrt(2) on mu, and implies ``Fn >= 0``.

Kinematic residuals (eq. 3.2) of the surface frame (``p``, ``R``) against its target, per pose component
in :data:`POSE_COMPONENTS` order: ``fixed`` (kappa = 1) gives ``R_t^T (p - p_t)`` (x, y, z) [m] and
``log3(R_t^T R)`` (roll, pitch, yaw slots) [rad]; ``constant`` (kappa = 0) gives the velocity components
``R_t^T pdot`` [m/s] and ``R_t^T omega`` [rad/s] (omega: world angular velocity), which must vanish.
With ``PhaseContacts(fixed_rates=True)`` the fixed components get these rate rows too (``<name>.d<comp>``, after
the position rows): the velocity of the surface in every held component, which the SIP bounds so that a contact
surface does not move (:mod:`pipeline.sip.problem`); near the held pose, where |log3| <= 5e-4 rad, ``R_t^T omega`` is
the derivative of ``log3(R_t^T R)`` to within that angle (relative).
With ``PhaseContacts(hold_constants=True)`` a constant component is *held* instead: it gets the position row of a
fixed one, ``<name>.<comp>``, the same residual against the target, which the SIP bounds around a value of its own
(one variable per contact life and component, :mod:`pipeline.sip.problem`), and a rate row only with ``fixed_rates``, as
a fixed component. The same "found by the optimizer, constant while touching" (kappa = 0), stated as a position: its
drift is bounded directly, not as the integral of a rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from pipeline.errors import InfeasibleError, ModelError, unknown_name_message

#: The six components of a contact vector (same order as :data:`pipeline.scenario.schema.POSE_COMPONENTS`).
POSE_COMPONENTS = ("x", "y", "z", "roll", "pitch", "yaw")

#: Friction constraint forms, see the module docstring.
FRICTION_FORMS = ("cone", "pyramid")

#: Default tangential weight alpha of Appendix A [-] (the paper's value, Section 6.1).
DEFAULT_ALPHA = 1000.0

#: Parametrizations of a contact's share of the load (its weight gamma, ``W^-1 = gamma W0^-1``, Appendix A):
#: ``"beta"``, the paper's beta > 0 with gamma = 1 / beta; ``"gamma"``, gamma itself >= 0 (zero: no load).
SHARES = ("beta", "gamma")

#: The share parametrization of each ``sip.load_transfer`` (:mod:`pipeline.scenario.schema`): ``free`` is the paper's
#: beta linear over each phase; ``continuous`` has gamma piecewise linear over the motion, zero where a contact
#: is created or released (:mod:`pipeline.sip.problem`).
SHARE_OF_LOAD_TRANSFER = {"free": "beta", "continuous": "gamma", "linear": "gamma"}


def share_weights(p: np.ndarray, share: str) -> tuple[np.ndarray, np.ndarray]:
    """The weights gamma of share coefficients ``p`` (any shape) and d gamma / d p, elementwise: ``share`` "beta":
    gamma = 1 / p (p > 0), "gamma": gamma = p (p >= 0). Raises :class:`InfeasibleError` outside that domain."""
    p = np.asarray(p, dtype=float)
    if share == "beta":
        if np.any(p <= 0):
            raise InfeasibleError(f"beta must be > 0, got min {p.min()!r}")
        g = 1.0 / p
        return g, -g * g
    if share == "gamma":
        if np.any(p < 0):
            raise InfeasibleError(f"gamma must be >= 0, got min {p.min()!r}")
        return p, np.ones_like(p)
    raise ValueError(unknown_name_message("load share parametrization", share, SHARES))

_SMALL_ANGLE = 1e-4  # [rad] below it, log3 / Jlog3 use their Taylor series


def _mask(components, what: str) -> np.ndarray:
    comps = tuple(components)
    for c in comps:
        if c not in POSE_COMPONENTS:
            raise ModelError(unknown_name_message(f"{what} pose component", c, POSE_COMPONENTS))
    return np.array([c in comps for c in POSE_COMPONENTS])


@dataclass(frozen=True, eq=False)
class ContactModel:
    """One active contact: a robot surface held against an environment surface.

    Build it with :meth:`create` (names checked against the robot) or :meth:`from_scenario`.
    """

    name: str                       # contact name (scenario key), used in constraint names
    surface: str                    # robot surface, e.g. "r_sole"
    kind: str                       # "planar", "edge" or "point"
    frame: str                      # surface frame (the residuals act on it)
    points: tuple[str, ...]         # frames of the contact points carrying forces
    frame_id: int                   # Pinocchio frame index of ``frame``
    point_ids: tuple[int, ...]      # Pinocchio frame indices of ``points``
    target_position: np.ndarray     # p_t, (3,) [m], world
    target_rotation: np.ndarray     # R_t, (3, 3), target frame to world
    env_rotation: np.ndarray        # R_e, (3, 3), z = outward normal of the environment surface, world
    friction: float                 # Coulomb coefficient mu [-]
    alpha: float                    # tangential weight of Appendix A [-]
    fixed: np.ndarray               # (6,) bool, kappa = 1 components (POSE_COMPONENTS order)
    constant: np.ndarray            # (6,) bool, kappa = 0 components

    @classmethod
    def create(cls, robot, name: str, surface: str, *, target_position=(0.0, 0.0, 0.0), target_rotation=None,
               fixed=POSE_COMPONENTS, constant=(), friction: float = 0.7, alpha: float = DEFAULT_ALPHA,
               points: Sequence[str] | None = None, env_rotation=None) -> "ContactModel":
        """Contact ``name`` of ``robot`` (a :class:`~pipeline.model.robot.RobotModel`) on its surface ``surface``.

        ``points`` defaults to all the surface's points (planar: 4 corners; point: the frame itself).
        ``env_rotation`` defaults to ``target_rotation`` (identity if not given).
        """
        from robots import robot_info

        surfaces = robot_info(robot.spec.name).surfaces
        if surface not in surfaces:
            raise ModelError(unknown_name_message("contact surface", surface, surfaces))
        info = surfaces[surface]
        pts = tuple(info.points) if points is None else tuple(points)
        for p in pts:
            if p not in info.points:
                raise ModelError(unknown_name_message(f"contact point of surface {surface!r}", p, info.points))
        if not pts:
            raise ModelError(f"contact {name!r} has no contact point")
        kind = {1: "point", 2: "edge"}.get(len(pts), info.kind)
        Rt = np.eye(3) if target_rotation is None else np.array(target_rotation, dtype=float).reshape(3, 3)
        Re = Rt.copy() if env_rotation is None else np.array(env_rotation, dtype=float).reshape(3, 3)
        for what, R in (("target_rotation", Rt), ("env_rotation", Re)):
            if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
                raise ModelError(f"contact {name!r}: {what} is not a rotation matrix: {R.tolist()}")
        if not np.isfinite(friction) or friction <= 0:
            raise ModelError(f"contact {name!r}: friction coefficient must be > 0, got {friction!r}")
        if not np.isfinite(alpha) or alpha <= 0:
            raise ModelError(f"contact {name!r}: alpha must be > 0, got {alpha!r}")
        fx, cs = _mask(fixed, "fixed"), _mask(constant, "constant")
        if np.any(fx & cs):
            both = [c for c, b in zip(POSE_COMPONENTS, fx & cs) if b]
            raise ModelError(f"contact {name!r}: components {both} are both fixed and constant")
        return cls(name=name, surface=surface, kind=kind, frame=surface, points=pts,
                   frame_id=robot.frame_id(surface), point_ids=tuple(robot.frame_id(p) for p in pts),
                   target_position=np.array(target_position, dtype=float).reshape(3), target_rotation=Rt,
                   env_rotation=Re, friction=float(friction), alpha=float(alpha), fixed=fx, constant=cs)

    @classmethod
    def from_scenario(cls, robot, contact) -> "ContactModel":
        """From a :class:`pipeline.scenario.schema.Contact`: name, surface, target, components, friction, alpha,
        points."""
        return cls.create(robot, contact.name, contact.surface, target_position=contact.target.translation(),
                          target_rotation=contact.target.rotation(), fixed=contact.fixed,
                          constant=contact.constant,
                          friction=contact.friction, alpha=getattr(contact, "alpha", DEFAULT_ALPHA),
                          points=contact.points)

    @property
    def n_points(self) -> int:
        return len(self.points)

    def residual_names(self, fixed_rates: bool = False, hold_constants: bool = False) -> list[str]:
        """Names of this contact's residual rows: ``<name>.<comp>`` (:meth:`position_mask`), then ``<name>.d<comp>``
        (:meth:`rate_mask`)."""
        return ([f"{self.name}.{c}" for c, b in zip(POSE_COMPONENTS, self.position_mask(hold_constants)) if b]
                + [f"{self.name}.d{c}" for c, b in zip(POSE_COMPONENTS, self.rate_mask(fixed_rates, hold_constants))
                   if b])

    def position_mask(self, hold_constants: bool = False) -> np.ndarray:
        """(6,) bool: the components with a position row, the fixed ones (and the constant ones, held)."""
        return self.fixed | self.constant if hold_constants else self.fixed.copy()

    def rate_mask(self, fixed_rates: bool = False, hold_constants: bool = False) -> np.ndarray:
        """(6,) bool: the components with a rate row: with ``fixed_rates`` the fixed and the constant ones; without,
        the constant ones unless they are held (their position row replaces the rate row)."""
        if fixed_rates:
            return self.constant | self.fixed
        return np.zeros(6, dtype=bool) if hold_constants else self.constant.copy()


@dataclass(frozen=True, eq=False)
class PhaseContacts:
    """The active contacts of one phase and the constant arrays the kernel stacks them with.

    ``contacts``: the phase's :class:`ContactModel` list (order = order of the beta values);
    ``friction_form``: one of :data:`FRICTION_FORMS`; ``fixed_rates``: rate rows for the fixed components too;
    ``hold_constants``: position rows for the constant components (see the module docstring). Raises :class:`InfeasibleError` if the contacts
    cannot carry an arbitrary wrench (fewer than 3 contact points; collinear points are caught when
    ``Psi`` turns out singular).
    """

    contacts: tuple[ContactModel, ...]
    friction_form: str = "cone"
    fixed_rates: bool = False
    hold_constants: bool = False
    # Derived, stacked over all contact points (np) or contacts (nc):
    point_contact: np.ndarray = field(init=False)    # (np,) contact index of each point
    point_ids: np.ndarray = field(init=False)        # (np,) Pinocchio frame ids of the points
    weight_inv: np.ndarray = field(init=False)       # (nc, 3, 3) R_e diag(1/alpha, 1/alpha, 1) R_e^T
    env_rotation: np.ndarray = field(init=False)     # (nc, 3, 3) R_e
    friction: np.ndarray = field(init=False)         # (nc,) mu
    target_rotation_T: np.ndarray = field(init=False)  # (nc, 3, 3) R_t^T
    target_position: np.ndarray = field(init=False)    # (nc, 3) p_t [m]
    residual_blocks: tuple = field(init=False)       # per block (position, rotation, velocity, angular
                                                     # velocity): (out rows, contact index, component 0..2)

    def __post_init__(self):
        cs = tuple(self.contacts)
        object.__setattr__(self, "contacts", cs)
        if self.friction_form not in FRICTION_FORMS:
            raise ModelError(unknown_name_message("friction form", self.friction_form, FRICTION_FORMS))
        names = [c.name for c in cs]
        if len(set(names)) != len(names):
            raise ModelError(f"duplicate contact names in a phase: {names}")
        n_pts = sum(c.n_points for c in cs)
        if n_pts < 3:
            raise InfeasibleError(
                f"contacts {names} cannot carry an arbitrary wrench: a phase needs at least 3 contact points "
                f"(e.g. one planar contact), it has {n_pts}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("point_contact", np.repeat(np.arange(len(cs)), [c.n_points for c in cs]))
        set_("point_ids", np.array([i for c in cs for i in c.point_ids], dtype=int))
        Re = np.array([c.env_rotation for c in cs]).reshape(-1, 3, 3)
        diag = np.array([[1.0 / c.alpha, 1.0 / c.alpha, 1.0] for c in cs]).reshape(-1, 3)
        set_("weight_inv", np.einsum("cij,cj,ckj->cik", Re, diag, Re))
        set_("env_rotation", Re)
        set_("friction", np.array([c.friction for c in cs], dtype=float))
        set_("target_rotation_T", np.array([c.target_rotation.T for c in cs]).reshape(-1, 3, 3))
        set_("target_position", np.array([c.target_position for c in cs]).reshape(-1, 3))
        # Rows per contact: its position components, then its rate components (POSE_COMPONENTS order each).
        cand = [(k, blk, i) for k, c in enumerate(cs)
                for kind, mask in ((0, c.position_mask(self.hold_constants)),
                                   (2, c.rate_mask(self.fixed_rates, self.hold_constants)))
                for blk, i in ((kind + j // 3, j % 3) for j in range(6) if mask[j])]
        blocks = []
        for blk in range(4):
            sel = [(r, k, i) for r, (k, b, i) in enumerate(cand) if b == blk]
            blocks.append(tuple(np.array([x[j] for x in sel], dtype=int) for j in range(3)))
        set_("residual_blocks", tuple(blocks))

    @property
    def n_contacts(self) -> int:
        return len(self.contacts)

    @property
    def n_points(self) -> int:
        return int(self.point_ids.size)

    def point_names(self) -> list[str]:
        """``<contact>.<point frame>`` for every contact point, stacking order."""
        return [f"{c.name}.{p}" for c in self.contacts for p in c.points]

    def force_names(self) -> list[str]:
        """Rows of the force family: ``<contact>.<point>.f<x|y|z>`` (world frame)."""
        return [f"{p}.f{a}" for p in self.point_names() for a in "xyz"]

    def friction_names(self) -> list[str]:
        """Rows of the friction family, ``friction_per_point`` per contact point."""
        tags = ("normal", "cone") if self.friction_form == "cone" else ("+x", "-x", "+y", "-y")
        return [f"{p}.{t}" for p in self.point_names() for t in tags]

    @property
    def friction_per_point(self) -> int:
        return 2 if self.friction_form == "cone" else 4

    def residual_names(self) -> list[str]:
        """Rows of the contact family (see :meth:`ContactModel.residual_names`)."""
        return [n for c in self.contacts for n in c.residual_names(self.fixed_rates, self.hold_constants)]

    def held_rows(self) -> list[tuple[int, int, int]]:
        """The position rows of held constant components, as (row in :meth:`residual_names`, contact index,
        component index in :data:`POSE_COMPONENTS`), in row order: the rows the SIP bounds around a variable of
        its own (empty without ``hold_constants``)."""
        out, r = [], 0
        for k, c in enumerate(self.contacts):
            for j in range(6):
                if c.position_mask(self.hold_constants)[j]:
                    if c.constant[j]:
                        out.append((r, k, j))
                    r += 1
            r += int(c.rate_mask(self.fixed_rates, self.hold_constants).sum())
        return out


# ------------------------------------------------------------------ friction
def friction_values(contacts: PhaseContacts, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Friction values and their per-point force Jacobian for world forces ``F`` (n, np, 3) [N].

    Returns ``g`` (n, np, k) and ``dg_dF`` (n, np, k, 3) (each point's values depend on its own force only).
    """
    pc = contacts.point_contact
    ReT = np.swapaxes(contacts.env_rotation[pc], -1, -2)    # (np, 3, 3) d Fl / d F
    mu = contacts.friction[pc]                              # (np,)
    Fl = (ReT @ F[..., None])[..., 0]                       # (n, np, 3) local = R_e^T F
    if contacts.friction_form == "cone":
        fn = Fl[..., 2]
        g = np.stack((-fn, Fl[..., 0] ** 2 + Fl[..., 1] ** 2 - (mu * fn) ** 2), axis=-1)   # (n, np, 2)
        dg_dl = np.zeros(F.shape[:2] + (2, 3))
        dg_dl[..., 0, 2] = -1.0
        dg_dl[..., 1, 0] = 2.0 * Fl[..., 0]
        dg_dl[..., 1, 1] = 2.0 * Fl[..., 1]
        dg_dl[..., 1, 2] = -2.0 * mu ** 2 * fn
        return g, dg_dl @ ReT
    m = mu / np.sqrt(2.0)
    L = np.zeros((pc.size, 4, 3))                           # (np, 4, 3) linear map of the local force
    L[:, [0, 1, 2, 3], [0, 0, 1, 1]] = [1.0, -1.0, 1.0, -1.0]
    L[:, :, 2] = -m[:, None]
    LR = L @ ReT                                            # (np, 4, 3)
    return (LR @ F[..., None])[..., 0], np.broadcast_to(LR, F.shape[:2] + (4, 3))


# ------------------------------------------------------------------ SO(3) helpers
def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrices [w]x of vectors ``w`` (..., 3), shape (..., 3, 3)."""
    z = np.zeros(w.shape[:-1])
    return np.stack((np.stack((z, -w[..., 2], w[..., 1]), -1),
                     np.stack((w[..., 2], z, -w[..., 0]), -1),
                     np.stack((-w[..., 1], w[..., 0], z), -1)), -2)


def log3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotations ``R`` (..., 3, 3), shape (..., 3) [rad]; valid for angles < pi."""
    w = 0.5 * np.stack((R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]), -1)
    s = np.linalg.norm(w, axis=-1)                          # sin(theta)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)       # cos(theta)
    th = np.arctan2(s, c)
    small = s < _SMALL_ANGLE
    factor = np.where(small, 1.0 + th ** 2 / 6.0, th / np.where(small, 1.0, s))
    return factor[..., None] * w


def jlog3(e: np.ndarray) -> np.ndarray:
    """Jacobians of log3 at rotation vectors ``e`` (..., 3), shape (..., 3, 3).

    ``d log3(R exp(d)) = jlog3(log3 R) d`` (inverse right Jacobian of exp3).
    """
    th2 = np.einsum("...i,...i->...", e, e)
    th = np.sqrt(th2)
    small = th < _SMALL_ANGLE
    ths = np.where(small, 1.0, th)
    coef = np.where(small, 1.0 / 12.0 + th2 / 720.0,
                    1.0 / ths ** 2 - (1.0 + np.cos(ths)) / (2.0 * ths * np.sin(ths)))
    K = skew(e)
    return np.eye(3) + 0.5 * K + coef[..., None, None] * (K @ K)


# ------------------------------------------------------------------ kinematic residuals
def contact_residuals(contacts: PhaseContacts, p, R, Jlin, Jang, v, dpdot_dq, domega_dq, *, n_cols=None):
    """Kinematic residuals of the surface frames and their Jacobian with respect to (q, v).

    Per contact (nc) and sample (n): frame position ``p`` (n, nc, 3) [m], rotation ``R`` (n, nc, 3, 3),
    LOCAL_WORLD_ALIGNED Jacobians ``Jlin``, ``Jang`` (n, nc, 3, nv), velocity ``v`` (n, nv) and the
    q-derivatives of the frame's linear and angular velocity ``dpdot_dq``, ``domega_dq`` (n, nc, 3, nv)
    (only used if some contact has a constant component). Returns ``value`` (n, nr) and ``jac``
    (n, nr, n_cols) with columns [q | v | zeros] (``n_cols`` >= 2 nv, default 2 nv), rows as
    :meth:`PhaseContacts.residual_names`.
    """
    n, nc, _, nv = Jlin.shape
    pos, rot, vel, ang = contacts.residual_blocks
    nr = sum(b[0].size for b in contacts.residual_blocks)
    val = np.empty((n, nr))
    jac = np.zeros((n, nr, 2 * nv if n_cols is None else n_cols))
    RtT = contacts.target_rotation_T                                   # (nc, 3, 3)
    Jl = RtT @ Jlin if (pos[0].size or vel[0].size) else None          # (n, nc, 3, nv) target frame
    if pos[0].size:
        e = np.einsum("cij,ncj->nci", RtT, p - contacts.target_position)
        val[:, pos[0]] = e[:, pos[1], pos[2]]
        jac[:, pos[0], :nv] = Jl[:, pos[1], pos[2]]
    if rot[0].size:
        eR = log3(RtT @ R)                                             # (n, nc, 3)
        val[:, rot[0]] = eR[:, rot[1], rot[2]]
        jac[:, rot[0], :nv] = (jlog3(eR) @ (np.swapaxes(R, -1, -2) @ Jang))[:, rot[1], rot[2]]
    if vel[0].size:
        val[:, vel[0]] = np.einsum("ncij,nj->nci", Jl, v)[:, vel[1], vel[2]]
        jac[:, vel[0], :nv] = (RtT @ dpdot_dq)[:, vel[1], vel[2]]
        jac[:, vel[0], nv : 2 * nv] = Jl[:, vel[1], vel[2]]
    if ang[0].size:
        Ja = RtT @ Jang
        val[:, ang[0]] = np.einsum("ncij,nj->nci", Ja, v)[:, ang[1], ang[2]]
        jac[:, ang[0], :nv] = (RtT @ domega_dq)[:, ang[1], ang[2]]
        jac[:, ang[0], nv : 2 * nv] = Ja[:, ang[1], ang[2]]
    return val, jac
