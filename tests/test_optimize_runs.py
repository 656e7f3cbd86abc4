"""The optimize stage as a user runs it (issue 16): identical inputs give a bitwise-identical plan, whatever ran
before in the process; a converged plan survives a failed rerun byte for byte; a code change reruns a stage;
Ctrl-C stops the stage and ``mcsip run``, keeps the best iterate, and ``--resume`` continues from it."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cli_harness import REPO, run_cli

SCENARIO = "shift_weight"


def _cli(*args: str, **kw) -> subprocess.Popen:
    """``python -m pipeline.cli args`` in its own process group (so a test can Ctrl-C it like a terminal)."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "pipeline.cli", *args], cwd=REPO, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, **kw)


def _pollute_coal() -> None:
    """One distance query in this process: coal keeps process-wide state that changes the last bits of later
    queries (see pipeline.runner), so a solve in this process would now take another path."""
    import coal

    req, res = coal.DistanceRequest(), coal.DistanceResult()
    t2 = coal.Transform3s()
    t2.setTranslation(np.array([0.1, 0.2, 0.3]))
    coal.distance(coal.Box(1.0, 1.0, 0.1), coal.Transform3s(), coal.Capsule(0.05, 0.2), t2, req, res)


@pytest.fixture(scope="module")
def imported(tmp_path_factory) -> Path:
    """A runs directory holding the import stage of the small scenario."""
    runs = tmp_path_factory.mktemp("imported")
    assert run_cli(["import", SCENARIO, "--runs-dir", runs, "--no-plot"]).code == 0
    return runs


def _copy_runs(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


@pytest.fixture(scope="module")
def two_solves(imported, tmp_path_factory):
    """The same solve twice from the same import: once by ``mcsip optimize`` in a fresh process, once by ``mcsip
    run --until optimize`` from this test process after a coal query (its stages run in fresh processes)."""
    base = tmp_path_factory.mktemp("solves")
    a = _copy_runs(imported, base / "a")
    b = _copy_runs(imported, base / "b")
    proc = _cli("optimize", SCENARIO, "--runs-dir", str(a))          # runs while the other solve runs
    _pollute_coal()
    from pipeline.runner import run_pipeline

    assert run_pipeline(SCENARIO, runs_dir=b, until="optimize") == 0
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    return a, b


def _optimize_dir(runs: Path) -> Path:
    return runs / SCENARIO / "optimize"


def test_identical_inputs_give_a_bitwise_identical_plan(two_solves):
    """Both solves reach IPOPT success after the same iterations, with byte-identical plan.npz and trajectory.npz."""
    a, b = (_optimize_dir(r) for r in two_solves)
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa["success"] and sb["success"]
    assert sa["iterations"] == sb["iterations"]
    assert (a / "plan.npz").read_bytes() == (b / "plan.npz").read_bytes()
    assert (a / "trajectory.npz").read_bytes() == (b / "trajectory.npz").read_bytes()
    assert not (a / "attempt").exists() and not (b / "attempt").exists()      # promoted, nothing left behind


def test_failed_rerun_keeps_the_converged_plan_byte_for_byte(two_solves, tmp_path):
    """A rerun that stops on its iteration limit leaves the seven files of the converged plan untouched, keeps
    itself in optimize/attempt/ and says so; --force lets it replace the plan."""
    runs = _copy_runs(two_solves[0], tmp_path / "runs")
    out = _optimize_dir(runs)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != "manifest.json"}
    assert {"plan.npz", "trajectory.npz", "summary.json", "checkpoint.npz", "ipopt.log", "progress.log"} <= set(before)
    res = run_cli(["optimize", SCENARIO, "--runs-dir", runs, "--max-iter", "3", "--warmup-iter", "2"])
    assert res.code != 0
    assert "converged plan" in res.stderr and "is kept" in res.stderr and "attempt" in res.stderr
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != "manifest.json"}
    assert after == before
    attempt = json.loads((out / "attempt" / "summary.json").read_text())
    assert not attempt["success"] and "not_kept" in attempt
    assert (out / "attempt" / "plan.npz").exists()

    res = run_cli(["optimize", SCENARIO, "--runs-dir", runs, "--max-iter", "3", "--warmup-iter", "2", "--force"])
    assert res.code != 0
    assert (out / "plan.npz").read_bytes() != before["plan.npz"]
    assert not json.loads((out / "summary.json").read_text())["success"]
    assert not (out / "attempt").exists()


def test_code_digest_follows_the_sources(tmp_path, monkeypatch):
    """The stage hash contains the code: one changed byte in a source file changes the digest."""
    import pipeline.runner as runner

    tree = tmp_path / "pkg"
    (tree / "sub").mkdir(parents=True)
    (tree / "a.py").write_text("x = 1\n")
    (tree / "sub" / "b.py").write_text("y = 2\n")
    first = runner.tree_digest([("pkg", tree)])
    assert runner.tree_digest([("pkg", tree)]) == first
    (tree / "sub" / "b.py").write_text("y = 3\n")
    assert runner.tree_digest([("pkg", tree)]) != first
    (tree / "sub" / "b.py").write_text("y = 2\n")
    (tree / "sub" / "b.py").rename(tree / "sub" / "c.py")                 # a renamed file counts too
    assert runner.tree_digest([("pkg", tree)]) != first
    assert len(runner.code_digest()) == 16


def test_code_change_reruns_the_stage(tmp_path, monkeypatch, capsys):
    """With the scenario and the options unchanged, a different code digest reruns an up-to-date stage."""
    import stages
    import pipeline.runner as runner
    from pipeline.runner import run_pipeline

    monkeypatch.setattr(stages, "ORDER", ("import",))
    run_pipeline(SCENARIO, runs_dir=tmp_path, isolate=False)
    run_pipeline(SCENARIO, runs_dir=tmp_path, isolate=False)
    assert "[import] up to date" in capsys.readouterr().out
    monkeypatch.setattr(runner, "code_digest", lambda: "0123456789abcdef")
    run_pipeline(SCENARIO, runs_dir=tmp_path, isolate=False)
    assert "[import] running" in capsys.readouterr().out


def _interrupt_after(proc: subprocess.Popen, marker: str, timeout: float = 300.0) -> tuple[str, str, float]:
    """Read ``proc``'s stdout until a line contains ``marker``, then Ctrl-C its process group; return its stdout,
    stderr and the seconds from the signal to its exit."""
    lines, t_sig = [], None
    deadline = time.monotonic() + timeout
    for line in proc.stdout:
        lines.append(line)
        if t_sig is None and marker in line:
            os.killpg(proc.pid, signal.SIGINT)
            t_sig = time.monotonic()
        assert time.monotonic() < deadline, "".join(lines[-20:])
    err = proc.stderr.read()
    proc.wait(timeout=120)
    assert t_sig is not None, "".join(lines[-20:]) + err
    return "".join(lines), err, time.monotonic() - t_sig


def test_ctrl_c_stops_the_stage_and_the_run_and_resume_continues(imported, tmp_path):
    """SIGINT to ``mcsip run`` during the L-BFGS warm-up: the run ends with exit code 130 within a few
    iterations, without starting the exact-Hessian run or a later stage, the best iterate is in
    optimize/attempt/checkpoint.npz, the messages say so, and ``mcsip optimize --resume`` starts from it."""
    runs = _copy_runs(imported, tmp_path / "runs")
    proc = _cli("run", SCENARIO, "--runs-dir", str(runs), "--until", "audit")
    out, err, seconds = _interrupt_after(proc, "[optimize] iter    2")
    assert proc.returncode == 130, out[-2000:] + err
    assert "interrupted" in err and "attempt/checkpoint.npz" in err and "--resume" in err
    assert len(err.strip().splitlines()) <= 3, err
    assert "Traceback" not in err
    iters = [int(line.split()[2]) for line in out.splitlines() if line.startswith("[optimize] iter")]
    assert max(iters) < 60, "the warm-up (60 L-BFGS iterations) was not stopped"
    assert "[audit]" not in out and "exact-Hessian" not in out
    opt = _optimize_dir(runs)
    assert (opt / "attempt" / "checkpoint.npz").exists() and not (opt / "plan.npz").exists()
    assert json.loads((opt / "manifest.json").read_text())["status"] == "interrupted"

    res = run_cli(["optimize", SCENARIO, "--runs-dir", runs, "--resume", "--max-iter", "2", "--warmup-iter", "1"])
    assert f"resuming from {opt / 'attempt' / 'checkpoint.npz'}" in res.stdout


def test_max_iter_bounds_the_warm_up_too(imported, tmp_path):
    """--max-iter is the limit of the whole solve: with the default 60-iteration L-BFGS warm-up, --max-iter 2 stops
    after 2 iterations (the warm-up used to run its 60 first)."""
    runs = _copy_runs(imported, tmp_path / "runs")
    res = run_cli(["optimize", SCENARIO, "--runs-dir", runs, "--max-iter", "2"])
    assert res.code != 0
    summary = json.loads((_optimize_dir(runs) / "summary.json").read_text())
    assert summary["iterations"] == 2 and summary["status"] == "Maximum_Iterations_Exceeded", summary["status"]


def test_resuming_a_converged_plan_ends_at_once_from_its_multipliers(two_solves, tmp_path):
    """The converged plan is saved with its multipliers (multipliers.npz, checkpoint_multipliers.npz);
    ``--resume`` then starts IPOPT's exact run from them without the L-BFGS warm-up and ends within 5
    iterations at the same objective (it used to run both stages again, as many iterations as from the import)."""
    runs = _copy_runs(two_solves[0], tmp_path / "runs")
    out = _optimize_dir(runs)
    assert (out / "multipliers.npz").exists() and (out / "checkpoint_multipliers.npz").exists()
    before = json.loads((out / "summary.json").read_text())
    res = run_cli(["optimize", SCENARIO, "--runs-dir", runs, "--resume"])
    assert res.code == 0, res.stderr
    assert "and its multipliers (no warm-up)" in res.stdout
    after = json.loads((out / "summary.json").read_text())
    assert after["success"] and after["iterations"] <= 5, after["iterations"]
    assert after["objective"]["total"] == pytest.approx(before["objective"]["total"], rel=1e-6)


def test_resuming_with_multipliers_of_another_size_says_so(two_solves, tmp_path):
    """Multipliers saved for a problem of another size (another version of the rows) are not used, and the stage
    says so instead of starting quietly without them."""
    import numpy as np

    from pipeline.sip.solve import WarmStart

    runs = _copy_runs(two_solves[0], tmp_path / "runs")
    out = _optimize_dir(runs)
    for name in ("multipliers.npz", "checkpoint_multipliers.npz"):
        lam = np.load(out / name)
        WarmStart(lam["lam_g"][:-1], lam["lam_x"]).save(out / name)
    res = run_cli(["optimize", SCENARIO, "--runs-dir", runs, "--resume", "--max-iter", "1"])
    assert "and its multipliers" not in res.stdout
    assert "checkpoint_multipliers.npz is for a problem of another size" in res.stdout, res.stdout


def test_warm_start_of_a_variant_and_its_bad_inputs(two_solves, tmp_path):
    """``--warm-start DIR`` starts a variant of the scenario (the right foot put back 2 cm ahead: same phases and
    size) from the converged plan and its multipliers, and converges; a missing plan is a one-line error, and
    --warm-start with --resume is refused at parse time."""
    import yaml

    data = yaml.safe_load((REPO / "scenarios" / f"{SCENARIO}.yaml").read_text())
    data["name"] = "shift_weight_ahead"
    data["contacts"]["RF1"]["target"]["xyz"][0] += 0.02
    path = tmp_path / "shift_weight_ahead.yaml"
    path.write_text(yaml.safe_dump(data))
    runs = tmp_path / "runs"
    assert run_cli(["import", str(path), "--runs-dir", runs, "--no-plot"]).code == 0
    src = _optimize_dir(two_solves[0])
    res = run_cli(["optimize", str(path), "--runs-dir", runs, "--warm-start", src])
    assert res.code == 0, res.stderr
    assert f"warm start from {src / 'plan.npz'} and its multipliers" in res.stdout
    summary = json.loads((runs / "shift_weight_ahead" / "optimize" / "summary.json").read_text())
    assert summary["success"], summary["status"]

    res = run_cli(["optimize", str(path), "--runs-dir", runs, "--warm-start", tmp_path / "nowhere"])
    assert res.code != 0 and "--warm-start" in res.stderr and "no such plan file" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    res = run_cli(["optimize", str(path), "--runs-dir", runs, "--warm-start", src, "--resume"])
    assert res.code == 2 and "not allowed with" in res.stderr
