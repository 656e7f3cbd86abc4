"""Broken artifacts (issue 16, family 5): a stage's input file truncated, replaced by text or random bytes,
emptied, missing an array, holding pickled objects, a directory, or a JSON summary cut in the middle; and an
import made with other SIP settings than the scenario's.

Each row of :data:`CASES` is (artifact, corruption, command, producer): the command must stop with one line
naming the file and the command that re-creates it (:func:`cli_harness.assert_clean_error`), before any work.

The artifacts are fabricated cheaply once per module (:func:`pristine`): ``mcsip import shift_weight`` (a few
seconds), its plan and trajectory copied as the optimizer's ``plan.npz``, ``checkpoint.npz`` and
``trajectory.npz`` (the same format), small JSON summaries, and a stand-in simulation recording; each case
corrupts one file of a copy of that tree.
"""

from __future__ import annotations

import json
import random
import shutil
from pathlib import Path

import numpy as np
import pytest

from cli_harness import assert_clean_error, run_cli
from robots import robot_info

S = "shift_weight"

#: Keys of a simulation recording that the compare stage reads (the stand-in holds only these).
RECORDING_KEYS = ("t", "base_xyz", "base_quat", "joint_q", "tau", "wrench", "normal_force", "surface_xyz", "surfaces")


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    """A runs directory with valid artifacts of every stage (see the module docstring)."""
    runs = tmp_path_factory.mktemp("pristine") / "runs"
    result = run_cli(["import", S, "--runs-dir", runs, "--no-plot"])
    assert result.code == 0, result.stderr
    base = runs / S
    for stage in ("optimize", "simulate", "audit"):
        (base / stage).mkdir()
    for name in ("plan.npz", "checkpoint.npz"):
        shutil.copy(base / "import" / "plan.npz", base / "optimize" / name)
    shutil.copy(base / "import" / "trajectory.npz", base / "optimize" / "trajectory.npz")
    (base / "optimize" / "summary.json").write_text(json.dumps({"scenario": S, "status": "fabricated"}, indent=2))
    (base / "audit" / "audit.json").write_text(json.dumps({"scenario": S, "pass": True, "families": {}}, indent=2))
    (base / "simulate" / "simulate.json").write_text(json.dumps({"scenario": S, "runs": {}}, indent=2))
    with np.load(base / "import" / "trajectory.npz") as z:
        t = z["t"]
    n = t.size
    stand_in = {"t": t, "base_xyz": np.zeros((n, 3)), "base_quat": np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
                "joint_q": np.zeros((n, 30)), "tau": np.zeros((n, 30)), "wrench": np.zeros((n, 2, 6)),
                "normal_force": np.zeros((n, 2)), "surface_xyz": np.zeros((n, 2, 3)),
                "surfaces": np.array(["l_sole", "r_sole"])}
    np.savez_compressed(base / "simulate" / "flexible.npz", **stand_in)
    joints = robot_info("hrp2").joint_names
    reference = {"t": t, "force": np.zeros((n, 2, 3)), "tau": np.zeros((n, len(joints))),
                 "surfaces": np.array(["l_sole", "r_sole"]), "joint_names": np.array(joints),
                 "phase_start": np.array([0.0, t[-1]]), "meta": np.array(json.dumps({"contact_force_N": 5.0}))}
    np.savez_compressed(base / "simulate" / "reference.npz", **reference)
    return runs


@pytest.fixture(scope="module")
def other_settings(tmp_path_factory) -> Path:
    """The plan of an import of shift_weight with 2 intervals per phase instead of its 3."""
    root = tmp_path_factory.mktemp("other_settings")
    text = (Path(__file__).resolve().parents[1] / "scenarios" / f"{S}.yaml").read_text()
    assert "intervals_per_phase: 3 " in text
    (root / "sw2.yaml").write_text(text.replace("intervals_per_phase: 3 ", "intervals_per_phase: 2 "))
    result = run_cli(["import", root / "sw2.yaml", "--runs-dir", root / "runs", "--no-plot"])
    assert result.code == 0, result.stderr
    return root / "runs" / S / "import" / "plan.npz"


# ------------------------------------------------------------------------------------------------ corruptions
def truncated(path: Path) -> None:
    """The first half of the bytes (an interrupted copy)."""
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def text(path: Path) -> None:
    """A text file in place of the artifact."""
    path.write_text("this is not what mcsip wrote\n")


def random_bytes(path: Path) -> None:
    """Random bytes of the same length (at most 64 KiB)."""
    path.write_bytes(random.Random(16).randbytes(min(path.stat().st_size, 1 << 16)))


def empty(path: Path) -> None:
    path.write_bytes(b"")


def directory(path: Path) -> None:
    """A directory of that name."""
    path.unlink()
    path.mkdir()


def missing(key: str):
    """A valid .npz without ``key``."""
    def corrupt(path: Path) -> None:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files if k != key}
        path.unlink()
        np.savez(path.with_suffix(""), **arrays)          # np.savez appends .npz
    corrupt.__name__ = f"missing_{key}"
    return corrupt


def pickled(path: Path) -> None:
    """A valid .npz whose first array holds Python objects (loading it would run pickle)."""
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    first = next(iter(arrays))
    arrays[first] = np.array([{"a": 1}, None], dtype=object)
    path.unlink()
    np.savez(path.with_suffix(""), **arrays)


def json_cut(path: Path) -> None:
    """The JSON cut in the middle of a value."""
    data = path.read_text()
    path.write_text(data[: len(data) // 2])


def json_list(path: Path) -> None:
    """Valid JSON that is not an object."""
    path.write_text("[1, 2, 3]\n")


# ------------------------------------------------------------------------------------------------ the table
OPT = ["--max-iter", "1", "--warmup-iter", "0", "--time-budget", "5"]      # a missed error costs seconds, not minutes
AUDIT = ["--rate", "10", "--no-plots"]
SIM = ["--no-video", "--flexible-ankles", "--hold", "0"]
CMP = ["--no-recording"]

#: (artifact relative to runs/shift_weight, corruption, command after "mcsip", producer the message must name)
CASES = [
    *[("import/plan.npz", c, ["optimize", S, *OPT], f"mcsip import {S}")
      for c in (truncated, text, random_bytes, empty, directory, missing("ctrl"), missing("meta"), pickled)],
    *[("import/plan.npz", c, ["audit", S, "--plan", "import", *AUDIT], f"mcsip import {S}")
      for c in (truncated, text)],
    *[("optimize/plan.npz", c, ["audit", S, *AUDIT], f"mcsip optimize {S}") for c in (truncated, missing("beta"))],
    *[("optimize/checkpoint.npz", c, ["optimize", S, "--resume", *OPT], f"mcsip optimize {S}")
      for c in (truncated, text, random_bytes, missing("durations"))],
    *[("optimize/trajectory.npz", c, ["simulate", S, *SIM], f"mcsip optimize {S}")
      for c in (truncated, text, random_bytes, empty, missing("q"), pickled)],
    ("import/trajectory.npz", truncated, ["simulate", S, "--plan-dir", "{base}/import", *SIM], f"mcsip import {S}"),
    *[("optimize/trajectory.npz", c, ["compare", S, *CMP], f"mcsip optimize {S}") for c in (truncated, text)],
    *[("simulate/reference.npz", c, ["compare", S, *CMP], f"mcsip simulate {S}") for c in (truncated, text)],
    *[("simulate/flexible.npz", c, ["compare", S, *CMP], f"mcsip simulate {S}")
      for c in (truncated, text, random_bytes, missing("wrench"))],
    *[("optimize/summary.json", c, ["compare", S, *CMP], f"mcsip optimize {S}")
      for c in (json_cut, text, empty, json_list, random_bytes)],
    ("simulate/simulate.json", json_cut, ["compare", S, *CMP], f"mcsip simulate {S}"),
    ("audit/audit.json", json_cut, ["compare", S, *CMP], f"mcsip audit {S}"),
]


def _id(case) -> str:
    artifact, corruption, argv, _ = case
    return f"{artifact}-{corruption.__name__}-{argv[0]}"


@pytest.mark.parametrize("artifact, corruption, argv, producer", CASES, ids=[_id(c) for c in CASES])
def test_broken_artifact_names_the_file_and_its_producer(artifact, corruption, argv, producer, pristine,
                                                         tmp_path):
    """A damaged input is one line naming the file and the command that re-creates it; nothing is written."""
    runs = tmp_path / "runs"
    shutil.copytree(pristine, runs)
    path = runs / S / artifact
    corruption(path)
    before = sorted(p.relative_to(runs) for p in runs.rglob("*") if p.is_file() and p.name != "manifest.json")
    result = run_cli([a.replace("{base}", str(runs / S)) for a in argv] + ["--runs-dir", runs])
    assert_clean_error(result, str(path), producer)
    after = sorted(p.relative_to(runs) for p in runs.rglob("*") if p.is_file() and p.name != "manifest.json")
    assert after == before, f"files written: {sorted(set(after) - set(before))}"


def test_pristine_artifacts_are_valid_inputs(pristine):
    """The fabricated artifacts read cleanly (so the cases above fail because of the corruption alone)."""
    from pipeline.artifacts import read_json, read_npz
    from pipeline.trajectory.plan import Plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sim.simulation import load_reference

    sc = load_scenario(S)
    base = pristine / S
    for rel in ("import/plan.npz", "optimize/plan.npz", "optimize/checkpoint.npz"):
        Plan.load(base / rel).check_fits(sc, path=base / rel, producer="-")
    for rel in ("import/trajectory.npz", "optimize/trajectory.npz"):
        load_reference(base / rel, load_robot(sc.robot).spec, dt=1e-3, scenario=sc)
    read_npz(base / "simulate" / "flexible.npz", RECORDING_KEYS, what="simulation recording")
    for rel in ("optimize/summary.json", "simulate/simulate.json", "audit/audit.json"):
        read_json(base / rel, what="summary")


@pytest.mark.parametrize("argv", [["optimize", S, *OPT], ["optimize", S, "--resume", *OPT]],
                         ids=["import", "checkpoint"])
def test_plan_made_with_other_sip_settings_says_rerun_import(argv, pristine, other_settings, tmp_path):
    """An import (or a checkpoint) made with 2 intervals per phase, the scenario has 3: one line naming the
    file, the setting and the command that re-creates it, where SipProblem raised a ValueError."""
    runs = tmp_path / "runs"
    shutil.copytree(pristine, runs)
    target = runs / S / ("optimize/checkpoint.npz" if "--resume" in argv else "import/plan.npz")
    shutil.copy(other_settings, target)
    result = run_cli([*argv, "--runs-dir", runs])
    producer = f"mcsip optimize {S}" if "--resume" in argv else f"mcsip import {S}"
    assert_clean_error(result, str(target), "other settings", "intervals_per_phase 2", producer)
