"""Hostile and malformed YAML, and scenario names that would be paths (issue 16, families 1 and 4).

Every case runs ``mcsip check`` and must end in a clean error (tests/cli_harness.py: non-zero exit, at most 3
lines, no traceback, < 10 s, < 1 GB) whose message contains the case's strings, among them the file or field.

- Files of ``tests/bad_inputs/yaml/``: ``scenario_*.yaml`` are checked as scenario files, ``plan_*.yaml`` as the
  momentumopt contact plan of the walk_four_steps scenario (copied into tmp_path, its ``contact_plan.file``
  pointing at the fixture). The first line ``# expect: a | b`` lists the strings the message must contain;
  ``# runner: subprocess`` runs the case in a capped child process (a regression then fails instead of eating
  the machine's memory), the others run in-process.
- Generated cases (big, binary or explosive; never committed) are written into tmp_path at test time, for a
  scenario file and for a plan file, and always run in a capped child process.
"""

from __future__ import annotations

import random
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline import REPO_ROOT
from pipeline.scenario.yaml_io import MAX_DEPTH, MAX_FILE_BYTES, MAX_NODES, YList, short_repr
from cli_harness import assert_clean_error, run_cli, run_cli_subprocess

CASES_DIR = Path(__file__).resolve().parent / "bad_inputs" / "yaml"
WALK = REPO_ROOT / "scenarios" / "walk_four_steps.yaml"
WALK_PLAN_LINE = "file: contact_plans/hrp2_walk_four_steps.yaml"
#: A case whose runner misbehaves is killed after this many seconds (the contract's limit is 10 s).
TIMEOUT = 30.0
#: Longest message [characters]: an excerpt of the bad value, never the value.
MAX_MESSAGE_CHARS = 600


def _expectations(path: Path) -> tuple[list[str], bool]:
    """The strings of a fixture's ``# expect:`` line and whether it asks for the subprocess runner."""
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines and lines[0].startswith("# expect: "), f"{path.name}: first line must be '# expect: a | b'"
    needles = [n.strip() for n in lines[0].removeprefix("# expect: ").split(" | ")]
    return needles, any(ln.strip() == "# runner: subprocess" for ln in lines[1:3])


def _walk_with_plan(tmp_path: Path, plan: Path) -> Path:
    """walk_four_steps.yaml copied into tmp_path, its contact plan replaced by ``plan`` (absolute path)."""
    text = WALK.read_text(encoding="utf-8")
    assert WALK_PLAN_LINE in text
    path = tmp_path / "walk_four_steps.yaml"
    path.write_text(text.replace(WALK_PLAN_LINE, f"file: {plan}"), encoding="utf-8")
    return path


def _check(path: Path, needles: list[str], *, isolated: bool) -> None:
    """``mcsip check path`` (in a capped child process if ``isolated``) ends in a clean, short error."""
    result = run_cli_subprocess(["check", path], timeout=TIMEOUT) if isolated else run_cli(["check", path])
    assert_clean_error(result, *needles)
    assert len(result.stderr.strip()) <= MAX_MESSAGE_CHARS, f"message of {len(result.stderr)} characters"


# ---------------------------------------------------------------------------------------------------------------
# Hand-written cases (files)
# ---------------------------------------------------------------------------------------------------------------

SCENARIO_FILES = sorted(CASES_DIR.glob("scenario_*.yaml"))
PLAN_FILES = sorted(CASES_DIR.glob("plan_*.yaml"))


def test_case_files_are_small_and_all_used():
    """The committed cases are small hand-written files (big ones are generated), each of a known kind."""
    assert SCENARIO_FILES and PLAN_FILES
    for path in CASES_DIR.iterdir():
        assert path.name.startswith(("scenario_", "plan_")) and path.suffix == ".yaml", path.name
        assert path.stat().st_size < 8192, f"{path.name}: generate big cases in the test instead"


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=[p.stem for p in SCENARIO_FILES])
def test_bad_scenario_file_gives_a_clean_error(path):
    """``mcsip check tests/bad_inputs/yaml/scenario_*.yaml``: one line naming the file and the problem."""
    needles, isolated = _expectations(path)
    _check(path, [path.name, *needles], isolated=isolated)


@pytest.mark.parametrize("path", PLAN_FILES, ids=[p.stem for p in PLAN_FILES])
def test_bad_plan_file_gives_a_clean_error(tmp_path, path):
    """A scenario whose ``contact_plan.file`` is ``tests/bad_inputs/yaml/plan_*.yaml``: the plan file is named."""
    needles, isolated = _expectations(path)
    _check(_walk_with_plan(tmp_path, path), [path.name, *needles], isolated=isolated)


def test_traversal_name_writes_nothing_outside_the_runs_dir(tmp_path):
    """``name: ../../x`` is refused before a stage writes anything: tmp_path holds only what the test made."""
    runs = tmp_path / "a" / "b" / "runs"
    result = run_cli(["import", CASES_DIR / "scenario_name_traversal.yaml", "--runs-dir", runs, "--no-plot"])
    assert_clean_error(result, "invalid scenario name '../../x'")
    assert list(tmp_path.rglob("*")) == [], sorted(map(str, tmp_path.rglob("*")))


# ---------------------------------------------------------------------------------------------------------------
# Generated cases (big or binary: written at test time, run in a capped child process)
# ---------------------------------------------------------------------------------------------------------------

ROW = "[0.0, 1.0, 0.0245, -0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]"


SCENARIO_BODY = """robot: hrp2
environment:
  floor: {shape: box, size: [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
contacts:
  LF0: {surface: l_sole, env: floor, target: {xyz: [0.0245, 0.105, 0.0]}}
phases:
  - {contacts: [LF0], duration: 1.0}
"""


def _doc(target: str, entries: list[str]) -> str:
    """``entries`` (``key: value`` lines) from line 2 on: of a scenario (name, entries, robot, environment,
    contacts, phases) or under a plan's ``contact_plan:``."""
    if target == "scenario":
        return "name: hostile\n" + "".join(e + "\n" for e in entries) + SCENARIO_BODY
    return "contact_plan:\n" + "".join(f"  {e}\n" for e in entries)


def _billion_laughs(target: str) -> bytes:
    """10 levels of 10 aliases (10**10 strings if expanded), in a value that a message shows (the old loader's
    message printed the expanded value: out of memory)."""
    levels = ['&a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    levels += [f"&{cur} [" + ", ".join([f"*{prev}"] * 10) + "]" for prev, cur in zip("abcdefghi", "bcdefghij")]
    if target == "scenario":                                  # description: expected a string; got a list ...
        return _doc(target, ["description:"] + [f"  - {lv}" for lv in levels]).encode()
    return _doc(target, ["effvia_laughs:"] + [f"  - {lv}" for lv in levels] + ["effcnt_rf: *j"]).encode()


def _nested_lists(target: str) -> bytes:
    return _doc(target, ["effcnt_rf: " + "[" * 100_000 + "]" * 100_000]).encode()


def _nested_mappings(target: str) -> bytes:
    return _doc(target, ["effcnt_rf: " + "{a: " * 100_000 + "1" + "}" * 100_000]).encode()


def _fifty_megabytes(target: str) -> bytes:
    rows = f"- {ROW}\n" * (50 * 2**20 // (len(ROW) + 3) + 1)
    indent = "    " if target == "plan" else "  "
    return _doc(target, ["effcnt_rf:"]).encode() + rows.replace("- ", indent + "- ").encode()


def _just_under_the_size_cap(target: str) -> bytes:
    n = (MAX_FILE_BYTES - 1000) // 2                                   # "0," per value
    return _doc(target, ["effcnt_rf: [" + "0," * (n - 1) + "0]"]).encode()


def _many_keys(target: str) -> bytes:
    return _doc(target, [f"effvia_{i}: 0" for i in range(MAX_NODES)]).encode()


def _random_bytes(target: str) -> bytes:
    return random.Random(16).randbytes(65536)


def _nul_bytes(target: str) -> bytes:
    return _doc(target, ["effcnt_rf: []"]).encode() + b"\x00" * 1000


def _control_character(target: str) -> bytes:
    return _doc(target, ["effcnt_rf: \x01"]).encode()


def _utf16(target: str) -> bytes:
    return _doc(target, [f"effcnt_rf: [{ROW}]"]).encode("utf-16")


def _latin1(target: str) -> bytes:
    return _doc(target, ["description: caf\xe9"]).encode("latin-1")


def _long_string(target: str) -> bytes:
    key = "initial_posture" if target == "scenario" else "effcnt_rf"
    return _doc(target, [f"{key}: " + "a" * 500_000]).encode()


def _long_flow_list(target: str) -> bytes:
    key = "description" if target == "scenario" else "effcnt_rf"
    return _doc(target, [f"{key}: [" + ", ".join(["x" * 1000] * 300) + "]"]).encode()


def _huge_integer(target: str) -> bytes:
    return _doc(target, ["effcnt_rf: [[" + "7" * 5000 + "]]"]).encode()


# (case, generator, strings of the scenario's message, strings of the plan's message); the file name is added.
GENERATED = [
    ("billion_laughs", _billion_laughs, ["alias *a refused"], ["alias *a refused"]),
    # libyaml's scanner, which reads ahead, may stop at its own nesting limit first ("maximum nesting depth")
    ("nested_lists_100k", _nested_lists, [":2:", "nest"], [":2:", "nest"]),
    ("nested_mappings_100k", _nested_mappings, [":2:", "nest"], [":2:", "nest"]),
    ("fifty_megabytes", _fifty_megabytes, ["larger than 1 MiB"], ["larger than 1 MiB"]),
    ("just_under_the_size_cap", _just_under_the_size_cap, [f"more than {MAX_NODES} values"],
     [f"more than {MAX_NODES} values"]),
    ("many_keys", _many_keys, [f"more than {MAX_NODES} values"], [f"more than {MAX_NODES} values"]),
    ("random_bytes", _random_bytes, ["not UTF-8 text"], ["not UTF-8 text"]),
    ("nul_bytes", _nul_bytes, ["U+0000", "binary"], ["U+0000", "binary"]),
    ("control_character", _control_character, [":2:12:", "U+0001"], [":2:14:", "U+0001"]),
    ("utf16", _utf16, ["not UTF-8 text", "0xff"], ["not UTF-8 text", "0xff"]),
    ("latin1", _latin1, ["not UTF-8 text", "0xe9"], ["not UTF-8 text", "0xe9"]),
    ("long_string", _long_string, [":2: initial_posture: unknown posture 'aaa"],
     [":2: contact_plan.effcnt_rf: expected a list of rows", "got 'aaa"]),
    ("long_flow_list", _long_flow_list, [":2: description: expected a string; got a list ['xxx"],
     [":2: contact_plan.effcnt_rf: expected a list of rows", "got ['xxx"]),
    ("huge_integer", _huge_integer, [":2:14:", "integer", "too long"], [":2:16:", "integer", "too long"]),
]


@pytest.mark.parametrize("target", ["scenario", "plan"])
@pytest.mark.parametrize("case, make, scenario_needles, plan_needles", GENERATED, ids=[g[0] for g in GENERATED])
def test_generated_hostile_file_gives_a_clean_error(tmp_path, target, case, make, scenario_needles, plan_needles):
    """A big, binary or explosive scenario or plan file: refused quickly, with the file named, in < 1 GB."""
    path = tmp_path / f"{case}.yaml"
    path.write_bytes(make(target))
    needles = scenario_needles if target == "scenario" else plan_needles
    checked = path if target == "scenario" else _walk_with_plan(tmp_path, path)
    _check(checked, [path.name, *needles], isolated=True)


def _long_walk(rows_per_foot: int) -> str:
    """A valid momentumopt plan: the feet alternate 1 s contacts, 0.5 s apart (2 * rows_per_foot phases)."""
    rf = [f"[{1.2 * i:.1f}, {1.2 * i + 1.0:.1f}, 0.0245, -0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]"
          for i in range(rows_per_foot)]
    lf = [f"[{1.2 * i + 0.5:.1f}, {1.2 * i + 1.5:.1f}, 0.0245, 0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]"
          for i in range(rows_per_foot)]
    return "contact_plan:\n  effcnt_rf:\n" + "".join(f"    - {r}\n" for r in rf) + \
        "  effcnt_lf:\n" + "".join(f"    - {r}\n" for r in lf)


def test_plan_within_the_loader_limits_is_checked_in_time(tmp_path):
    """A plan of 3,800 rows (45,000 values, under MAX_NODES) is expanded in linear time: done within the
    contract's limits, accepted or refused by the schema with a clean error."""
    plan = tmp_path / "long_walk.yaml"
    plan.write_text(_long_walk(1900), encoding="utf-8")
    result = run_cli_subprocess(["check", _walk_with_plan(tmp_path, plan)], timeout=TIMEOUT)
    if result.code != 0:
        assert_clean_error(result)
    assert "Traceback" not in result.stderr and result.seconds < 10.0, (result.seconds, result.stderr[-2000:])
    assert result.max_rss_bytes < 1 << 30


# ---------------------------------------------------------------------------------------------------------------
# The bounded repr of messages
# ---------------------------------------------------------------------------------------------------------------


def test_short_repr_of_a_huge_value_is_short_and_quick():
    """short_repr never builds the whole repr: a list of 10**6 strings, a deep list, a huge int, a YList."""
    deep: list = []
    for _ in range(10_000):
        deep = [deep]
    huge = YList(["x" * 1000] * 1_000_000)
    for value in (huge, deep, {"k" * 10**6: huge}, 7 ** 100_000, b"\x00" * 10**6, "s" * 10**7):
        text = short_repr(value)
        assert len(text) <= 60, text
    assert short_repr(YList([1, 2])) == "[1, 2]" and short_repr({"a": None}) == "{'a': None}"


FALLBACK_SCRIPT = """
import sys
sys.modules["yaml._yaml"] = None                       # PyYAML without libyaml
from pathlib import Path
from pipeline import REPO_ROOT
from pipeline.scenario import yaml_io
from pipeline.errors import ScenarioError
assert yaml_io._Parser.__module__ == "pipeline.scenario.yaml_io", yaml_io._Parser
for path in [*REPO_ROOT.glob("scenarios/*.yaml"), *REPO_ROOT.glob("scenarios/contact_plans/*.yaml")]:
    assert isinstance(yaml_io.read_yaml(path, what="file"), dict), path
tmp = Path(sys.argv[1])
for name, text in [("alias", "a: &x 1\\nb: *x\\n"), ("deep", "a: " + "[" * 100000 + "]" * 100000 + "\\n"),
                   ("values", "a: [" + "0," * 60000 + "0]\\n"), ("syntax", "a: [1\\nb: 2\\n")]:
    (tmp / f"{name}.yaml").write_text(text)
    try:
        yaml_io.read_yaml(tmp / f"{name}.yaml", what="file", where=name)
    except ScenarioError as exc:
        print(exc)
"""


def test_pure_python_parser_keeps_the_limits(tmp_path):
    """Without libyaml (pure-Python parser) the shipped files load and the limits give the same errors."""
    res = subprocess.run([sys.executable, "-c", FALLBACK_SCRIPT, str(tmp_path)], cwd=REPO_ROOT, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert len(lines) == 4, res.stdout
    assert lines[0].startswith("alias:2:4: alias *x refused")
    assert lines[1].startswith(f"deep:1:{MAX_DEPTH + 3}: lists and mappings nested more than {MAX_DEPTH} deep")
    assert lines[2].startswith("values:1:") and f"more than {MAX_NODES} values" in lines[2]
    assert lines[3].startswith("syntax:2:") and "YAML syntax error" in lines[3]
