"""Bad inputs of issue 16, families 2 (sizes that explode) and 6 (geometry ``mcsip check`` should see), and the
problem-size estimate (:mod:`pipeline.scenario.problem_size`) against the real :class:`pipeline.sip.problem.SipProblem`.

Each bad case is a table row: a shipped scenario with a one-field patch (``path`` -> new value; a dotted path,
list items by index) and the strings its one-line error must name (:func:`cli_harness.assert_clean_error`).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from cli_harness import assert_clean_error, run_cli, run_cli_subprocess
from pipeline import REPO_ROOT

SCENARIOS = REPO_ROOT / "scenarios"


class _NoAliases(yaml.SafeDumper):
    """Writes repeated values out: the scenario loader refuses YAML aliases."""

    def ignore_aliases(self, data):
        return True


def _patched(tmp_path, base: str, patch: dict) -> str:
    """Write ``scenarios/<base>.yaml`` with ``patch`` applied ({"a.b.0.c": value}) to tmp_path; return its path."""
    data = yaml.safe_load((SCENARIOS / f"{base}.yaml").read_text())
    for path, value in patch.items():
        *parents, last = [int(k) if k.isdigit() else k for k in path.split(".")]
        node = data
        for k in parents:
            node = node[k]
        node[last] = copy.deepcopy(value)
    out = tmp_path / f"{base}_patched.yaml"
    out.write_text(yaml.dump(data, Dumper=_NoAliases, sort_keys=False))
    return str(out)


def _floor_box(i: int) -> dict:
    return {"shape": "box", "size": [0.1, 0.1, 0.1], "pose": {"xyz": [3.0 + i, 3.0, 0.05]}}


#: sit_on_chair's left wrist pad (radius 0.04 m) on top of a 0.1 m ball lying on the table top (z 0.72), x, y and z
#: fixed: its target 0.96 m high touches the ball; the patch of a contact on a sphere (one of the cases below).
_WRIST_ON_BALL = {"environment.ball": {"shape": "sphere", "radius": 0.1, "pose": {"xyz": [0.3, 0.3, 0.82]}},
                  "contacts.LW.env": "ball", "contacts.LW.fixed": ["x", "y", "z"], "contacts.LW.constant": [],
                  "contacts.LW.target.xyz": [0.3, 0.3, 0.96]}

# (id, base scenario, patch, strings the message names)
SIZE_CASES = [
    ("intervals_1e9", "shift_weight", {"sip.intervals_per_phase": 1_000_000_000},
     ["sip.intervals_per_phase", "1..50", "1000000000"]),
    ("poly_order_1e6", "shift_weight", {"sip.poly_order": 1_000_000}, ["sip.poly_order", "1..12"]),
    ("equality_order_above_max", "shift_weight", {"sip.equality_order": 40}, ["sip.equality_order", "0..12"]),
    ("collision_samples_1e6", "shift_weight", {"sip.collision_samples": 1_000_000},
     ["sip.collision_samples", "2..50"]),
    ("phases_1000", "shift_weight", {"phases": [{"contacts": ["LF0", "RF0"]}] * 1000}, ["phases", "at most 100"]),
    ("duration_bound_1e6_s", "shift_weight", {"duration_bounds": [0.3, 1.0e6]}, ["duration_bounds", "<= 60"]),
    ("environment_bodies_200", "shift_weight", {"environment": {f"b{i}": _floor_box(i) for i in range(200)}},
     ["environment", "at most 100"]),
    ("collision_pairs_5000", "shift_weight", {"collision.pairs.robot_environment": [["r_foot", "floor"]] * 5000},
     ["collision.pairs", "at most 500"]),
]

GEOMETRY_CASES = [
    ("sole_5cm_into_floor", "shift_weight", {"contacts.LF0.target.xyz": [0.0245, 0.105, -0.05]},
     ["contacts.LF0.target", "l_sole is 50.0 mm inside floor", "top face at z = 0.000 m", "within 1 mm"]),
    ("sole_far_below_floor", "shift_weight", {"contacts.RF1.target.xyz": [0.0245, -0.105, -3.0]},
     ["contacts.RF1.target", "3000.0 mm inside floor"]),
    ("sole_in_the_air", "shift_weight", {"contacts.RF0.target.xyz": [0.0245, -0.105, 0.02]},
     ["contacts.RF0.target", "r_sole is 20.0 mm above floor"]),
    ("sole_beyond_the_floor_edge", "shift_weight", {"contacts.LF0.target.xyz": [1.95, 0.105, 0.0]},
     ["contacts.LF0.target", "point l_sole_p0 of l_sole", "beyond the edge of floor's top face", "4.000 x 4.000 m"]),
    ("sole_tilted_3_deg", "shift_weight", {"contacts.LF0.target.rpy": [0.05, 0.0, 0.0]},
     ["contacts.LF0.target", "of l_sole is", "floor", "tilted 2.9 deg"]),
    ("sole_tilted_29_deg", "shift_weight", {"contacts.LF0.target.rpy": [0.5, 0.0, 0.0]},
     ["contacts.LF0.target", "normal to no face of floor", "0.878"]),
    ("feet_too_far_apart", "shift_weight", {"contacts.RF0.target.xyz": [0.0245, -1.8, 0.0]},
     ["phases[0].contacts", "LF0 and RF0", "1.905 m apart", "1.614 m"]),
    ("step_too_long", "shift_weight", {"contacts.RF1.target.xyz": [1.7, -0.105, 0.0]},
     ["phases[2].contacts", "LF0 and RF1", "apart"]),
    ("wrist_pad_inside_table", "sit_on_chair", {"contacts.LW.target.xyz": [0.28, 0.28, 0.72]},
     ["contacts.LW.target", "the pad of l_wrist (radius 0.040 m) is 40.0 mm inside table_top",
      "top face at z = 0.720 m"]),
    ("seat_5cm_into_the_chair", "sit_on_chair", {"contacts.SEAT.target.xyz": [-0.435, 0.0, 0.37]},
     ["contacts.SEAT.target", "seat is 50.0 mm inside chair_seat", "z = 0.420 m"]),
    ("sole_target_on_the_wrong_body", "sit_on_chair", {"contacts.LF0.env": "table_top"},
     ["contacts.LF0.target", "inside table_top"]),
    ("wrist_pad_inside_the_ball", "sit_on_chair", {**_WRIST_ON_BALL, "contacts.LW.target.xyz": [0.3, 0.3, 0.94]},
     ["contacts.LW.target", "the pad of l_wrist (radius 0.040 m) is 20.0 mm inside ball",
      "its surface, radius 0.100 m about (0.300, 0.300, 0.820) m", "within 1 mm"]),
    ("wrist_pad_above_the_ball", "sit_on_chair", {**_WRIST_ON_BALL, "contacts.LW.target.xyz": [0.3, 0.3, 0.99]},
     ["contacts.LW.target", "is 30.0 mm above ball"]),
    ("wrist_target_not_radial_on_the_ball", "sit_on_chair",
     {**_WRIST_ON_BALL, "contacts.LW.target.xyz": [0.44, 0.3, 0.82]},
     ["contacts.LW.target", "z axis (0.000, 0.000, 1.000) is not radial on sphere ball", "cosine 0.000 < 0.99"]),
]


@pytest.mark.parametrize("case, base, patch, names", SIZE_CASES + GEOMETRY_CASES,
                         ids=[c[0] for c in SIZE_CASES + GEOMETRY_CASES])
def test_check_refuses_bad_size_or_geometry(tmp_path, case, base, patch, names):
    """`mcsip check` refuses the patched scenario with one line naming the field, the value and what is valid."""
    path = _patched(tmp_path, base, patch)
    assert_clean_error(run_cli(["check", path]), *names)


@pytest.mark.parametrize("patch", [
    {"contacts.LF0.fixed": ["x", "y", "roll", "pitch", "yaw"], "contacts.LF0.constant": ["z"],
     "contacts.LF0.target.xyz": [0.0245, 0.105, -0.05]},                      # z is found by the optimizer
    {"contacts.LF0.target.xyz": [0.0245, 0.105, 0.0009]},                      # within the 1 mm tolerance
], ids=["constant_z_not_checked", "within_tolerance"])
def test_check_accepts_what_it_cannot_or_need_not_refuse(tmp_path, patch):
    """Only fixed components are checked, within SURFACE_TOLERANCE: no false alarm."""
    res = run_cli(["check", _patched(tmp_path, "shift_weight", patch)])
    assert res.code == 0, res.stderr


def test_check_accepts_a_wrist_pad_on_a_ball(tmp_path):
    """A point contact on a sphere, x, y and z fixed, its pad touching the ball and its z axis radial: accepted."""
    res = run_cli(["check", _patched(tmp_path, "sit_on_chair", _WRIST_ON_BALL)])
    assert res.code == 0, res.stderr
    assert "ball (sphere)" in res.stdout and "LW     l_wrist on ball, point" in res.stdout


@pytest.mark.parametrize("name", sorted(p.stem for p in SCENARIOS.glob("*.yaml")))
def test_every_shipped_scenario_passes_check_with_its_problem_size(name):
    """Every scenario of scenarios/ passes `mcsip check`, whose summary states the problem size and the limit."""
    res = run_cli(["check", name])
    assert res.code == 0, res.stderr
    assert "Jacobian nonzeros" in res.stdout and "GiB of memory" in res.stdout and "limit" in res.stdout


def _too_big(tmp_path) -> str:
    """A schema-valid scenario whose problem no machine holds: 100 phases (the right foot stepping in place, a new
    contact each touch) of 50 intervals, order 12."""
    data = yaml.safe_load((SCENARIOS / "shift_weight.yaml").read_text())
    right = data["contacts"]["RF0"]
    data["contacts"] = {"LF0": data["contacts"]["LF0"], **{f"R{i}": copy.deepcopy(right) for i in range(50)}}
    data["phases"] = [{"contacts": ["LF0", f"R{i}"] if j == 0 else ["LF0"]} for i in range(50) for j in (0, 1)]
    data["sip"].update(intervals_per_phase=50, poly_order=12)
    out = tmp_path / "too_big.yaml"
    out.write_text(yaml.dump(data, Dumper=_NoAliases, sort_keys=False))
    return str(out)


def test_import_refuses_a_schema_valid_problem_too_big_for_memory_before_allocating(tmp_path):
    """`mcsip import` of 100 phases x 50 intervals at order 12 (each within its bound) stops on the estimate, in a
    capped child process: one line with the sizes and the limit, under 1 GB and 10 s (nothing was allocated)."""
    from pipeline.scenario.problem_size import estimate_problem_size, memory_limit
    from pipeline.scenario.schema import load_scenario

    path = _too_big(tmp_path)
    size = estimate_problem_size(load_scenario(path))
    assert size.memory_bytes > 10 * memory_limit()[0]          # far above, on any machine this runs on
    res = run_cli_subprocess(["import", path, "--runs-dir", str(tmp_path / "runs"), "--no-plot"])
    assert_clean_error(res, "sip.intervals_per_phase (50)", "sip.poly_order (12)", "phases (100)", "GiB", "limit")
    assert not (tmp_path / "runs" / "shift_weight" / "import" / "plan.npz").exists()


def test_import_refuses_a_billion_intervals_in_a_capped_process(tmp_path):
    """The schema bound stops `mcsip import` of 1e9 intervals per phase before any allocation."""
    path = _patched(tmp_path, "shift_weight", {"sip.intervals_per_phase": 1_000_000_000})
    res = run_cli_subprocess(["import", path, "--runs-dir", str(tmp_path / "runs"), "--no-plot"])
    assert_clean_error(res, "sip.intervals_per_phase", "1..50")


def test_check_and_optimize_refuse_above_the_memory_limit(tmp_path, monkeypatch):
    """With a 2 GiB limit, `mcsip check` and `mcsip optimize` refuse shift_weight at 30 intervals per phase, order
    10 (schema-valid), naming the sizes to reduce and the limit; the optimizer refuses before reading its input."""
    import pipeline.scenario.problem_size as ps
    from pipeline.scenario.schema import load_scenario

    monkeypatch.setattr(ps, "memory_limit", lambda: (2 << 30, "a test limit"))
    path = _patched(tmp_path, "shift_weight", {"sip.intervals_per_phase": 30, "sip.poly_order": 10})
    for argv in (["check", path], ["optimize", path, "--runs-dir", str(tmp_path / "runs")]):
        assert_clean_error(run_cli(argv), "sip.intervals_per_phase (30)", "sip.poly_order (10)",
                           "above the limit 2.0 GiB (a test limit)")
    sc = load_scenario(path)                         # the L-BFGS Hessian: no CasADi kernels, a sparser KKT matrix
    assert ps.estimate_problem_size(sc, hessian="lbfgs").memory_bytes < ps.estimate_problem_size(sc).memory_bytes


# ------------------------------------------------------------------------------------------------ the estimate

def _dummy_problem(name: str, sip=None, **options):
    """The SipProblem of a shipped scenario around a still half-sitting plan (its sizes do not depend on the plan),
    and the scenario (``sip``: changes to its sip settings)."""
    import dataclasses

    from pipeline.trajectory.plan import Plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import SipOptions, SipProblem

    sc = load_scenario(name)
    if sip:
        sc = dataclasses.replace(sc, sip=dataclasses.replace(sc.sip, **sip))
    robot = load_robot(sc.robot)
    K, m = sc.num_phases, sc.sip.intervals_per_phase
    plan = Plan(sc.name, sc.robot, np.ones(K), m, np.tile(robot.half_sitting(), (K * m + 3, 1)),
                tuple(str(i) for i in range(robot.nv)), [np.ones((len(p.contacts), 2)) for p in sc.phases])
    return sc, SipProblem(sc, robot, plan, SipOptions(**options))


def _family_nonzeros(prob) -> dict:
    rows, _ = prob.jacobian_structure()
    bounds = [(info[0], info[4]) for info in prob._row_info] + [("end", prob.m_rows)]
    out: dict = {}
    for (fam, first), (_, nxt) in zip(bounds[:-1], bounds[1:]):
        out[fam] = out.get(fam, 0) + int(np.count_nonzero((rows >= first) & (rows < nxt)))
    return out


@pytest.mark.parametrize("name, options", [
    ("shift_weight", {}),
    ("shift_weight", {"contact_form": "equality"}),
    ("shift_weight", {"discretization": "grid"}),
    ("shift_weight", {"friction_form": "pyramid"}),
    ("shift_weight", {"sip": {"load_transfer": "free"}}),
    ("shift_weight", {"contact_form": "equality", "sip": {"load_transfer": "free"}}),
    ("sit_on_chair", {}),
    ("sit_on_chair", {"sip": {"load_transfer": "free"}}),
    ("sit_on_chair", {"sip": {"load_transfer": "linear"}}),
    (str(REPO_ROOT / "tests" / "scenarios" / "shift_weight_reach.yaml"), {}),
], ids=["shift_weight", "shift_weight-equality", "shift_weight-grid", "shift_weight-pyramid",
        "shift_weight-free-load", "shift_weight-equality-free-load", "sit_on_chair", "sit_on_chair-free-load",
        "sit_on_chair-linear-load", "shift_weight_reach-task"])
def test_estimate_counts_are_exactly_the_sip_problems(name, options):
    """Variables, rows and Jacobian nonzeros per family and the Hessian pattern's nonzeros, from the scenario and
    the parameter file alone, equal the built SipProblem's (sit_on_chair: regions, cylinders, 72 pairs;
    shift_weight_reach: a pose task)."""
    from pipeline.scenario.problem_size import estimate_problem_size

    sc, prob = _dummy_problem(name, hessian="lbfgs", **options)
    options = {k: v for k, v in options.items() if k != "sip"}
    size = estimate_problem_size(sc, hessian="lbfgs", **options)
    assert size.variables == prob.n
    assert size.rows == prob.family_sizes()
    assert size.nonzeros == _family_nonzeros(prob)
    assert size.n_rows == prob.m and size.n_nonzeros == prob.jacobian_structure()[0].size
    assert size.hessian_nonzeros == prob.hessian_structure()[0].size


def test_memory_items_bound_the_traced_allocations_of_build_and_evaluation():
    """The problem's memory items (all but base, second_order, ipopt, trajectory, guess) bound the peak of
    NumPy/Python allocations while building shift_weight's exact-Hessian SipProblem, evaluating its Jacobian twice
    and its Hessian of the Lagrangian once (CasADi's own allocations are not traced: second_order)."""
    import tracemalloc

    from pipeline.scenario.problem_size import estimate_problem_size

    tracemalloc.start()
    sc, prob = _dummy_problem("shift_weight", hessian="exact")
    x = prob.pack(prob.initial)
    prob.jacobian_values(x)
    prob.jacobian_values(x + 1e-6 * (prob.x_lb < prob.x_ub))
    prob.hessian_values(x, 1.0, np.ones(prob.m))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    mem = estimate_problem_size(sc).memory
    arrays = sum(v for k, v in mem.items() if k not in ("base", "second_order", "ipopt", "trajectory", "guess"))
    assert peak < arrays, (peak, mem)


def test_estimate_bounds_the_peak_memory_of_a_short_exact_hessian_solve(tmp_path):
    """A child process building shift_weight's exact-Hessian problem and running 3 IPOPT iterations (KKT factored
    with the Hessian) peaks below the estimate."""
    import os
    import subprocess
    import sys

    from pipeline.scenario.problem_size import estimate_problem_size
    from pipeline.scenario.schema import load_scenario

    script = tmp_path / "solve.py"
    script.write_text(
        "import sys\nsys.path.insert(0, sys.argv[1])\n"
        "from test_bad_sizes_geometry import _dummy_problem\n"
        "from pipeline.sip.ipopt import solve\nfrom pipeline.sip.solve import ipopt_options\n"
        "sc, prob = _dummy_problem('shift_weight', hessian='exact')\n"
        "solve(prob, prob.pack(prob.initial), options=ipopt_options(max_iter=3, hessian='exact'))\n")
    proc = subprocess.Popen([sys.executable, str(script), str(REPO_ROOT / "tests")], cwd=REPO_ROOT,
                            env=dict(os.environ, PYTHONPATH=str(REPO_ROOT)), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    assert proc.returncode == 0, proc.stderr.read().decode()
    assert usage.ru_maxrss * 1024 < estimate_problem_size(load_scenario("shift_weight")).memory_bytes


def test_export_chunk_is_the_one_the_estimate_assumes():
    from pipeline.trajectory.plan import EXPORT_CHUNK
    from pipeline.scenario.problem_size import EXPORT_CHUNK as ASSUMED

    assert EXPORT_CHUNK == ASSUMED


@pytest.mark.parametrize("shift, fixed, expected", [
    (0.0, ("x", "y", "z"), None),
    (-0.01, ("x", "y", "z"), "the pad of l_wrist (radius 0.040 m) is 10.0 mm inside leg (its side, radius 0.015 m"),
    (0.02, ("x", "y", "z"), "is 20.0 mm off leg"),
    (0.02, ("x", "y"), None),                                     # z (along the side's normal) not fixed
], ids=["touching", "inside", "off", "z_constant"])
def test_point_contact_on_a_cylinder_side(shift, fixed, expected):
    """A wrist pad against a chair leg's side: the face is the side (radial normal), the pad's bottom must touch it."""
    from pipeline.scenario.region import target_off_surface
    from pipeline.scenario.schema import Contact, EnvironmentBody, Pose
    from robots import robot_spec

    leg = EnvironmentBody(name="leg", shape="cylinder", radius=0.015, length=0.38, pose=Pose(xyz=(-0.37, 0.2, 0.19)))
    target = Pose(xyz=(-0.37 + 0.015 + 0.04 + shift, 0.2, 0.19), rpy=(0.0, np.pi / 2, 0.0))   # z axis along +x
    contact = Contact(name="LW", surface="l_wrist", link="LARM_LINK5", env="leg", target=target, fixed=fixed,
                      constant=tuple(c for c in ("x", "y", "z") if c not in fixed), friction=0.6, type="point",
                      points=("l_wrist",))
    surface = next(s for s in robot_spec("hrp2").surfaces if s.name == "l_wrist")
    problem = target_off_surface(contact, leg, surface)
    assert problem is None if expected is None else expected in problem, problem


@pytest.mark.parametrize("shift, rpy, expected", [
    (0.0, (0.0, np.pi / 4, 0.0), None),
    (-0.01, (0.0, np.pi / 4, 0.0),
     "the pad of l_wrist (radius 0.040 m) is 10.0 mm inside ball (its surface, radius 0.100 m about (1.000, 0.000, "
     "0.100) m)"),
    (0.02, (0.0, np.pi / 4, 0.0), "is 20.0 mm off ball"),
    (0.0, (0.0, 0.0, 0.0), "is not radial on sphere ball at the target (cosine 0.707 < 0.99)"),
], ids=["touching", "inside", "off", "not_radial"])
def test_point_contact_on_a_sphere(shift, rpy, expected):
    """A wrist pad on a 0.1 m ball, 45 degrees up from its equator: the face is the ball's surface, its normal radial
    at the target; the pad's bottom must touch it and the target's z axis must be that normal."""
    from pipeline.scenario.region import find_face, target_off_surface
    from pipeline.scenario.schema import Contact, EnvironmentBody, Pose
    from robots import robot_spec

    ball = EnvironmentBody(name="ball", shape="sphere", radius=0.1, pose=Pose(xyz=(1.0, 0.0, 0.1)))
    radial = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)
    target = Pose(xyz=tuple(np.array([1.0, 0.0, 0.1]) + (0.1 + 0.04 + shift) * radial), rpy=rpy)
    contact = Contact(name="LW", surface="l_wrist", link="LARM_LINK5", env="ball", target=target,
                      fixed=("x", "y", "z"), constant=(), friction=0.6, type="point", points=("l_wrist",))
    surface = next(s for s in robot_spec("hrp2").surfaces if s.name == "l_wrist")
    problem = target_off_surface(contact, ball, surface)
    assert problem is None if expected is None else expected in problem, problem
    face, cos = find_face(ball, radial, target.translation())
    assert face.kind == "sphere" and cos == pytest.approx(1.0) and np.allclose(face.normal, radial)
    assert face.offset(np.array([1.0, 0.0, 0.35])) == pytest.approx(0.15) and face.beyond_edge(radial) < 0
    assert find_face(ball, radial, None) == (None, 0.0)


def test_contact_regions_refuse_a_sphere():
    """A contact on a sphere whose x or y is left to the optimizer (a scenario built in code, past the loader's
    check) has no region: contact_regions says so in one line instead of planning it on a plane."""
    import dataclasses

    from pipeline.errors import ScenarioError
    from pipeline.scenario.region import contact_regions
    from pipeline.scenario.schema import EnvironmentBody, Pose, load_scenario

    sc = load_scenario("sit_on_chair")
    ball = EnvironmentBody(name="ball", shape="sphere", radius=0.1, pose=Pose(xyz=(0.3, 0.3, 0.82)))
    lw = dataclasses.replace(sc.contacts["LW"], env="ball")
    sc = dataclasses.replace(sc, environment={**sc.environment, "ball": ball}, contacts={**sc.contacts, "LW": lw})
    with pytest.raises(ScenarioError, match=r"^contact 'LW': 'ball' is a sphere, which has no contact region"):
        contact_regions(sc)


def test_planar_contact_on_a_cylinder_cap_beyond_its_rim():
    """A sole on a 10 cm radius cylinder's top cap: on the cap's plane, but its corners beyond the rim."""
    from pipeline.scenario.region import target_off_surface
    from pipeline.scenario.schema import POSE_COMPONENTS, Contact, EnvironmentBody, Pose
    from robots import robot_spec

    drum = EnvironmentBody(name="drum", shape="cylinder", radius=0.1, length=0.4, pose=Pose(xyz=(1.0, 0.0, 0.2)))
    surface = next(s for s in robot_spec("hrp2").surfaces if s.name == "l_sole")
    contact = Contact(name="LF", surface="l_sole", link=surface.link, env="drum", target=Pose(xyz=(1.0, 0.0, 0.4)),
                      fixed=POSE_COMPONENTS, constant=(), friction=0.7, type="planar",
                      points=tuple(p.name for p in surface.points))
    problem = target_off_surface(contact, drum, surface)
    assert "beyond the edge of drum's top cap (radius 0.100 m)" in problem, problem
