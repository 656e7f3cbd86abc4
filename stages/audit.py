"""Audit a plan on a dense time grid: every constraint between the optimizer's grid points, pass/fail for CI.

``mcsip audit SCENARIO [--plan sip|import] [--rate HZ]`` evaluates the plan with
:func:`pipeline.audit.checks.audit_plan` and writes, in ``runs/<scenario>/audit/`` (``audit-import/`` for the initial
plan): ``audit.json``, ``audit.md``, ``junit.xml`` (:mod:`pipeline.audit.reports`) and the plots ``torques.png``
(torques against their limits), ``friction.png`` (friction margins), ``distances.png`` (collision distances, like
the paper's Fig. 7), ``contact_forces.png`` (forces per contact surface, Fig. 5) and ``knee_torques.png``
(Fig. 6). A plan that fails raises :class:`pipeline.audit.checks.AuditFailed` (exit code 4) after every report is
written: the SIP plan's audit gates the run. The grid baseline has its own stage, ``audit-grid``
(:mod:`stages.audit_grid`, the same reports in ``audit-grid/``, a verdict that does not gate); the compare stage
puts the two side by side. A failing family that does not gate
(:func:`pipeline.audit.checks.default_gating`: ``force_jump`` with ``sip.load_transfer: free``) is
reported as failing in every report and printed "FAIL (not gating)", but does not fail the stage.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np

from pipeline.artifacts import (atomic_write_json, atomic_write_text, content_hash, producer_command, read_json,
                                stage_dir)
from pipeline.errors import ArtifactError
from stages.common import rate_type, stage_command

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
        write_plots(result, ctx.scenario, robot, out_dir, title=f"{ctx.scenario.name}, {kind} plan")
    return report


def run(ctx) -> dict:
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


# ---------------------------------------------------------------------------------------------------- plots
def _save(fig, path: Path) -> None:
    from pipeline.artifacts import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    atomic_write_bytes(path, buf.getvalue())


def _phases(ax, result) -> None:
    for tb in result.phase_start[1:-1]:
        ax.axvline(tb, color="0.8", lw=0.6, zorder=0)


def write_plots(result, scenario, robot, out_dir: Path, *, title: str) -> list[Path]:
    """The five PNG plots of an audit (matplotlib, Agg canvas, no pyplot state); return their paths."""
    from matplotlib.figure import Figure

    t = result.samples.t
    paths = []

    # torques against their limits
    fig = Figure(figsize=(10, 5))
    ax = fig.add_subplot()
    ratio = np.abs(result.torque) / result.torque_limit                  # (n, 30)
    top = np.argsort(-ratio.max(axis=0))[:6]
    for j in range(ratio.shape[1]):
        if j not in top:
            ax.plot(t, ratio[:, j], color="0.75", lw=0.6)
    for j in top:
        ax.plot(t, ratio[:, j], lw=1.1, label=result.joint_names[j])
    ax.axhline(1.0, color="k", ls="--", lw=1, label="limit")
    _phases(ax, result)
    ax.set(xlabel="t [s]", ylabel="|tau| / tau_max", title=f"Joint torques against their limits ({title})",
           ylim=(0, max(1.1, 1.05 * float(ratio.max()))))
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    paths.append(out_dir / "torques.png")
    _save(fig, paths[-1])

    # friction margins per contact (min over its points)
    fr = result.series["friction"]
    fig = Figure(figsize=(10, 6))
    ax1, ax2 = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2, sharex=None)
    for c in scenario.contacts:
        cone = [i for i, n in enumerate(fr.names) if n.startswith(c + ".") and n.endswith(".cone")]
        normal = [i for i, n in enumerate(fr.names) if n.startswith(c + ".") and n.endswith(".normal")]
        mc = np.fmin.reduce(fr.margin[:, cone], axis=1) if cone else None      # NaN where inactive
        mn = np.fmin.reduce(fr.margin[:, normal], axis=1) if normal else None
        if mc is not None and np.isfinite(mc).any():
            ax1.plot(t, mc, lw=1, label=c)
            ax2.plot(t, mn, lw=1, label=c)
    for ax, lab in ((ax1, "min mu Fn - |Ft| [N]"), (ax2, "min Fn [N]")):
        ax.axhline(0.0, color="k", ls="--", lw=1)
        _phases(ax, result)
        ax.set_ylabel(lab)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    ax1.set_title(f"Friction margins per contact, worst point ({title})")
    ax2.set_xlabel("t [s]")
    paths.append(out_dir / "friction.png")
    _save(fig, paths[-1])

    # distances (Fig. 7): the closest robot-environment and self pairs
    fig = Figure(figsize=(10, 7))
    margin = result.series["collision"].margin                           # (n, n_pairs), NaN where unchecked
    worst = np.array([np.nanmin(margin[:, p]) if np.isfinite(margin[:, p]).any() else np.inf
                      for p in range(margin.shape[1])])
    for row, (is_self, what) in enumerate(((False, "robot-environment"), (True, "self-collision"))):
        ax = fig.add_subplot(2, 1, row + 1)
        idx = [p for p in np.argsort(worst) if result.pair_is_self[p] == is_self and np.isfinite(worst[p])][:5]
        lo = 0.0
        for p in idx:
            d = result.distance[:, p]
            ex = np.where(result.distance_exact[:, p], d, np.nan)
            bd = np.where(~result.distance_exact[:, p], d, np.nan)
            line, = ax.plot(t, ex, lw=1.1, label=result.pair_names[p].removeprefix("collision/"))
            ax.plot(t, bd, lw=0.6, ls=":", color=line.get_color())
            own = np.nanmax(result.required_margin[:, p])                 # the pair's margin where it applies
            if np.isfinite(own) and own != scenario.collision.margin:      # a pair with its own margin
                ax.axhline(own, color=line.get_color(), ls="--", lw=0.8)
            if np.isfinite(ex).any():
                lo = min(lo, float(np.nanmin(ex)))
        ax.axhline(scenario.collision.margin, color="k", ls="--", lw=1, label="margin")
        _phases(ax, result)
        ax.set(ylabel="distance [m]", ylim=(lo - 0.005, 0.15),
               title=f"Closest {what} pairs ({title}); dotted: lower bound, fcl not needed")
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    fig.axes[-1].set_xlabel("t [s]")
    paths.append(out_dir / "distances.png")
    _save(fig, paths[-1])

    # contact forces per surface (Fig. 5)
    surfaces = list(dict.fromkeys(result.point_surface))
    surfaces.sort(key=lambda s: (not s.endswith("sole"), s))
    fig = Figure(figsize=(10, 2.4 * max(1, len(surfaces))))
    for i, s in enumerate(surfaces):
        ax = fig.add_subplot(len(surfaces), 1, i + 1)
        cols = [j for j, ps in enumerate(result.point_surface) if ps == s]
        F = result.forces[:, cols].sum(axis=1)                          # (n, 3) world
        for a, lab in enumerate("xyz"):
            ax.plot(t, F[:, a], lw=1, label=f"F{lab}")
        _phases(ax, result)
        ax.set_ylabel(f"{s} [N]")
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    fig.axes[0].set_title(f"Contact forces per surface, world frame ({title})")
    fig.axes[-1].set_xlabel("t [s]")
    paths.append(out_dir / "contact_forces.png")
    _save(fig, paths[-1])

    # knee torques (Fig. 6)
    knees = [j for j in reversed(robot.spec.knee_joints) if j in result.joint_names]    # left, right
    fig = Figure(figsize=(10, 2.8 * max(1, len(knees))))
    for i, jname in enumerate(knees):
        ax = fig.add_subplot(len(knees), 1, i + 1)
        j = result.joint_names.index(jname)
        ax.plot(t, result.torque[:, j], lw=1.1, label=jname)
        for sgn in (1, -1):
            ax.axhline(sgn * result.torque_limit[j], color="k", ls="--", lw=1)
        _phases(ax, result)
        ax.set_ylabel(f"{jname} [N.m]")
    if fig.axes:
        fig.axes[0].set_title(f"Knee torques, limits dashed ({title})")
        fig.axes[-1].set_xlabel("t [s]")
    paths.append(out_dir / "knee_torques.png")
    _save(fig, paths[-1])
    return paths
