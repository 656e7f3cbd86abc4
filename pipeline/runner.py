"""The stage runner behind ``mcsip run``: scenario check, model files, then every implemented stage.

A stage is skipped when its manifest records a successful run with the same input hash (scenario file,
robot parameter file, the manifests of the stages it depends on); ``force`` reruns it. A failing stage stops
the run with its name; what earlier stages wrote stays.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.artifacts import atomic_write_json, content_hash, stage_dir
from pipeline.errors import McsipError

import json


@dataclass
class StageContext:
    """What a stage gets: its scenario, where to read and write."""

    scenario: object          # pipeline.scenario.Scenario
    scenario_path: Path
    runs_dir: Path
    out_dir: Path             # this stage's directory

    def input_dir(self, stage: str) -> Path:
        """Directory of an earlier stage's artifacts."""
        return Path(self.runs_dir) / self.scenario.name / stage


def _manifest(path: Path) -> dict | None:
    try:
        return json.loads((path / "manifest.json").read_text())
    except (OSError, ValueError):
        return None


def run_pipeline(scenario_ref: str, *, runs_dir: Path, force: bool = False) -> int:
    """Run the pipeline on a scenario; return the exit code."""
    from pipeline.scenario import load_scenario
    from robots import build_robot_files, robot_spec
    import stages

    t_start = time.perf_counter()
    scenario = load_scenario(scenario_ref)
    scenario_path = Path(scenario.source)
    print(scenario.summary(), flush=True)
    model_dir = stage_dir(runs_dir, scenario.name, "model")
    for p in build_robot_files(scenario.robot, model_dir):
        print(f"[model] wrote {p}")
    robot_param_file = robot_spec(scenario.robot).source

    missing = []
    for name in stages.ORDER:
        module = stages.stage_module(name)
        if module is None:
            missing.append(name)
            continue
        if missing:
            raise McsipError(f"stage {name!r} needs {', '.join(missing)}, which is not implemented yet")
        out = stage_dir(runs_dir, scenario.name, name)
        deps = [json.dumps(_manifest(stage_dir(runs_dir, scenario.name, d)), sort_keys=True) for d in module.DEPENDS]
        digest = content_hash(scenario_path, robot_param_file, deps, name)
        old = _manifest(out)
        if not force and old and old.get("status") == "ok" and old.get("input_hash") == digest:
            print(f"[{name}] up to date (input hash {digest}), skipped")
            continue
        print(f"[{name}] running ...", flush=True)
        t0 = time.perf_counter()
        ctx = StageContext(scenario=scenario, scenario_path=scenario_path, runs_dir=Path(runs_dir), out_dir=out)
        try:
            summary = module.run(ctx)
        except McsipError as exc:
            atomic_write_json(out / "manifest.json", {"stage": name, "status": "failed", "input_hash": digest,
                                                      "error": str(exc)})
            raise McsipError(f"stage {name!r} failed: {exc}") from None
        atomic_write_json(out / "manifest.json", {"stage": name, "status": "ok", "input_hash": digest,
                                                  "wall_time_s": round(time.perf_counter() - t0, 3),
                                                  "summary": summary})
        print(f"[{name}] done in {time.perf_counter() - t0:.1f} s")
    if missing:
        print(f"not implemented yet: {', '.join(missing)} (see the open issues)")
    print(f"run of {scenario.name!r} finished in {time.perf_counter() - t_start:.1f} s; artifacts in "
          f"{Path(runs_dir) / scenario.name}")
    return 0
