"""Plans: save/load, and the 1 kHz export in the free-flyer convention against an independent RNEA."""

import numpy as np
import pinocchio as pin
import pytest

from pipeline.trajectory.bspline import SplineLayout, interpolate_waypoints
from pipeline.trajectory.plan import Plan, export_trajectory
from pipeline.model.robot import freeflyer_model, load_robot
from pipeline.scenario.schema import load_scenario


@pytest.fixture(scope="module")
def robot():
    return load_robot("hrp2")


def moving_plan(robot, scenario, amplitude=0.05, seed=0):
    """Half-sitting plus smooth random deviations of every DoF (base included) through the phase boundaries."""
    rng = np.random.default_rng(seed)
    K = scenario.num_phases
    durations = scenario.duration_guesses()
    layout = SplineLayout(durations, scenario.sip.intervals_per_phase)
    q0 = robot.half_sitting()
    Q = q0 + amplitude * rng.uniform(-1, 1, (K + 1, robot.nv))
    ctrl = interpolate_waypoints(layout, Q)
    beta = [rng.uniform(0.5, 2.0, (len(p.contacts), 2)) for p in scenario.phases]
    names = tuple(robot.model.names[j] for j in range(1, robot.model.njoints))
    return Plan(scenario=scenario.name, robot="hrp2", durations=durations,
                intervals_per_phase=scenario.sip.intervals_per_phase, ctrl=ctrl, dof_names=names, beta=beta)


def test_plan_round_trips_through_npz(tmp_path, robot):
    """save then load gives the same arrays and metadata."""
    sc = load_scenario("shift_weight")
    plan = moving_plan(robot, sc)
    plan.meta["stage"] = "test"
    back = Plan.load(plan.save(tmp_path / "plan.npz"))
    assert np.array_equal(back.ctrl, plan.ctrl) and np.array_equal(back.durations, plan.durations)
    assert all(np.array_equal(a, b) for a, b in zip(back.beta, plan.beta))
    assert back.dof_names == plan.dof_names and back.meta["stage"] == "test"


def test_missing_plan_is_a_clear_error(tmp_path):
    """Loading a plan that is not there names the file and what to run."""
    from pipeline.errors import ArtifactError

    with pytest.raises(ArtifactError, match="no plan at .*run the stage"):
        Plan.load(tmp_path / "nope.npz")


def test_exported_trajectory_reproduces_torques_with_the_freeflyer_model(robot):
    """rnea_ff(q, v, a) - sum J^T F of the exported (free-flyer) samples equals the exported torques (1e-7),
    and the base rows balance: the conversion of the ZYX coordinates, velocities and accelerations is exact."""
    sc = load_scenario("shift_weight")
    plan = moving_plan(robot, sc)
    traj = export_trajectory(plan, sc, robot, rate=50.0)
    ff = freeflyer_model("hrp2")
    m, d = ff.model, ff.data
    names = list(traj["contact_points"])
    for i in range(0, len(traj["t"]), 7):
        q, v, a = traj["q"][i], traj["v"][i], traj["a"][i]
        tau_full = pin.rnea(m, d, q, v, a).copy()
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        for p, f in zip(names, traj["contact_forces"][i]):
            if not np.any(f):
                continue
            fid = m.getFrameId(p.split(".", 1)[1])
            J = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            tau_full -= J.T @ f
        assert np.abs(tau_full[:6]).max() < 1e-7 * max(1.0, np.abs(tau_full).max())
        assert np.allclose(tau_full[ff.v_index], traj["tau"][i], atol=1e-7)


def test_standing_plan_forces_carry_the_weight(robot):
    """A plan holding half-sitting: vertical forces sum to m g at every sample, no motion."""
    sc = load_scenario("shift_weight")
    plan = moving_plan(robot, sc, amplitude=0.0)
    traj = export_trajectory(plan, sc, robot, rate=20.0)
    fz = traj["contact_forces"][:, :, 2].sum(axis=1)
    assert np.allclose(fz, robot.total_mass * 9.81, rtol=1e-9)
    assert np.abs(traj["v"]).max() < 1e-9
