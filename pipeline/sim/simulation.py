"""Open-loop execution of a plan in MuJoCo: joint PD tracking, 1 kHz recording, contact events, metrics.

As on HRP-2 in Lengagne et al. 2013, Section 6.3: every joint tracks the planned position and velocity with a
PD law (``tau = kp (q_ref - q) + kv (v_ref - v)``, the gains of the robot's parameter file), without torque
feedforward unless asked (``feedforward=True`` adds the planned torques), without any balance feedback; the
floating base is free and starts at the plan's first state.

``simulate(..., controller="admittance")`` adds the contact-force admittance of :mod:`pipeline.sim.admittance` (the
force feedback of HRP-2-class stabilizers) to the PD references; the default ``"pd"`` is the paper's setting.

Pieces (pure functions except :func:`simulate`):

- :func:`load_reference`: the optimizer's ``trajectory.npz`` (:func:`pipeline.trajectory.plan.export_trajectory`) on the
  simulation grid, checked against the robot; forces grouped per robot contact surface.
- :func:`initial_state`: the plan's first state in MuJoCo coordinates at the equilibrium of the PD law and the
  springs: joints sagged under the planned torques, ankle bushes deflected under the planned contact forces
  (without it the run would start with a drop of about 7 mm and a 60 % force spike).
- :func:`simulate`: the rollout, after standing 0.5 s at that state (as the robot does before the motion is
  played); every step records the state, the actuator torques and the raw contacts, aggregated afterwards
  into a :class:`Recording` (per-surface contact wrenches, unplanned contacts).
- :func:`contact_intervals`, :func:`contact_events`, :func:`evaluate`, :func:`compare_runs`: contact events
  against the plan (timing, missing and extra contacts, foot hops after contact creation, contacts released
  while planned, e.g. the hand at the end), tracking, force and torque errors.

Conventions: world frame z up; forces are those the environment applies on the robot [N], world frame;
surface torques are about the surface frame origin, world frame [N.m]; quaternions are stored xyzw like the
trajectory (MuJoCo's own wxyz only in ``qpos``).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from pipeline import GRAVITY
from pipeline.errors import ArtifactError, SimulationError

#: Keys a trajectory file must hold.
TRAJECTORY_KEYS = ("t", "q", "v", "tau", "joint_names", "contact_forces", "contact_active", "contact_points",
                   "phase_start")

#: The robot starts this much lower than planned [m]: the static penetration of the contacts under the
#: weight (pipeline/sim/mjscene.py), so that the planned contacts hold from the first step.
CONTACT_SINK = 1e-4

#: Time the robot stands at the plan's first state before the recorded run starts [s] (see :func:`simulate`).
PRESETTLE = 0.5


class SimulationDiverged(SimulationError):
    """The rollout produced non-finite or absurd values; ``recording`` holds what was recorded before."""

    def __init__(self, message: str, recording: "Recording"):
        super().__init__(message)
        self.recording = recording


# ----------------------------------------------------------------------------------------------------------------
# Settings
# ----------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Bounds:
    """Thresholds of the checks (all reported in ``simulate.json``)."""

    # The robot fell if its waist is lower than planned by more than this [m] ...
    fall_height: float = 0.20
    # ... or its waist orientation is off the plan by more than this [deg].
    fall_tilt_deg: float = 30.0
    # Simulated time after a fall before the rollout stops [s].
    after_fall: float = 0.5
    # A surface is in contact when its total normal force exceeds this [N] (about 1 % of HRP-2's weight).
    contact_force: float = 5.0
    # Contact and no-contact stretches shorter than this are merged into their neighbours [s].
    debounce: float = 0.005
    # A simulated event matches a planned one of the same surface and kind within this delay [s].
    event_window: float = 0.3
    # Releases and re-creations within this time after a touchdown are hops, and conversely retouches [s].
    hop_window: float = 0.5
    # ... if the surface rises by this much meanwhile [m]; otherwise the force only dipped (chatter).
    hop_lift: float = 0.0005
    # Errors are measured from this time on [s] (0: the pre-settling of simulate() removes the start transient).
    settle: float = 0.0
    # A contact of the plan's final phase is held if its surface is in contact (after the debounce) over the
    # last this much of the run [s]: 250 samples, longer than any bounce seen at a touchdown (< 0.1 s) and
    # shorter than the 1 s default hold of `mcsip simulate`, so that it judges the resting state.
    end_window: float = 0.25
    # A planned contact is unreachable if its robot pad is farther than this from every environment body at
    # some planned configuration of its stretch [m]: 4x the 0.5 mm contact tolerance of the SIP (README), far
    # below the 20 mm pads; the simulated robot cannot lean on such a contact, it falls or drifts instead.
    contact_gap: float = 0.002


# ----------------------------------------------------------------------------------------------------------------
# Reference
# ----------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Reference:
    """A planned motion on the simulation grid (``n`` samples every ``dt``), the last state held after its end."""

    source: Path
    dt: float                      # [s] simulation step
    duration: float                # [s] end of the plan (the hold follows)
    t: np.ndarray                  # (n,) [s]
    base_xyz: np.ndarray           # (n, 3) [m] waist position, world
    base_quat: np.ndarray          # (n, 4) waist orientation, xyzw
    base_velocity: np.ndarray      # (6,) at t = 0: linear (world) [m/s], angular (waist frame) [rad/s]
    q: np.ndarray                  # (n, nj) [rad] actuated joints, robot (SoT) order
    v: np.ndarray                  # (n, nj) [rad/s]
    tau: np.ndarray                # (n, nj) [N.m]
    joint_names: tuple[str, ...]   # (nj,)
    surfaces: tuple[str, ...]      # robot contact surfaces (spec order)
    force: np.ndarray              # (n, ns, 3) [N] planned force on the robot per surface, world
    active: np.ndarray             # (n, ns) bool, a contact of the surface is planned
    point_names: tuple[str, ...]   # (P,) "CONTACT.frame" of the trajectory
    point_force: np.ndarray        # (P, 3) [N] planned point forces at t = 0 (initial bush deflection)
    phase_start: np.ndarray        # (K+1,) [s]
    phase_contacts: list = field(default_factory=list)   # K lists of contact names
    point_forces: np.ndarray | None = None   # (n, P, 3) [N] planned point forces on the grid (the admittance's)
    # the robot's parts the metrics name (robots.params.RobotSpec): knees right then left (Fig. 6), the legs'
    # joints (SoT order), the surfaces a seated robot rests on (the ``seated`` verdict of :func:`evaluate`)
    knee_joints: tuple[str, ...] = ()
    leg_joints: tuple[str, ...] = ()
    seat_surfaces: tuple[str, ...] = ()

    @property
    def n(self) -> int:
        return self.t.size


def _interp(t_new: np.ndarray, t: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Linear interpolation of the rows of Y (len(t), ...) at t_new, held constant outside [t0, t_end]."""
    if t.size == 1:
        return np.repeat(Y[:1], t_new.size, axis=0)
    j = np.clip(np.searchsorted(t, t_new, side="right") - 1, 0, t.size - 2)
    w = np.clip((t_new - t[j]) / (t[j + 1] - t[j]), 0.0, 1.0).reshape((-1,) + (1,) * (Y.ndim - 1))
    return Y[j] * (1.0 - w) + Y[j + 1] * w


def load_reference(path: Path, spec, *, dt: float, hold: float = 0.0, scenario=None) -> Reference:
    """Read ``trajectory.npz`` and sample it every ``dt`` [s], the final state held for ``hold`` [s] more.

    :class:`~pipeline.errors.ArtifactError` if the file is missing (naming the command that writes it), is
    not a trajectory, does not match the robot ``spec`` (joint or contact-point names) or, with ``scenario``,
    refers to contacts the scenario does not define.
    """
    from pipeline.model.robot import freeflyer_model

    from pipeline.artifacts import producer_command, read_npz

    scen = scenario.name if scenario is not None else "SCENARIO"
    producer = producer_command(path, default=f"mcsip optimize {scen}")
    raw = read_npz(Path(path), TRAJECTORY_KEYS, what="trajectory", producer=producer)

    names = tuple(str(n) for n in raw["joint_names"])
    expected = spec.joint_names
    if set(names) != set(expected) or len(names) != len(expected):
        lacking = [n for n in expected if n not in names]
        unknown = [n for n in names if n not in expected]
        raise ArtifactError(
            f"trajectory {path} does not match robot {spec.name!r}: joints missing: {', '.join(lacking) or '-'}; "
            f"unknown: {', '.join(unknown) or '-'} (the trajectory has {len(names)} joints, the robot "
            f"{len(expected)}); rerun `{producer}`")
    nj = len(expected)
    t, q, v, tau = (np.asarray(raw[k], dtype=float) for k in ("t", "q", "v", "tau"))
    N = t.size
    shapes = {"q": (N, 7 + nj), "v": (N, 6 + nj), "tau": (N, nj)}
    for key, shape in shapes.items():
        if raw[key].shape != shape:
            raise ArtifactError(f"trajectory {path}: {key} has shape {raw[key].shape}, expected {shape} for "
                                f"{spec.name!r} (free-flyer q = xyz + quaternion xyzw + {nj} joints)")
    if N < 1 or np.any(np.diff(t) <= 0) or abs(t[0]) > 1e-9:
        raise ArtifactError(f"trajectory {path}: times must start at 0 and increase")
    for key in ("t", "q", "v", "tau", "contact_forces"):
        if not np.all(np.isfinite(raw[key])):
            raise ArtifactError(f"trajectory {path}: {key} holds non-finite values")

    # Contact points -> robot surfaces.
    point_names, surfaces, forces, surf_force, surf_active = _surface_forces(raw, spec, scenario, path, producer, N)

    # Resample on the simulation grid; hold the final state.
    T = float(t[-1])
    n = int(round(T / dt)) + int(round(hold / dt)) + 1
    tg = np.arange(n) * dt
    ff = freeflyer_model(spec.name)
    order = [names.index(j) for j in expected]
    base_quat = _interp(tg, t, q[:, 3:7])
    base_quat /= np.linalg.norm(base_quat, axis=1, keepdims=True)
    vj = _interp(tg, t, v[:, ff.v_index])
    vj[tg > T + 1e-12] = 0.0
    prev = np.clip(np.searchsorted(t, tg + 1e-9, side="right") - 1, 0, N - 1)
    x, y, zq, w = q[0, 3:7]
    R0 = _quat_to_matrix(np.array([w, x, y, zq]))
    base_v0 = np.concatenate([R0 @ v[0, :3], v[0, 3:6]])
    try:
        phase_contacts = json.loads(str(raw["phase_contacts"])) if "phase_contacts" in raw else []
    except ValueError:
        raise ArtifactError(f"trajectory {path}: phase_contacts is not JSON: rerun `{producer}`") from None
    return Reference(
        source=path, dt=dt, duration=T, t=tg, base_xyz=_interp(tg, t, q[:, :3]), base_quat=base_quat,
        base_velocity=base_v0, q=_interp(tg, t, q[:, ff.q_index]), v=vj, tau=_interp(tg, t, tau[:, order]),
        joint_names=expected, surfaces=surfaces, force=_interp(tg, t, surf_force), active=surf_active[prev],
        point_names=point_names, point_force=forces[0], phase_start=np.asarray(raw["phase_start"], dtype=float),
        phase_contacts=phase_contacts, point_forces=_interp(tg, t, forces), knee_joints=spec.knee_joints,
        leg_joints=spec.leg_joints, seat_surfaces=spec.seat_surfaces)


def _surface_forces(raw, spec, scenario, path, producer: str, N: int):
    """The trajectory's contact points mapped to the robot's surfaces: ``(point_names, surfaces, forces (N, P, 3),
    surface forces (N, ns, 3) [N] world, surface active (N, ns))``; an :class:`ArtifactError` for a point the robot
    does not have, a contact the scenario does not define, or arrays of the wrong shape."""
    point_names = tuple(str(p) for p in raw["contact_points"])
    of_frame = {p.name: s.name for s in spec.surfaces for p in s.points}
    surfaces = tuple(s.name for s in spec.surfaces)
    cols = []
    for p in point_names:
        contact, _, frame = p.partition(".")
        if frame not in of_frame:
            raise ArtifactError(f"trajectory {path}: contact point {p!r} is not a contact point of robot "
                                f"{spec.name!r} (valid frames: {', '.join(sorted(of_frame))})")
        if scenario is not None and contact not in scenario.contacts:
            raise ArtifactError(f"trajectory {path} has contact {contact!r}, which scenario {scenario.name!r} "
                                f"does not define (contacts: {', '.join(scenario.contacts)}): rerun "
                                f"`{producer}`")
        cols.append(surfaces.index(of_frame[frame]))
    forces = np.asarray(raw["contact_forces"], dtype=float)          # (N, P, 3)
    active = np.asarray(raw["contact_active"], dtype=bool)           # (N, P)
    if forces.shape != (N, len(point_names), 3) or active.shape != (N, len(point_names)):
        raise ArtifactError(f"trajectory {path}: contact_forces / contact_active shapes {forces.shape} / "
                            f"{active.shape} do not match {N} samples and {len(point_names)} points")
    ns = len(surfaces)
    M = np.zeros((len(point_names), ns))
    M[np.arange(len(point_names)), cols] = 1.0
    surf_force = np.einsum("npk,ps->nsk", forces, M)                   # (N, ns, 3)
    surf_active = (active.astype(float) @ M) > 0                       # (N, ns)
    return point_names, surfaces, forces, surf_force, surf_active


def _quat_to_matrix(wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = wxyz
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _tilt_deg(quat_a: np.ndarray, quat_b: np.ndarray) -> np.ndarray:
    """Rotation angle between orientations (n, 4) given in the same convention [deg]."""
    dot = np.clip(np.abs(np.sum(quat_a * quat_b, axis=-1)), 0.0, 1.0)
    return np.degrees(2.0 * np.arccos(dot))


# ----------------------------------------------------------------------------------------------------------------
# Initial state
# ----------------------------------------------------------------------------------------------------------------


def _rigid_fit(S: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimizing sum |R S_i + t - P_i|^2 (Kabsch); points (n, 3), n >= 1."""
    cs, cp = S.mean(axis=0), P.mean(axis=0)
    if len(S) < 3:
        return np.eye(3), cp - cs
    U, _, Vt = np.linalg.svd((S - cs).T @ (P - cp))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cp - R @ cs


def initial_state(model, index, ref: Reference, *, feedforward: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo ``(qpos, qvel)`` of the plan's first state, at the equilibrium of the PD law and the springs.

    As on the robot, which stands under its joint PD before the motion starts: each joint starts deflected
    by ``(tau_ff - tau_plan) / kp`` from the plan (its PD sag under the planned torques at t = 0; none with
    the feedforward), and the waist is moved rigidly so that the contact points planned at t = 0 stay where
    the plan puts them (least squares). With flexible ankles each bush starts at its static deflection under
    the planned forces of its foot (``k q = F`` for the vertical slide, ``k q = M`` about the roll and pitch
    axes through the bush origin, ankle frame) and the robot is lowered by the mean compression of the loaded
    feet. Always lowered by :data:`CONTACT_SINK` more. Velocities: the plan's.
    """
    import mujoco

    from robots.mjcf import bush_joint_names

    d = mujoco.MjData(model)
    r = index.root_qpos
    qpos = model.qpos0.copy()
    qpos[r:r + 3] = ref.base_xyz[0]
    x, y, z, w = ref.base_quat[0]
    qpos[r + 3:r + 7] = [w, x, y, z]
    qpos[index.joint_qpos] = ref.q[0]
    qvel = np.zeros(model.nv)
    qvel[index.root_dof:index.root_dof + 6] = ref.base_velocity
    qvel[index.joint_dof] = ref.v[0]

    # contact points loaded at t = 0 (MuJoCo sites are named like the planner's frames)
    sites, forces = [], []
    for name, f in zip(ref.point_names, ref.point_force):
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name.partition(".")[2])
        if sid >= 0 and np.any(f):
            sites.append(sid)
            forces.append(f)
    kp = model.actuator_gainprm[:, 0]
    sag = (0.0 if feedforward else -ref.tau[0]) / kp                        # (nu,) [rad]
    if sites:
        d.qpos[:] = qpos
        mujoco.mj_kinematics(model, d)
        planned = d.site_xpos[sites].copy()
        qpos[index.joint_qpos] = ref.q[0] + sag
        d.qpos[:] = qpos
        mujoco.mj_kinematics(model, d)
        R, t = _rigid_fit(d.site_xpos[sites], planned)
        qpos[r:r + 3] = R @ qpos[r:r + 3] + t
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R.reshape(9))
        mujoco.mju_mulQuat(quat, quat, qpos[r + 3:r + 7].copy())
        qpos[r + 3:r + 7] = quat / np.linalg.norm(quat)
    qpos[r + 2] -= CONTACT_SINK
    if not index.bush_qpos:
        return qpos, qvel
    d.qpos[:] = qpos
    mujoco.mj_kinematics(model, d)
    sinks = []
    for side, adr in index.bush_qpos.items():
        plate = index.bush_body[side]
        o, R = d.xpos[plate], d.xmat[plate].reshape(3, 3)
        F, M = np.zeros(3), np.zeros(3)
        for sid, f in zip(sites, forces):
            if model.site_bodyid[sid] == plate:
                F += f
                M += np.cross(d.site_xpos[sid] - o, f)
        if F @ R[:, 2] <= 1.0:
            continue
        F_loc, M_loc = R.T @ F, R.T @ M
        w_loc = R.T @ np.array([0.0, 0.0, -model.body_mass[plate] * GRAVITY])
        jids = [model.joint(name).id for name in bush_joint_names(side)]
        k = model.jnt_stiffness[jids]
        deflection = np.array([(F_loc[2] + w_loc[2]) / k[0], M_loc[0] / k[1], M_loc[1] / k[2]])
        qpos[adr] = np.clip(deflection, model.jnt_range[jids, 0], model.jnt_range[jids, 1])
        sinks.append(qpos[adr[0]])
    if sinks:
        qpos[r + 2] -= float(np.mean(sinks))
    return qpos, qvel


def planned_qpos(model, index, ref: Reference, k: int) -> np.ndarray:
    """MuJoCo ``qpos`` of the planned state at reference sample k (base pose and joints; bushes undeflected)."""
    qpos = model.qpos0.copy()
    r = index.root_qpos
    qpos[r:r + 3] = ref.base_xyz[k]
    x, y, z, w = ref.base_quat[k]
    qpos[r + 3:r + 7] = [w, x, y, z]                  # trajectory xyzw -> MuJoCo wxyz
    qpos[index.joint_qpos] = ref.q[k]
    return qpos


def plan_contact_gaps(model, index, ref: Reference, *, bounds: Bounds = Bounds(), every: float = 0.01) -> dict:
    """Whether the plan's contacts can physically be made: pad-to-environment distances at the planned states.

    For every planned contact stretch of every surface (over the plan, not the hold), the signed distance
    [m] between the surface's pad geom and the nearest environment geom (``mujoco.mj_geomDistance``; < 0:
    penetration) at the planned configuration (bushes undeflected, no PD sag), every ``every`` [s] and at the
    stretch's last sample. The planner's contact constraints only fix the surface frame's pose components
    (e.g. a wrist's height, its x, y free): nothing there keeps the point on the environment body's face, so
    a contact planned beside the table is "feasible" for the planner and the audit, and the simulated robot,
    which cannot lean on air, falls.

    Returns ``{"stretches": [...], "unreachable": [...], "tolerance_m": bounds.contact_gap}``; each stretch
    has ``surface``, ``t_start``, ``t_end`` [s], ``max_gap_mm`` (its worst sample), ``t_worst`` [s],
    ``nearest`` (the environment body nearest to the pad then) and ``min_gap_mm``; ``unreachable`` lists the
    stretches whose ``max_gap_mm`` exceeds ``bounds.contact_gap``.
    """
    import mujoco

    d = mujoco.MjData(model)
    env = np.array(sorted(index.env_geoms), dtype=int)
    n_plan = min(ref.n, int(round(ref.duration / ref.dt)) + 1)
    step = max(1, int(round(every / ref.dt)))
    distmax = 1.0                                   # [m] mj_geomDistance returns this when farther
    stretches = []
    for i, s in enumerate(ref.surfaces):
        pad = model.geom(f"{s}_pad").id
        for a, b in _runs(ref.active[:n_plan, i]):
            ks = sorted(set(range(a, b, step)) | {b - 1})
            gaps = np.empty(len(ks))
            nearest = []
            for j, k in enumerate(ks):
                d.qpos[:] = planned_qpos(model, index, ref, k)
                mujoco.mj_kinematics(model, d)
                dist = np.array([mujoco.mj_geomDistance(model, d, pad, int(g), distmax, None) for g in env])
                gaps[j] = dist.min()
                nearest.append(index.env_geoms[int(env[int(np.argmin(dist))])])
            w = int(np.argmax(gaps))
            stretches.append({"surface": s, "t_start": round(float(ref.t[a]), 4), "t_end": round(float(ref.t[b - 1]), 4),
                              "max_gap_mm": round(1e3 * float(gaps[w]), 2), "t_worst": round(float(ref.t[ks[w]]), 4),
                              "nearest": nearest[w], "min_gap_mm": round(1e3 * float(gaps.min()), 2)})
    unreachable = [st for st in stretches if st["max_gap_mm"] > 1e3 * bounds.contact_gap]
    return {"stretches": stretches, "unreachable": unreachable, "tolerance_m": bounds.contact_gap}


# ----------------------------------------------------------------------------------------------------------------
# Rollout
# ----------------------------------------------------------------------------------------------------------------


@dataclass
class Recording:
    """One simulated run, sampled every ``dt`` (sample k: the state at t_k and the forces acting at t_k)."""

    ankles: str                    # "flexible" or "rigid"
    feedforward: bool
    t: np.ndarray                  # (n,) [s]
    qpos: np.ndarray               # (n, nq) MuJoCo qpos (replay, video)
    base_xyz: np.ndarray           # (n, 3) [m]
    base_quat: np.ndarray          # (n, 4) xyzw
    joint_q: np.ndarray            # (n, nj) [rad], robot joint order
    joint_v: np.ndarray            # (n, nj) [rad/s]
    tau: np.ndarray                # (n, nj) [N.m] actuator torques (PD + feedforward, clipped at the limits)
    bush: np.ndarray               # (n, 6) r z, roll, pitch, l z, roll, pitch [m, rad]; (n, 0) if rigid
    surfaces: tuple[str, ...]      # (ns,)
    wrench: np.ndarray             # (n, ns, 6) force [N] and torque about the surface frame [N.m], world
    normal_force: np.ndarray       # (n, ns) [N] sum of the contact normal forces of each surface
    surface_xyz: np.ndarray        # (n, ns, 3) [m] surface frame origins
    bodies: tuple[str, ...]        # (nb,) robot collision bodies
    body_normal_force: np.ndarray  # (n, nb) [N] unplanned contacts (collision capsules on the environment)
    body_envs: dict                # body -> sorted environment bodies it touched
    penetration: np.ndarray        # (n,) [m] deepest contact penetration
    wall_time: float               # [s] rollout time
    completed: bool                # ran to the end (not stopped after a fall or a divergence)
    stop_reason: str = ""
    controller: str = "pd"         # pipeline.sim.admittance.CONTROLLERS key
    # (n, ns, 3) the admittance's offsets per surface: normal dz [m], tilts about the surface x, y [rad]; None
    # for the joint PD replay
    offsets: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.t.size

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays for ``atomic_write_npz`` (names as in the docstring of the fields)."""
        extra = {} if self.offsets is None else {"offsets": self.offsets}
        return {**extra, "t": self.t, "qpos": self.qpos, "base_xyz": self.base_xyz, "base_quat": self.base_quat,
                "joint_q": self.joint_q, "joint_v": self.joint_v, "tau": self.tau, "bush": self.bush,
                "surfaces": np.array(self.surfaces), "wrench": self.wrench, "normal_force": self.normal_force,
                "surface_xyz": self.surface_xyz, "bodies": np.array(self.bodies),
                "body_normal_force": self.body_normal_force, "penetration": self.penetration,
                "meta": np.array(json.dumps({"ankles": self.ankles, "feedforward": self.feedforward,
                                             "controller": self.controller,
                                             "completed": self.completed, "stop_reason": self.stop_reason,
                                             "body_envs": self.body_envs, "wall_time_s": self.wall_time}))}


#: MuJoCo warnings after which it resets the data, and what they mean.
_BAD = {"mjWARN_BADQPOS": "positions", "mjWARN_BADQVEL": "velocities", "mjWARN_BADQACC": "accelerations"}


def simulate(model, index, ref: Reference, *, feedforward: bool = False, bounds: Bounds = Bounds(),
             presettle: float = PRESETTLE, progress: Callable[[float, float, float], None] | None = None,
             progress_every: float = 2.0, max_speed: float = 1e3, controller: str = "pd", scenario=None,
             gains=None) -> Recording:
    """Track ``ref`` under joint PD from its first state; returns the :class:`Recording`.

    ``controller``: ``"pd"`` (the default, the paper's open-loop replay) or ``"admittance"``: the contact-force
    admittance of :mod:`pipeline.sim.admittance` adds offsets to the PD references of the limbs in contact, from the
    measured vs planned contact wrenches; it needs the plan's ``scenario``; ``gains`` an
    :class:`~pipeline.sim.admittance.AdmittanceGains` (None: the published defaults). An unknown name is a
    :class:`~pipeline.errors.McsipError`.

    The robot starts at :func:`initial_state`; if the plan starts at rest (speeds < 1e-3), it first stands
    for ``presettle`` [s] tracking the first sample (as the robot stands under its PD before the motion is
    played), so that the contact penetrations and the force distribution on the contact points settle; the
    recording starts after, at t = 0.

    Stops ``bounds.after_fall`` after a fall (the recording is then shorter than ``ref``).
    :class:`SimulationDiverged` (a :class:`~pipeline.errors.SimulationError`) with the time and the cause if
    MuJoCo rejects the state (non-finite or huge position, velocity or acceleration) or a speed exceeds
    ``max_speed`` [m/s or rad/s]; it carries the recording up to that step. ``progress(t, T, wall)`` is
    called every ``progress_every`` simulated seconds.
    """
    import mujoco

    from pipeline.sim.admittance import AdmittanceGains, make_controller

    if abs(model.opt.timestep - ref.dt) > 1e-12:
        raise ValueError(f"reference step {ref.dt} s differs from the model's {model.opt.timestep} s")
    ctl = make_controller(controller, model, index, ref, scenario=scenario,
                          gains=AdmittanceGains() if gains is None else gains)
    d, ctrl = _start(model, index, ref, ctl, feedforward=feedforward, presettle=presettle)
    n, dt = ref.n, ref.dt
    qpos = np.empty((n, model.nq))
    qvel = np.empty((n, model.nv))
    tau = np.empty((n, model.nu))
    sites = np.empty((n, len(index.surfaces), 3))
    contacts = ([], [], [], [], [], [])     # per step with contacts: step, geoms, frames, forces, positions, depths
    bad = [getattr(mujoco.mjtWarning, w) for w in _BAD]     # indices in d.warning
    fall_at, stop_reason, diverged = None, "", None
    offsets = None if ctl is None else np.zeros((n, len(index.surfaces), 3))
    t_wall = time.perf_counter()
    next_report = progress_every
    k_end = n
    for k in range(n):
        qpos[k] = d.qpos
        qvel[k] = d.qvel
        if ctl is None:
            d.ctrl[:] = ctrl[k]
        else:
            d.ctrl[:] = ctrl[k] + ctl.offsets(d, k)
            offsets[k, :, 0], offsets[k, :, 1:] = ctl.dz, ctl.theta
        mujoco.mj_step(model, d)
        tau[k] = d.actuator_force
        sites[k] = d.site_xpos[index.surface_site]
        _log_contacts(d, k, contacts)
        diverged = _rejected(d, k, dt, bad)
        if diverged:
            k_end = k
            break
        if k % 20 == 0:
            diverged = _too_fast(d, k, dt, max_speed)
            if diverged:
                k_end = k + 1
                break
            if fall_at is None and _fallen(ref, index, d, k, bounds):
                fall_at = (k + 1) * dt
            elif fall_at is not None and (k + 1) * dt >= fall_at + bounds.after_fall:
                k_end = k + 1
                stop_reason = f"stopped {bounds.after_fall} s after the fall at t = {fall_at:.3f} s"
                break
        if progress is not None and (k + 1) * dt >= next_report:
            progress((k + 1) * dt, ref.t[-1], time.perf_counter() - t_wall)
            next_report += progress_every
    rec = _assemble(model, index, ref, k_end, qpos, qvel, tau, sites, contacts, feedforward,
                    time.perf_counter() - t_wall, completed=k_end == n, stop_reason=diverged or stop_reason)
    rec.controller = controller
    rec.offsets = None if offsets is None else offsets[:k_end].copy()
    if diverged:
        raise SimulationDiverged(f"simulation diverged: {diverged}; kept {k_end} samples ({k_end * dt:.3f} s)", rec)
    return rec


def _start(model, index, ref: Reference, ctl, *, feedforward: bool, presettle: float) -> tuple[object, np.ndarray]:
    """``(data, ctrl)``: MuJoCo data at the replay's first state (:func:`initial_state`; stood on for
    ``presettle`` [s] by :func:`_stand` if the plan starts at rest, speeds < 1e-3) and the joint PD controls of
    every sample, (n, nu) (:func:`robots.mjcf.pd_control`; with the planned torques if ``feedforward``)."""
    import mujoco

    from robots.mjcf import pd_control

    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = initial_state(model, index, ref, feedforward=feedforward)
    kp = model.actuator_gainprm[:, 0].copy()
    kv = -model.actuator_biasprm[:, 2].copy()
    ctrl = pd_control(ref.q, ref.v, kp, kv, ref.tau if feedforward else None)      # (n, nu)
    if presettle > 0 and np.abs(ref.v[0]).max() < 1e-3 and np.abs(ref.base_velocity).max() < 1e-3:
        _stand(model, index, ref, d, ctrl[0], ctl, presettle, feedforward)
    mujoco.mj_forward(model, d)
    return d, ctrl


def _rejected(d, k: int, dt: float, bad: list) -> str | None:
    """Why MuJoCo reset the data during step ``k`` (its clock went back: it found a bad position, velocity or
    acceleration; ``bad`` the indices of those warnings in ``d.warning``), or None if it did not."""
    if d.time >= (k + 0.5) * dt:
        return None
    cause = next((_BAD[w] for w, i in zip(_BAD, bad) if d.warning[i].number > 0), "state")
    return f"MuJoCo rejected the state (bad {cause}: non-finite or huge) at t = {k * dt:.3f} s"


def _too_fast(d, k: int, dt: float, max_speed: float) -> str | None:
    """Why the state after step ``k`` is a divergence (a speed non-finite or above ``max_speed`` [m/s or rad/s]),
    or None."""
    speed = np.abs(d.qvel).max()
    if np.isfinite(speed) and speed <= max_speed:
        return None
    return f"speeds reached {speed:.3g} (> {max_speed:g} m/s or rad/s) at t = {(k + 1) * dt:.3f} s"


def _fallen(ref: Reference, index, d, k: int, bounds: Bounds) -> bool:
    """The robot has fallen after step ``k``: its waist more than ``bounds.fall_height`` [m] below the plan's
    (at the next sample) or tilted more than ``bounds.fall_tilt_deg`` from it."""
    n, r = ref.n, index.root_qpos
    z_err = ref.base_xyz[k + 1 if k + 1 < n else k, 2] - d.qpos[r + 2]
    tilt = _tilt_deg(d.qpos[r + 3:r + 7], ref.base_quat[min(k + 1, n - 1), [3, 0, 1, 2]])     # xyzw -> wxyz
    return bool(z_err > bounds.fall_height or tilt > bounds.fall_tilt_deg)


def _log_contacts(d, k: int, log: tuple) -> None:
    """Append step ``k``'s MuJoCo contacts (if any) to ``log`` (step, geom pairs, contact frames, forces in the
    contact frame, positions, distances: lists of arrays, :func:`_assemble` reads them)."""
    nc = d.ncon
    if nc:
        con = d.contact
        step, geom, frame, force, pos, dist = log
        step.append(np.full(nc, k))
        geom.append(con.geom.copy())
        frame.append(con.frame.copy())
        force.append(d.efc_force[con.efc_address[:, None] + np.arange(3)])
        pos.append(con.pos.copy())
        dist.append(con.dist.copy())


def _stand(model, index, ref: Reference, d, ctrl0: np.ndarray, ctl, duration: float, feedforward: bool) -> None:
    """Stand ``duration`` [s] tracking the plan's first state (``ctrl0``, plus the stabilizer's offsets if ``ctl``:
    it is on while the robot stands before the motion), then set the clock to 0. :class:`SimulationDiverged`
    (with an empty recording) if MuJoCo rejects the state."""
    import mujoco

    dt = ref.dt
    d.ctrl[:] = ctrl0
    for k in range(int(round(duration / dt))):
        if ctl is not None:
            d.ctrl[:] = ctrl0 + ctl.offsets(d, 0)
        mujoco.mj_step(model, d)
        if d.time < (k + 0.5) * dt:   # MuJoCo reset the data: it found a bad state
            raise SimulationDiverged(
                f"simulation diverged while standing at the plan's first state, {duration - k * dt:.3f} s "
                f"before t = 0 (MuJoCo rejected the state)", _empty_recording(model, index, ref, feedforward))
    d.time = 0.0


def _empty_recording(model, index, ref, feedforward) -> Recording:
    return _assemble(model, index, ref, 0, np.zeros((0, model.nq)), np.zeros((0, model.nv)), np.zeros((0, model.nu)),
                     np.zeros((0, len(index.surfaces), 3)), ([], [], [], [], [], []), feedforward, 0.0,
                     completed=False, stop_reason="diverged before t = 0")


def _assemble(model, index, ref, n, qpos, qvel, tau, sites, contacts, feedforward, wall, *, completed,
              stop_reason) -> Recording:
    """Per-surface wrenches and unplanned contacts from the raw contacts of the first n steps."""
    ns, nb = len(index.surfaces), len(index.bodies)
    r = index.root_qpos
    wrench = np.zeros((n, ns, 6))
    normal = np.zeros((n, ns + nb))
    penetration = np.zeros(n)
    body_envs: dict[str, set] = {}
    con_step, con_geom, con_frame, con_f, con_pos, con_dist = contacts
    if con_step:
        step = np.concatenate(con_step)
        keep = step < n
        step = step[keep]
        geom = np.concatenate(con_geom)[keep]
        frame = np.concatenate(con_frame)[keep].reshape(-1, 3, 3)           # rows: normal, tangent 1, tangent 2
        f_local = np.concatenate(con_f)[keep]
        pos = np.concatenate(con_pos)[keep]
        dist = np.concatenate(con_dist)[keep]
        f_world = np.einsum("cij,ci->cj", frame, f_local)                   # force on geom2, world
        s1, s2 = index.geom_slot[geom[:, 0]], index.geom_slot[geom[:, 1]]
        robot_is_1 = s1 >= 0
        slot = np.where(robot_is_1, s1, s2)
        env_geom = np.where(robot_is_1, geom[:, 1], geom[:, 0])
        f_robot = np.where(robot_is_1[:, None], -f_world, f_world)
        ok = slot >= 0
        step, slot, f_robot, pos, fn, env_geom = step[ok], slot[ok], f_robot[ok], pos[ok], f_local[ok, 0], env_geom[ok]
        np.add.at(normal, (step, slot), fn)
        np.maximum.at(penetration, step, np.maximum(-dist[ok], 0.0))
        on_surface = slot < ns
        ss, sl = step[on_surface], slot[on_surface]
        fs = f_robot[on_surface]
        torque = np.cross(pos[on_surface] - sites[ss, sl], fs)
        np.add.at(wrench, (ss, sl), np.concatenate([fs, torque], axis=1))
        for b, g in set(zip(slot[~on_surface].tolist(), env_geom[~on_surface].tolist())):
            body_envs.setdefault(index.bodies[b - ns], set()).add(index.env_geoms.get(g, str(g)))
    quat = qpos[:n, r + 3:r + 7]
    bush = (np.concatenate([qpos[:n, a] for a in index.bush_qpos.values()], axis=1) if index.bush_qpos
            else np.zeros((n, 0)))
    return Recording(
        ankles="rigid" if not index.bush_qpos else "flexible", feedforward=feedforward, t=ref.t[:n].copy(),
        qpos=qpos[:n].copy(), base_xyz=qpos[:n, r:r + 3].copy(), base_quat=quat[:, [1, 2, 3, 0]].copy(),
        joint_q=qpos[:n, index.joint_qpos].copy(), joint_v=qvel[:n, index.joint_dof].copy(), tau=tau[:n].copy(),
        bush=bush, surfaces=index.surfaces, wrench=wrench, normal_force=normal[:, :ns].copy(),
        surface_xyz=sites[:n].copy(), bodies=index.bodies, body_normal_force=normal[:, ns:].copy(),
        body_envs={b: sorted(e) for b, e in sorted(body_envs.items())}, penetration=penetration,
        wall_time=wall, completed=completed, stop_reason=stop_reason)


# ----------------------------------------------------------------------------------------------------------------
# Contact events
# ----------------------------------------------------------------------------------------------------------------


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def contact_intervals(active: np.ndarray, *, min_samples: int = 1) -> list[tuple[int, int]]:
    """Contact stretches [start, end) of a boolean series, after removing contact blips and then gaps shorter
    than ``min_samples``, also at the ends of the series (chatter of one contact is one stretch)."""
    a = np.asarray(active, dtype=bool).copy()
    if min_samples > 1:
        for s, e in _runs(a):
            if e - s < min_samples:
                a[s:e] = False
        if a.any():
            for s, e in _runs(~a):
                if e - s < min_samples:   # a short gap, also at either end (contact building up at t = 0)
                    a[s:e] = True
    return _runs(a)


def contact_events(t: np.ndarray, intervals_by_surface: dict[str, list[tuple[int, int]]]) -> list[dict]:
    """Creation and release events, time ordered: a stretch starting after t[0] is a creation at its first
    sample, one ending before t[-1] a release at its first sample without contact."""
    events = []
    for s, intervals in intervals_by_surface.items():
        for a, b in intervals:
            if a > 0:
                events.append({"surface": s, "kind": "creation", "t": round(float(t[a]), 4)})
            if b < t.size:
                events.append({"surface": s, "kind": "release", "t": round(float(t[b]), 4)})
    return sorted(events, key=lambda e: (e["t"], e["surface"], e["kind"]))


def compare_events(ref: Reference, rec: Recording, bounds: Bounds = Bounds()) -> dict:
    """Simulated contact events against the planned ones.

    Each planned event is matched to the first simulated event of the same surface and kind within
    ``bounds.event_window`` of it. After a matched event, the unmatched simulated events of that surface within
    ``bounds.hop_window`` (and before its next planned event) that come in pairs are bounces: after a
    creation, release-creation pairs are *hops* (flight time, lift of the surface frame above its
    touchdown height) if the surface rose by ``bounds.hop_lift``, else *chatter* (the force dipped under
    the threshold); after a release, creation-release pairs are *retouches*. What remains is ``extra``;
    an extra release while the surface is planned in contact is also listed in ``released_while_planned``
    (with the time it touched again, or None). ``end``: for each surface planned or simulated in contact at
    the last sample, both states and the time of its last release.
    """
    n, t, dt = rec.n, rec.t, ref.dt
    ms = max(1, int(round(bounds.debounce / dt)))
    sim_iv = {s: contact_intervals(rec.normal_force[:, i] > bounds.contact_force, min_samples=ms)
              for i, s in enumerate(rec.surfaces)}
    plan_iv = {s: _runs(ref.active[:n, i]) for i, s in enumerate(rec.surfaces)}
    planned = contact_events(t, plan_iv)
    simulated = contact_events(t, sim_iv)
    used = [False] * len(simulated)
    matched, missing, hops, retouches = [], [], [], []
    for e in planned:
        cands = [j for j, s in enumerate(simulated)
                 if not used[j] and s["surface"] == e["surface"] and s["kind"] == e["kind"]
                 and abs(s["t"] - e["t"]) <= bounds.event_window]
        if not cands:
            missing.append(e)
            continue
        best = cands[0]              # the first touchdown (or lift-off); what follows are bounces
        used[best] = True
        t_sim = simulated[best]["t"]
        matched.append({"surface": e["surface"], "kind": e["kind"], "t_planned": e["t"], "t_simulated": t_sim,
                        "delay_s": round(t_sim - e["t"], 4)})
        bounce = _bounces(e, t_sim, planned, simulated, used, rec, dt, bounds)
        (hops if e["kind"] == "creation" else retouches).append(bounce)
    extra = [s for j, s in enumerate(simulated) if not used[j]]
    released = []
    for s in extra:
        k = min(int(round(s["t"] / dt)), n - 1)
        if s["kind"] == "release" and ref.active[k, rec.surfaces.index(s["surface"])]:
            back = next((c["t"] for c in extra if c["surface"] == s["surface"] and c["kind"] == "creation"
                         and c["t"] > s["t"]), None)
            released.append({"surface": s["surface"], "t_release": s["t"], "t_recontact": back})
    return {"planned": planned, "simulated": simulated, "matched": matched, "missing": missing, "extra": extra,
            "hops": hops, "retouches": retouches, "released_while_planned": released,
            "end": _end_states(ref, rec, sim_iv)}


def _bounces(e: dict, t_sim: float, planned: list[dict], simulated: list[dict], used: list[bool], rec: Recording,
             dt: float, bounds: Bounds) -> dict:
    """The bounces after the planned event ``e``, matched to the simulated one at ``t_sim`` [s]: the pairs of
    unmatched simulated events of its surface within ``bounds.hop_window`` after it and before the surface's next
    planned event (marked in ``used``). After a creation: hops (flight time, largest lift of the surface above
    its touchdown height) or chatter (a lift under ``bounds.hop_lift``); after a release: retouches (time in
    contact, largest normal force)."""
    n = rec.n
    t_next = min((p["t"] for p in planned if p["surface"] == e["surface"] and p["t"] > e["t"]), default=np.inf)
    until = min(t_sim + bounds.hop_window, t_next)
    after = [j for j, s in enumerate(simulated) if not used[j] and s["surface"] == e["surface"]
             and t_sim < s["t"] < until]
    pairs = [(after[i], after[i + 1]) for i in range(0, len(after) - 1, 2)]
    i_s = rec.surfaces.index(e["surface"])
    k_touch = min(int(round(t_sim / dt)), n - 1)
    count, chatter, duration, lift, peak = 0, 0, 0.0, 0.0, 0.0
    for a, b in pairs:
        used[a] = used[b] = True
        ka, kb = int(round(simulated[a]["t"] / dt)), int(round(simulated[b]["t"] / dt))
        if e["kind"] == "creation":
            rise = float(np.max(rec.surface_xyz[ka:kb + 1, i_s, 2] - rec.surface_xyz[k_touch, i_s, 2]))
            if rise < bounds.hop_lift:      # the force dipped under the threshold, the surface stayed put
                chatter += 1
                continue
            lift = max(lift, rise)
        else:
            peak = max(peak, float(np.max(rec.normal_force[ka:kb + 1, i_s])))
        count += 1
        duration += simulated[b]["t"] - simulated[a]["t"]
    if e["kind"] == "creation":
        return {"surface": e["surface"], "t_planned": e["t"], "t_touchdown": t_sim, "hops": count,
                "flight_s": round(duration, 4), "max_lift_mm": round(1e3 * lift, 3), "chatter": chatter}
    return {"surface": e["surface"], "t_planned": e["t"], "t_release": t_sim,
            "retouches": count, "contact_s": round(duration, 4), "max_force_N": round(peak, 2)}


def _end_states(ref: Reference, rec: Recording, sim_iv: dict[str, list[tuple[int, int]]]) -> dict:
    """For each surface planned or simulated in contact at the last sample: both states and the time [s] of its
    last simulated release (None if it is still in contact or never touched); ``sim_iv`` the simulated contact
    intervals per surface (sample ranges)."""
    n, end = rec.n, {}
    for i, s in enumerate(rec.surfaces):
        planned_end, sim_end = bool(ref.active[n - 1, i]), bool(sim_iv[s] and sim_iv[s][-1][1] == n)
        if planned_end or sim_end:
            last_release = None if sim_end or not sim_iv[s] else round(float(rec.t[sim_iv[s][-1][1]]), 4)
            end[s] = {"planned": planned_end, "simulated": sim_end, "released_at_s": last_release}
    return end


def final_contacts(ref: Reference, rec: Recording, bounds: Bounds = Bounds()) -> dict:
    """The contacts of the plan's final phase against those the simulated robot rests on at the end of the run.

    ``planned``: the surfaces planned in contact at the reference's last sample (the final phase, held after
    the plan's end); ``held``: those of them in contact (after the ``bounds.debounce``) over the last
    ``bounds.end_window`` [s] of the recording; ``released``: the others, each with the time its last contact
    ended (None: never touched), e.g. the paper's left hand leaving the table at the end; ``extra``: surfaces
    in contact over that window though not planned at the end; ``seat_planned``: the final phase has a
    contact on a seat surface of the robot (``ref.seat_surfaces``).
    """
    n, dt = rec.n, ref.dt
    ms = max(1, int(round(bounds.debounce / dt)))
    w = max(1, min(n, int(round(bounds.end_window / dt))))
    planned, held, released, extra = [], [], [], []
    for i, s in enumerate(rec.surfaces):
        iv = contact_intervals(rec.normal_force[:, i] > bounds.contact_force, min_samples=ms) if n else []
        on = bool(iv) and iv[-1][1] == n and iv[-1][0] <= n - w
        if bool(ref.active[-1, i]):
            planned.append(s)
            if on:
                held.append(s)
            else:
                last = next((b for a, b in reversed(iv) if b < n), None) if iv else None
                released.append({"surface": s, "t_release": None if last is None else round(float(rec.t[last]), 4)})
        elif on:
            extra.append(s)
    return {"planned": planned, "held": held, "released": released, "extra": extra,
            "seat_planned": any(s in ref.seat_surfaces for s in planned), "window_s": bounds.end_window}


def end_verdicts(final: dict, *, completed: bool, fell: bool,
                 seat_surfaces: tuple[str, ...]) -> tuple[bool | None, bool]:
    """``(seated, ended_in_planned_contacts)`` of a run from its :func:`final_contacts` (see :func:`evaluate`):
    both need the run completed without a fall; ``seated`` (None without a planned seat contact) needs every
    planned contact on one of the robot's ``seat_surfaces`` held, ``ended_in_planned_contacts`` every planned
    final contact."""
    upright = bool(completed) and not fell
    seated = (upright and all(s in final["held"] for s in final["planned"] if s in seat_surfaces)
              if final["seat_planned"] else None)
    return seated, upright and not final["released"]


# ----------------------------------------------------------------------------------------------------------------
# Metrics
# ----------------------------------------------------------------------------------------------------------------


def _rms(x, axis=None) -> float | np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def evaluate(ref: Reference, rec: Recording, *, total_mass: float, torque_limit: np.ndarray,
             bounds: Bounds = Bounds()) -> dict:
    """The metrics of one run against its plan (the per-run entry of ``simulate.json``).

    Errors are over ``bounds.settle <= t <= t_end`` (the hold included, against the held final state):
    ``tracking`` joints [rad] and waist [m, deg]; ``contact_forces`` per surface planned or touched: vertical
    force error RMS / max [N] (and RMS in % of the weight), 3-D force error RMS / max, planned and simulated
    peaks; ``total_vertical_force`` error; ``knee_torque`` per knee; ``torque`` all joints and saturation;
    ``events`` (:func:`compare_events`): planned and simulated creations/releases, ``matched`` with their
    delay, ``missing``, ``extra``, ``hops`` after each planned creation, ``retouches`` after each planned
    release, ``released_while_planned`` (e.g. the hand leaving the table) and the contact state at the
    ``end``; ``unplanned_contacts`` of the collision bodies (capsules touching the environment).

    Verdicts on the end of the run (:func:`final_contacts` in ``final_contacts``):
    ``ended_in_planned_contacts``: the run completed without a fall and every contact of the plan's final
    phase is held over the last ``bounds.end_window``; ``seated`` (None if the final phase has no contact on a
    seat surface, ``ref.seat_surfaces``): the run completed without a fall and the seat contact is held at the end.
    ``seated`` does not require the other final contacts: the paper's robot sat although its left hand had
    left the table (``final_contacts.released`` says which contacts were lost, and when).
    """
    n = rec.n
    sel = rec.t >= bounds.settle
    if not sel.any():
        sel = np.ones(n, dtype=bool)
    weight = total_mass * GRAVITY
    z_err = ref.base_xyz[:n, 2] - rec.base_xyz[:, 2]
    tilt = _tilt_deg(rec.base_quat, ref.base_quat[:n])
    fell_mask = (z_err > bounds.fall_height) | (tilt > bounds.fall_tilt_deg)
    fall_time = float(rec.t[np.argmax(fell_mask)]) if fell_mask.any() else None
    tracking = _tracking_metrics(ref, rec, sel, tilt)
    forces, total = _force_metrics(ref, rec, sel, weight, bounds)
    knee, torque = _torque_metrics(ref, rec, sel, torque_limit)
    unplanned = _unplanned_body_contacts(ref, rec, bounds)
    final = final_contacts(ref, rec, bounds)
    seated, ended = end_verdicts(final, completed=rec.completed, fell=fall_time is not None,
                                 seat_surfaces=ref.seat_surfaces)
    return {
        "ankles": rec.ankles, "feedforward": rec.feedforward, "controller": rec.controller,
        "fell": fall_time is not None, "fall_time_s": fall_time,
        "seated": seated, "ended_in_planned_contacts": ended, "final_contacts": final,
        "completed": rec.completed, "stop_reason": rec.stop_reason, "simulated_s": round(float(rec.t[-1]), 4),
        "max_height_drop_m": round(float(max(z_err.max(), 0.0)), 5), "max_tilt_deg": round(float(tilt.max()), 4),
        "final_base_xyz": [round(float(x), 5) for x in rec.base_xyz[-1]],
        "wall_time_s": round(rec.wall_time, 3),
        "real_time_factor": round(float(rec.t[-1] + ref.dt) / max(rec.wall_time, 1e-9), 2),
        "max_penetration_mm": round(float(1e3 * rec.penetration.max()), 3),
        "tracking": tracking, "contact_forces": forces, "total_vertical_force": total, "knee_torque": knee,
        "torque": torque, "events": compare_events(ref, rec, bounds), "unplanned_contacts": unplanned,
    }


def _tracking_metrics(ref: Reference, rec: Recording, sel: np.ndarray, tilt: np.ndarray) -> dict:
    """Joint [rad] and waist [m, deg] tracking errors over the samples ``sel`` (bool, (n,)); ``tilt`` (n,) [deg]
    the waist's orientation error of every sample."""
    n = rec.n
    qerr = rec.joint_q - ref.q[:n]
    jmax = np.abs(qerr[sel]).max(axis=0)
    perr = np.linalg.norm(rec.base_xyz - ref.base_xyz[:n], axis=1)
    return {
        "joint_rms_rad": round(float(_rms(qerr[sel])), 6),
        "joint_max_rad": round(float(jmax.max()), 6),
        "joint_max_name": ref.joint_names[int(np.argmax(jmax))],
        "leg_rms_rad": round(float(_rms(qerr[sel][:, [ref.joint_names.index(j) for j in ref.leg_joints]])), 6),
        "base_position_rms_m": round(float(_rms(perr[sel])), 5),
        "base_position_max_m": round(float(perr[sel].max()), 5),
        "base_orientation_rms_deg": round(float(_rms(tilt[sel])), 4),
        "base_orientation_max_deg": round(float(tilt[sel].max()), 4),
    }


def _force_metrics(ref: Reference, rec: Recording, sel: np.ndarray, weight: float,
                   bounds: Bounds) -> tuple[dict, dict]:
    """``(per surface, total)`` contact-force errors over the samples ``sel``: per surface planned or touched
    (normal force > ``bounds.contact_force``), the vertical error RMS / max [N] and RMS in % of ``weight`` [N],
    the 3-D error RMS / max and the planned and simulated vertical peaks; the total vertical force's error."""
    n = rec.n
    forces = {}
    for i, s in enumerate(rec.surfaces):
        if not (ref.active[:n, i].any() or (rec.normal_force[:, i] > bounds.contact_force).any()):
            continue
        fp, fs = ref.force[:n, i][sel], rec.wrench[:, i, :3][sel]
        ez = fs[:, 2] - fp[:, 2]
        e3 = np.linalg.norm(fs - fp, axis=1)
        forces[s] = {"fz_rms_error_N": round(float(_rms(ez)), 3), "fz_max_error_N": round(float(np.abs(ez).max()), 3),
                     "fz_rms_error_weight_pct": round(float(100 * _rms(ez) / weight), 3),
                     "force_rms_error_N": round(float(_rms(e3)), 3), "force_max_error_N": round(float(e3.max()), 3),
                     "planned_fz_max_N": round(float(fp[:, 2].max()), 3),
                     "simulated_fz_max_N": round(float(fs[:, 2].max()), 3)}
    fz_sim = rec.wrench[:, :, 2].sum(axis=1)
    fz_plan = ref.force[:n, :, 2].sum(axis=1)
    total = {"fz_rms_error_N": round(float(_rms((fz_sim - fz_plan)[sel])), 3),
             "fz_max_error_N": round(float(np.abs(fz_sim - fz_plan)[sel].max()), 3),
             "weight_N": round(weight, 3)}
    return forces, total


def _torque_metrics(ref: Reference, rec: Recording, sel: np.ndarray,
                    torque_limit: np.ndarray) -> tuple[dict, dict]:
    """``(knees, all joints)`` torque errors [N m] over the samples ``sel``: per knee joint the error RMS / max
    and the planned and simulated peaks; for all joints the error RMS and the fraction of samples at which each
    joint is saturated (|tau| >= 0.999 ``torque_limit``, (nu,) [N m]), listed where > 0."""
    n = rec.n
    terr = rec.tau - ref.tau[:n]
    knee = {}
    for j in ref.knee_joints:
        c = ref.joint_names.index(j)
        knee[j] = {"rms_error_Nm": round(float(_rms(terr[sel, c])), 3),
                   "max_error_Nm": round(float(np.abs(terr[sel, c]).max()), 3),
                   "planned_max_abs_Nm": round(float(np.abs(ref.tau[:n][sel, c]).max()), 3),
                   "simulated_max_abs_Nm": round(float(np.abs(rec.tau[sel, c]).max()), 3)}
    saturated = (np.abs(rec.tau) >= 0.999 * np.asarray(torque_limit)[None, :]).mean(axis=0)
    torque = {"rms_error_Nm": round(float(_rms(terr[sel])), 3),
              "saturated_fraction": {j: round(float(f), 4) for j, f in zip(ref.joint_names, saturated) if f > 0}}
    return knee, torque


def _unplanned_body_contacts(ref: Reference, rec: Recording, bounds: Bounds) -> list[dict]:
    """The robot's collision bodies (capsules, not contact surfaces) that touched the environment with more than
    ``bounds.contact_force`` [N]: first time [s], time in contact [s], largest normal force [N]."""
    unplanned = []
    for b, name in enumerate(rec.bodies):
        fn = rec.body_normal_force[:, b]
        on = fn > bounds.contact_force
        if on.any():
            unplanned.append({"body": name, "environment": rec.body_envs.get(name, []),
                              "t_first": round(float(rec.t[np.argmax(on)]), 4),
                              "duration_s": round(float(on.sum() * ref.dt), 4),
                              "max_force_N": round(float(fn.max()), 2)})
    return unplanned


def final_summary(m: dict) -> str:
    """One run's final contacts in words: "3/4 (l_wrist released at 5.41 s)"."""
    f = m["final_contacts"]
    lost = ", ".join(f"{r['surface']} " + (f"released at {r['t_release']:.2f} s" if r["t_release"] is not None
                                           else "never touched") for r in f["released"])
    return f"{len(f['held'])}/{len(f['planned'])}" + (f" ({lost})" if lost else "")


def compare_runs(flexible: dict, rigid: dict) -> list[str]:
    """What differs between the flexible- and the rigid-ankle runs, one sentence each."""
    out = []

    def fell(m):
        return f"fell at {m['fall_time_s']:.2f} s" if m["fell"] else "stayed up"

    out.append(f"balance: flexible {fell(flexible)}, rigid {fell(rigid)}")
    if flexible.get("seated") is not None or rigid.get("seated") is not None:
        yes = {True: "seated", False: "NOT seated", None: "no seat contact planned"}
        out.append(f"end of the run: flexible {yes[flexible.get('seated')]}, rigid {yes[rigid.get('seated')]}")
    out.append(f"final contacts held: flexible {final_summary(flexible)}; rigid {final_summary(rigid)}")
    for name, m in (("flexible", flexible), ("rigid", rigid)):
        hops = [h for h in m["events"]["hops"] if h["hops"]]
        if hops:
            desc = "; ".join(f"{h['surface']} at {h['t_planned']:.2f} s: {h['hops']} hop(s), "
                             f"{1e3 * h['flight_s']:.0f} ms in the air, lift {h['max_lift_mm']:.1f} mm" for h in hops)
        else:
            desc = "none"
        out.append(f"hops at contact creation, {name}: {desc}")
    for name, m in (("flexible", flexible), ("rigid", rigid)):
        rel = m["events"]["released_while_planned"]
        desc = "; ".join(f"{r['surface']} at {r['t_release']:.2f} s"
                         + (f" (back at {r['t_recontact']:.2f} s)" if r["t_recontact"] is not None else " (for good)")
                         for r in rel) or "none"
        out.append(f"contacts released while planned, {name}: {desc}")
    for s in sorted(set(flexible["events"]["end"]) | set(rigid["events"]["end"])):
        f, r = flexible["events"]["end"].get(s), rigid["events"]["end"].get(s)
        if f and r and f["planned"] and (not f["simulated"] or not r["simulated"]):
            state = {True: "in contact", False: "released"}
            out.append(f"{s} at the end (planned in contact): flexible {state[f['simulated']]}, "
                       f"rigid {state[r['simulated']]}")
    for s in sorted(set(flexible["contact_forces"]) & set(rigid["contact_forces"])):
        out.append(f"{s} vertical force RMS error: flexible {flexible['contact_forces'][s]['fz_rms_error_N']:.1f} N, "
                   f"rigid {rigid['contact_forces'][s]['fz_rms_error_N']:.1f} N")
    for j in flexible["knee_torque"]:                                   # the robot's knees, right then left
        out.append(f"{j} torque RMS error: flexible {flexible['knee_torque'][j]['rms_error_Nm']:.1f} N.m, "
                   f"rigid {rigid['knee_torque'][j]['rms_error_Nm']:.1f} N.m")
    out.append(f"joint tracking RMS: flexible {1e3 * flexible['tracking']['joint_rms_rad']:.2f} mrad, "
               f"rigid {1e3 * rigid['tracking']['joint_rms_rad']:.2f} mrad")
    return out


def settings_dict(bounds: Bounds) -> dict:
    """JSON-able thresholds."""
    return asdict(bounds)
