"""Audit a plan on a dense time grid: every constraint between the optimizer's grid points, pass/fail for CI.

``mcsip audit SCENARIO [--plan sip|import] [--rate HZ]`` evaluates the plan with
:func:`pipeline.audit.checks.audit_plan` and writes, in ``runs/<scenario>/audit/`` (``audit-import/`` for the initial
plan): ``audit.json``, ``audit.md``, ``junit.xml`` (:mod:`pipeline.audit.reports`) and the plots ``torques.png``
(torques against their limits), ``friction.png`` (friction margins), ``distances.png`` (collision distances, like
the paper's Fig. 7), ``contact_forces.png`` (forces per contact surface, Fig. 5) and ``knee_torques.png``
(Fig. 6; drawn by :mod:`pipeline.report.plots`). A plan that fails raises :class:`pipeline.audit.checks.AuditFailed`
(exit code 4) after every report is written: the SIP plan's audit gates the run. The grid baseline has its own stage,
``audit-grid`` (:mod:`stages.audit_grid`, the same reports in ``audit-grid/``, a verdict that does not gate); the
compare stage puts the two side by side. A failing family that does not gate
(:func:`pipeline.audit.checks.default_gating`: ``force_jump`` with ``sip.load_transfer: free``) is
reported as failing in every report and printed "FAIL (not gating)", but does not fail the stage.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.artifacts import (atomic_write_json, atomic_write_text, content_hash, producer_command,
                                stage_dir)
from pipeline.errors import ArtifactError
from pipeline.report.plots import write_audit_plots
from stages.common import rate_type, stage_command

if TYPE_CHECKING:
    from pipeline.runner import StageContext

HELP = "check a plan's constraints on a dense time grid; exits 4 if it fails"
DEPENDS = ("optimize",)

#: --plan -> (stage directory holding plan.npz, output directory name, how to produce the plan)
PLAN_SOURCES = {
    "sip": ("optimize", "audit", "run `mcsip optimize {scenario}` first"),
    "grid": ("optimize-grid", "audit-grid", "run `mcsip optimize-grid {scenario}` first"),   # stages.audit_grid
    "import": ("import", "audit-import", "run `mcsip import {scenario}` first"),
}

#: Highest --rate [Hz]: the audit evaluates every constraint at every sample (10 kHz: 0.1 ms apart).
MAX_RATE = 10_000.0

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plan", choices=("sip", "import"), default="sip",
                        help="which plan: the SIP optimum or the imported initial plan (the grid baseline: "
                             "`mcsip audit-grid`)")
    parser.add_argument("--plan-file", default=None, metavar="PATH",
                        help="audit this plan.npz instead (reports still go to the --plan kind's directory)")
    parser.add_argument("--rate", type=rate_type(MAX_RATE), default=1000.0, metavar="HZ", help="dense grid rate [Hz]")
    parser.add_argument("--exact-distances", action="store_true",
                        help="python-fcl on every pair at every sample (no conservative prefilter)")
    parser.add_argument("--no-plots", action="store_true", help="write the reports only, no PNG")


def plan_path(ctx, kind: str) -> Path:
    src = PLAN_SOURCES[kind][0]
    return Path(ctx.runs_dir) / ctx.scenario.name / src / "plan.npz"


def output_dir(ctx) -> Path:
    """Where this run writes (audit/ or audit-import/): the runner puts the manifest there."""
    return _out_dir(ctx, getattr(ctx.options, "plan", "sip"))


def _out_dir(ctx, kind: str) -> Path:
    name = PLAN_SOURCES[kind][1]
    return Path(ctx.out_dir) if name == "audit" else stage_dir(ctx.runs_dir, ctx.scenario.name, name)


def audit_one(ctx, robot, kind: str, path: Path, out_dir: Path, opts) -> dict:
    """Audit the plan at ``path``, write its reports (and plots) in ``out_dir``; return the report dict."""
    from pipeline.audit.checks import audit_plan
    from pipeline.trajectory.plan import Plan
    from pipeline.audit.reports import audit_markdown, audit_report, junit_xml

    if not path.exists():
        hint = PLAN_SOURCES[kind][2].format(scenario=ctx.scenario.name)
        raise ArtifactError(f"no {kind} plan at {path}: {hint}")
    plan = Plan.load(path, producer=producer_command(path, default=stage_command(ctx, PLAN_SOURCES[kind][0])))
    result = audit_plan(plan, ctx.scenario, robot, rate=opts.rate, exact_distances=opts.exact_distances)
    report = audit_report(result, plan_kind=kind, plan_path=str(path), plan_hash=content_hash(path),
                          plan_meta=plan.meta)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out_dir / "audit.json", report)
    atomic_write_text(out_dir / "audit.md", audit_markdown(report))
    atomic_write_text(out_dir / "junit.xml", junit_xml(report))
    if not opts.no_plots:
        write_audit_plots(result, ctx.scenario, robot, out_dir, title=f"{ctx.scenario.name}, {kind} plan")
    return report


def run(ctx: StageContext) -> dict:
    from pipeline.audit.checks import AuditFailed
    from pipeline.audit.reports import failure_message
    from pipeline.model.robot import load_robot

    defaults = argparse.ArgumentParser(add_help=False)
    add_arguments(defaults)
    opts = defaults.parse_args([])
    for k in vars(opts):
        if hasattr(ctx.options, k):
            setattr(opts, k, getattr(ctx.options, k))
    kind = opts.plan
    robot = load_robot(ctx.scenario.robot)
    path = Path(opts.plan_file) if opts.plan_file else plan_path(ctx, kind)
    out_dir = _out_dir(ctx, kind)
    report = audit_one(ctx, robot, kind, path, out_dir, opts)
    print_summary(kind, report)
    summary = audit_summary(kind, path, out_dir, report)
    if not report["pass"]:
        raise AuditFailed(f"the {kind} plan of {ctx.scenario.name} fails the audit at {report['rate_hz']:g} Hz: "
                          f"{failure_message(report)}; reports in {out_dir}",
                          failing={k: report["families"][k] for k in report["failing_families"]})
    return summary


def audit_summary(kind: str, path: Path, out_dir: Path, report: dict) -> dict:
    """The stage summary (manifest) of an audit report."""
    return {"plan": kind, "plan_file": str(path), "pass": report["pass"], "out_dir": str(out_dir),
            "rate_hz": report["rate_hz"], "failing_families": report["failing_families"],
            "failing_non_gating": report.get("failing_non_gating", []),
            "worst_margins": {k: f["worst_margin"] for k, f in report["families"].items()}}


def print_summary(kind: str, report: dict) -> None:
    print(f"[audit] {kind} plan: {'PASS' if report['pass'] else 'FAIL'} at {report['rate_hz']:g} Hz "
          f"({report['n_samples']} samples)")
    for name, f in report["families"].items():
        wm = "-" if f["worst_margin"] is None else f"{f['worst_margin']:.4g}"
        verdict = "pass" if f["pass"] else "FAIL" if f.get("gating", True) else "FAIL (not gating)"
        print(f"[audit]   {name:20s} {verdict}  worst {wm} {f['unit']}"
              + (f"  [{f['worst_constraint']}]" if f["worst_constraint"] else "")
              + (f"  {f['time_in_violation_s']:.3f} s in violation" if not f["pass"] else ""))
