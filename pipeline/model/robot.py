"""The robot as the planner sees it: a Pinocchio model built from the generated URDF, with name look-ups.

Root parameterization. The planner needs q(t) to be a plain vector of B-splines, so by default the floating
base is a chain of six 1-DoF joints ``root_x, root_y, root_z`` (world translations) then ``root_yaw,
root_pitch, root_roll`` (Z-Y-X Euler angles, R = Rz(yaw) Ry(pitch) Rx(roll)) on massless bodies. Then
nq == nv == 36, v == dq/dt, every DoF (the base included) is one spline, and every joint has a constant
motion subspace, so Pinocchio's analytic derivatives apply unchanged. (A composite joint Translation +
``SphericalZYX`` has the same q and v, but ``computeRNEADerivatives`` returns wrong base derivatives for it,
errors ~1e2, found by the kernel's finite-difference tests.) The singularity at pitch = ±90° is far from any
humanoid motion.
``root="freeflyer"`` gives the standard model of the written URDF (xyz + quaternion xyzw), used for
exported trajectories and cross-checks; :meth:`RobotModel.to_freeflyer` converts configurations.

Pinocchio orders joints as urdfdom sorts them (alphabetically), not in the Stack-of-Tasks order of the
parameter file: always go through :attr:`RobotModel.q_index` / :attr:`RobotModel.v_index`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pinocchio as pin

from pipeline import GRAVITY
from pipeline.errors import ModelError, unknown_name_message
from robots import robot_spec
from robots.params import RobotSpec
from robots.urdf import urdf_string

ROOTS = ("zyx", "freeflyer")


#: The six 1-DoF joints of the "zyx" root, in q order.
ZYX_ROOT_JOINTS = (("root_x", pin.JointModelPX), ("root_y", pin.JointModelPY), ("root_z", pin.JointModelPZ),
                   ("root_yaw", pin.JointModelRZ), ("root_pitch", pin.JointModelRY), ("root_roll", pin.JointModelRX))


def _build_model(urdf: str, root: str) -> pin.Model:
    if root == "freeflyer":
        return pin.buildModelFromXML(urdf, pin.JointModelFreeFlyer())
    if root != "zyx":
        raise ModelError(f"unknown root joint {root!r}; valid: {', '.join(ROOTS)}")
    fixed_base = pin.buildModelFromXML(urdf)
    chain = pin.Model()
    parent = 0
    for name, joint in ZYX_ROOT_JOINTS:
        parent = chain.addJoint(parent, joint(), pin.SE3.Identity(), name)
    attach = chain.addFrame(pin.Frame("root_attach", parent, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return pin.appendModel(chain, fixed_base, attach, pin.SE3.Identity())


@dataclass
class RobotModel:
    """A Pinocchio model of a robot and the name maps the stages need."""

    spec: RobotSpec
    root: str                  # "zyx" or "freeflyer"
    model: pin.Model
    data: pin.Data
    joint_names: tuple[str, ...]   # actuated joints, Stack-of-Tasks order
    q_index: np.ndarray            # (n_joints,) index in q of each actuated joint (SoT order)
    v_index: np.ndarray            # (n_joints,) index in v of each actuated joint
    lower: np.ndarray              # (n_joints,) position limits [rad], SoT order
    upper: np.ndarray              # (n_joints,) [rad]
    velocity_limit: np.ndarray     # (n_joints,) [rad/s]
    torque_limit: np.ndarray       # (n_joints,) [N.m]

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def total_mass(self) -> float:
        """Total mass [kg]."""
        return float(sum(i.mass for i in self.model.inertias))

    def frame_id(self, name: str) -> int:
        """Pinocchio frame index of ``name``; :class:`ModelError` lists the named frames otherwise."""
        if not self.model.existFrame(name):
            from robots import robot_info

            valid = robot_info(self.spec.name).frames + self.spec.link_names
            raise ModelError(unknown_name_message("frame", name, valid))
        return self.model.getFrameId(name)

    def joint_index(self, name: str) -> int:
        """Position of actuated joint ``name`` in :attr:`joint_names`."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ModelError(unknown_name_message("joint", name, self.joint_names)) from None

    def configuration(self, joints, *, base_xyz=(0.0, 0.0, 0.0), base_rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Configuration q of this model.

        joints: (n_joints,) positions [rad] in SoT order, or a dict joint -> [rad] (missing ones are 0);
        base_xyz [m] and base_rpy = (roll, pitch, yaw) [rad] of the waist in the world.
        """
        q = pin.neutral(self.model)
        if isinstance(joints, dict):
            for name, val in joints.items():
                q[self.q_index[self.joint_index(name)]] = val
        else:
            q[self.q_index] = np.asarray(joints, dtype=float)
        roll, pitch, yaw = base_rpy
        if self.root == "zyx":
            q[:6] = [*base_xyz, yaw, pitch, roll]
        else:
            q[:3] = base_xyz
            q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(roll, pitch, yaw)).coeffs()
        return q

    def half_sitting(self) -> np.ndarray:
        """Half-sitting configuration with the soles flat on the floor (z = 0) [S4]."""
        q = self.configuration(self.spec.half_sitting)
        pin.framesForwardKinematics(self.model, self.data, q)
        sole_z = self.data.oMf[self.frame_id(self.spec.feet[0].sole)].translation[2]
        q[2] = -sole_z
        return q

    def to_freeflyer(self, q: np.ndarray) -> np.ndarray:
        """Configuration of the free-flyer model (xyz + quaternion xyzw) for q of this model."""
        if self.root == "freeflyer":
            return np.array(q, dtype=float)
        yaw, pitch, roll = q[3:6]
        quat = pin.Quaternion(pin.rpy.rpyToMatrix(roll, pitch, yaw)).coeffs()
        ff = freeflyer_model(self.spec.name)
        out = pin.neutral(ff.model)
        out[:3] = q[:3]
        out[3:7] = quat
        out[ff.q_index] = q[self.q_index]
        return out


@lru_cache(maxsize=None)
def _urdf(name: str) -> str:
    return urdf_string(robot_spec(name))


def load_robot(name: str = "hrp2", *, root: str = "zyx") -> RobotModel:
    """Build the Pinocchio model of robot ``name`` from its generated URDF (in memory) with the given root."""
    spec = robot_spec(name)
    model = _build_model(_urdf(name), root)
    model.gravity.linear = np.array([0.0, 0.0, -GRAVITY])
    names = spec.joint_names
    q_index = np.array([model.joints[model.getJointId(n)].idx_q for n in names])
    v_index = np.array([model.joints[model.getJointId(n)].idx_v for n in names])
    return RobotModel(
        spec=spec, root=root, model=model, data=model.createData(), joint_names=names, q_index=q_index,
        v_index=v_index, lower=np.array([spec.joint(n).lower for n in names]),
        upper=np.array([spec.joint(n).upper for n in names]),
        velocity_limit=np.array([spec.joint(n).velocity for n in names]),
        torque_limit=np.array([spec.joint(n).torque for n in names]))


@lru_cache(maxsize=None)
def freeflyer_model(name: str) -> RobotModel:
    """Cached free-flyer model of robot ``name`` (for conversions)."""
    return load_robot(name, root="freeflyer")
