"""The replay's contact-force admittance (pipeline/sim/admittance.py, ``mcsip simulate --controller admittance``).

Plans from pipeline/bench/simulate.py: the lateral CoM sway in double support (both feet planted, the planned weight
split moving from foot to foot), shortened to keep the tests fast, and the quasi-static shift_weight step (the right
foot lifted and put back, knees bent). Tolerances in % of the robot's weight m g.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.bench.simulate import sway_plan, weight_shift_plan, write_trajectory
from pipeline import GRAVITY
from pipeline.sim.admittance import ZERO_GAINS, AdmittanceGains, _limb_dofs, filtered_inverse
from pipeline.errors import McsipError
from pipeline.sim.fidelity import fidelity_verdict
from pipeline.sim.mjscene import build_scene
from pipeline.model.robot import load_robot
from pipeline.scenario.schema import load_scenario
from pipeline.sim.simulation import _tilt_deg, load_reference, simulate


@pytest.fixture(scope="module")
def sway(tmp_path_factory):
    """(robot, scenario, model, index, reference) of a 2 s sway, held 0.2 s, flexible ankles."""
    robot = load_robot("hrp2")
    plan, sc = sway_plan(robot, load_scenario("shift_weight"), amplitude=0.03, duration=2.0)
    path = write_trajectory(plan, sc, robot, tmp_path_factory.mktemp("sway") / "trajectory.npz")
    model, index = build_scene(sc)
    ref = load_reference(path, robot.spec, dt=model.opt.timestep, hold=0.2, scenario=sc)
    return robot, sc, model, index, ref, path


_RUNS: dict = {}


def _run(sway, controller, gains=None):
    robot, sc, model, index, ref, _ = sway
    key = (controller, gains)
    if key not in _RUNS:
        rec = simulate(model, index, ref, controller=controller, scenario=sc, gains=gains)
        v = fidelity_verdict(ref, rec, sc, robot.spec, weight=robot.total_mass * GRAVITY, controller=controller)
        _RUNS[key] = (rec, v)
    return _RUNS[key]


def _feet_rms(verdict) -> dict:
    return {f: r["rms_error_weight_pct"] for f, r in verdict["criteria"]["foot_force_rms"]["feet"].items()}


def test_zero_gains_reproduce_the_pd_replay_exactly(sway):
    """No feedback and no bush compensation: every recorded array equals the joint PD replay's, bit for bit."""
    pd, _ = _run(sway, "pd")
    zero, _ = _run(sway, "admittance", ZERO_GAINS)
    assert zero.controller == "admittance" and pd.controller == "pd" and pd.offsets is None
    assert not zero.offsets.any()
    for key in ("qpos", "tau", "wrench", "normal_force", "joint_v", "penetration"):
        assert np.array_equal(getattr(pd, key), getattr(zero, key)), key


def test_admittance_reduces_the_foot_force_error(sway):
    """The default admittance brings each foot's vertical force RMS error well below the joint PD replay's; the
    same law with the admittance's sign reversed (positive feedback) makes it worse: the comparison can fail."""
    _, v_pd = _run(sway, "pd")
    _, v_adm = _run(sway, "admittance", AdmittanceGains())
    _, v_bad = _run(sway, "admittance", AdmittanceGains(force=-1e-4, bush_compensation=False))
    pd, adm, bad = _feet_rms(v_pd), _feet_rms(v_adm), _feet_rms(v_bad)
    assert v_adm["pass"] and v_adm["controller"] == "admittance"
    for f in pd:
        assert adm[f] < 0.5 * pd[f], (f, pd, adm)
        assert bad[f] > pd[f], (f, pd, bad)


def test_admittance_keeps_the_step_up_where_joint_pd_falls(step):
    """The quasi-static step with flexible ankles: under joint PD the robot falls in single support (the stance
    bush's sag tips it over); with the admittance (the bush compensation, the force feedback) it completes the
    plan, no foot hop, each foot within 5 % m g RMS of its planned vertical force."""
    robot = load_robot("hrp2")
    sc, model, index, ref = step
    W = robot.total_mass * GRAVITY
    verdicts = {}
    for controller in ("pd", "admittance"):
        rec = simulate(model, index, ref, controller=controller, scenario=sc)
        verdicts[controller] = fidelity_verdict(ref, rec, sc, robot.spec, weight=W, controller=controller)
    assert not verdicts["pd"]["covered"]["pass"]                       # the PD replay stopped after a fall
    adm = verdicts["admittance"]
    assert adm["covered"]["pass"] and adm["criteria"]["no_foot_hop"]["pass"]
    assert max(_feet_rms(adm).values()) < 5.0, _feet_rms(adm)


@pytest.fixture(scope="module")
def step(tmp_path_factory):
    """(scenario, model, index, reference) of the quasi-static shift_weight step, held 0.2 s, flexible ankles."""
    robot = load_robot("hrp2")
    sc = load_scenario("shift_weight")
    path = write_trajectory(weight_shift_plan(robot, sc), sc, robot, tmp_path_factory.mktemp("step") / "trajectory.npz")
    model, index = build_scene(sc)
    return sc, model, index, load_reference(path, robot.spec, dt=model.opt.timestep, hold=0.2, scenario=sc)


_STEP_RUNS: dict = {}


def _step_errors(step, gains):
    """(waist tilt error [rad] (n,), waist height error [m] (n,), completed) of the step replayed under admittance
    + feed-forward with ``gains``."""
    sc, model, index, ref = step
    if gains not in _STEP_RUNS:
        rec = simulate(model, index, ref, controller="admittance", scenario=sc, feedforward=True, gains=gains)
        n = min(rec.t.size, ref.n)
        wxyz = [3, 0, 1, 2]
        tilt = np.deg2rad(_tilt_deg(rec.base_quat[:n][:, wxyz], ref.base_quat[:n][:, wxyz]))
        _STEP_RUNS[gains] = (tilt, rec.base_xyz[:n, 2] - ref.base_xyz[:n, 2], rec.completed)
    return _STEP_RUNS[gains]


def test_bush_compensation_keeps_the_waist_on_the_plan_in_single_support(step):
    """With the planned torques as feed-forward, the bush compensation pre-tilts each foot by its planned torque
    about the bush's hinges (the ankle) and extends the leg by its compression: through the quasi-static step,
    single support included, the waist stays within 15 mrad and 1 mm of the plan. The torque about the sole centre,
    or plain damped least squares, fail it (docs/decisions.md, 2026-12-22 session 13)."""
    tilt, dz, _ = _step_errors(step, AdmittanceGains())
    assert tilt.max() < 0.015, tilt.max()
    assert abs(dz.mean()) < 1e-3 and np.abs(dz).max() < 2e-3, (dz.mean(), np.abs(dz).max())


def test_waist_attitude_feedback_halves_the_lean_and_its_reverse_sign_tips_the_robot(step):
    """The feet's tilt by K_a times the waist's attitude error: the step's mean tilt error falls below 0.6 x its
    value without the feedback; with the sign reversed (K_a = -1, positive feedback on the lean) it grows."""
    on, off, bad = (_step_errors(step, AdmittanceGains(attitude=a)) for a in (1.0, 0.0, -1.0))
    assert on[2] and off[2]
    assert on[0].mean() < 0.6 * off[0].mean() and on[0].max() < off[0].max(), (on[0].max(), off[0].max())
    assert (not bad[2]) or bad[0].mean() > 2 * off[0].mean(), (bad[0].mean(), off[0].mean())


def test_filtered_inverse_is_exact_away_from_singularities_and_bounded_near_them():
    """Singular values above lambda are inverted exactly (the map equals J^+); below, the gain is s / lambda^2,
    at most 1 / lambda, continuous at s = lambda; a rank-deficient J maps nothing along its null output."""
    rng = np.random.default_rng(3)
    U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    V, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    lam = 0.05
    rhs = rng.normal(size=(6, 2))
    well = U @ np.diag([1.8, 1.5, 1.0, 0.36, 0.36, 0.1]) @ V.T
    assert np.allclose(filtered_inverse(well, rhs, lam), np.linalg.solve(well, rhs), rtol=1e-10, atol=1e-12)
    for s_min, gain in ((0.05, 20.0), (0.02, 0.02 / lam ** 2), (0.0, 0.0), (0.0501, 1 / 0.0501)):
        J = U @ np.diag([1.8, 1.5, 1.0, 0.36, 0.36, s_min]) @ V.T
        out = filtered_inverse(J, U[:, 5:], lam)                     # the weakest output direction
        assert np.allclose(out[:, 0], gain * V[:, 5], atol=1e-9), (s_min, np.linalg.norm(out))
    arm = rng.normal(size=(3, 6))                                      # a point surface: 3 rows, 6 joints
    assert np.allclose(filtered_inverse(arm, rhs[:3], 1e-6), np.linalg.pinv(arm) @ rhs[:3], atol=1e-9)


def test_offsets_stay_bounded_and_only_the_limbs_in_contact_move(sway):
    """The normal offsets stay within +-max_offset; the arms (not in contact) and the seat (on the waist, no
    limb) get none; the legs' dofs are the six leg joints, the arms' the six arm joints up to the chest."""
    _, sc, model, index, ref, _ = sway
    rec, _ = _run(sway, "admittance", AdmittanceGains())
    g = AdmittanceGains()
    assert np.abs(rec.offsets[:, :, 0]).max() <= g.max_offset + 1e-12
    i = {s: index.surfaces.index(s) for s in ("r_sole", "l_sole", "r_wrist", "seat")}
    assert np.abs(rec.offsets[:, i["r_sole"], 0]).max() > 1e-4
    assert not rec.offsets[:, i["r_wrist"]].any() and not rec.offsets[:, i["seat"]].any()
    name_of = {int(model.jnt_dofadr[j]): model.joint(j).name for j in range(model.njnt)}
    assert [name_of[a] for a in _limb_dofs(model, index, i["l_sole"])] == [f"LLEG_JOINT{k}" for k in range(6)]
    assert [name_of[a] for a in _limb_dofs(model, index, i["r_wrist"])] == [f"RARM_JOINT{k}" for k in range(6)]
    assert _limb_dofs(model, index, i["seat"]).size == 0


def test_unknown_controller_and_missing_scenario_are_errors(sway):
    robot, sc, model, index, ref, _ = sway
    with pytest.raises(McsipError, match="unknown replay controller 'stiff'.*pd, admittance"):
        simulate(model, index, ref, controller="stiff", scenario=sc)
    with pytest.raises(McsipError, match="needs the plan's scenario"):
        simulate(model, index, ref, controller="admittance")


def test_stage_names_the_controller_in_the_verdict_and_settings(sway, tmp_path):
    """`mcsip simulate --controller admittance`: simulate.json names the controller and its gains, the fidelity
    verdict names it, the recording holds the offsets."""
    import stages.simulate as stage
    from pipeline.runner import StageContext, default_options

    _, sc, _, _, _, path = sway
    opts = default_options(stage)
    for k, v in dict(plan_dir=str(path), hold=0.0, flexible_ankles=True, no_video=True,
                     controller="admittance").items():
        setattr(opts, k, v)
    out = tmp_path / "runs" / sc.name / "simulate"
    out.mkdir(parents=True)
    ctx = StageContext(scenario=sc, scenario_path=Path(sc.source), runs_dir=tmp_path / "runs", out_dir=out,
                       options=opts)
    stage.run(ctx)
    doc = json.loads((out / "simulate.json").read_text())
    assert doc["controller"]["name"] == "admittance"
    assert doc["controller"]["gains"] == AdmittanceGains().as_dict()
    assert doc["fidelity"]["controller"] == "joint PD + contact-force admittance" and doc["fidelity"]["pass"]
    assert doc["runs"]["flexible"]["controller"] == "admittance"
    with np.load(out / "flexible.npz") as z:
        assert z["offsets"].shape == (z["t"].size, 5, 3)
        assert json.loads(str(z["meta"]))["controller"] == "admittance"


def test_the_scenario_chooses_the_replay_controller_and_the_command_line_overrides_it(tmp_path):
    """``replay: {controller, feedforward}`` of the scenario is the simulate stage's default; ``--controller`` and
    ``--feedforward / --no-feedforward`` override it; bad values are one error naming the field and the valid
    ones; the schema's controller names are the replay's."""
    import dataclasses
    import types

    from pipeline.errors import ScenarioError
    from pipeline.scenario.schema import REPLAY_CONTROLLERS, ReplaySettings
    from pipeline.sim.admittance import CONTROLLERS
    from stages.simulate import controller_choice

    assert tuple(CONTROLLERS) == REPLAY_CONTROLLERS
    base = load_scenario("shift_weight")
    assert base.replay == ReplaySettings(controller="pd", feedforward=False)
    text = Path(base.source).read_text()
    good = tmp_path / "good.yaml"
    good.write_text(text + "\nreplay: {controller: admittance, feedforward: true}\n")
    sc = load_scenario(str(good))
    assert sc.replay == ReplaySettings(controller="admittance", feedforward=True)
    assert "replay: admittance, planned torques fed forward" in sc.summary()

    def ctx(scenario, **opts):
        return types.SimpleNamespace(scenario=scenario, options=types.SimpleNamespace(**opts))

    assert controller_choice(ctx(base, controller=None, feedforward=None)) == ("pd", False)
    assert controller_choice(ctx(sc, controller=None, feedforward=None)) == ("admittance", True)
    assert controller_choice(ctx(sc, controller="pd", feedforward=False)) == ("pd", False)
    assert controller_choice(ctx(base, controller="admittance", feedforward=True)) == ("admittance", True)
    assert controller_choice(types.SimpleNamespace(scenario=sc, options=None)) == ("admittance", True)
    with pytest.raises(McsipError, match="unknown replay controller"):
        controller_choice(ctx(dataclasses.replace(sc, replay=ReplaySettings(controller="stiff")), controller=None))
    for value, match in (("{controller: stiff}", r"replay\.controller.*'stiff'.*valid: pd, admittance"),
                         ("{feedforward: maybe}", r"replay\.feedforward"), ("{gain: 2}", r"replay.*gain"),
                         ("admittance", r"replay")):
        bad = tmp_path / "bad.yaml"
        bad.write_text(text + f"\nreplay: {value}\n")
        with pytest.raises(ScenarioError, match=match) as err:
            load_scenario(str(bad))
        assert "\n" not in str(err.value)


def test_the_bent_knee_step_is_executed_as_planned(tmp_path):
    """scenarios/shift_weight_bent_knees.yaml through import, optimize, audit and simulate (`mcsip run --until
    simulate`, exit 0): the SIP reaches Solve_Succeeded, its audit passes, and its flexible-ankle replay under the
    scenario's controller (admittance + feed-forward) passes every fidelity criterion: the plan is executed as
    planned. Any regression of the plan's contacts or of the controller shows here (the bush-compensation error
    of docs/decisions.md, 2026-12-22 session 13, failed it)."""
    from pipeline.cli import main

    runs = tmp_path / "runs"
    assert main(["run", "shift_weight_bent_knees", "--runs-dir", str(runs), "--until", "simulate"]) == 0
    base = runs / "shift_weight_bent_knees"
    summary = json.loads((base / "optimize" / "summary.json").read_text())
    audit = json.loads((base / "audit" / "audit.json").read_text())
    sim = json.loads((base / "simulate" / "simulate.json").read_text())
    assert summary["status"] == "Solve_Succeeded" and audit["pass"]
    flexible = sim["fidelity"]
    assert flexible["run"] == "flexible" and flexible["gated"] and flexible["pass"], flexible["failing"]
    assert flexible["controller"] == "joint PD + contact-force admittance + planned torque feed-forward"
