"""The stage runner behind ``mcsip run``: scenario check, model files, then every implemented stage.

A stage is skipped when its manifest records a successful run with the same input hash (scenario file,
robot parameter file, the manifests of the stages it depends on); ``force`` reruns it. A failing stage stops
the run with its name; what earlier stages wrote stays. One exception: an optimizer that stops on a feasible
plan it has not proven optimal (:class:`~pipeline.errors.NotConverged`) records ``status: "not_converged"``;
the run goes on with that plan, skips the stage next time like a successful one (the solve is deterministic:
same inputs, same plan), and ends with the NotConverged exit code (3) after naming it. A simulation whose fidelity
verdict fails (:class:`~pipeline.errors.FidelityError`, raised after its artifacts are written) is handled the
same way (status ``"verdict_failed"``): the compare stage still writes the report, and the run ends with exit
code 5. With both, the first one's exit code wins.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.artifacts import atomic_write_json, content_hash, stage_dir
from pipeline.errors import FidelityError, McsipError, NotConverged

#: Stage errors after which the run goes on (the stage wrote its artifacts) -> the status its manifest records.
GOES_ON = {NotConverged: "not_converged", FidelityError: "verdict_failed"}


@dataclass
class StageContext:
    """What a stage gets: its scenario, where to read and write, its options."""

    scenario: object          # pipeline.scenario.Scenario
    scenario_path: Path
    runs_dir: Path
    out_dir: Path             # this stage's directory
    options: argparse.Namespace = field(default_factory=argparse.Namespace)

    def input_dir(self, stage: str) -> Path:
        """Directory of an earlier stage's artifacts."""
        return Path(self.runs_dir) / self.scenario.name / stage


def _manifest(path: Path) -> dict | None:
    try:
        return json.loads((path / "manifest.json").read_text())
    except (OSError, ValueError):
        return None


def default_options(module) -> argparse.Namespace:
    """A stage's options at their defaults (what ``mcsip run`` uses)."""
    parser = argparse.ArgumentParser(add_help=False)
    module.add_arguments(parser)
    return parser.parse_args([])


def _manifest_dir(module, ctx: StageContext) -> Path:
    """A stage's output directory: ``ctx.out_dir`` unless the module redirects it (``output_dir(ctx)``, e.g. the
    grid baseline's ``optimize-grid/``)."""
    hook = getattr(module, "output_dir", None)
    return Path(hook(ctx)) if hook is not None else ctx.out_dir


def _run_stage(name: str, module, ctx: StageContext, digest: str) -> dict:
    """Run one stage and write its manifest (status ok or failed); re-raise its McsipError."""
    t0 = time.perf_counter()
    where = _manifest_dir(module, ctx)
    try:
        summary = module.run(ctx)
    except tuple(GOES_ON) as exc:
        status = next(v for k, v in GOES_ON.items() if isinstance(exc, k))
        atomic_write_json(where / "manifest.json", {"stage": name, "status": status, "input_hash": digest,
                                                    "wall_time_s": round(time.perf_counter() - t0, 3),
                                                    "error": str(exc)})
        raise
    except McsipError as exc:
        atomic_write_json(where / "manifest.json", {"stage": name, "status": "failed", "input_hash": digest,
                                                    "error": str(exc)})
        raise
    atomic_write_json(where / "manifest.json", {"stage": name, "status": "ok", "input_hash": digest,
                                                "wall_time_s": round(time.perf_counter() - t0, 3),
                                                "summary": summary})
    print(f"[{name}] done in {time.perf_counter() - t0:.1f} s")
    return summary


def _input_hash(module, name: str, scenario, scenario_path: Path, runs_dir: Path, options=None) -> str:
    from robots import robot_spec

    deps = [json.dumps(_manifest(stage_dir(runs_dir, scenario.name, d)), sort_keys=True) for d in module.DEPENDS]
    opts = sorted(vars(options).items()) if options is not None else []
    return content_hash(scenario_path, robot_spec(scenario.robot).source, deps, name, [str(o) for o in opts])


def run_single_stage(name: str, args: argparse.Namespace) -> int:
    """``mcsip <stage> SCENARIO [options]``: run one stage now (no up-to-date check)."""
    from pipeline.scenario import load_scenario
    import stages

    module = stages.stage_module(name)
    scenario = load_scenario(args.scenario)
    runs_dir = Path(args.runs_dir)
    out = stage_dir(runs_dir, scenario.name, name)
    ctx = StageContext(scenario=scenario, scenario_path=Path(scenario.source), runs_dir=runs_dir, out_dir=out,
                       options=args)
    own = argparse.Namespace(**{k: getattr(args, k) for k in vars(default_options(module))})
    print(f"[{name}] {scenario.name} -> {out}", flush=True)
    _run_stage(name, module, ctx, _input_hash(module, name, scenario, Path(scenario.source), runs_dir, own))
    return 0


def run_pipeline(scenario_ref: str, *, runs_dir: Path, force: bool = False) -> int:
    """Run the pipeline on a scenario; return the exit code."""
    from pipeline.scenario import load_scenario
    from robots import build_robot_files
    import stages

    t_start = time.perf_counter()
    scenario = load_scenario(scenario_ref)
    scenario_path = Path(scenario.source)
    print(scenario.summary(), flush=True)
    model_dir = stage_dir(runs_dir, scenario.name, "model")
    for p in build_robot_files(scenario.robot, model_dir):
        print(f"[model] wrote {p}")

    missing, warnings = [], []
    for name in stages.ORDER:
        module = stages.stage_module(name)
        if module is None:
            missing.append(name)
            continue
        if missing:
            raise McsipError(f"stage {name!r} needs {', '.join(missing)}, which is not implemented yet")
        out = stage_dir(runs_dir, scenario.name, name)
        digest = _input_hash(module, name, scenario, scenario_path, Path(runs_dir), default_options(module))
        old = _manifest(out)
        if not force and old and old.get("status") in ("ok", *GOES_ON.values()) and old.get("input_hash") == digest:
            print(f"[{name}] up to date (input hash {digest}), skipped")
            for cls, status in GOES_ON.items():
                if old.get("status") == status:
                    warnings.append(cls(f"stage {name!r}: {old.get('error', status)}"))
            continue
        print(f"[{name}] running ...", flush=True)
        ctx = StageContext(scenario=scenario, scenario_path=scenario_path, runs_dir=Path(runs_dir), out_dir=out,
                           options=default_options(module))
        try:
            _run_stage(name, module, ctx, digest)
        except tuple(GOES_ON) as exc:
            print(f"[{name}] WARNING: {exc}; going on", flush=True)
            warnings.append(type(exc)(f"stage {name!r}: {exc}"))
        except McsipError as exc:
            wrapped = McsipError(f"stage {name!r} failed: {exc}")
            wrapped.exit_code = exc.exit_code          # keep the stage's exit code (e.g. 4: audit failed)
            raise wrapped from None
    if missing:
        print(f"not implemented yet: {', '.join(missing)} (see the open issues)")
    print(f"run of {scenario.name!r} finished in {time.perf_counter() - t_start:.1f} s; artifacts in "
          f"{Path(runs_dir) / scenario.name}")
    report = Path(runs_dir) / scenario.name / "report.md"
    if report.exists():
        print(f"report: {report}")
    if warnings:
        raise warnings[0]
    return 0
