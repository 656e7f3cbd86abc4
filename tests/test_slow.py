"""Full-size runs, kept out of ``make test`` (``make test-slow``): the paper's sitting motion through import,
optimize and audit, and its solve repeated from the same import to the same bytes (about 10 minutes a solve on
a 2-core machine)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cli_harness import REPO

pytestmark = pytest.mark.slow
SCENARIO = "sit_on_chair"


def _mcsip(*args: str, timeout: float = 3600.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args], cwd=REPO, env=env, text=True,
                          capture_output=True, timeout=timeout)


@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> Path:
    """sit_on_chair through import, optimize and audit with the defaults of ``mcsip run``."""
    runs = tmp_path_factory.mktemp("sit")
    res = _mcsip("run", SCENARIO, "--runs-dir", str(runs), "--until", "audit")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr
    return runs


def test_sit_on_chair_solves_and_passes_the_audit(planned):
    """IPOPT success on the paper's problem size, and the 1 kHz audit passes in every gating family."""
    summary = json.loads((planned / SCENARIO / "optimize" / "summary.json").read_text())
    assert summary["status"] == "Solve_Succeeded" and summary["success"]
    assert summary["n_variables"] > 2000 and summary["n_constraints"] > 30000
    audit = json.loads((planned / SCENARIO / "audit" / "audit.json").read_text())
    assert audit["pass"], audit["failing_families"]


def test_sit_on_chair_solve_is_reproducible(planned, tmp_path):
    """A second solve from the same import, by ``mcsip optimize`` instead of ``mcsip run``: same iterations,
    byte-identical plan."""
    runs = tmp_path / "again"
    shutil.copytree(planned / SCENARIO / "import", runs / SCENARIO / "import")
    res = _mcsip("optimize", SCENARIO, "--runs-dir", str(runs))
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr
    first, second = (json.loads((r / SCENARIO / "optimize" / "summary.json").read_text()) for r in (planned, runs))
    assert first["iterations"] == second["iterations"]
    assert ((planned / SCENARIO / "optimize" / "plan.npz").read_bytes()
            == (runs / SCENARIO / "optimize" / "plan.npz").read_bytes())
