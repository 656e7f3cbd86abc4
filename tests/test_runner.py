"""The stage runner: up-to-date stages are skipped, --force reruns, failures are named, writes are atomic."""

import json

import pytest

import stages
from pipeline.artifacts import atomic_write_json, atomic_write_text
from pipeline.errors import McsipError
from pipeline.runner import run_pipeline


@pytest.fixture
def import_only(monkeypatch):
    """A pipeline of the import stage alone (the later stages have their own tests)."""
    monkeypatch.setattr(stages, "ORDER", ("import",))


def test_second_run_with_nothing_changed_skips_the_stage(tmp_path, capsys, import_only):
    """Run twice: the second run reports the import stage up to date; --force reruns it."""
    run_pipeline("shift_weight", runs_dir=tmp_path, isolate=False)
    first = capsys.readouterr().out
    assert "[import] running" in first
    manifest = json.loads((tmp_path / "shift_weight" / "import" / "manifest.json").read_text())
    assert manifest["status"] == "ok" and manifest["input_hash"]
    run_pipeline("shift_weight", runs_dir=tmp_path, isolate=False)
    assert "[import] up to date" in capsys.readouterr().out
    run_pipeline("shift_weight", runs_dir=tmp_path, force=True, isolate=False)
    assert "[import] running" in capsys.readouterr().out


def test_changed_scenario_reruns_the_stage(tmp_path, capsys, import_only):
    """Editing the scenario file changes the input hash."""
    from pipeline import REPO_ROOT

    path = tmp_path / "sw.yaml"
    path.write_text((REPO_ROOT / "scenarios" / "shift_weight.yaml").read_text())
    run_pipeline(str(path), runs_dir=tmp_path, isolate=False)
    capsys.readouterr()
    path.write_text(path.read_text().replace("margin: 0.01", "margin: 0.012"))
    run_pipeline(str(path), runs_dir=tmp_path, isolate=False)
    assert "[import] running" in capsys.readouterr().out


def test_failing_stage_is_named_and_recorded(tmp_path, monkeypatch):
    """A stage raising McsipError stops the run with its name; its manifest says failed; nothing is skipped next."""
    import stages.import_stage as imp

    def boom(ctx):
        raise McsipError("planted failure")

    monkeypatch.setattr(stages, "ORDER", ("import",))
    monkeypatch.setattr(imp, "run", boom)
    with pytest.raises(McsipError, match="stage 'import' failed: planted failure"):
        run_pipeline("shift_weight", runs_dir=tmp_path, isolate=False)
    manifest = json.loads((tmp_path / "shift_weight" / "import" / "manifest.json").read_text())
    assert manifest["status"] == "failed" and "planted" in manifest["error"]


def test_not_converged_stage_lets_the_run_go_on_and_exits_non_zero(tmp_path, monkeypatch, capsys):
    """A stage raising NotConverged (a feasible plan, not proven optimal) does not stop the run: the later stages
    run, the run ends with NotConverged (exit code 3), and the next run skips the stage but warns again."""
    import stages.import_stage as imp
    from pipeline.errors import NotConverged

    calls = []

    def stalled(ctx):
        raise NotConverged("planted: feasible, not converged")

    def later(ctx):
        calls.append("later")
        return {}

    monkeypatch.setattr(stages, "ORDER", ("import", "audit"))
    monkeypatch.setattr(imp, "run", stalled)
    import stages.audit as aud
    monkeypatch.setattr(aud, "run", later)
    with pytest.raises(NotConverged, match="planted") as err:
        run_pipeline("shift_weight", runs_dir=tmp_path, isolate=False)
    assert err.value.exit_code == 3 and calls == ["later"]
    assert "WARNING" in capsys.readouterr().out
    manifest = json.loads((tmp_path / "shift_weight" / "import" / "manifest.json").read_text())
    assert manifest["status"] == "not_converged"
    with pytest.raises(NotConverged):
        run_pipeline("shift_weight", runs_dir=tmp_path, isolate=False)
    out = capsys.readouterr().out
    assert "[import] up to date" in out and "[audit] up to date" in out


def test_failed_fidelity_verdict_lets_the_report_be_written_and_exits_5(tmp_path, monkeypatch, capsys):
    """A simulate stage whose fidelity verdict fails (FidelityError, after its artifacts) does not stop the run:
    the compare stage (the report) still runs, the run ends with exit code 5, and the next run skips the stage but
    fails again."""
    import stages.compare as cmp
    import stages.simulate as sim
    from pipeline.errors import FidelityError

    calls = []

    def unfaithful(ctx):
        raise FidelityError("planted: foot_force_rms")

    def report(ctx):
        calls.append("compare")
        return {}

    monkeypatch.setattr(stages, "ORDER", ("simulate", "compare"))
    monkeypatch.setattr(sim, "run", unfaithful)
    monkeypatch.setattr(cmp, "run", report)
    with pytest.raises(FidelityError, match="planted") as err:
        run_pipeline("shift_weight", runs_dir=tmp_path, isolate=False)
    assert err.value.exit_code == 5 and calls == ["compare"]
    manifest = json.loads((tmp_path / "shift_weight" / "simulate" / "manifest.json").read_text())
    assert manifest["status"] == "verdict_failed"
    with pytest.raises(FidelityError):
        run_pipeline("shift_weight", runs_dir=tmp_path, isolate=False)
    assert "[simulate] up to date" in capsys.readouterr().out


def test_interrupted_write_leaves_the_old_file_intact(tmp_path, monkeypatch):
    """Ctrl-C in the middle of a write (after the data went to disk, before the rename) leaves the previous file
    unchanged and no temporary file behind."""
    import os

    target = tmp_path / "summary.json"
    atomic_write_text(target, "old")

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_json(target, {"new": 1})
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]
