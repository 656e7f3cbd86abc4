"""Audit-grid stage: the grid baseline's plan on the audit's dense time grid, where it is checked between its points.

``mcsip audit-grid SCENARIO [--rate HZ]`` audits ``runs/<scenario>/optimize-grid/plan.npz`` exactly as the audit
stage audits the SIP plan (:func:`stages.audit.audit_one`) and writes only ``runs/<scenario>/audit-grid/``:
``audit.json``, ``audit.md``, ``junit.xml`` and the five plots. The baseline constrains its knots only, so it is
*expected* to violate constraints between them (the comparison the audit exists for): a failing verdict is a
result, recorded in ``audit.json`` and in the stage summary (``pass``, ``failing_families``,
``between_grid_points``: the families with a violation stretch that contains no grid point, ``at_grid_points``:
those with one that does), not an error. The stage exits 0 on either verdict and never gates ``mcsip run``
(:data:`GATING` False: a missing plan is warned about, not fatal). The SIP plan's audit (``mcsip audit``) gates.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from stages.common import rate_type

if TYPE_CHECKING:
    from pipeline.runner import StageContext

HELP = "check the grid baseline's plan on a dense time grid (a failing verdict is recorded, exit 0)"
DEPENDS = ("optimize-grid",)

#: A failure of this stage (no grid plan) does not stop ``mcsip run`` (see :func:`pipeline.runner.run_pipeline`).
GATING = False


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from stages.audit import MAX_RATE

    parser.add_argument("--rate", type=rate_type(MAX_RATE), default=1000.0, metavar="HZ", help="dense grid rate [Hz]")
    parser.add_argument("--exact-distances", action="store_true",
                        help="python-fcl on every pair at every sample (no conservative prefilter)")
    parser.add_argument("--no-plots", action="store_true", help="write the reports only, no PNG")


def violated_families(report: dict) -> tuple[list[str], list[str]]:
    """(families with a violation stretch containing no grid point, families with one containing a grid point),
    from an ``audit.json`` dictionary's ``violations`` (each family's worst stretch is always listed)."""
    between = list(dict.fromkeys(v["family"] for v in report.get("violations", []) if not v["on_grid"]))
    at = list(dict.fromkeys(v["family"] for v in report.get("violations", []) if v["on_grid"]))
    return between, at


def run(ctx: StageContext) -> dict:
    from pipeline.model.robot import load_robot
    from stages.audit import audit_one, plan_path, print_summary, audit_summary

    defaults = argparse.ArgumentParser(add_help=False)
    add_arguments(defaults)
    opts = defaults.parse_args([])                   # the options not given (e.g. a test's context) at their defaults
    for k in vars(opts):
        if hasattr(ctx.options, k):
            setattr(opts, k, getattr(ctx.options, k))
    robot = load_robot(ctx.scenario.robot)
    path, out_dir = plan_path(ctx, "grid"), Path(ctx.out_dir)
    report = audit_one(ctx, robot, "grid", path, out_dir, opts)
    print_summary("grid", report)
    between, at = violated_families(report)
    summary = audit_summary("grid", path, out_dir, report) | {"between_grid_points": between,
                                                             "at_grid_points": at}
    if not report["pass"]:
        print(f"[audit-grid] the grid baseline fails the audit (expected between its points): "
              f"{', '.join(report['failing_families'])}; violated between grid points: {', '.join(between) or 'none'}"
              f"; at grid points: {', '.join(at) or 'none'}; recorded in {out_dir / 'audit.json'}")
    return summary
