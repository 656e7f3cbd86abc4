"""Contact-force admittance on top of the joint PD replay: the force feedback of HRP-2-class stabilizers.

The default replay (:func:`pipeline.simulation.simulate`, ``controller="pd"``) is joint PD only, the open-loop
setting of the paper's experiment. Under position tracking the planned contact forces are not what the robot
applies: in double support the split of the weight between the feet is set by the stiffness of the legs and of
the ankle bushes, and a limb resting on a table loses its load when the flexible ankles let the body sag. Real
HRP-2 / HRP-4 controllers close a force loop on the contact surfaces' references: *foot force difference control*
(Kajita et al. 2010, "Biped walking stabilization based on linear inverted pendulum tracking", IROS) moves the
feet's height references apart in proportion to the error of the force difference, and *foot damping control*
tilts each foot in proportion to its ankle-torque (CoP) error; Caron et al. 2019 ("Stair climbing stabilization
of the HRP-4 humanoid robot using whole-body admittance control", ICRA) run both on HRP-4 and HRP-2Kai.
``controller="admittance"`` is that scheme, generalised to every contact surface carried by a limb:

For each controlled surface s (a contact surface whose frame a limb of actuated joints carries: the feet
through the legs, the wrists through the arms; the seat sits on the floating base and is not controlled) with
environment normal n_s (its planned contact's target z axis, pointing into the robot) and, for a planar
surface, its frame axes x_s, y_s:

- measured: the normal load f_s = F_s . n_s [N] and the torque tau_s about the surface frame origin [N.m] of
  MuJoCo's contact forces on the surface's pad (the previous step's, as a force sensor's latest sample);
- planned: the planned load f*_s and torque tau*_s (the planned point forces of the surface, their moment about
  the surface frame at the current geometry), scaled by r = sum_s f_s / sum_s f*_s over all planned contacts:
  the planned *distribution* of the measured total. As in foot force difference control, which tracks the
  difference of the foot forces and leaves their sum to the body's dynamics, the sum is not the contacts'
  business (a joint-space offset cannot change m (g + a_z); it would only drift the body's height). Outside
  its planned contacts a surface's target is zero (a swing foot or a wrist still loaded is retracted);
- admittance, with a leak that brings the offsets back to the plan (Caron's vertical drift control)::

      dz_s'     = clip(A_f (f_s - r f*_s) - dz_s / T, +-v_max),        |dz_s| <= z_max        [m]
      theta_s'  = clip(A_t (tau_s - (f_s / f*_s) tau*_s) . (x_s, y_s) - theta_s / T, +-w_max),  |theta| <= theta_max

  dz_s > 0 moves the surface reference away from the environment along n_s (less load); theta_s [rad] tilts a
  planar surface about its x and y axes (a rotation about an axis lowers the torque about it) to bring its CoP to
  the planned one (none while its planned load is < 5 % m g; A_t is 0 by default, see :class:`AdmittanceGains`);
- bush compensation (feed-forward, flexible ankles only): a foot behind an ankle bush of stiffness k (z slide,
  roll and pitch hinges of the sole plate, the robot's parameter file) sinks f*_s / k and tilts tau^a_s / k_ang
  under its planned load, tau^a_s = tau*_s + (p_s - p_a) x F*_s being the planned torque about the hinges'
  anchor p_a (the ankle, not the surface frame origin p_s). That lowers the body (m g / 2k in double support,
  m g / k on one foot) and so presses a swing foot or a wrist into what it should leave or merely touch. The
  planned deflection is added to the offsets (dz_s - f*_s / k, theta_s - tau^a_s / k_ang), as a stabilizer that
  knows its robot's flexibility does;
- waist attitude feedback (the balance layer, on loaded planar surfaces: the feet): each foot carrying >= 5 %
  m g of planned load is tilted by K_a e about its x and y axes, e the waist's attitude error (measured minus
  planned, the IMU's estimate on the robot): a foot flat on the floor tilted by theta relative to the leg turns
  the body by -theta. Why it is needed: on one foot an ankle-torque error eps leans the robot by
  eps / (k_ang - m g h) (k_ang the bush's angular stiffness, m g h the gravity's toppling stiffness, h the CoM
  height), large where k_ang barely exceeds m g h, as on HRP-2 (docs/decisions.md, 2026-12-22 session 13);
  with the feedback the lean is eps / ((1 + K_a) k_ang - m g h). HRP-2's stack-of-tasks stabilizers also feed
  back the flexibility's estimated deflection, there in an LQR state feedback of the CoM and the flexibility
  (stack-of-tasks/sot-stabilizer, FACTS.md S8); K_a = 1 is the full static correction of the measured tilt;
- joint offsets: the surface's displacement (n_s dz_s; and R_s (theta_x, theta_y, 0) for a planar surface:
  6 components with its tangential translation and normal rotation held at zero; a point surface: its 3
  translations) mapped to the limb's joints by a damped least-squares inverse of the MuJoCo site Jacobian
  restricted to them, damped only near a singularity (:func:`filtered_inverse`), and the same map of the
  feedback rates for the velocity reference;
  both are added to the PD references of those joints (``ctrl = q_ref + dq + kv (v_ref + dq') / kp``).

The gains (:class:`AdmittanceGains`) are the published ones (K_a: the full static correction), the same for every
scenario and every surface. With
both admittances zero and no bush compensation (:data:`ZERO_GAINS`) the offsets stay zero and the replay is the
joint PD one, bit for bit. The controller acts from the pre-settling stand on (the stabilizer is on before the
motion is played).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from pipeline import GRAVITY
from pipeline.errors import McsipError

#: Replay controllers: name -> how the verdict names it.
CONTROLLERS = {"pd": "joint PD", "admittance": "joint PD + contact-force admittance"}


@dataclass(frozen=True, kw_only=True)
class AdmittanceGains:
    """Gains of the contact-force admittance (module docstring); the same for every scenario and surface.

    ``force`` is the normal-force admittance of Caron's HRP-4 / HRP-2Kai stabilizer
    (stephane-caron/lipm_walking_controller, etc/LIPMWalking.conf.cmake, robot ``hrp2_drc``: ``dfz`` 1e-4 s/kg);
    its foot CoP admittance is 0.01 rad/(N.m.s), but ``cop`` is 0 by default: there, foot damping control tracks
    the ZMP that the DCM feedback asks for; tracking the *plan's* CoP without that balance layer is positive
    feedback on the body's lean (a body leaning forward moves the CoP forward, the foot rotates to bring it back,
    the body leans further), measured in docs/decisions.md (2026-12-17, the replay's admittance). ``leak_time``
    is the inverse of its 1 Hz vertical-drift-control frequency, ``max_rate`` its
    bound on the foot damping control's angular velocity (``MAX_FDC_R*_VEL`` = 0.2 rad/s, applied here to the
    translation too, in m/s). The offset bounds are the travel of the ankle bush (robots/hrp2/params.yaml:
    +-20 mm, +-10 deg): a correction larger than the foot's own compliance is no longer a force correction.
    ``dls_damping`` is lambda of :func:`filtered_inverse`, in m (and rad): its gain on a Jacobian singular value s
    is 1 / s above lambda (exact) and s / lambda^2 below, at most 1 / lambda = 20 rad/m, so a 1 cm correction asks
    at most 0.2 rad of a limb near a singularity (a stretched knee, where a leg cannot lengthen: the correction is
    then mostly lost, as it physically must be; a linearisation there would ask for large joint offsets that
    shorten the leg). ``attitude`` is K_a of the waist attitude feedback (module docstring), 1: the stance
    ankles take back the whole measured tilt; 0 turns it off.
    """

    force: float = 1.0e-4          # A_f [m/(N.s)] normal-force admittance
    cop: float = 0.0               # A_t [rad/(N.m.s)] surface-torque (CoP) admittance, planar surfaces (off)
    leak_time: float = 1.0         # T [s] the offsets' return to the plan
    max_rate: float = 0.2          # v_max [m/s], w_max [rad/s]
    max_offset: float = 0.02       # z_max [m]
    max_tilt: float = 0.1745       # theta_max [rad] (10 deg)
    dls_damping: float = 0.05      # lambda [m, rad]
    attitude: float = 1.0          # K_a [rad/rad] waist attitude feedback on the loaded planar surfaces
    # Compensate the ankle bushes' deflection under the planned loads (feed-forward, see the module docstring).
    bush_compensation: bool = True
    # Track the planned distribution of the measured total (True), or the planned loads themselves (False).
    distribution: bool = True

    def as_dict(self) -> dict:
        """JSON-able."""
        return asdict(self)


#: No feedback and no compensation: the replay is the joint PD one.
ZERO_GAINS = AdmittanceGains(force=0.0, cop=0.0, attitude=0.0, bush_compensation=False)


def check_controller(name: str) -> str:
    """``name`` if it is a replay controller, else a :class:`McsipError` naming the valid ones."""
    if name not in CONTROLLERS:
        raise McsipError(f"unknown replay controller {name!r}; valid: {', '.join(CONTROLLERS)}")
    return name


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b of two (k, 3) arrays (np.cross's axis handling costs more than the product at this size,
    once per surface and simulation step)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def filtered_inverse(J: np.ndarray, rhs: np.ndarray, damping: float) -> np.ndarray:
    """``J^+ rhs`` by a damped least-squares inverse whose damping acts only on small singular values:
    with J = U diag(s) V^T, ``V diag(g(s)) U^T rhs``, g(s) = s / (s^2 + lambda_s^2), lambda_s^2 = max(0, lambda^2
    - s^2), i.e. g(s) = 1 / s for s >= lambda and s / lambda^2 below (Maciejewski & Klein 1988's numerical
    filtering). Why not plain damped least squares, s / (s^2 + lambda^2): it also shrinks well-conditioned
    directions whose singular value is a few lambda, such as a bent leg's lengthening (docs/decisions.md,
    2026-12-22 session 13). ``J`` (m, n) [m/rad or rad/rad], ``rhs`` (m, k), ``damping`` lambda; returns (n, k)."""
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    gain = s / np.maximum(s, damping) ** 2
    return Vt.T @ (gain[:, None] * (U.T @ rhs))


def _limb_dofs(model, index, surface: int) -> np.ndarray:
    """The dof addresses of the actuated joints between surface ``surface``'s body and the first ancestor body
    that also carries another contact surface (the limb: a leg up to the waist, an arm up to the chest)."""
    bodies = [int(b) for b in index.surface_body]

    def ancestors(b):
        out = []
        while b > 0:
            out.append(b)
            b = int(model.body_parentid[b])
        return out

    others = [set(ancestors(b)) for j, b in enumerate(bodies) if j != surface]
    actuated = {int(a): i for i, a in enumerate(index.joint_dof)}
    dofs = []
    for b in ancestors(bodies[surface]):
        if any(b in o for o in others):
            break
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            adr = int(model.jnt_dofadr[j])
            if adr in actuated:
                dofs.append(adr)
    return np.array(sorted(dofs), dtype=int)


class Admittance:
    """The controller's state and step (module docstring) for one rollout of ``ref`` in ``model``.

    ``scenario`` gives the planned contacts' normals, ``spec`` (the robot's) the surface of each planned contact
    point (``ref.point_forces``); ``weight`` = m g [N] (the planned loads are not rescaled to the measured total
    while their sum is below 5 % of it). :meth:`offsets` is called once per step with the MuJoCo data after the
    previous step and the sample index; it returns the (nu,) control offset to add to the PD control.
    """

    def __init__(self, model, index, ref, scenario, spec, *, weight: float, gains: AdmittanceGains = AdmittanceGains()):
        import mujoco

        from pipeline.sim.fidelity import planned_contacts

        self.model, self.index, self.ref, self.gains = model, index, ref, gains
        self.weight = float(weight)
        ns = len(index.surfaces)
        surfaces = tuple(index.surfaces)
        if tuple(ref.surfaces) != surfaces or ref.point_forces is None:
            raise ValueError("the reference must come from load_reference for this scene's robot")
        # normals (n, ns, 3): the planned contact's target z; outside contacts the nearest planned one's (else z)
        contact = planned_contacts(scenario, ref.phase_start, ref.t, surfaces)         # (n, ns)
        names = list(scenario.contacts)
        z_of = np.array([scenario.contacts[c].target.rotation()[:, 2] for c in names]).reshape(-1, 3)
        normal = np.tile([0.0, 0.0, 1.0], (ref.n, ns, 1))
        for i in range(ns):
            on = np.flatnonzero(contact[:, i] >= 0)
            if on.size:
                nearest = on[np.clip(np.searchsorted(on, np.arange(ref.n)), 0, on.size - 1)]
                prev = on[np.clip(np.searchsorted(on, np.arange(ref.n), side="right") - 1, 0, on.size - 1)]
                pick = np.where(np.abs(prev - np.arange(ref.n)) <= np.abs(nearest - np.arange(ref.n)), prev, nearest)
                normal[:, i] = z_of[contact[pick, i]]
        self.contact, self.normal = contact, normal
        # planned point forces -> surfaces; MuJoCo sites of the points
        of_frame = {p.name: surfaces.index(s.name) for s in spec.surfaces for p in s.points}
        self.point_site = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, p.partition(".")[2])
                                    for p in ref.point_names], dtype=int)
        self.point_surface = np.array([of_frame.get(p.partition(".")[2], -1) for p in ref.point_names], dtype=int)
        self.planar = np.array([np.sum(self.point_surface == i) >= 3 for i in range(ns)])
        self.dofs = [_limb_dofs(model, index, i) for i in range(ns)]
        self.controlled = np.array([d.size > 0 for d in self.dofs])
        act_of_dof = {int(a): i for i, a in enumerate(index.joint_dof)}
        self.actuators = [np.array([act_of_dof[int(a)] for a in d], dtype=int) for d in self.dofs]
        # passive springs of the surface's own body (an ankle bush: z slide, roll and pitch hinges) [N/m, N.m/rad]
        # and the joint whose anchor the bush's hinges turn about (-1: none)
        self.bush = np.zeros((ns, 3))
        self.hinge = np.full(ns, -1)
        for i in range(ns):
            b = int(index.surface_body[i])
            for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
                if model.jnt_stiffness[j] <= 0:
                    continue
                if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                    self.bush[i, 0] = model.jnt_stiffness[j]
                elif model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
                    axis = model.jnt_axis[j]
                    self.bush[i, 1 if abs(axis[0]) >= abs(axis[1]) else 2] = model.jnt_stiffness[j]
                    self.hinge[i] = j
        self.compensated = self.controlled & (self.bush[:, 0] > 0) & gains.bush_compensation
        self.kv_over_kp = (-model.actuator_biasprm[:, 2]) / model.actuator_gainprm[:, 0]
        self.dz = np.zeros(ns)
        self.theta = np.zeros((ns, 2))
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._slot = index.geom_slot

    # ------------------------------------------------------------------------------------------------ sensing
    def measured(self, d) -> tuple[np.ndarray, np.ndarray]:
        """Per surface: the contact force on the robot [N] (ns, 3) and its torque about the surface frame
        origin [N.m] (ns, 3), world frame, from the data's current contacts."""
        ns = len(self.index.surfaces)
        F, M = np.zeros((ns, 3)), np.zeros((ns, 3))
        nc = d.ncon
        if not nc:
            return F, M
        con = d.contact
        g = con.geom
        s1, s2 = self._slot[g[:, 0]], self._slot[g[:, 1]]
        robot_is_1 = s1 >= 0
        slot = np.where(robot_is_1, s1, s2)
        keep = (slot >= 0) & (slot < ns) & (con.efc_address >= 0)
        if not keep.any():
            return F, M
        adr = con.efc_address[keep]
        f_local = d.efc_force[adr[:, None] + np.arange(3)]
        frame = con.frame[keep].reshape(-1, 3, 3)
        f_world = np.einsum("cij,ci->cj", frame, f_local)                    # on geom2
        f_robot = np.where(robot_is_1[keep, None], -f_world, f_world)
        sl = slot[keep]
        site = d.site_xpos[self.index.surface_site[sl]]
        np.add.at(F, sl, f_robot)
        np.add.at(M, sl, _cross(con.pos[keep] - site, f_robot))
        return F, M

    def planned(self, d, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Per surface: the planned force (ns, 3) [N] and its torque about the surface frame origin (ns, 3)
        [N.m] at sample k, world frame, the point lever arms taken at the data's current geometry."""
        ns = len(self.index.surfaces)
        F, M = np.zeros((ns, 3)), np.zeros((ns, 3))
        f = self.ref.point_forces[k]                                          # (P, 3)
        ok = (self.point_surface >= 0) & (self.point_site >= 0)
        sl = self.point_surface[ok]
        arm = d.site_xpos[self.point_site[ok]] - d.site_xpos[self.index.surface_site[sl]]
        np.add.at(F, sl, f[ok])
        np.add.at(M, sl, _cross(arm, f[ok]))
        return F, M

    def bush_compensation(self, d, R, Fp, Mp, f_plan, planned) -> tuple[np.ndarray, np.ndarray]:
        """The bushes' deflection under the planned loads, pre-applied (module docstring): (ns,) normal offsets
        -f*_s / k [m] (toward the environment) and (ns, 2) tilts -tau^a_s / k_ang [rad] about the surface x, y
        axes; zero for surfaces without a compensated bush. ``R`` (ns, 3, 3) surface frames, ``Fp``, ``Mp`` (ns, 3)
        the planned forces and their torques about the surface frame origins, ``f_plan`` (ns,) the planned
        normal loads, ``planned`` (ns,) in a planned contact."""
        ff_z, ff_t = np.zeros(len(self.dz)), np.zeros_like(self.theta)
        c = self.compensated
        if not c.any():
            return ff_z, ff_t
        ff_z[c] = -f_plan[c] / self.bush[c, 0]
        # the planned torque about the hinges' anchor (the ankle, which need not be under the sole centre),
        # M_anchor = M_site + (p_site - p_anchor) x F
        site = d.site_xpos[self.index.surface_site]
        anchor = np.where((self.hinge >= 0)[:, None], d.xanchor[np.maximum(self.hinge, 0)], site)
        tp = np.einsum("sij,si->sj", R[:, :, :2], Mp + _cross(site - anchor, Fp))
        with np.errstate(divide="ignore", invalid="ignore"):
            ff_t[c] = np.where(planned[c, None], -tp[c] / self.bush[c, 1:], 0.0)
        return ff_z, ff_t

    def attitude_error(self, d, k: int, R: np.ndarray, light: np.ndarray) -> np.ndarray:
        """(ns, 2) [rad]: the waist's attitude error e = rotvec(R_waist R*_waist(k)^T) (world frame) about each
        planar controlled surface's x and y axes (``R`` (ns, 3, 3) their frames); zero for the other surfaces
        and where the planned load is light (``light`` (ns,))."""
        import mujoco

        r = self.index.root_qpos
        x, y, z, w = self.ref.base_quat[k]
        q_err, e = np.empty(4), np.empty(3)
        mujoco.mju_mulQuat(q_err, d.qpos[r + 3:r + 7], np.array([w, -x, -y, -z]))     # q q*^-1, wxyz
        mujoco.mju_quat2Vel(e, q_err, 1.0)                                              # its rotation vector
        out = np.einsum("sij,i->sj", R[:, :, :2], e)
        out[light | ~self.planar | ~self.controlled] = 0.0
        return out

    # ------------------------------------------------------------------------------------------------ control
    def offsets(self, d, k: int) -> np.ndarray:
        """Advance the admittance by one step at sample k; the (nu,) control offset dq + kv dq' / kp [rad]."""
        import mujoco

        g, dt = self.gains, self.ref.dt
        nu = self.model.nu
        out = np.zeros(nu)
        if (g.force == 0.0 and g.cop == 0.0 and g.attitude == 0.0 and not self.compensated.any() and not self.dz.any()
                and not self.theta.any()):
            return out
        k = min(k, self.ref.n - 1)
        n = self.normal[k]                                                    # (ns, 3)
        F, M = self.measured(d)
        Fp, Mp = self.planned(d, k)
        planned = self.contact[k] >= 0
        f_meas = np.einsum("ij,ij->i", F, n)
        f_plan = np.where(planned, np.einsum("ij,ij->i", Fp, n), 0.0)
        total_plan = f_plan.sum()
        r = 1.0
        if g.distribution and total_plan > 0.05 * self.weight:
            r = f_meas[planned | (f_meas > 0)].sum() / total_plan
        e_f = f_meas - r * f_plan
        R = d.site_xmat[self.index.surface_site].reshape(-1, 3, 3)            # (ns, 3, 3) surface frames
        # torque target: the planned CoP at the measured load (the planned torque scaled by f_s / f*_s); none
        # where the planned load is light (its CoP is then ill-defined)
        light = ~planned | (f_plan < 0.05 * self.weight)
        scale = np.where(light, 0.0, f_meas / np.where(light, 1.0, f_plan))
        e_t = np.einsum("sij,si->sj", R[:, :, :2], M - scale[:, None] * Mp)                      # (ns, 2)
        e_t[light] = 0.0
        leak = 1.0 / g.leak_time if g.leak_time > 0 else 0.0
        rate_z = np.clip(g.force * e_f - leak * self.dz, -g.max_rate, g.max_rate)
        rate_t = np.clip(g.cop * e_t - leak * self.theta, -g.max_rate, g.max_rate)
        rate_t[~self.planar] = 0.0
        rate_z[~self.controlled] = 0.0
        rate_t[~self.controlled] = 0.0
        self.dz = np.clip(self.dz + dt * rate_z, -g.max_offset, g.max_offset)
        self.theta = np.clip(self.theta + dt * rate_t, -g.max_tilt, g.max_tilt)
        ff_z, ff_t = self.bush_compensation(d, R, Fp, Mp, f_plan, planned)
        if g.attitude:
            ff_t = ff_t + g.attitude * self.attitude_error(d, k, R, light)
        for i in np.flatnonzero(self.controlled):
            z_i, t_i = self.dz[i] + ff_z[i], self.theta[i] + ff_t[i]
            if z_i == 0.0 and not t_i.any() and rate_z[i] == 0.0 and not rate_t[i].any():
                continue
            mujoco.mj_jacSite(self.model, d, self._jacp, self._jacr, int(self.index.surface_site[i]))
            cols = self.dofs[i]
            if self.planar[i]:
                J = np.vstack([self._jacp[:, cols], self._jacr[:, cols]])
                dx = np.concatenate([n[i] * z_i, R[i, :, :2] @ t_i])
                dxr = np.concatenate([n[i] * rate_z[i], R[i, :, :2] @ rate_t[i]])
            else:
                J = self._jacp[:, cols]
                dx, dxr = n[i] * z_i, n[i] * rate_z[i]
            sol = filtered_inverse(J, np.stack([dx, dxr], axis=1), g.dls_damping)          # (nd, 2)
            a = self.actuators[i]
            out[a] += sol[:, 0] + self.kv_over_kp[a] * sol[:, 1]
        return out


def make_controller(name: str, model, index, ref, *, scenario=None, gains: AdmittanceGains = AdmittanceGains()):
    """The controller object of ``name`` for one rollout: None for "pd", an :class:`Admittance` otherwise
    (which needs the ``scenario`` of the plan; the weight is the scene robot's, waist subtree)."""
    from robots import robot_spec

    check_controller(name)
    if name == "pd":
        return None
    if scenario is None:
        raise McsipError("the admittance controller needs the plan's scenario (its contacts' normals)")
    spec = robot_spec(scenario.robot)
    weight = float(model.body_subtreemass[model.body(spec.root_link).id]) * GRAVITY
    return Admittance(model, index, ref, scenario, spec, weight=weight, gains=gains)
