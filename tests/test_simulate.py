"""The simulation stage: scene composition, PD-tracking rollouts of built plans, contact events, bad input.

Plans are built by pipeline/bench/simulate.py (the optimizer's plans do not exist yet): half-sitting held, a lateral
CoM sway in double support, and the quasi-static ``shift_weight`` step (the right foot lifted and put back).
Tolerances are in % of the robot's weight W = m g = 558 N.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from pipeline.bench.simulate import reach_plan, standing_plan, sway_plan, weight_shift_plan, write_trajectory
from pipeline.errors import ArtifactError, McsipError, SimulationError
from pipeline.sim.mjscene import ENV_PREFIX, build_scene, compose_scene
from pipeline.model.robot import load_robot
from pipeline.scenario.schema import load_scenario
from robots import robot_info
from pipeline.sim.simulation import (Bounds, SimulationDiverged, compare_events, contact_intervals, end_verdicts,
                                 evaluate, final_contacts, load_reference, plan_contact_gaps, simulate)

WEIGHT = None  # set by the robot fixture
SEATS = robot_info("hrp2").seat_surfaces


@pytest.fixture(scope="module")
def robot():
    global WEIGHT
    r = load_robot("hrp2")
    WEIGHT = r.total_mass * 9.81
    return r


@pytest.fixture(scope="module")
def shift():
    return load_scenario("shift_weight")


def _free_load(sc):
    import dataclasses

    return dataclasses.replace(sc, sip=dataclasses.replace(sc.sip, load_transfer="free"))


@pytest.fixture(scope="module")
def plans(robot, shift, tmp_path_factory):
    """name -> (trajectory.npz path, scenario of the plan)."""
    out = tmp_path_factory.mktemp("plans")
    built = {
        "stand": standing_plan(robot, shift, duration=1.0),
        "sway": sway_plan(robot, shift, amplitude=0.03, duration=3.0),
        "step": (weight_shift_plan(robot, shift), shift),
        # the right foot lifted with the CoM left between the feet: the robot must fall
        "no_shift": (weight_shift_plan(robot, shift, shift=0.0, durations=(0.6, 1.5, 0.6)), shift),
        # sit_on_chair's first two phases: the left wrist put on the table (planned creation at 2.5 s) with the
        # paper's beta per phase, so that the wrist carries a constant share from its creation on (the replay's
        # force tracking under a planned load, not a load that ramps up from zero)
        "reach": reach_plan(robot, _free_load(load_scenario("sit_on_chair"))),
    }
    return {name: (write_trajectory(plan, sc, robot, out / name / "trajectory.npz"), sc)
            for name, (plan, sc) in built.items()}


_RUNS: dict = {}


def run(robot, plans, name, *, rigid, feedforward=False, hold=0.2):
    """(reference, recording, metrics) of a plan, cached."""
    key = (name, rigid, feedforward, hold)
    if key not in _RUNS:
        path, sc = plans[name]
        model, index = build_scene(sc, rigid_ankles=rigid)
        ref = load_reference(path, robot.spec, dt=model.opt.timestep, hold=hold, scenario=sc)
        rec = simulate(model, index, ref, feedforward=feedforward)
        _RUNS[key] = (ref, rec, evaluate(ref, rec, total_mass=robot.total_mass, torque_limit=robot.torque_limit))
    return _RUNS[key]


# ---------------------------------------------------------------------------------------------------- scene


def test_scene_holds_the_scenario_environment():
    """sit_on_chair composed with dm_control: every environment body is a static geom of its shape, size, pose
    and friction, with priority over the robot's geoms; the robot keeps its names and keyframe; step <= 1 ms."""
    import mujoco

    sc = load_scenario("sit_on_chair")
    model, index = build_scene(sc)
    assert model.opt.timestep <= 1e-3 and model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.nu == 30 and model.key("half_sitting").id == 0 and set(index.env_geoms.values()) == set(sc.environment)
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    for name, body in sc.environment.items():
        g = model.geom(ENV_PREFIX + name)
        assert model.geom_friction[g.id][0] == body.friction and model.geom_priority[g.id] == 1
        assert model.geom_contype[g.id] == 0 and model.geom_conaffinity[g.id] == 1
        assert np.allclose(d.geom_xpos[g.id], body.pose.translation())
        assert np.allclose(d.geom_xmat[g.id].reshape(3, 3), body.pose.rotation())
        if body.shape == "box":
            assert model.geom_type[g.id] == mujoco.mjtGeom.mjGEOM_BOX
            assert np.allclose(2 * model.geom_size[g.id], body.size)
        else:
            assert model.geom_type[g.id] == mujoco.mjtGeom.mjGEOM_CYLINDER
            assert np.allclose(model.geom_size[g.id][:2], [body.radius, body.length / 2])
    assert index.slots[:5] == ("r_sole", "l_sole", "r_wrist", "l_wrist", "seat")
    assert (index.geom_slot >= 0).sum() == 5 + sum(1 for g in range(model.ngeom)
                                                    if model.geom_contype[g] and model.geom(g).name.rsplit("_", 1)[0]
                                                    in index.bodies)


def test_scene_holds_a_sphere_body_as_a_sphere_geom():
    """A ball (tests/scenarios/shift_weight_ball.yaml) is a static MuJoCo sphere geom of its radius at its centre, with
    its friction, colliding with the robot only; the ball rests on the floor top."""
    import mujoco

    sc = load_scenario(Path(__file__).resolve().parent / "scenarios" / "shift_weight_ball.yaml")
    ball = sc.body("ball")
    model, index = build_scene(sc, rigid_ankles=True)
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    g = model.geom(ENV_PREFIX + "ball")
    assert model.geom_type[g.id] == mujoco.mjtGeom.mjGEOM_SPHERE and index.env_geoms[g.id] == "ball"
    assert model.geom_size[g.id][0] == pytest.approx(ball.radius, abs=1e-12)
    np.testing.assert_allclose(d.geom_xpos[g.id], ball.pose.translation(), atol=1e-12)
    assert model.geom_friction[g.id][0] == ball.friction and model.geom_priority[g.id] == 1
    assert model.geom_contype[g.id] == 0 and model.geom_conaffinity[g.id] == 1
    assert d.geom_xpos[g.id][2] - model.geom_size[g.id][0] == pytest.approx(0.0, abs=1e-12)


def test_scene_adds_a_ground_when_the_scenario_has_no_floor(shift):
    """Without a `floor` body the scene gets a ground plane at z = 0."""
    sc = dataclasses.replace(shift, environment={})
    root = compose_scene(sc, rigid_ankles=True)
    geoms = {g.name: g for g in root.find_all("geom") if g.name}
    assert geoms["ground"].type == "plane"


def test_contacts_take_the_scenario_friction(robot, plans):
    """Standing on the shift_weight floor: every contact uses the floor's mu (0.7), not MuJoCo's max rule (1.0)."""
    import mujoco

    path, sc = plans["stand"]
    model, _ = build_scene(sc, rigid_ankles=True)
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    for _ in range(50):
        mujoco.mj_step(model, d)
    assert d.ncon >= 8
    assert np.allclose(d.contact.friction[:, :2], sc.environment["floor"].friction)


# ---------------------------------------------------------------------------------------------------- rollouts


@pytest.mark.parametrize("rigid", [False, True], ids=["flexible", "rigid"])
def test_standing_plan_stays_up_and_forces_match(robot, plans, rigid):
    """Half-sitting held for 1 s (+ 0.2 s hold): no fall, waist within 1 deg, each foot's vertical force within
    1 % W RMS and 3 % W max of the plan's, no contact event, penetration below 1 mm."""
    ref, rec, m = run(robot, plans, "stand", rigid=rigid)
    assert not m["fell"] and m["completed"] and rec.n == ref.n
    assert m["max_tilt_deg"] < 1.0
    for foot in ("l_sole", "r_sole"):
        f = m["contact_forces"][foot]
        assert f["fz_rms_error_N"] < 0.01 * WEIGHT and f["fz_max_error_N"] < 0.03 * WEIGHT, (foot, f)
    assert m["events"]["planned"] == [] and m["events"]["simulated"] == []
    assert m["max_penetration_mm"] < 1.0
    # ends in its planned contacts; no seat contact planned, so no seated verdict
    assert m["ended_in_planned_contacts"] and m["seated"] is None
    assert sorted(m["final_contacts"]["held"]) == ["l_sole", "r_sole"] and m["final_contacts"]["released"] == []


@pytest.mark.parametrize("rigid", [False, True], ids=["flexible", "rigid"])
def test_sway_in_double_support_stays_up_and_forces_agree(robot, plans, rigid):
    """The CoM 3 cm toward the left foot and back in 3 s: no fall, joints tracked within 10 mrad RMS, each
    foot's vertical force within 5 % W RMS and 10 % W max (the split between the feet is statically
    indeterminate: it depends on the joint PD and bush compliance), their sum within 1 % W RMS."""
    ref, rec, m = run(robot, plans, "sway", rigid=rigid)
    assert not m["fell"] and m["completed"]
    assert m["tracking"]["joint_rms_rad"] < 0.010
    for foot in ("l_sole", "r_sole"):
        f = m["contact_forces"][foot]
        assert f["fz_rms_error_N"] < 0.05 * WEIGHT and f["fz_max_error_N"] < 0.10 * WEIGHT, (foot, f)
    assert m["total_vertical_force"]["fz_rms_error_N"] < 0.01 * WEIGHT
    assert m["events"]["simulated"] == []
    # the planned transfer of load happens: at mid-sway the left foot gained at least half the planned extra load
    k, i = int(np.argmin(np.abs(rec.t - 1.5))), rec.surfaces.index("l_sole")
    gained, planned = rec.wrench[k, i, 2] - rec.wrench[0, i, 2], ref.force[k, i, 2] - ref.force[0, i, 2]
    assert planned > 0.1 * WEIGHT and gained > 0.5 * planned


def test_planted_hop_is_reported_at_the_planned_times(robot, plans):
    """shift_weight step, rigid ankles, torque feedforward: the right foot's release (planned 2.0 s) and
    creation (3.2 s) are found within 50 and 150 ms, no event missing or extra; in single support the left
    foot carries the planned load within 5 % W RMS."""
    ref, rec, m = run(robot, plans, "step", rigid=True, feedforward=True)
    ev = m["events"]
    assert not m["fell"]
    assert [(e["surface"], e["kind"]) for e in ev["planned"]] == [("r_sole", "release"), ("r_sole", "creation")]
    delays = {e["kind"]: e["delay_s"] for e in ev["matched"]}
    assert abs(delays["release"]) <= 0.05 and abs(delays["creation"]) <= 0.15, delays
    assert ev["missing"] == [] and ev["extra"] == []
    assert [h["t_planned"] for h in ev["hops"]] == [3.2]
    single = (rec.t > 2.1) & (rec.t < 3.0)
    i = rec.surfaces.index("l_sole")
    err = rec.wrench[single, i, 2] - ref.force[:rec.n][single, i, 2]
    assert np.sqrt(np.mean(err ** 2)) < 0.05 * WEIGHT


def test_planted_hop_under_pd_only_is_matched(robot, plans):
    """The same step under joint PD only (as on the robot): the robot stays up with rigid ankles and both
    planned events are matched (the PD sag lowers the swing foot: it touches down early)."""
    ref, rec, m = run(robot, plans, "step", rigid=True)
    assert not m["fell"]
    assert {e["kind"] for e in m["events"]["matched"]} == {"release", "creation"}
    assert m["events"]["missing"] == []


@pytest.mark.parametrize("rigid", [False, True], ids=["flexible", "rigid"])
def test_wrist_put_on_the_table_stays_there(robot, plans, rigid):
    """sit_on_chair scene, the left wrist put on the table: its contact is created within 0.3 s of the plan
    (with flexible ankles the robot leans ~1 deg forward and the wrist touches early and bounces), it holds
    to the end with a positive force, no other robot body touches the table or the chair."""
    ref, rec, m = run(robot, plans, "reach", rigid=rigid, hold=0.5)
    ev = m["events"]
    assert not m["fell"]
    assert [(e["surface"], e["kind"]) for e in ev["matched"]] == [("l_wrist", "creation")] and ev["missing"] == []
    assert ev["end"]["l_wrist"] == {"planned": True, "simulated": True, "released_at_s": None}
    assert ev["released_while_planned"] == [] and m["unplanned_contacts"] == []
    i = rec.surfaces.index("l_wrist")
    assert rec.wrench[-500:, i, 2].min() > 5.0


def test_wrist_contact_force_with_feedforward_matches(robot, plans):
    """The same with rigid ankles and torque feedforward: the creation within 50 ms, no extra event, the
    wrist's vertical force within 1 % W RMS of the planned ~10 N."""
    ref, rec, m = run(robot, plans, "reach", rigid=True, feedforward=True, hold=0.5)
    ev = m["events"]
    assert abs(ev["matched"][0]["delay_s"]) <= 0.05 and ev["extra"] == []
    assert m["contact_forces"]["l_wrist"]["fz_rms_error_N"] < 0.01 * WEIGHT


def test_lifting_a_foot_without_shifting_the_weight_falls(robot, plans):
    """The right foot lifted with the CoM between the feet: reported as a fall during the single support, and
    the rollout stops 0.5 s after it."""
    ref, rec, m = run(robot, plans, "no_shift", rigid=True)
    assert m["fell"] and 0.6 < m["fall_time_s"] < 2.1
    assert not m["completed"] and "after the fall" in m["stop_reason"]
    assert rec.t[-1] <= m["fall_time_s"] + Bounds().after_fall + 0.05
    assert not m["ended_in_planned_contacts"]


def test_divergence_is_a_simulation_error_with_the_recording(robot, plans):
    """A rollout whose speeds exceed the bound stops with a SimulationError naming the time; it keeps the
    samples before."""
    path, sc = plans["stand"]
    model, index = build_scene(sc, rigid_ankles=True)
    ref = load_reference(path, robot.spec, dt=model.opt.timestep)
    with pytest.raises(SimulationError, match=r"diverged: speeds reached .* at t = 0\.\d+ s") as info:
        simulate(model, index, ref, max_speed=1e-12)
    assert isinstance(info.value, SimulationDiverged) and info.value.recording.n >= 1
    model.jnt_stiffness[model.joint("RLEG_JOINT3").id] = 1e14   # an absurd knee spring: MuJoCo rejects the state
    with pytest.raises(SimulationError, match="diverged .*MuJoCo rejected the state"):
        simulate(model, index, ref)
    with pytest.raises(SimulationError, match=r"diverged: MuJoCo rejected the state \(bad \w+: .*\) at t = 0\.\d+ s"):
        simulate(model, index, ref, presettle=0.0)


# ---------------------------------------------------------------------------------------------------- events


def test_contact_intervals_merge_chatter_and_drop_blips():
    """Gaps and blips shorter than min_samples vanish, also a short gap at the start."""
    a = np.array([0, 1, 1, 1, 0, 1, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 1, 1, 1], dtype=bool)
    assert contact_intervals(a, min_samples=2) == [(0, 7), (16, 20)]
    assert contact_intervals(a, min_samples=1) == [(1, 4), (5, 7), (11, 12), (16, 20)]


def _synthetic(dt=0.001, T=2.0):
    """A right sole planned to touch down at 1.0 s, a left wrist planned in contact throughout."""
    t = np.arange(0, T + dt / 2, dt)
    n = t.size
    planned = np.zeros((n, 2), dtype=bool)
    planned[t >= 1.0, 0] = True
    planned[:, 1] = True
    fn = np.zeros((n, 2))
    fn[(t >= 1.02) & ~((t >= 1.05) & (t < 1.08)) & ~((t >= 1.2) & (t < 1.21)), 0] = 200.0
    # touchdown at 1.02, a 30 ms hop at 1.05, a 10 ms force dip at 1.2 with the sole staying down
    fn[t < 1.5, 1] = 30.0                                        # the wrist leaves at 1.5 s, for good
    z = np.zeros((n, 2, 3))
    z[(t >= 1.05) & (t < 1.08), 0, 2] = 0.004                    # 4 mm in the air
    ref = SimpleNamespace(dt=dt, active=planned)
    rec = SimpleNamespace(t=t, n=n, surfaces=("r_sole", "l_wrist"), normal_force=fn, surface_xyz=z)
    return ref, rec


def test_hops_and_releases_while_planned_are_reported():
    """A touchdown followed by a 30 ms flight is one hop (4 mm), a force dip without lift is chatter; a wrist
    leaving while planned in contact is a release while planned, and released at the end."""
    ref, rec = _synthetic()
    ev = compare_events(ref, rec, Bounds())
    assert ev["matched"] == [{"surface": "r_sole", "kind": "creation", "t_planned": 1.0, "t_simulated": 1.02,
                              "delay_s": 0.02}]
    (hop,) = ev["hops"]
    assert hop["hops"] == 1 and hop["flight_s"] == pytest.approx(0.03) and hop["max_lift_mm"] == pytest.approx(4.0)
    assert hop["chatter"] == 1 and ev["extra"] == [{"surface": "l_wrist", "kind": "release", "t": 1.5}]
    assert ev["released_while_planned"] == [{"surface": "l_wrist", "t_release": 1.5, "t_recontact": None}]
    assert ev["end"]["l_wrist"] == {"planned": True, "simulated": False, "released_at_s": 1.5}
    assert ev["end"]["r_sole"]["simulated"] and ev["missing"] == []


def test_a_late_contact_beyond_the_window_is_missing_and_extra():
    """A touchdown 0.5 s after the planned one is not matched: the creation is missing, the simulated one extra."""
    ref, rec = _synthetic()
    rec.normal_force[:, 0] = np.where(rec.t >= 1.5, 200.0, 0.0)
    ev = compare_events(ref, rec, Bounds())
    assert ev["missing"] == [{"surface": "r_sole", "kind": "creation", "t": 1.0}]
    assert {"surface": "r_sole", "kind": "creation", "t": 1.5} in ev["extra"]


def _seated_synthetic(dt=0.001, T=2.0):
    """Feet, left wrist and seat planned in contact at the end (the seat from 1.0 s); in the simulation the seat
    touches down at 1.02 s, the wrist leaves at 1.5 s for good, the right sole only lands 0.1 s before the end."""
    t = np.arange(0, T + dt / 2, dt)
    n = t.size
    surfaces = ("r_sole", "l_sole", "l_wrist", "seat")
    planned = np.ones((n, 4), dtype=bool)
    planned[t < 1.0, 3] = False
    fn = np.full((n, 4), 150.0)
    fn[t < 1.02, 3] = 0.0
    fn[t >= 1.5, 2] = 0.0
    fn[t < T - 0.1, 0] = 0.0
    ref = SimpleNamespace(dt=dt, active=planned, seat_surfaces=SEATS)
    rec = SimpleNamespace(t=t, n=n, surfaces=surfaces, normal_force=fn)
    return ref, rec


def test_final_contacts_say_which_are_held_and_when_the_others_left():
    """A contact of the final phase is held only if in contact over the whole end window: the seat and left
    sole are, the wrist left at 1.5 s, the right sole landing 0.1 s before the end (< 0.25 s) is not held."""
    ref, rec = _seated_synthetic()
    f = final_contacts(ref, rec, Bounds())
    assert f["planned"] == ["r_sole", "l_sole", "l_wrist", "seat"] and f["seat_planned"]
    assert f["held"] == ["l_sole", "seat"] and f["extra"] == []
    assert f["released"] == [{"surface": "r_sole", "t_release": None}, {"surface": "l_wrist", "t_release": 1.5}]
    assert final_contacts(ref, rec, Bounds(end_window=0.05))["held"] == ["r_sole", "l_sole", "seat"]


def test_seated_needs_the_seat_held_and_no_fall_but_not_the_hand():
    """Seated: completed, no fall, the seat held, even with the hand released (the paper's run); not seated
    after a fall or a stopped run or with the seat lost; None without a planned seat contact."""
    ref, rec = _seated_synthetic()
    f = final_contacts(ref, rec, Bounds())
    assert end_verdicts(f, completed=True, fell=False, seat_surfaces=SEATS) == (True, False)
    assert end_verdicts(f, completed=True, fell=True, seat_surfaces=SEATS) == (False, False)
    assert end_verdicts(f, completed=False, fell=False, seat_surfaces=SEATS) == (False, False)
    rec.normal_force[-100:, 3] = 0.0                          # the waist leaves the seat 0.1 s before the end
    assert end_verdicts(final_contacts(ref, rec, Bounds()), completed=True, fell=False,
                        seat_surfaces=SEATS) == (False, False)
    ref.active[:, 3] = False
    rec.normal_force[:] = 150.0
    assert end_verdicts(final_contacts(ref, rec, Bounds()), completed=True, fell=False,
                        seat_surfaces=SEATS) == (None, True)


def test_plan_contacts_off_the_environment_are_unreachable(robot, plans):
    """The reach plan's wrist lands on the table top (pad within 1 mm of it, the feet on the floor): nothing is
    unreachable; with the table top moved 0.3 m farther (its near edge 0.3 m beyond the wrist), the same plan's
    wrist contact is unreachable: its pad is more than 0.2 m from every environment body."""
    path, sc = plans["reach"]
    model, index = build_scene(sc, rigid_ankles=True)
    ref = load_reference(path, robot.spec, dt=model.opt.timestep, scenario=sc)
    gaps = plan_contact_gaps(model, index, ref)
    assert gaps["unreachable"] == []
    by_surface = {st["surface"]: st for st in gaps["stretches"]}
    assert set(by_surface) == {"l_sole", "r_sole", "l_wrist"}
    assert by_surface["l_wrist"]["nearest"] == "table_top" and abs(by_surface["l_wrist"]["max_gap_mm"]) < 1.0
    assert all(abs(by_surface[f]["max_gap_mm"]) < 1.0 and by_surface[f]["nearest"] == "floor"
               for f in ("l_sole", "r_sole"))
    table = sc.environment["table_top"]
    moved = dataclasses.replace(table, pose=dataclasses.replace(table.pose, xyz=tuple(np.add(table.pose.xyz,
                                                                                             (0.36, 0.0, 0.0)))))
    far = dataclasses.replace(sc, environment={**sc.environment, "table_top": moved})
    model2, index2 = build_scene(far, rigid_ankles=True)
    (st,) = plan_contact_gaps(model2, index2, ref)["unreachable"]
    assert st["surface"] == "l_wrist" and 200.0 < st["max_gap_mm"] < 350.0


# ---------------------------------------------------------------------------------------------------- stage


def _ctx(sc, tmp_path, **options):
    import stages.simulate as stage
    from pipeline.runner import StageContext, default_options

    opts = default_options(stage)
    for k, v in options.items():
        setattr(opts, k, v)
    out = tmp_path / "runs" / sc.name / "simulate"
    out.mkdir(parents=True, exist_ok=True)
    return StageContext(scenario=sc, scenario_path=Path(sc.source), runs_dir=tmp_path / "runs", out_dir=out,
                        options=opts)


def test_stage_writes_recordings_report_video_and_plot(plans, tmp_path):
    """`mcsip simulate` on the standing plan: both runs, simulate.json with the documented fields, 1 kHz
    recordings, a video per run (unless offscreen rendering is unavailable) and the force/torque plot."""
    import json

    import stages.simulate as stage

    path, sc = plans["stand"]
    ctx = _ctx(sc, tmp_path, plan_dir=str(path.parent), hold=0.2)
    summary = stage.run(ctx)
    assert set(summary["runs"]) == {"flexible", "rigid"} and not any(r["fell"] for r in summary["runs"].values())
    doc = json.loads((ctx.out_dir / "simulate.json").read_text())
    assert doc["robot_mass_kg"] == pytest.approx(56.858, abs=1e-3)   # the robot, not the environment bodies
    assert {"scenario", "trajectory", "plan_duration_s", "hold_s", "timestep_s", "contact", "bounds", "artifacts",
            "runs", "differences", "plan_contacts"} <= set(doc)
    assert doc["plan_contacts"]["unreachable"] == []
    assert doc["contact"]["friction"] == {"floor": 0.7} and doc["contact"]["condim"] == 3
    for ankles in ("flexible", "rigid"):
        m = doc["runs"][ankles]
        assert {"fell", "seated", "ended_in_planned_contacts", "final_contacts", "tracking", "contact_forces",
                "total_vertical_force", "knee_torque", "torque", "events", "unplanned_contacts",
                "real_time_factor"} <= set(m)
        assert m["seated"] is None and m["ended_in_planned_contacts"]
        assert {"planned", "simulated", "matched", "missing", "extra", "hops", "retouches",
                "released_while_planned", "end"} <= set(m["events"])
        with np.load(ctx.out_dir / f"{ankles}.npz") as z:
            assert np.allclose(np.diff(z["t"]), 1e-3) and z["wrench"].shape == (z["t"].size, 5, 6)
            assert z["tau"].shape == (z["t"].size, 30) and z["base_quat"].shape == (z["t"].size, 4)
        video = doc["artifacts"][f"video_{ankles}"]
        assert video.startswith("skipped") or (ctx.out_dir / video).stat().st_size > 1000
    assert (ctx.out_dir / "forces.png").stat().st_size > 10000
    assert any("hops" in line for line in doc["differences"])
    assert any(line.startswith("final contacts held: flexible 2/2; rigid 2/2") for line in doc["differences"])
    fid = doc["fidelity"]                               # standing still: executed as planned
    assert fid["run"] == "flexible" and fid["gated"] and fid["pass"], fid["failing"]
    assert set(fid["criteria"]) == {"foot_force_rms", "no_unplanned_load", "contacts_carry_load", "no_foot_hop"}
    assert not doc["runs"]["rigid"]["fidelity"]["failing"] and summary["fidelity"]["pass"]


def test_stage_exits_5_when_the_flexible_replay_is_not_faithful(plans, tmp_path):
    """The plan that lifts a foot without shifting the weight falls: the fidelity verdict fails, the stage writes
    simulate.json and raises FidelityError (exit 5) naming the failing criteria; with --no-fidelity-gate it
    only warns."""
    import json

    import stages.simulate as stage
    from pipeline.errors import FidelityError

    path, sc = plans["no_shift"]
    ctx = _ctx(sc, tmp_path, plan_dir=str(path), hold=0.0, flexible_ankles=True, no_video=True)
    with pytest.raises(FidelityError) as err:
        stage.run(ctx)
    assert err.value.exit_code == 5 and "\n" not in str(err.value)
    doc = json.loads((ctx.out_dir / "simulate.json").read_text())
    fid = doc["fidelity"]
    assert not fid["pass"] and fid["gated"] and fid["failing"]
    assert all(name in str(err.value) for name in fid["failing"])
    ctx = _ctx(sc, tmp_path, plan_dir=str(path), hold=0.0, flexible_ankles=True, no_video=True,
               no_fidelity_gate=True)
    assert stage.run(ctx)["fidelity"] == {"run": "flexible", "pass": False, "failing": fid["failing"],
                                          "gated": False}


def test_stage_rigid_only_with_feedforward(plans, tmp_path):
    """--rigid-ankles --feedforward: one run, flagged, no video with --no-video."""
    import json

    import stages.simulate as stage

    path, sc = plans["stand"]
    ctx = _ctx(sc, tmp_path, plan_dir=str(path), hold=0.0, rigid_ankles=True, feedforward=True, no_video=True)
    stage.run(ctx)
    doc = json.loads((ctx.out_dir / "simulate.json").read_text())
    assert set(doc["runs"]) == {"rigid"} and doc["runs"]["rigid"]["feedforward"] and "differences" not in doc
    assert not list(ctx.out_dir.glob("video_*"))


def test_missing_trajectory_names_what_to_run(shift, tmp_path):
    """No optimize output: a one-line McsipError naming the file and `mcsip optimize SCENARIO`."""
    import stages.simulate as stage

    with pytest.raises(McsipError, match=r"no trajectory at .*optimize/trajectory\.npz: run `mcsip optimize "
                                         r"shift_weight --runs-dir \S+` first") as info:
        stage.run(_ctx(shift, tmp_path))
    assert "\n" not in str(info.value)


def test_trajectory_of_another_robot_is_rejected(robot, plans, tmp_path):
    """A trajectory whose joint names differ from the model's names the missing and the unknown joints."""
    path, sc = plans["stand"]
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    names = data["joint_names"].astype(object)
    names[0] = "RLEG_HIP_Y"
    data["joint_names"] = names.astype(str)
    bad = tmp_path / "trajectory.npz"
    np.savez(bad, **data)
    with pytest.raises(ArtifactError, match=r"does not match robot 'hrp2': joints missing: RLEG_JOINT0; "
                                            r"unknown: RLEG_HIP_Y"):
        load_reference(bad, robot.spec, dt=1e-3, scenario=sc)
    data["contact_points"] = np.array(["XX." + p.split(".", 1)[1] for p in data["contact_points"]])
    data["joint_names"] = np.array(robot.joint_names)
    np.savez(bad, **data)
    with pytest.raises(ArtifactError, match="contact 'XX', which scenario 'shift_weight' does not define"):
        load_reference(bad, robot.spec, dt=1e-3, scenario=sc)


def test_cli_registers_the_stage_and_its_options():
    """`mcsip simulate` exists with --rigid-ankles, --feedforward, --plan-dir, --hold, --no-video; the two
    ankle selections exclude each other."""
    from pipeline.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["simulate", "shift_weight", "--rigid-ankles", "--feedforward", "--plan-dir", "x",
                              "--hold", "0.5", "--no-video"])
    assert args.rigid_ankles and args.feedforward and args.plan_dir == "x" and args.hold == 0.5 and args.no_video
    with pytest.raises(SystemExit):
        parser.parse_args(["simulate", "--rigid-ankles", "--flexible-ankles"])
    assert isinstance(args, argparse.Namespace)
