"""Contact plans in the momentumopt format: the four-step walk fixture, and bad plans with clear errors."""

import copy
import subprocess
import sys

import pytest
import yaml

from pipeline import REPO_ROOT
from pipeline.scenario.schema import load_scenario

PLAN = REPO_ROOT / "scenarios" / "contact_plans" / "hrp2_walk_four_steps.yaml"
SCENARIO = REPO_ROOT / "scenarios" / "walk_four_steps.yaml"


def test_four_step_walk_becomes_nine_phases_with_the_plan_timing():
    """6 contact rows -> 6 contacts; 10 event times -> 9 phases alternating double and single support."""
    sc = load_scenario("walk_four_steps")
    assert sc.num_phases == 9 and len(sc.contacts) == 6
    assert [len(p.contacts) for p in sc.phases] == [2, 1, 2, 1, 2, 1, 2, 1, 2]
    assert [p.duration for p in sc.phases] == pytest.approx([1.0] + [0.8] * 8)
    assert sc.contacts["rf1"].surface == "r_sole" and sc.contacts["rf1"].target.xyz[0] == pytest.approx(0.1245)
    assert sc.phases[1].contacts == ("lf0",) and sc.phases[3].contacts == ("rf1",)


def _write(tmp_path, plan_rows=None, scenario_edit=None):
    plan = yaml.safe_load(PLAN.read_text())
    if plan_rows is not None:
        plan_rows(plan["contact_plan"])
    (tmp_path / "plan.yaml").write_text(yaml.safe_dump(plan))
    sc = yaml.safe_load(SCENARIO.read_text())
    sc["contact_plan"]["file"] = "plan.yaml"
    if scenario_edit is not None:
        scenario_edit(sc)
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(sc))
    return path


def _set_row(eff, i, j, value):
    def edit(cp):
        cp[eff][i][j] = value
    return edit


def _swap_rows(cp):
    cp["effcnt_rf"][0], cp["effcnt_rf"][1] = cp["effcnt_rf"][1], cp["effcnt_rf"][0]


BAD = [
    ("overlapping contacts", dict(plan_rows=_set_row("effcnt_rf", 1, 0, 0.5)), ["effcnt_rf[1]", "overlaps"]),
    ("rows out of order", dict(plan_rows=_swap_rows), ["effcnt_rf[1]", "out of order"]),
    ("quaternion not normalized", dict(plan_rows=_set_row("effcnt_lf", 2, 5, 0.9)),
     ["effcnt_lf[2]", "not normalized", "0.9"]),
    ("end before start", dict(plan_rows=_set_row("effcnt_lf", 0, 1, -1.0)), ["effcnt_lf[0]", "must be after"]),
    ("unknown effector", dict(plan_rows=lambda cp: cp.update(effcnt_rh=[[0.0, 1.0] + [0.0] * 3 + [1, 0, 0, 0, 1, -1]])),
     ["effcnt_rh", "no robot surface", "effcnt_lf, effcnt_rf"]),
    ("unsupported contact type", dict(plan_rows=_set_row("effcnt_rf", 0, 9, 0)), ["effcnt_rf[0]", "contact type 0"]),
    ("short row", dict(plan_rows=lambda cp: cp["effcnt_rf"][0].pop()), ["effcnt_rf[0]", "expected 11 numbers"]),
    ("flight phase", dict(plan_rows=lambda cp: (_set_row("effcnt_lf", 0, 1, 0.9)(cp), _set_row("effcnt_lf", 1, 0, 1.2)(cp))),
     ["no contact between", "flight"]),
    ("unknown surface in the mapping", dict(scenario_edit=lambda s: s["contact_plan"]["effectors"].update(
        effcnt_rf="r_soel")), ["r_soel", "r_sole"]),
    ("contacts next to a contact plan", dict(scenario_edit=lambda s: s.update(contacts={})), ["exclusive"]),
    ("unknown key", dict(scenario_edit=lambda s: s["contact_plan"].update(fromat="momentumopt")),
     ["contact_plan.fromat", "unknown key"]),
    ("missing plan file", dict(scenario_edit=lambda s: s["contact_plan"].update(file="nope.yaml")),
     ["nope.yaml", "cannot read"]),
    ("unknown format", dict(scenario_edit=lambda s: s["contact_plan"].update(format="crocoddyl")),
     ["unknown format 'crocoddyl'", "momentumopt"]),
]


@pytest.mark.parametrize("case, edits, needles", BAD, ids=[b[0] for b in BAD])
def test_bad_contact_plan_gives_a_one_line_error(tmp_path, case, edits, needles):
    """Each bad plan: non-zero exit, one stderr line `mcsip check: error: ...` naming the problem."""
    path = _write(tmp_path, **copy.deepcopy(edits))
    res = subprocess.run([sys.executable, "-m", "pipeline.cli", "check", str(path)], cwd=REPO_ROOT,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode != 0, res.stdout
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mcsip check: error:"), res.stderr
    assert "Traceback" not in res.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
