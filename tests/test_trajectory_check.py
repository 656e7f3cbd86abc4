"""pipeline/bench/trajectory_check.py, the independent check of an exported plan (issue 17's acceptance): a plan whose
load moves between the feet continuously and whose feet stay still passes; the same motion with the paper's free
beta (the right foot's load dropped at its release) fails on the force jump, and a planted foot slide on the
speed."""

import dataclasses

import numpy as np
import pytest

from pipeline.bench.simulate import weight_shift_plan, write_trajectory
from pipeline.bench.trajectory_check import JUMP_BOUND, SPEED_BOUND, check
from pipeline.model.robot import _urdf, load_robot
from pipeline.scenario.schema import load_scenario


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    out = tmp_path_factory.mktemp("check")
    urdf = out / "hrp2.urdf"
    urdf.write_text(_urdf("hrp2"))
    return load_robot("hrp2"), load_scenario("shift_weight"), out, str(urdf)


def test_continuous_plan_passes_and_a_free_beta_jump_fails(setup):
    robot, sc, out, urdf = setup
    smooth = check(str(write_trajectory(weight_shift_plan(robot, sc), sc, robot, out / "a.npz")), urdf)
    assert smooth["pass"], smooth
    assert smooth["worst_speed_m_s"] < 0.5 * SPEED_BOUND and smooth["worst_jump_fraction_of_weight"] < 0.01
    free = dataclasses.replace(sc, sip=dataclasses.replace(sc.sip, load_transfer="free"))
    # the paper's beta, the right foot keeping its share until its release (beta 1 throughout): its load drops
    jump = check(str(write_trajectory(weight_shift_plan(robot, free, unload_beta=1.0), free, robot, out / "b.npz")),
                 urdf)
    assert not jump["pass"] and jump["worst_jump_fraction_of_weight"] > JUMP_BOUND


def test_a_planted_slide_fails_on_the_speed(setup):
    robot, sc, out, urdf = setup
    path = write_trajectory(weight_shift_plan(robot, sc), sc, robot, out / "c.npz")
    z = dict(np.load(path))
    t = z["t"]
    z["q"] = z["q"].copy()
    z["v"] = z["v"].copy()
    z["q"][:, 0] += 0.02 * t                  # the whole robot, feet included, drifts 2 cm/s along x
    z["v"][:, 0] += 0.02                      # (the base frame starts aligned with the world: a small tilt aside)
    np.savez(out / "slide.npz", **z)
    res = check(str(out / "slide.npz"), urdf)
    assert not res["pass"] and res["worst_speed_m_s"] > SPEED_BOUND
