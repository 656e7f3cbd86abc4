"""Baseline costs of the model layer: Pinocchio kinematics/dynamics and a MuJoCo step of HRP-2."""

from __future__ import annotations

import time

import numpy as np

from pipeline.bench.common import best_time


def _best_us(fn, repeat: int = 5, number: int = 200) -> float:
    return best_time(fn, repeat, number) * 1e6


def bench_model() -> dict:
    """Time model generation, RNEA, RNEA derivatives and one MuJoCo step [us]."""
    import mujoco
    import pinocchio as pin

    from pipeline.model.robot import load_robot
    from robots import robot_spec
    from robots.mjcf import mjcf_string
    from robots.urdf import urdf_string

    spec = robot_spec("hrp2")
    t0 = time.perf_counter()
    urdf_string(spec)
    mjcf_string(spec)
    generate_ms = (time.perf_counter() - t0) * 1e3
    robot = load_robot("hrp2")
    m, d = robot.model, robot.data
    rng = np.random.default_rng(0)
    q = robot.configuration(rng.uniform(robot.lower, robot.upper))
    v, a = rng.normal(size=robot.nv), rng.normal(size=robot.nv)

    mm = mujoco.MjModel.from_xml_string(mjcf_string(spec))
    md = mujoco.MjData(mm)
    mujoco.mj_resetDataKeyframe(mm, md, 0)
    return {
        "generate_urdf_mjcf_ms": round(generate_ms, 2),
        "rnea_us": round(_best_us(lambda: pin.rnea(m, d, q, v, a)), 2),
        "rnea_derivatives_us": round(_best_us(lambda: pin.computeRNEADerivatives(m, d, q, v, a)), 2),
        "frames_forward_kinematics_us": round(_best_us(lambda: pin.framesForwardKinematics(m, d, q)), 2),
        "mujoco_step_us": round(_best_us(lambda: mujoco.mj_step(mm, md)), 2),
    }
