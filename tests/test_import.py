"""Import stage: stance postures, initial durations and the initial trajectory."""

import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
import yaml

from pipeline import REPO_ROOT
from pipeline.trajectory.plan import Plan, initial_shares
from pipeline.model.robot import load_robot

MARGIN_TOL = 1e-9


def run_cli(*args, cwd=REPO_ROOT):
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    out = {}
    for name in ("shift_weight", "sit_on_chair"):
        res = run_cli("import", name, "--runs-dir", str(runs))
        assert res.returncode == 0, res.stderr
        out[name] = runs / name / "import"
    return out


@pytest.mark.parametrize("name", ["shift_weight", "sit_on_chair"])
def test_every_stance_is_on_target_balanced_and_collision_free(imported, name):
    """Each stance: contact residual < 1e-6 m, friction margin > 0 N, min distance >= margin."""
    s = json.loads((imported[name] / "summary.json").read_text())
    for st in s["stances"]:
        assert st["contact_residual"] < 1e-6, st
        assert st["friction_margin"] > 0, st
        assert st["min_distance"] >= s["margin_m"] - MARGIN_TOL, st
    assert s["n_stances"] == len(s["durations_s"]) + 1


def test_initial_trajectory_passes_through_the_stances_at_rest_ends(imported):
    """The plan's splines hit every stance posture at the phase boundaries and start and end at rest."""
    robot = load_robot()
    plan = Plan.load(imported["sit_on_chair"] / "plan.npz")
    with np.load(imported["sit_on_chair"] / "stances.npz") as z:
        Q = z["postures"]
    q, v, a = plan.sample(plan.phase_start, order=2)
    assert np.abs(q - Q).max() < 1e-9
    assert np.abs(v[[0, -1]]).max() < 1e-9 and np.abs(a[[0, -1]]).max() < 1e-9
    assert plan.ctrl.shape == (plan.num_phases * plan.intervals_per_phase + 3, robot.nv)
    from pipeline.scenario.schema import load_scenario

    sc = load_scenario("sit_on_chair")
    assert [b.shape for b in plan.beta] == [(len(p.contacts), 2) for p in sc.phases]
    assert all(np.array_equal(b, w) for b, w in zip(plan.beta, initial_shares(sc)))   # gamma 1, 0 at transitions
    assert sc.sip.load_transfer in ("continuous", "linear")
    if sc.sip.load_transfer == "continuous":                     # 1 inside a contact life, 0 at its ends
        assert all(np.all((b == 1.0) | (b == 0.0)) for b in plan.beta)
    else:                                                        # linear shares: weights within [0, 1]
        assert all(np.all((b >= 0.0) & (b <= 1.0)) for b in plan.beta)
    assert any(np.any(b == 0.0) for b in plan.beta)


@pytest.mark.parametrize("name", ["shift_weight", "sit_on_chair"])
def test_initial_trajectory_holds_each_phase_contacts(imported, name):
    """Between the stances the initial trajectory keeps every contact of the phase within 0.5 mm / 5e-4 rad
    (dense sampling, 20 samples per interval), where a plain joint-space interpolation drifts by centimetres."""
    from pipeline.model.dynamics import DynamicsKernel
    from pipeline.initial.guess import held_contacts
    from pipeline.scenario.schema import load_scenario

    sc = load_scenario(name)
    robot = load_robot(sc.robot)
    plan = Plan.load(imported[name] / "plan.npz")
    Q = np.load(imported[name] / "stances.npz")["postures"]
    worst = 0.0
    for k, pc in enumerate(held_contacts(robot, sc, Q)):
        kernel = DynamicsKernel(robot, pc)
        t = np.linspace(plan.phase_start[k], plan.phase_start[k + 1], 20 * plan.intervals_per_phase + 1)
        q = plan.sample(t, order=0)[0]
        z = np.zeros_like(q)
        ev = kernel.evaluate(q, z, z, np.ones((t.size, kernel.nc)))
        worst = max(worst, float(np.abs(ev.contact.value).max()))
    assert worst < 5e-4, worst
    summary = json.loads((imported[name] / "summary.json").read_text())
    assert summary["trajectory_contact_residual"] < 5e-4


def test_partially_defined_contacts_land_inside_their_surface(imported):
    """sit_on_chair's wrists are "anywhere on the table top" (x, y constant): each stance puts the pads on the
    table, REGION_MARGIN inside its edges (without the region rows a pad landed 18 cm in front of the table)."""
    from pipeline.scenario.region import REGION_MARGIN, contact_regions
    from pipeline.scenario.schema import load_scenario

    sc = load_scenario("sit_on_chair")
    robot = load_robot(sc.robot)
    regions = contact_regions(sc)
    assert sorted(regions) == ["LW", "RW"]
    Q = np.load(imported["sit_on_chair"] / "stances.npz")["postures"]
    seen = 0
    for b, names in enumerate(sc.stances()):
        pin.framesForwardKinematics(robot.model, robot.data, Q[b])
        for c in names:
            if c in regions:
                p = robot.data.oMf[robot.frame_id(sc.contacts[c].surface)].translation
                assert np.all(regions[c].margins(p) >= REGION_MARGIN - 1e-6), (b, c, regions[c].margins(p))
                seen += 1
    assert seen > 0


def test_scenario_duration_wins_and_others_come_from_toppra(imported):
    """shift_weight gives phase 1 a duration (1.0 s): kept; phases 0 and 2 are timed by TOPP-RA."""
    s = json.loads((imported["shift_weight"] / "summary.json").read_text())
    assert s["durations_s"][1] == pytest.approx(1.0)
    assert s["duration_source"][1] == "scenario" and set(s["duration_source"][::2]) <= {"toppra", "bound"}


def test_constant_joints_stay_constant(imported):
    """Head and wrist joints keep their initial value in every stance."""
    from pipeline.scenario.schema import load_scenario

    robot = load_robot()
    sc = load_scenario("sit_on_chair")
    with np.load(imported["sit_on_chair"] / "stances.npz") as z:
        Q = z["postures"]
    for j in sc.constant_joints:
        col = robot.v_index[robot.joint_index(j)]
        assert np.allclose(Q[:, col], sc.initial_posture[j], atol=1e-12), j


def test_stance_feet_are_flat_on_their_targets(imported):
    """The sole frames of the contacts holding at each stance coincide with their targets."""
    from pipeline.scenario.schema import load_scenario

    robot = load_robot()
    sc = load_scenario("sit_on_chair")
    s = json.loads((imported["sit_on_chair"] / "summary.json").read_text())
    with np.load(imported["sit_on_chair"] / "stances.npz") as z:
        Q = z["postures"]
    for st, q in zip(s["stances"], Q):
        pin.framesForwardKinematics(robot.model, robot.data, q)
        for c in st["contacts"]:
            contact = sc.contacts[c]
            if contact.surface.endswith("sole"):
                oMf = robot.data.oMf[robot.frame_id(contact.surface)]
                assert np.abs(oMf.translation - contact.target.translation()).max() < 1e-6
                assert np.abs(oMf.rotation - contact.target.rotation()).max() < 1e-6


def test_unreachable_contact_is_a_one_line_error(tmp_path):
    """A foot target 1.5 m away cannot be reached: exit non-zero, one line naming the boundary."""
    data = yaml.safe_load((REPO_ROOT / "scenarios" / "shift_weight.yaml").read_text())
    data["contacts"]["RF1"]["target"]["xyz"] = [1.5, -0.1, 0.0]
    path = tmp_path / "unreachable.yaml"
    path.write_text(yaml.safe_dump(data))
    res = run_cli("import", str(path), "--runs-dir", str(tmp_path / "runs"), "--no-plot")
    assert res.returncode != 0
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert "no stance posture at boundary" in lines[0] and "RF1" in lines[0]


def test_contact_region_needs_a_face_normal_to_the_target(tmp_path):
    """A partially defined contact whose target z axis is normal to no face of its environment box is a scenario
    error naming the contact, the body and what to change; `mcsip import` reports it on one line, exit 2."""
    from pipeline.errors import ScenarioError
    from pipeline.scenario.region import contact_regions
    from pipeline.scenario.schema import scenario_from_data

    path = REPO_ROOT / "scenarios" / "sit_on_chair.yaml"
    data = yaml.safe_load(path.read_text())
    data["contacts"]["LW"]["target"]["rpy"] = [0.5, 0.0, 0.0]                # tilted 29 degrees off the table top
    sc = scenario_from_data(data, where="tilted wrist", source=path)
    with pytest.raises(ScenarioError, match=r"contact 'LW': no face of 'table_top' is normal to the target's z axis"):
        contact_regions(sc)
    bad = tmp_path / "tilted.yaml"
    bad.write_text(yaml.safe_dump(data))
    res = run_cli("import", str(bad), "--runs-dir", str(tmp_path / "runs"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "no face of 'table_top'" in res.stderr


def test_perturbed_start_keeps_the_stances_and_the_contacts(imported):
    """A perturbed start (mcsip bench solve --starts N): deterministic in its seed, the same stance postures at
    the boundaries, each free duration scaled within U(0.8, 1.25) and the duration bounds (a scenario duration
    kept), the motion between them moved, and every contact still held within 1.5 mm / 1.5e-3 rad (dense
    sampling) after the import's projection and refit (3 x the import's own bound: the refit of a bumped motion
    on 3 intervals per phase is looser, see StartPerturbation)."""
    from pipeline.model.dynamics import DynamicsKernel
    from pipeline.initial.guess import StartPerturbation, held_contacts, perturbed_start
    from pipeline.scenario.schema import load_scenario

    sc = load_scenario("shift_weight")
    robot = load_robot(sc.robot)
    plan = Plan.load(imported["shift_weight"] / "plan.npz")
    Q = np.load(imported["shift_weight"] / "stances.npz")["postures"]
    a, b = (perturbed_start(robot, sc, plan, StartPerturbation(seed=4)) for _ in range(2))
    np.testing.assert_array_equal(a.ctrl, b.ctrl)
    np.testing.assert_array_equal(a.durations, b.durations)
    c = perturbed_start(robot, sc, plan, StartPerturbation(seed=5))
    assert not np.allclose(a.ctrl, c.ctrl)
    lo, hi = sc.duration_bounds
    for k, p in enumerate(sc.phases):
        if p.duration is not None:
            assert a.durations[k] == plan.durations[k]
        else:
            r = a.durations[k] / plan.durations[k]
            assert (0.8 - 1e-12 <= r <= 1.25 + 1e-12) or a.durations[k] in (lo, hi), (k, r)
    np.testing.assert_allclose(a.sample(a.phase_start, order=0)[0], Q, atol=1e-9)
    shift, worst = 0.0, 0.0
    for k, pc in enumerate(held_contacts(robot, sc, Q)):
        kernel = DynamicsKernel(robot, pc)
        s = np.linspace(0.0, 1.0, 20 * plan.intervals_per_phase + 1)
        q = a.sample(a.phase_start[k] + s * a.durations[k], order=0)[0]
        q0 = plan.sample(plan.phase_start[k] + s * plan.durations[k], order=0)[0]
        shift = max(shift, float(np.abs(q - q0)[:, robot.v_index].max()))
        z = np.zeros_like(q)
        worst = max(worst, float(np.abs(kernel.evaluate(q, z, z, np.ones((s.size, kernel.nc))).contact.value).max()))
    assert worst < 1.5e-3, worst
    assert shift > 0.005, shift


def test_a_touchdown_not_reachable_quasi_statically_is_reported(imported):
    """sit_on_chair's seat touchdown (boundary 12, load transfer linear): no posture with the seat touching and
    unloaded is balanced on the feet and the left wrist with the import's margins, so the import reports that
    boundary (why: the seat's x), and only it; the other touchdowns (every foot and wrist) are balanced on the
    contacts held across them; boundaries where nothing is created are not checked (null)."""
    from pipeline.initial.stance import created_contacts
    from pipeline.scenario.schema import load_scenario

    sc = load_scenario("sit_on_chair")
    s = json.loads((imported["sit_on_chair"] / "summary.json").read_text())
    assert s["touchdowns_not_quasi_static"] == [12]
    for st in s["stances"]:
        b = st["boundary"]
        if b == 12:
            assert "SEAT.x" in st["unloaded_touchdown"], st
        elif created_contacts(sc, b):
            assert st["unloaded_touchdown"] == "", st
        else:
            assert st["unloaded_touchdown"] is None, st


@pytest.mark.parametrize("transfer", ["continuous", "free"])
def test_touchdowns_are_checked_only_with_a_continuous_load_transfer(tmp_path, transfer):
    """shift_weight puts its right foot down at boundary 2 while standing on the left one: balanced there with
    a continuous load transfer; with ``free`` (the forces may jump, a new contact may take load at once) nothing
    is checked."""
    data = yaml.safe_load((REPO_ROOT / "scenarios" / "shift_weight.yaml").read_text())
    data["sip"]["load_transfer"] = transfer
    path = tmp_path / "shift.yaml"
    path.write_text(yaml.safe_dump(data))
    res = run_cli("import", str(path), "--runs-dir", str(tmp_path / "runs"), "--no-plot")
    assert res.returncode == 0, res.stderr
    s = json.loads((tmp_path / "runs" / "shift_weight" / "import" / "summary.json").read_text())
    expected = [None, None, "" if transfer == "continuous" else None, None]
    assert [st["unloaded_touchdown"] for st in s["stances"]] == expected
    assert s["touchdowns_not_quasi_static"] == [] and "warning" not in res.stdout
