"""The fidelity verdict of a replay (pipeline.sim.fidelity) on fabricated force records: a faithful replay passes, and
each planted fault (an unplanned impact before the seat's contact, an impact inside a contact, a loaded collision
body, a contact that carries nothing, a foot hop, a foot force offset, a run that stopped) fails its criterion by
name with the measured figure; `mcsip simulate`'s gate raises FidelityError (exit code 5)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pipeline import GRAVITY
from pipeline.errors import FidelityError
from pipeline.sim.fidelity import CRITERIA, failure_summary, feet_of, fidelity_verdict, planned_contacts
from pipeline.scenario.schema import load_scenario
from robots import robot_spec

SIT_YAML = """\
name: sit_small
description: both feet, then the waist on a seat (fidelity tests).
robot: hrp2
environment:
  floor:
    shape: box
    size: [4.0, 4.0, 0.1]
    pose: {xyz: [0.0, 0.0, -0.05], rpy: [0.0, 0.0, 0.0]}
  chair_seat:
    shape: box
    size: [0.40, 0.44, 0.04]
    pose: {xyz: [-0.55, 0.0, 0.40], rpy: [0.0, 0.0, 0.0]}
contacts:
  LF0: {surface: l_sole, env: floor, target: {xyz: [0.0245, 0.105, 0.0], rpy: [0.0, 0.0, 0.0]}}
  RF0: {surface: r_sole, env: floor, target: {xyz: [0.0245, -0.105, 0.0], rpy: [0.0, 0.0, 0.0]}}
  SEAT: {surface: seat, env: chair_seat, target: {xyz: [-0.435, 0.0, 0.42], rpy: [0.0, 0.0, 0.0]}}
phases:
  - {contacts: [LF0, RF0], duration: 1.0}
  - {contacts: [LF0, RF0, SEAT], duration: 1.0}
"""

DT = 0.001
MASS = 56.0
W = MASS * GRAVITY


@pytest.fixture(scope="module")
def spec():
    return robot_spec("hrp2")


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenarios") / "sit_small.yaml"
    path.write_text(SIT_YAML)
    return load_scenario(str(path))


def faithful(spec, *, hold=0.2):
    """A 2 s plan (+ hold): feet W/2 each, then from t = 1 s feet W/4 each and the seat W/2 (vertical); the
    recording is the plan exactly."""
    surfaces = tuple(s.name for s in spec.surfaces)
    bodies = tuple(dict.fromkeys(c.body for c in spec.capsules))
    t = np.arange(0.0, 2.0 + hold + DT / 2, DT)
    n = t.size
    fz = np.zeros((n, len(surfaces)))
    r, l, seat = (surfaces.index(s) for s in ("r_sole", "l_sole", "seat"))
    fz[:, [r, l]] = np.where(t[:, None] < 1.0, W / 2, W / 4)
    fz[t >= 1.0, seat] = W / 2
    force = np.zeros((n, len(surfaces), 3))
    force[..., 2] = fz
    ref = SimpleNamespace(t=t, dt=DT, duration=2.0, surfaces=surfaces, force=force,
                          phase_start=np.array([0.0, 1.0, 2.0]))
    wrench = np.zeros((n, len(surfaces), 6))
    wrench[..., :3] = force
    rec = SimpleNamespace(n=n, surfaces=surfaces, wrench=wrench, normal_force=fz.copy(), bodies=bodies,
                          body_normal_force=np.zeros((n, len(bodies))))
    return ref, rec


def _set(rec, surface, t0, t1, value):
    """Simulated load (normal and vertical) of ``surface`` set to ``value`` [N] over [t0, t1)."""
    i = rec.surfaces.index(surface)
    sel = slice(int(round(t0 / DT)), int(round(t1 / DT)))
    rec.normal_force[sel, i] = value
    rec.wrench[sel, i, 2] = value


def verdict(scenario, spec, ref, rec):
    return fidelity_verdict(ref, rec, scenario, spec, weight=W)


def test_feet_come_from_the_parameter_file(spec):
    """The feet are the surfaces on the sole plates behind the ankle bushes (robots/hrp2/params.yaml)."""
    assert feet_of(spec) == ("r_sole", "l_sole")


def test_planned_contacts_follow_the_phases_and_hold_the_last(scenario, spec):
    surfaces = tuple(s.name for s in spec.surfaces)
    c = planned_contacts(scenario, np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.999, 1.0, 2.5]), surfaces)
    seat = surfaces.index("seat")
    assert c[:, seat].tolist() == [-1, -1, 2, 2] and (c[:, surfaces.index("r_sole")] == 1).all()


def test_a_faithful_replay_passes_every_criterion(scenario, spec):
    ref, rec = faithful(spec)
    v = verdict(scenario, spec, ref, rec)
    assert v["pass"] and v["failing"] == [] and list(v["criteria"]) == list(CRITERIA)
    assert v["criteria"]["foot_force_rms"]["feet"]["l_sole"]["rms_error_N"] == 0.0
    assert v["criteria"]["contacts_carry_load"]["contacts"]["SEAT"]["carried_fraction"] == 1.0
    assert v["criteria"]["no_unplanned_load"]["unplanned_time_s"] == 0.0


def test_a_planted_seat_impact_before_its_contact_is_caught(scenario, spec):
    """The seat hits with 7.8 m g 100 ms before its planned contact, for 30 ms: unplanned load (30 ms > 20 ms), and
    the message names the criterion, the body, the force and the time."""
    ref, rec = faithful(spec)
    _set(rec, "seat", 0.9, 0.93, 7.8 * W)
    v = verdict(scenario, spec, ref, rec)
    assert not v["pass"] and v["failing"] == ["no_unplanned_load"]
    x = v["criteria"]["no_unplanned_load"]
    assert x["unplanned_time_s"] == pytest.approx(0.030) and not x["unplanned_time_pass"] and x["peaks_pass"]
    assert x["bodies"]["seat"] == {"kind": "surface", "time_s": pytest.approx(0.030), "peak_N": pytest.approx(7.8 * W),
                                   "t_first": pytest.approx(0.9)}
    msg = failure_summary(v)
    assert "no_unplanned_load" in msg and "seat" in msg and "0.900 s" in msg
    short = faithful(spec)[1]
    _set(short, "seat", 0.9, 0.915, 7.8 * W)                      # 15 ms: within the 20 ms budget
    assert verdict(scenario, spec, ref, short)["criteria"]["no_unplanned_load"]["unplanned_time_pass"]


def test_an_impact_inside_a_planned_contact_exceeds_its_peak_bound(scenario, spec):
    """A 5 ms spike of 3 m g at the seat's touchdown: within the unplanned-time budget, but above 1.5 x the planned
    peak (W/2) + 10 % W."""
    ref, rec = faithful(spec)
    _set(rec, "seat", 1.0, 1.005, 3.0 * W)
    v = verdict(scenario, spec, ref, rec)
    assert v["failing"] == ["no_unplanned_load"]
    p = v["criteria"]["no_unplanned_load"]["peaks"]["SEAT"]
    assert p["limit_N"] == pytest.approx(1.5 * W / 2 + 0.1 * W) and p["simulated_peak_N"] == pytest.approx(3 * W)
    assert not p["pass"] and p["t_peak"] == pytest.approx(1.0)
    assert "SEAT peak" in failure_summary(v)


def test_a_loaded_collision_body_is_unplanned_load_unless_it_carries_a_planned_contact(scenario, spec):
    """The right hand's capsule pushes on the environment with 20 % m g for 25 ms: unplanned; the right foot's
    capsule (which carries r_sole, planned on the floor) loaded as long is not."""
    ref, rec = faithful(spec)
    rec.body_normal_force[500:525, rec.bodies.index("r_hand")] = 0.2 * W
    v = verdict(scenario, spec, ref, rec)
    assert v["failing"] == ["no_unplanned_load"]
    assert v["criteria"]["no_unplanned_load"]["bodies"]["r_hand"]["kind"] == "collision body"
    ref, rec = faithful(spec)
    rec.body_normal_force[500:525, rec.bodies.index("r_foot")] = 0.2 * W
    assert verdict(scenario, spec, ref, rec)["pass"]


def test_a_contact_that_does_not_carry_its_load_is_caught(scenario, spec):
    """The seat carries nothing during its first 0.2 s (of 1.2 s planned loaded): 83 % < 90 %."""
    ref, rec = faithful(spec)
    _set(rec, "seat", 1.0, 1.2, 0.0)
    v = verdict(scenario, spec, ref, rec)
    assert v["failing"] == ["contacts_carry_load"]
    x = v["criteria"]["contacts_carry_load"]["contacts"]["SEAT"]
    assert x["carried_fraction"] == pytest.approx(1.0 / 1.2, abs=2e-3) and x["unloaded_stretches"] == 1


def test_a_foot_hop_longer_than_10_ms_is_caught(scenario, spec):
    """The left foot leaves the floor for 15 ms while planned with W/2: a hop; for 9 ms it is not."""
    ref, rec = faithful(spec)
    _set(rec, "l_sole", 0.5, 0.515, 0.0)
    v = verdict(scenario, spec, ref, rec)
    assert "no_foot_hop" in v["failing"]
    h = v["criteria"]["no_foot_hop"]["feet"]["l_sole"]
    assert h["longest_drop_s"] == pytest.approx(0.015) and h["t_longest"] == pytest.approx(0.5)
    assert h["drops_over_limit"] == 1 and v["criteria"]["no_foot_hop"]["feet"]["r_sole"]["pass"]
    ref, rec = faithful(spec)
    _set(rec, "l_sole", 0.5, 0.509, 0.0)
    assert verdict(scenario, spec, ref, rec)["criteria"]["no_foot_hop"]["pass"]


def test_foot_force_rms_is_over_the_plan_only(scenario, spec):
    """A right-foot offset of 12 % m g over the plan fails the RMS criterion (12 % > 10 %); the same offset only
    during the hold does not count."""
    ref, rec = faithful(spec)
    i = rec.surfaces.index("r_sole")
    rec.wrench[:2001, i, 2] += 0.12 * W
    v = verdict(scenario, spec, ref, rec)
    assert v["failing"] == ["foot_force_rms"]
    assert v["criteria"]["foot_force_rms"]["feet"]["r_sole"]["rms_error_weight_pct"] == pytest.approx(12.0)
    ref, rec = faithful(spec)
    rec.wrench[2001:, i, 2] += 0.5 * W
    assert verdict(scenario, spec, ref, rec)["pass"]


def test_a_run_that_stopped_before_the_plan_ends_fails(scenario, spec):
    ref, rec = faithful(spec)
    n = 1500
    cut = SimpleNamespace(n=n, surfaces=rec.surfaces, wrench=rec.wrench[:n], normal_force=rec.normal_force[:n],
                          bodies=rec.bodies, body_normal_force=rec.body_normal_force[:n])
    v = verdict(scenario, spec, ref, cut)
    assert not v["pass"] and v["failing"] == [] and not v["covered"]["pass"]
    assert "stopped at 1.500 s" in failure_summary(v)


def test_the_gate_raises_fidelity_error_with_its_own_exit_code():
    """FidelityError is an McsipError with exit code 5 (distinct from the audit's 4 and the solver's 3)."""
    from pipeline.audit.checks import AuditFailed
    from pipeline.errors import McsipError, SolverError

    assert issubclass(FidelityError, McsipError) and FidelityError.exit_code == 5
    assert len({FidelityError.exit_code, AuditFailed.exit_code, SolverError.exit_code, McsipError.exit_code}) == 4
    assert FidelityError("x", {"pass": False}).verdict == {"pass": False}


def test_report_puts_the_fidelity_verdict_first_and_times_the_motion_against_the_paper(scenario, spec, tmp_path):
    """report.md (built from fabricated artifacts): the first verdict line is the gated replay's fidelity FAIL
    naming the failing criterion, a fidelity section lists every criterion with its figures for both replays, and
    the timing section gives the phase durations next to the paper's final stance at 12 s."""
    import json

    from pipeline.report.run_report import build_report

    ref, rec = faithful(spec)
    _set(rec, "seat", 0.9, 0.93, 7.8 * W)
    bad = verdict(scenario, spec, ref, rec)
    good = verdict(scenario, spec, *faithful(spec))
    base = tmp_path / "runs" / "sit_small"
    for sub, name, doc in (
            ("simulate", "simulate.json", {"fidelity": {"run": "flexible", "gated": True, **bad},
                                           "runs": {"flexible": {"fidelity": bad}, "rigid": {"fidelity": good}}}),
            ("optimize", "summary.json", {"status": "Solve_Succeeded", "success": True, "durations_s": [1.0, 1.0]}),
            ("audit", "audit.json", {"pass": True, "phase_start": [0.0, 1.0, 2.0], "families": {}})):
        (base / sub).mkdir(parents=True)
        (base / sub / name).write_text(json.dumps(doc))
    md = build_report(tmp_path / "runs", "sit_small")
    verdict_block = md.split("## Verdict", 1)[1].strip().splitlines()
    assert verdict_block[0].startswith("- **execution fidelity, flexible ankles (joint PD): FAIL** (gates")
    assert "failing: **no_unplanned_load**" in verdict_block[0]
    fid = md.split("## Execution fidelity", 1)[1].split("\n## ", 1)[0]
    assert "### flexible ankles, joint PD: **FAIL** (gated)" in fid and "### rigid ankles, joint PD: **PASS**" in fid
    assert all(f"| {c} |" in fid for c in CRITERIA) and "seat 0.03 s" in fid
    timing = md.split("## Timing", 1)[1].split("\n## ", 1)[0]
    assert "| 1 | - | 1.0 | 1.0 |" in timing and "paper" not in timing      # not the paper's scenario
    import pipeline.report.run_report as report

    (tmp_path / "runs" / "sit_small").rename(tmp_path / "runs" / report.PAPER_SCENARIO)
    base = tmp_path / "runs" / report.PAPER_SCENARIO
    durations = [0.5] * 12 + [1.0]
    (base / "optimize" / "summary.json").write_text(json.dumps({"durations_s": durations}))
    (base / "audit" / "audit.json").write_text(json.dumps(
        {"pass": True, "phase_start": [0.5 * k for k in range(13)] + [7.0], "families": {}}))
    timing = build_report(tmp_path / "runs", report.PAPER_SCENARIO).split("## Timing", 1)[1].split("\n## ", 1)[0]
    assert "final contact stance at t = 12 s" in timing and "this one at 6.000 s" in timing
    assert "| 12 | LF2 RF2 LW SEAT | 6.0 | 1.0 | begins at ≈ 12 s |" in timing
    assert "What is still different from the paper" in timing and "does not execute the plan as planned" in timing
