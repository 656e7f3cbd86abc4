"""The compare stage: the Rerun recording of plan vs simulation, its plot, and the run's report.md.

The optimizer does not converge yet, so the fixture builds the artifacts itself: a smooth random plan of
``shift_weight`` (tests/test_plan.py::moving_plan) exported as ``optimize/trajectory.npz`` with a hand-written
``summary.json``, both simulations of it by the simulate stage (no video), and audit reports with the
documented keys.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import ArtifactError
from pipeline.trajectory.plan import export_trajectory
from pipeline.report.run_report import build_report, v
from pipeline.model.robot import freeflyer_model, load_robot
from pipeline.runner import StageContext
from pipeline.scenario.schema import load_scenario
from test_plan import moving_plan  # tests/ is on sys.path (rootdir conftest, no __init__.py)

SCENARIO = "shift_weight"


def _rerun_cli() -> str | None:
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else shutil.which("rerun")


def _ctx(runs: Path, stage: str, **options) -> StageContext:
    sc = load_scenario(SCENARIO)
    return StageContext(scenario=sc, scenario_path=Path(sc.source), runs_dir=runs, out_dir=runs / SCENARIO / stage,
                        options=argparse.Namespace(**options))


SUMMARY = {"scenario": SCENARIO, "discretization": "sip", "status": "Maximum_Iterations_Exceeded", "success": False,
           "iterations": 3000, "wall_time_s": 1234.56, "n_variables": 2468, "n_constraints": 13579,
           "constraints_by_family": {"torque": 4321, "friction": 987, "collision": 65},
           "objective": {"total": 12.3456, "torque": 10.5, "jerk": 0.8456, "duration": 1.0},
           "max_violation_by_family": {"torque": 0.0123, "friction": 0.00045, "collision": 0.0},
           "max_violation": 0.0123}


GRID_SUMMARY = dict(SUMMARY, discretization="grid", status="Solve_Succeeded", success=True, iterations=77,
                    wall_time_s=65.43, n_constraints=4321, objective={"total": 10.9876, "total_duration_s": 3.21},
                    max_violation=1.5e-07)


def _audit(passed: bool, scale: float) -> dict:
    fams = {}
    for i, name in enumerate(("torque", "friction", "collision")):
        fams[name] = {"pass": passed or i > 0, "unit": "-", "tolerance": 1e-6,
                      "worst_margin": round(scale * (i - 0.7), 4), "t_worst": 1.234 + i, "phase_worst": i,
                      "time_in_violation_s": 0.0 if passed else 0.056 * (i + 1)}
    # torque's worst stretch, between grid points, and a milder one containing a knot
    viols = [] if passed else [
        {"family": "torque", "constraint": "torque/RLEG_JOINT3", "t_start": 1.2, "t_end": 1.256, "duration_s": 0.056,
         "worst_margin": round(scale * -0.7, 4), "t_worst": 1.234, "on_grid": False},
        {"family": "torque", "constraint": "torque/LLEG_JOINT3", "t_start": 2.0, "t_end": 2.01, "duration_s": 0.01,
         "worst_margin": -0.001, "t_worst": 2.005, "on_grid": True}]
    return {"schema": "mcsip.audit/1", "pass": passed, "scenario": SCENARIO, "rate_hz": 1000.0, "duration_s": 5.2,
            "failing_families": [] if passed else ["torque"], "families": fams, "violations": viols}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A runs directory with a plan, its two simulations and audit reports of ``shift_weight``."""
    from stages import simulate

    root = tmp_path_factory.mktemp("runs")
    robot = load_robot("hrp2")
    sc = load_scenario(SCENARIO)
    opt = root / SCENARIO / "optimize"
    opt.mkdir(parents=True)
    traj = export_trajectory(moving_plan(robot, sc, amplitude=0.02), sc, robot, rate=100.0)
    np.savez(opt / "trajectory.npz", **traj)
    (opt / "summary.json").write_text(json.dumps(SUMMARY))
    # a random plan, not executed as planned: its fidelity verdict is reported, not gated
    simulate.run(_ctx(root, "simulate", no_video=True, hold=0.2, no_fidelity_gate=True))
    for sub, doc in (("audit", _audit(True, 0.1)), ("audit-grid", _audit(False, 0.2))):
        (root / SCENARIO / sub).mkdir()
        (root / SCENARIO / sub / "audit.json").write_text(json.dumps(doc))
    (root / SCENARIO / "optimize-grid").mkdir()
    (root / SCENARIO / "optimize-grid" / "summary.json").write_text(json.dumps(GRID_SUMMARY))
    return root


@pytest.fixture(scope="module")
def compared(runs):
    """The compare stage's summary on ``runs``."""
    from stages import compare

    return compare.run(_ctx(runs, "compare"))


def test_recording_is_accepted_by_rerun_verify(runs, compared):
    """`rerun rrd verify` accepts plan_vs_sim.rrd, which stays small (< 10 MB)."""
    rrd = runs / SCENARIO / "compare" / "plan_vs_sim.rrd"
    assert compared["artifacts"]["recording"] == rrd.name and rrd.stat().st_size < 10e6
    cli = _rerun_cli()
    if cli is None:
        pytest.skip("no rerun CLI")
    res = subprocess.run([cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


def test_recording_holds_plan_simulations_environment_and_series(runs, compared):
    """The recording has the robot and force arrows of the plan and of both runs, the floor, and the force and
    knee-torque series of every motion (entity paths from `rerun rrd stats`)."""
    cli = _rerun_cli()
    if cli is None:
        pytest.skip("no rerun CLI")
    rrd = runs / SCENARIO / "compare" / "plan_vs_sim.rrd"
    out = subprocess.run([cli, "rrd", "stats", str(rrd)], capture_output=True, text=True, timeout=120).stdout
    entities = set(re.findall(r"^(/[\w/]+):", out, flags=re.M))
    expected = {"/world/environment/floor"}
    for m in ("plan", "flexible", "rigid"):
        expected |= {f"/world/{m}/robot", f"/world/{m}/forces", f"/plots/fz/r_sole/{m}", f"/plots/fz/l_sole/{m}",
                     f"/plots/fz/seat/{m}", f"/plots/fz/total/{m}", f"/plots/knee/RLEG_JOINT3/{m}",
                     f"/plots/knee/LLEG_JOINT3/{m}"}
    assert expected <= entities, sorted(expected - entities)
    assert (runs / SCENARIO / "compare" / "plan_vs_sim.png").stat().st_size > 10_000


def test_capsules_are_placed_as_in_mujoco(runs):
    """Capsule poses from Pinocchio FK of a simulated state (bush deflections included) put every capsule's
    centre and axis where MuJoCo has its geom (1e-9 m)."""
    import mujoco
    import pinocchio as pin

    from pipeline.sim.mjscene import build_scene
    from pipeline.report.recording import capsule_poses
    from robots import robot_spec
    from stages.compare import _freeflyer_q

    spec, ff = robot_spec("hrp2"), freeflyer_model("hrp2")
    z = np.load(runs / SCENARIO / "simulate" / "flexible.npz")
    model, _ = build_scene(load_scenario(SCENARIO), rigid_ankles=False)
    data = mujoco.MjData(model)
    for k in (0, z["t"].size // 2, z["t"].size - 1):
        data.qpos[:] = z["qpos"][k]
        mujoco.mj_forward(model, data)
        Q = _freeflyer_q(ff, z["base_xyz"][k:k + 1], z["base_quat"][k:k + 1], z["joint_q"][k:k + 1])
        trans, quats = capsule_poses(ff, spec, Q, z["bush"][k:k + 1])
        seen: dict = {}
        for i, cap in enumerate(spec.capsules):
            j = seen.setdefault(cap.body, 0)
            seen[cap.body] += 1
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{cap.body}_{j}")
            assert g >= 0, cap.body
            R = pin.Quaternion(quats[0, i]).toRotationMatrix()          # xyzw, as logged
            centre = trans[0, i] + 0.5 * cap.length * R[:, 2]
            assert np.linalg.norm(centre - data.geom_xpos[g]) < 1e-9
            assert np.linalg.norm(np.cross(R[:, 2], data.geom_xmat[g].reshape(3, 3)[:, 2])) < 1e-9


def test_a_sphere_body_is_logged_and_drawn_as_a_sphere():
    """The ball of tests/scenarios/shift_weight_ball.yaml is a static Rerun Ellipsoids3D of its radius at its centre
    (``world/environment/ball``), and the matplotlib posture view draws it as 3 great circles of that radius."""
    import rerun as rr

    from pipeline.report.recording import _log_environment
    from pipeline.report.render import draw_posture

    sc = load_scenario(Path(__file__).resolve().parent / "scenarios" / "shift_weight_ball.yaml")
    centre, radius = sc.body("ball").pose.translation(), sc.body("ball").radius
    logged, lines = {}, []

    class _Recording:                       # the one method _log_environment calls
        def log(self, path, archetype, static=False):
            logged[path] = (archetype, static)

    class _Axis:                            # the one method draw_posture calls
        def plot(self, *xyz, **style):
            lines.append(np.stack(xyz, axis=1))

    _log_environment(_Recording(), sc)
    ball, static = logged["world/environment/ball"]
    assert isinstance(ball, rr.Ellipsoids3D) and static and isinstance(logged["world/environment/floor"][0], rr.Boxes3D)
    np.testing.assert_allclose(ball.half_sizes.as_arrow_array().to_pylist(), [[radius] * 3], rtol=1e-6)
    np.testing.assert_allclose(ball.centers.as_arrow_array().to_pylist(), [centre], rtol=1e-6)
    robot = load_robot("hrp2")
    draw_posture(_Axis(), robot, sc, robot.half_sitting())
    circles = [ln for ln in lines if ln.shape[0] > 2]   # the capsules are 2-point segments, the floor is not drawn
    assert len(circles) == 3
    offsets = np.concatenate(circles) - centre
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), radius, atol=1e-12)
    np.testing.assert_allclose(np.abs(offsets).max(axis=0), radius, atol=1e-12)


def test_sample_indices_downsample_to_the_rate():
    """1 kHz samples at 50 Hz: every 20th sample, the first and the last included."""
    from pipeline.report.recording import sample_indices

    t = np.arange(1001) * 1e-3
    assert np.array_equal(sample_indices(t, 50.0), np.arange(0, 1001, 20))


def test_report_numbers_are_those_of_the_artifacts(runs, compared):
    """report.md (written by the stage, equal to build_report) shows the numbers of summary.json, audit.json,
    audit-grid/audit.json and simulate.json exactly as they are in the JSON, in their rows."""
    base = runs / SCENARIO
    text = (base / "report.md").read_text()
    assert text == build_report(runs, SCENARIO)
    s = json.loads((base / "optimize" / "summary.json").read_text())
    assert (f"{v(s['iterations'])} iterations in {v(s['wall_time_s'])} s" in text
            and f"{v(s['n_variables'])} variables, {v(s['n_constraints'])} constraints" in text)
    assert f"objective: {v(s['objective']['total'])}; max violation: {v(s['max_violation'])}" in text
    for fam, rows in s["constraints_by_family"].items():
        assert f"| {fam} | {v(rows)} | {v(s['max_violation_by_family'][fam])} |" in text
    for sub in ("audit", "audit-grid"):
        a = json.loads((base / sub / "audit.json").read_text())
        assert f"**{'PASS' if a['pass'] else 'FAIL'}** at {v(a['rate_hz'])} Hz" in text
        for fam, f in a["families"].items():
            assert (f"| {fam} | {'pass' if f['pass'] else 'FAIL'} | {v(f['worst_margin'])} | {f['unit']} | "
                    f"{v(f['t_worst'])} | {v(f['phase_worst'])} | {v(f['time_in_violation_s'])} |") in text
    # the SIP plan and the grid baseline side by side: solves, then per family worst margin, time in violation and
    # the worst stretch between grid points
    g = json.loads((base / "optimize-grid" / "summary.json").read_text())
    for label, key in (("iterations", "iterations"), ("solve time [s]", "wall_time_s"), ("solver status", "status")):
        assert f"| {label} | {v(s[key])} | {v(g[key])} |" in text
    assert f"| objective | {v(s['objective']['total'])} | {v(g['objective']['total'])} |" in text
    sip_a, grid_a = (json.loads((base / sub / "audit.json").read_text()) for sub in ("audit", "audit-grid"))
    worst = grid_a["violations"][0]
    for fam in sip_a["families"]:
        a, b = sip_a["families"][fam], grid_a["families"][fam]
        off = (f"{v(worst['worst_margin'])} at {v(worst['t_worst'])} s ({v(worst['duration_s'])} s)"
               if fam == "torque" else "-")
        assert (f"| {fam} | {a['unit']} | pass | {v(a['worst_margin'])} | {v(a['time_in_violation_s'])} | - | "
                f"{'pass' if b['pass'] else 'FAIL'} | {v(b['worst_margin'])} | {v(b['time_in_violation_s'])} | "
                f"{off} |") in text, fam
    sim = json.loads((base / "simulate" / "simulate.json").read_text())
    assert set(sim["runs"]) == {"flexible", "rigid"}
    for name, m in sim["runs"].items():
        balance = f"FELL at {v(m['fall_time_s'])} s" if m["fell"] else "stayed up"
        assert f"| {name} | {balance} | {v(m['simulated_s'])} | {v(m['tracking']['joint_rms_rad'])} |" in text
        for surface, f in m["contact_forces"].items():
            assert (f"| {surface} | {name} | {v(f['fz_rms_error_N'])} | {v(f['fz_max_error_N'])} | "
                    f"{v(f['planned_fz_max_N'])} | {v(f['simulated_fz_max_N'])} |") in text
        for knee, k in m["knee_torque"].items():
            assert f"| {knee} | {name} | {v(k['rms_error_Nm'])} | {v(k['max_error_Nm'])} |" in text
        for e in m["events"]["matched"]:
            assert f"| {name} | {e['surface']} | {e['kind']} | {v(e['t_planned'])} | {v(e['t_simulated'])} |" in text
    for line in sim["differences"]:
        assert f"- {line}\n" in text
    for rel in ("compare/plan_vs_sim.png", "simulate/forces.png", "compare/plan_vs_sim.rrd",
                "simulate/simulate.json", "optimize/summary.json"):
        assert f"]({rel})" in text


def test_report_of_missing_artifacts_says_not_run(tmp_path):
    """With no artifact at all, every section says "not run" and nothing fails."""
    text = build_report(tmp_path, SCENARIO)
    for what in ("optimize/summary.json", "audit/audit.json", "audit-grid/audit.json", "simulate/simulate.json"):
        assert f"not run (no `{what}`)" in text
    assert "- compare/plan_vs_sim.rrd: not run" in text


def test_unreadable_artifact_is_reported_not_raised(tmp_path):
    """A truncated summary.json is reported as unreadable."""
    (tmp_path / SCENARIO / "optimize").mkdir(parents=True)
    (tmp_path / SCENARIO / "optimize" / "summary.json").write_text('{"status": ')
    assert "unreadable (JSONDecodeError" in build_report(tmp_path, SCENARIO)


def test_compare_without_simulation_names_the_command_and_still_writes_the_report(runs, tmp_path):
    """No flexible.npz nor rigid.npz: ArtifactError naming `mcsip simulate`; report.md is written anyway."""
    from stages import compare

    (tmp_path / SCENARIO / "optimize").mkdir(parents=True)
    shutil.copy(runs / SCENARIO / "optimize" / "summary.json", tmp_path / SCENARIO / "optimize")
    with pytest.raises(ArtifactError, match=f"run `mcsip simulate {SCENARIO}` first"):
        compare.run(_ctx(tmp_path, "compare"))
    assert "not run (no `simulate/simulate.json`)" in (tmp_path / SCENARIO / "report.md").read_text()


def test_compare_reads_the_plan_of_plan_dir(runs, tmp_path):
    """--plan-dir elsewhere: a missing trajectory there is an ArtifactError naming the file."""
    from stages import compare

    with pytest.raises(ArtifactError, match="no trajectory at .*nowhere"):
        compare.run(_ctx(runs, "compare", plan_dir=str(tmp_path / "nowhere"), no_recording=True))
