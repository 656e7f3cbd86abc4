"""The stage runner behind ``mcsip run``: scenario check, model files, then every implemented stage.

A stage is skipped when its manifest records a successful run with the same input hash (scenario file, robot
parameter file, the manifests of the stages it depends on, the stage's options and the code: every source file
of the ``pipeline``, ``stages`` and ``robots`` packages and ``pyproject.toml``, :func:`code_digest`); ``force``
reruns it. A failing stage stops the run with its name; what earlier stages wrote stays. One exception: an
optimizer that stops on a feasible plan it has not proven optimal (:class:`~pipeline.errors.NotConverged`)
records ``status: "not_converged"``; the run goes on with that plan, skips the stage next time like a successful
one (the solve is deterministic: same inputs, same plan), and ends with the NotConverged exit code (3) after
naming it. A simulation whose fidelity verdict fails (:class:`~pipeline.errors.FidelityError`, raised after
its artifacts are written) is handled the same way (status ``"verdict_failed"``): the compare stage still writes
the report, and the run ends with exit code 5; with both, the first one's exit code wins. A baseline stage (``GATING = False`` in its module: the grid baseline's ``optimize-grid`` and
``audit-grid``) never stops the run nor changes its exit code: its failure is recorded in its manifest, warned
about when it happens and again at the end, and, its inputs unchanged, skipped next time like a success
(``force`` reruns it); the stages after it read whatever it left. Ctrl-C stops the stage and the run (exit code
130).

Each stage runs in a fresh Python process (``python -m pipeline.cli <stage>``), as ``mcsip <stage>`` does, so
that its result does not depend on what ran before it in the same process: coal's distance queries keep
process-wide state that changes their last bits (docs/decisions.md, "Determinism"), and a solve amplifies a
last-bit change into other iterates. ``isolate=False`` runs the stages in this process (tests that patch them).
"""
from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.artifacts import atomic_write_json, check_output_dir, content_hash, stage_dir
from pipeline.errors import FidelityError, Interrupted, McsipError, NotConverged

if TYPE_CHECKING:
    from types import ModuleType

    from pipeline.scenario.schema import Scenario

#: Stage errors after which the run goes on (the stage wrote its artifacts) -> the status its manifest records.
GOES_ON = {NotConverged: "not_converged", FidelityError: "verdict_failed"}


@dataclass
class StageContext:
    """What a stage gets: its scenario, where to read and write, its options."""

    scenario: Scenario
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
    """A stage's output directory: ``ctx.out_dir`` unless the module redirects it (``output_dir(ctx)``, e.g.
    ``mcsip audit --plan import``'s ``audit-import/``)."""
    hook = getattr(module, "output_dir", None)
    return Path(hook(ctx)) if hook is not None else ctx.out_dir


def _run_stage(name: str, module, ctx: StageContext, digest: str) -> dict:
    """Run one stage and write its manifest (status ok, not_converged, interrupted or failed); re-raise its
    McsipError."""
    t0 = time.perf_counter()
    where = _manifest_dir(module, ctx)

    def record(status: str, **extra):
        atomic_write_json(where / "manifest.json", {"stage": name, "status": status, "input_hash": digest,
                                                    "wall_time_s": round(time.perf_counter() - t0, 3), **extra})

    try:
        summary = module.run(ctx)
    except tuple(GOES_ON) as exc:
        record(next(v for k, v in GOES_ON.items() if isinstance(exc, k)), error=str(exc))
        raise
    except Interrupted as exc:
        record("interrupted", error=str(exc))
        raise
    except KeyboardInterrupt:
        record("interrupted", error="interrupted (Ctrl-C)")
        raise Interrupted(f"stage {name!r} interrupted after {time.perf_counter() - t0:.1f} s; nothing of it "
                          "was kept (its artifacts are written when it ends)") from None
    except McsipError as exc:
        record("failed", error=str(exc))
        raise
    record("ok", summary=summary)
    print(f"[{name}] done in {time.perf_counter() - t0:.1f} s")
    return summary


def tree_digest(roots: list[tuple[str, Path]], extra: tuple[Path, ...] = ()) -> str:
    """SHA-256 (hex, 16 chars) of every ``*.py`` file under each ``(name, root)`` (its path relative to the root,
    prefixed by ``name``, and its bytes, in sorted order), then of each file in ``extra`` (its bytes, or a marker if
    it does not exist)."""
    h = hashlib.sha256()
    for name, root in roots:
        root = Path(root)
        for path in sorted(root.rglob("*.py")):
            h.update(f"{name}/{path.relative_to(root).as_posix()}\0".encode())
            h.update(path.read_bytes())
    for path in extra:
        h.update(Path(path).read_bytes() if Path(path).is_file() else b"<missing>")
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=None)
def code_digest() -> str:
    """:func:`tree_digest` of the code a stage runs: the ``pipeline``, ``stages`` and ``robots`` packages and the
    project's ``pyproject.toml`` (its pinned dependencies), so that a changed planner reruns the stages it feeds."""
    import pipeline
    import robots
    import stages

    roots = [(p.__name__, Path(p.__file__).resolve().parent) for p in (pipeline, robots, stages)]
    return tree_digest(roots, (Path(pipeline.__file__).resolve().parent.parent / "pyproject.toml",))


def _input_hash(module, name: str, scenario, scenario_path: Path, runs_dir: Path, options=None) -> str:
    from robots import robot_spec

    deps = [json.dumps(_manifest(stage_dir(runs_dir, scenario.name, d)), sort_keys=True) for d in module.DEPENDS]
    unhashed = getattr(module, "UNHASHED_OPTIONS", ())          # how to compute, not what (e.g. --resume)
    opts = sorted((k, v) for k, v in vars(options).items() if k not in unhashed) if options is not None else []
    return content_hash(scenario_path, robot_spec(scenario.robot).source, deps, name, [str(o) for o in opts],
                        code_digest())


def run_single_stage(name: str, args: argparse.Namespace) -> int:
    """``mcsip <stage> SCENARIO [options]``: run one stage now (no up-to-date check)."""
    from pipeline.scenario.schema import load_scenario
    import stages

    module = stages.stage_module(name)
    scenario = load_scenario(args.scenario)
    runs_dir = check_output_dir(Path(args.runs_dir))          # after the scenario: a bad one creates nothing
    out = stage_dir(runs_dir, scenario.name, name)
    ctx = StageContext(scenario=scenario, scenario_path=Path(scenario.source), runs_dir=runs_dir, out_dir=out,
                       options=args)
    own = argparse.Namespace(**{k: getattr(args, k) for k in vars(default_options(module))})
    print(f"[{name}] {scenario.name} -> {out}", flush=True)
    _run_stage(name, module, ctx, _input_hash(module, name, scenario, Path(scenario.source), runs_dir, own))
    return 0


def _run_stage_in_child(name: str, scenario_path: Path, runs_dir: Path) -> tuple[int, str]:
    """Run ``mcsip <name> SCENARIO --runs-dir RUNS`` in a fresh interpreter (its stdout streams through); return
    its exit code and the message of its one-line error (empty if none). The other lines it writes on stderr
    (warnings, a traceback) are passed on. Ctrl-C reaches the child with the terminal's process group; this
    process waits for the child to stop on its own (it keeps its best iterate) instead of dying first."""
    cmd = [sys.executable, "-m", "pipeline.cli", name, str(scenario_path), "--runs-dir", str(runs_dir)]
    prefix = f"mcsip {name}: error: "
    interrupted = {"count": 0}

    def on_sigint(signum, frame):                      # the child got the same SIGINT and is stopping
        interrupted["count"] += 1
        if interrupted["count"] > 1:                    # a second Ctrl-C: pass it on and stop waiting
            proc.send_signal(signal.SIGINT)

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
        error = ""
        for line in proc.stderr:
            if line.startswith(prefix):
                error = line[len(prefix):].strip()
            else:
                sys.stderr.write(line)
        code = proc.wait()
    finally:
        signal.signal(signal.SIGINT, previous)
    if interrupted["count"] and code == 0:
        code = Interrupted.exit_code
    return code, error


def _child_outcome(name: str, module, ctx: StageContext, code: int, error: str) -> None:
    """Turn a child stage's exit code and manifest into the exception :func:`_run_stage` would have raised."""
    if code == 0:
        return
    status = (_manifest(_manifest_dir(module, ctx)) or {}).get("status")
    for cls, recorded in GOES_ON.items():
        if status == recorded:
            raise cls(error or f"stage {name!r}: {recorded}")
    if status == "interrupted" or code in (Interrupted.exit_code, -signal.SIGINT):
        raise Interrupted(error or f"stage {name!r} interrupted")
    exc = McsipError(error or f"exited with code {code} (see its output above)")
    exc.exit_code = code if code > 0 else 1
    raise exc


def run_pipeline(scenario_ref: str, *, runs_dir: Path, force: bool = False, until: str | None = None,
                 isolate: bool = True) -> int:
    """Run the pipeline on a scenario, through stage ``until`` if given; return the exit code.

    ``isolate``: each stage in a fresh process (see the module docstring); False runs them in this one."""
    from pipeline.scenario.schema import load_scenario
    from robots import build_robot_files
    import stages

    if until is not None and until not in stages.ORDER:
        raise McsipError(f"unknown stage {until!r} for --until; valid: {', '.join(stages.ORDER)}")
    t_start = time.perf_counter()
    scenario = load_scenario(scenario_ref)
    runs_dir = check_output_dir(Path(runs_dir))               # after the scenario: a bad one creates nothing
    scenario_path = Path(scenario.source).resolve()
    print(scenario.summary(), flush=True)
    model_dir = stage_dir(runs_dir, scenario.name, "model")
    for p in build_robot_files(scenario.robot, model_dir):
        print(f"[model] wrote {p}")

    order = stages.ORDER if until is None else stages.ORDER[: stages.ORDER.index(until) + 1]
    missing, warnings, baseline = [], [], []
    for name in order:
        module = stages.stage_module(name)
        if module is None:
            missing.append(name)
            continue
        if missing:
            raise McsipError(f"stage {name!r} needs {', '.join(missing)}, which is not implemented yet")
        out = stage_dir(runs_dir, scenario.name, name)
        digest = _input_hash(module, name, scenario, scenario_path, Path(runs_dir), default_options(module))
        if _up_to_date(name, module, out, digest, force=force, warnings=warnings, baseline=baseline):
            continue
        print(f"[{name}] running ...", flush=True)
        ctx = StageContext(scenario=scenario, scenario_path=scenario_path, runs_dir=Path(runs_dir), out_dir=out,
                           options=default_options(module))
        _run_in_pipeline(name, module, ctx, digest, isolate=isolate, warnings=warnings, baseline=baseline)
    if missing:
        print(f"not implemented yet: {', '.join(missing)} (see the open issues)")
    print(f"run of {scenario.name!r} finished in {time.perf_counter() - t_start:.1f} s; artifacts in "
          f"{Path(runs_dir) / scenario.name}")
    report = Path(runs_dir) / scenario.name / "report.md"
    if report.exists():
        print(f"report: {report}")
    for line in baseline:
        print(f"WARNING: {line} (does not change the exit code)")
    if warnings:
        raise warnings[0]
    return 0


def _up_to_date(name: str, module: ModuleType, out: Path, digest: str, *, force: bool, warnings: list[McsipError],
                baseline: list[str]) -> bool:
    """Whether ``mcsip run`` skips stage ``name``: not ``force`` and its manifest in ``out`` records a finished run
    (ok, a status of :data:`GOES_ON`, or for a baseline stage also failed) with input hash ``digest``. A skipped
    stage's recorded outcome is carried on: a baseline's failure into ``baseline`` (one line each), a GOES_ON
    status into ``warnings`` (its exception, re-raised at the end of the run)."""
    old = _manifest(out)
    gating = getattr(module, "GATING", True)
    done = ("ok", *GOES_ON.values()) if gating else ("ok", *GOES_ON.values(), "failed")
    if force or not (old and old.get("status") in done and old.get("input_hash") == digest):
        return False
    print(f"[{name}] up to date (input hash {digest}), skipped")
    if old.get("status") != "ok" and not gating:
        baseline.append(f"stage {name!r} (baseline, {old['status']}): {old.get('error', '')}")
    else:
        for cls, status in GOES_ON.items():
            if old.get("status") == status:
                warnings.append(cls(f"stage {name!r}: {old.get('error', status)}"))
    return True


def _run_in_pipeline(name: str, module: ModuleType, ctx: StageContext, digest: str, *, isolate: bool,
                     warnings: list[McsipError], baseline: list[str]) -> None:
    """Run stage ``name`` as ``mcsip run`` does (in a child process if ``isolate``). A baseline stage's failure
    goes into ``baseline`` and a :data:`GOES_ON` error into ``warnings``, and the run goes on; any other error
    stops it, prefixed with the stage's name and keeping its exit code; Ctrl-C stops it with
    :class:`~pipeline.errors.Interrupted`."""
    gating = getattr(module, "GATING", True)
    try:
        if isolate:
            _child_outcome(name, module, ctx, *_run_stage_in_child(name, ctx.scenario_path, ctx.runs_dir))
        else:
            _run_stage(name, module, ctx, digest)
    except Interrupted as exc:
        raise Interrupted(f"stage {name!r}: {exc}; `mcsip run` then goes on with the later stages") from None
    except McsipError as exc:
        if not gating:                                 # a baseline: recorded in its manifest, warned about
            status = "not_converged" if isinstance(exc, NotConverged) else "failed"
            print(f"[{name}] WARNING: baseline stage {status}: {exc}; the run goes on", flush=True)
            baseline.append(f"stage {name!r} (baseline, {status}): {exc}")
            return
        if isinstance(exc, tuple(GOES_ON)):
            print(f"[{name}] WARNING: {exc}; going on", flush=True)
            warnings.append(type(exc)(f"stage {name!r}: {exc}"))
            return
        wrapped = McsipError(f"stage {name!r} failed: {exc}")
        wrapped.exit_code = exc.exit_code          # keep the stage's exit code (e.g. 4: audit failed)
        raise wrapped from None
