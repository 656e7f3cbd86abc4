"""The simulation scene: the generated robot MJCF and a scenario's environment, composed with dm_control's mjcf.

:func:`compose_scene` parses the robot document of :func:`robots.mjcf.mjcf_string` (it stays the root model, so
its joint, actuator, site and keyframe names are unchanged), builds the environment as a second MJCF model
(one static geom per :class:`~pipeline.scenario.schema.EnvironmentBody`: a ``box`` of half sizes, a ``cylinder`` of
radius and half length, a ``sphere`` of radius; a ground plane if the scenario has no ``floor``) and attaches it:
environment geoms are named ``environment/<body>``. :func:`build_scene` compiles it and returns the model with its
name maps (:class:`SceneIndex`).

Contact model (:class:`ContactSettings`; values measured with ``tests/test_simulate.py`` and
``pipeline/bench/simulate.py`` on HRP-2, 57 kg, at the 1 ms step of the robot MJCF):

- Only robot-environment pairs collide (robot geoms contype 1 conaffinity 0, environment geoms contype 0
  conaffinity 1): self-collision avoidance is the planner's job, the simulation checks the environment.
- Environment geoms have ``priority=1``, so a contact takes the environment body's parameters: its Coulomb
  friction is the scenario's mu (MuJoCo would otherwise take the larger of the two geoms' friction, and the
  robot geoms have MuJoCo's default 1.0), and its condim, solref and solimp are the ones below.
- ``condim=3`` with elliptic cones: point contacts with the exact Coulomb cone, as the planner's point forces
  (no torsional or rolling friction; a sole's moment comes from its several contact points, 4 to 8 per box).
- ``solref=(0.005, 1)``: time constant 5 ms = 5 steps (MuJoCo needs at least 2 for stability; the 0.3 kg
  sole plate between the bush spring and the floor oscillates with MuJoCo's default 20 ms: 1.8 mm at the
  waist, 5.6 mm penetration), critically damped. ``solimp=(0.9, 0.95, 0.001)``: MuJoCo's default impedance over 1 mm of
  penetration: the penetrations stay below a millimetre except in the impacts of a fall (``mcsip bench
  simulate``; docs/decisions.md). The default 20 ms makes the flexible sole plates chatter; a stiffer impedance
  (0.95 to 0.99) doubles the solver time with the flexible ankles.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field

import numpy as np

from pipeline.errors import ScenarioError, unknown_name_message
from pipeline.scenario.schema import SHAPES
from robots.mjcf import TIMESTEP, bush_joint_names

#: Prefix of the attached environment model's names.
ENV_PREFIX = "environment/"

#: Friction of the ground plane added when the scenario has no ``floor`` body [-] (EnvironmentBody's default).
GROUND_FRICTION = 0.7


@dataclass(frozen=True, kw_only=True)
class ContactSettings:
    """MuJoCo contact parameters of every robot-environment contact (see the module docstring)."""

    # (time constant [s], damping ratio [-]) of the contact constraint.
    solref: tuple[float, float] = (0.005, 1.0)
    # (d0, dwidth, width [m], midpoint, power): impedance from d0 at contact to dwidth at `width` penetration.
    solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    # Contact dimensionality: 3 = normal + 2D Coulomb friction.
    condim: int = 3
    # Friction cone, "elliptic" (exact) or "pyramidal".
    cone: str = "elliptic"
    # (torsional, rolling) friction coefficients of the environment geoms [m]; unused with condim 3.
    spin_roll: tuple[float, float] = (0.005, 0.0001)

    def as_dict(self) -> dict:
        """JSON-able summary."""
        return {"solref": list(self.solref), "solimp": list(self.solimp), "condim": self.condim, "cone": self.cone}


def default_gl_backend() -> None:
    """Make EGL the default OpenGL backend on Linux (headless offscreen rendering), unless MUJOCO_GL is set.

    MuJoCo and dm_control read ``MUJOCO_GL`` when first imported: call this before importing them.
    """
    if sys.platform.startswith("linux"):
        os.environ.setdefault("MUJOCO_GL", "egl")


def _import_mjcf():
    default_gl_backend()
    from dm_control import mjcf

    return mjcf


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    default_gl_backend()
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q


def _geom_shape(body) -> dict:
    """MJCF ``type`` and ``size`` of an environment body's geom: a box's half sizes, a cylinder's radius and half
    length, a sphere's radius [m]."""
    if body.shape == "box":
        return dict(type="box", size=list(0.5 * np.asarray(body.size, dtype=float)))
    if body.shape == "cylinder":
        return dict(type="cylinder", size=[float(body.radius), 0.5 * float(body.length)])
    if body.shape == "sphere":
        return dict(type="sphere", size=[float(body.radius)])
    raise ScenarioError(unknown_name_message("environment shape", body.shape, SHAPES))


def environment_model(scenario, contact: ContactSettings = ContactSettings()):
    """The scenario's environment as an MJCF model (static geoms named like the bodies; a ground plane if no floor)."""
    mjcf = _import_mjcf()
    env = mjcf.RootElement(model="environment")
    env.asset.add("texture", name="grid", type="2d", builtin="checker", rgb1=[0.82, 0.82, 0.80],
                  rgb2=[0.62, 0.62, 0.60], width=256, height=256)
    env.asset.add("material", name="grid", texture="grid", texrepeat=[4, 4], texuniform=True)
    env.asset.add("material", name="furniture", rgba=[0.62, 0.45, 0.30, 1.0])
    common = dict(contype=0, conaffinity=1, priority=1, condim=contact.condim, solref=list(contact.solref),
                  solimp=list(contact.solimp))
    for name, body in scenario.environment.items():
        friction = [body.friction, *contact.spin_roll]
        material = "grid" if name == "floor" else "furniture"
        pose = dict(pos=list(body.pose.translation()), quat=list(_quat_wxyz(body.pose.rotation())))
        env.worldbody.add("geom", name=name, **_geom_shape(body), friction=friction, material=material, **pose,
                          **common)
    if "floor" not in scenario.environment:
        env.worldbody.add("geom", name="ground", type="plane", size=[5, 5, 0.1], material="grid",
                          friction=[GROUND_FRICTION, *contact.spin_roll], **common)
    return env


def compose_scene(scenario, *, rigid_ankles: bool = False, contact: ContactSettings = ContactSettings(),
                  timestep: float = TIMESTEP):
    """The robot of ``scenario.robot`` with its environment, lights and a camera, as a dm_control MJCF model.

    ``timestep`` [s] must be in (0, 1e-3]. The camera ``side`` looks at the waist from the robot's right,
    slightly from the front.
    """
    from robots import robot_spec
    from robots.mjcf import mjcf_string

    if not 0.0 < timestep <= 1e-3:
        raise ValueError(f"timestep must be in (0, 0.001] s, got {timestep!r}")
    mjcf = _import_mjcf()
    spec = robot_spec(scenario.robot)
    scene = mjcf.from_xml_string(mjcf_string(spec, rigid_ankles=rigid_ankles))
    scene.model = "scene"
    scene.option.timestep = timestep
    scene.option.cone = contact.cone
    scene.visual.headlight.ambient = [0.35, 0.35, 0.35]
    scene.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    scene.visual.map.znear = 0.01
    scene.visual.__getattr__("global").offwidth = 960
    scene.visual.__getattr__("global").offheight = 720
    # no shadows nor reflections: they triple the render time of the software (llvmpipe) EGL renderer
    scene.worldbody.add("light", name="sun", pos=[0.5, -1.0, 4.0], dir=[-0.1, 0.25, -1.0], directional=True,
                        castshadow=False, diffuse=[0.5, 0.5, 0.5])
    scene.worldbody.add("camera", name="side", mode="targetbody", target=scene.find("body", spec.root_link),
                        pos=[0.5, -3.0, 1.3], fovy=45)
    scene.attach(environment_model(scenario, contact))
    return scene


@dataclass(frozen=True)
class SceneIndex:
    """Name maps of a compiled scene: where each robot quantity sits in MuJoCo's arrays."""

    joint_names: tuple[str, ...]      # actuated joints, actuator order (the robot's SoT order)
    joint_qpos: np.ndarray            # (nj,) qpos address of each actuated joint
    joint_dof: np.ndarray             # (nj,) qvel address
    bush_qpos: dict[str, np.ndarray]  # side "r"/"l" -> (3,) qpos addresses (z, roll, pitch); empty if rigid
    surfaces: tuple[str, ...]         # contact surfaces, spec order (r_sole, l_sole, r_wrist, l_wrist, seat)
    surface_site: np.ndarray          # (ns,) site id of each surface frame
    surface_body: np.ndarray          # (ns,) body id carrying each surface's pad
    bodies: tuple[str, ...]           # robot collision bodies (capsule names), for unplanned contacts
    geom_slot: np.ndarray             # (ngeom,) robot geom -> slot (surfaces then bodies), -1 otherwise
    env_geoms: dict[int, str] = field(default_factory=dict)   # geom id -> environment body name
    bush_body: dict[str, int] = field(default_factory=dict)   # side "r"/"l" -> sole plate body id; empty if rigid
    root_qpos: int = 0                # qpos address of the free joint
    root_dof: int = 0                 # qvel address of the free joint

    @property
    def slots(self) -> tuple[str, ...]:
        """Surfaces then collision bodies: the columns of the recorded contact arrays."""
        return self.surfaces + self.bodies


def scene_index(model, spec, *, rigid_ankles: bool) -> SceneIndex:
    """Name maps of a scene compiled from :func:`compose_scene` for the robot ``spec``."""
    import mujoco

    names = spec.joint_names
    if model.nu != len(names) or any(model.actuator(i).name != n for i, n in enumerate(names)):
        raise ValueError("scene actuators are not the robot's joints in order")
    jid = [model.joint(n).id for n in names]
    bush = {} if rigid_ankles else {
        s: np.array([model.jnt_qposadr[model.joint(n).id] for n in bush_joint_names(s)]) for s in ("r", "l")}
    plates = {} if rigid_ankles else {b.side: int(model.body(b.child).id) for b in spec.bushes}
    surfaces = tuple(s.name for s in spec.surfaces)
    bodies = tuple(dict.fromkeys(c.body for c in spec.capsules))
    slot = np.full(model.ngeom, -1, dtype=int)
    env: dict[int, str] = {}
    for g in range(model.ngeom):
        gname = model.geom(g).name
        if gname.startswith(ENV_PREFIX):
            env[g] = gname[len(ENV_PREFIX):]
        elif gname.endswith("_pad") and gname[:-4] in surfaces:
            slot[g] = surfaces.index(gname[:-4])
        elif gname and model.geom_contype[g]:
            body = gname.rsplit("_", 1)[0]
            if body in bodies:
                slot[g] = len(surfaces) + bodies.index(body)
    root = model.joint("root").id
    return SceneIndex(
        joint_names=names, joint_qpos=model.jnt_qposadr[jid].copy(), joint_dof=model.jnt_dofadr[jid].copy(),
        bush_qpos=bush, surfaces=surfaces,
        surface_site=np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s) for s in surfaces]),
        surface_body=np.array([model.geom_bodyid[model.geom(f"{s}_pad").id] for s in surfaces]),
        bodies=bodies, geom_slot=slot, env_geoms=env, bush_body=plates, root_qpos=int(model.jnt_qposadr[root]),
        root_dof=int(model.jnt_dofadr[root]))


def build_scene(scenario, *, rigid_ankles: bool = False, contact: ContactSettings = ContactSettings(),
                timestep: float = TIMESTEP):
    """Compile :func:`compose_scene`: returns ``(mujoco.MjModel, SceneIndex)``."""
    default_gl_backend()
    import mujoco

    from robots import robot_spec

    scene = compose_scene(scenario, rigid_ankles=rigid_ankles, contact=contact, timestep=timestep)
    model = mujoco.MjModel.from_xml_string(scene.to_xml_string(), assets=scene.get_assets())
    return model, scene_index(model, robot_spec(scenario.robot), rigid_ankles=rigid_ankles)
