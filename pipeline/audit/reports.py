"""The audit's reports: ``audit.json`` (the record), ``audit.md`` (for people) and ``junit.xml`` (for CI); the
SIP plan versus the grid baseline is a section of ``report.md`` (:mod:`pipeline.report.run_report`). Pure functions of
an :class:`pipeline.audit.checks.AuditResult` or of the ``audit.json`` dictionary; the stages write them
(:mod:`stages.audit`, :mod:`stages.audit_grid`).

``audit.json`` (schema :data:`SCHEMA`), every time in s and every margin in its family's unit:

- ``pass`` (bool: every *gating* family passes), ``scenario``, ``plan`` {``kind`` (sip, grid, import), ``path``,
  ``hash``, ``meta``}, ``rate_hz``, ``n_samples``, ``duration_s``, ``phase_start``, ``failing_families`` (the
  gating families that fail), ``failing_non_gating`` (the families that fail but do not gate,
  :func:`pipeline.audit.checks.default_gating`);
- ``families``: one entry per family of :data:`pipeline.audit.checks.FAMILIES` with ``pass``, ``gating``, ``unit``,
  ``tolerance`` (a constraint is violated where its margin < -tolerance), ``margin`` (its definition),
  ``worst_margin``, ``worst_margin_exact``, ``worst_constraint``, ``t_worst``, ``phase_worst``,
  ``time_in_violation_s`` (time where any of its constraints is violated), ``n_constraints``, ``n_violated``
  and ``constraints``: name -> {``worst_margin``, ``exact``, ``t_worst``, ``phase_worst``,
  ``time_in_violation_s``} (null margins for a constraint that never applies); ``contact_velocity`` and
  ``force_jump`` also carry ``details``: their limit and, per contact, the worst rate (component, time, phase,
  surface position, rate at creation) resp. the largest jump at a phase boundary (N and fraction of m g);
  ``task_pose`` its ``details``: per pose task, the worst error [m], its axis, the time [s] and phase, the
  frame's position and the target [m];
- ``violations``: the contiguous violation stretches (at most :data:`MAX_VIOLATIONS`, the worst of each family
  first; ``n_violations`` counts them all) with ``family``, ``constraint``, ``t_start``, ``t_end``,
  ``duration_s``, ``worst_margin``, ``t_worst``, ``phase_worst``, ``interval``, ``tau_interval``,
  ``grid_gap_s``, ``on_grid``; ``grid`` {``source``, ``n_points``}: the grid points they are located against;
- ``diagnostics``: ``base_wrench_residual`` [N, N.m], distance evaluation counts, wall times.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

from pipeline.audit.checks import FAMILIES, AuditResult

SCHEMA = "mcsip.audit/1"

#: Violation stretches kept in audit.json.
MAX_VIOLATIONS = 200

#: Margin definition of each family (see pipeline.audit.checks).
MARGINS = {
    "joint_position": "min(q - lower, upper - q)",
    "joint_velocity": "1 - |dq/dt| / velocity limit",
    "torque": "1 - |tau| / torque limit (tau = RNEA - sum J^T F, Appendix A forces)",
    "friction": "normal: Fn; cone: mu Fn - |Ft| (contact frame)",
    "contact_position": "-|drift| of fixed (vs target) and constant (vs contact start) x, y, z",
    "contact_orientation": "-|drift| of fixed and constant components of log3(R_target^T R)",
    "contact_region": "half extent - |in-plane offset| of a partially defined contact on its environment face",
    "collision": "python-fcl signed distance - required margin (0 near touch-down / lift-off)",
    "contact_velocity": "1 - |rate| / limit of each fixed and constant contact component (Pinocchio J v)",
    "force_jump": "limit - |F(t_b+) - F(t_b-)| of each contact's planned force at each phase boundary",
    "task_pose": "tolerance - |frame position - target| per axis at each pose task's instant (Pinocchio FK)",
}


def _num(x):
    """JSON-safe float (None for NaN, inf or None)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def audit_report(result: AuditResult, *, plan_kind: str, plan_path: str, plan_hash: str,
                 plan_meta: dict | None = None) -> dict:
    """The ``audit.json`` dictionary of ``result`` (see the module docstring)."""
    fams = {}
    for name in FAMILIES:
        f = result.families[name]
        fams[name] = {
            "pass": f.passed, "gating": bool(result.gating.get(name, True)), "unit": f.unit, "tolerance": f.tolerance, "margin": MARGINS[name],
            "worst_margin": _num(f.worst_margin), "worst_margin_exact": f.exact,
            "worst_constraint": f.worst_constraint, "t_worst": _num(f.t_worst), "phase_worst": f.phase_worst,
            "time_in_violation_s": f.time_in_violation_s, "n_constraints": f.n_constraints,
            "n_violated": f.n_violated,
            "constraints": {c.name: {"worst_margin": _num(c.worst_margin), "exact": c.exact,
                                     "t_worst": _num(c.t_worst), "phase_worst": c.phase_worst,
                                     "time_in_violation_s": c.time_in_violation_s} for c in f.constraints},
        }
        if name in result.details:
            fams[name]["details"] = result.details[name]
    order = {f: i for i, f in enumerate(FAMILIES)}
    viols = sorted(result.violations, key=lambda v: (order[v.family], v.worst_margin))
    if len(viols) > MAX_VIOLATIONS:   # keep the worst of every family, then fill by severity
        first = {v.family: v for v in reversed(viols)}
        rest = [v for v in viols if v not in first.values()]
        viols = sorted(list(first.values()) + rest[: MAX_VIOLATIONS - len(first)],
                       key=lambda v: (order[v.family], v.worst_margin))
    S = result.samples
    return {
        "schema": SCHEMA,
        "pass": result.passed,
        "scenario": result.scenario,
        "plan": {"kind": plan_kind, "path": str(plan_path), "hash": plan_hash, "meta": plan_meta or {}},
        "rate_hz": result.rate,
        "n_samples": int(S.t.size),
        "duration_s": float(result.phase_start[-1]),
        "phase_start": [float(x) for x in result.phase_start],
        "failing_families": list(result.failing()),
        "failing_non_gating": list(result.failing_non_gating()),
        "tolerances": {k: result.families[k].tolerance for k in FAMILIES},
        "families": fams,
        "n_violations": len(result.violations),
        "violations": [{k: (_num(v) if isinstance(v, float) else v) for k, v in x._asdict().items()}
                       for x in viols],
        "grid": {"source": result.grid_source, "n_points": int(result.grid_times.size)},
        "diagnostics": result.diagnostics,
    }


def _fmt(x, unit: str = "") -> str:
    if x is None:
        return "-"
    s = f"{x:.4g}"
    return f"{s} {unit}".rstrip() if unit and unit != "-" else s


def _where(f: dict) -> str:
    if f["t_worst"] is None:
        return "-"
    return f"t = {f['t_worst']:.3f} s, phase {f['phase_worst']}"


def failure_message(report: dict) -> str:
    """One line naming the failing families with their worst margins (for :class:`AuditFailed`)."""
    parts = []
    for name in report["failing_families"]:
        f = report["families"][name]
        parts.append(f"{name} worst margin {_fmt(f['worst_margin'], f['unit'])} (tolerance {f['tolerance']:.3g}) "
                     f"at {_where(f)} [{f['worst_constraint']}], {f['time_in_violation_s']:.3f} s in violation")
    return "; ".join(parts)


def audit_markdown(report: dict) -> str:
    """``audit.md``: verdict, one row per family, the worst constraints, the violation stretches."""
    lines = _family_table_lines(report)
    lines += _detail_lines(report)
    lines += ["", "## Margins", ""]
    lines += [f"- `{name}` [{report['families'][name]['unit']}]: {MARGINS[name]}" for name in report["families"]]
    lines += _closest_lines(report)
    lines += _violation_lines(report)
    lines += _note_lines(report)
    return "\n".join(lines) + "\n"


def _family_table_lines(report: dict) -> list[str]:
    """The title with the verdict, the non-gating families, what was evaluated and how, and one table row per
    family (result, worst margin in its unit, tolerance, where, time in violation [s], violated constraints)."""
    plan = report["plan"]
    verdict = "PASS" if report["pass"] else "FAIL"
    non_gating = [k for k, f in report["families"].items() if not f.get("gating", True)]
    lines = [
        f"# Audit of the {plan['kind']} plan of `{report['scenario']}`: {verdict}",
        "",
    ]
    if non_gating:
        failing_ng = report.get("failing_non_gating") or []
        lines += [f"Not gating (reported, not part of the verdict yet): {', '.join(non_gating)}"
                  + (f"; of them failing: **{', '.join(failing_ng)}**." if failing_ng else "; all pass."), ""]
    lines += [
        f"Plan `{plan['path']}` (hash {plan['hash']}), {report['duration_s']:.3f} s, "
        f"{len(report['phase_start']) - 1} phases, evaluated at {report['rate_hz']:g} Hz "
        f"({report['n_samples']} samples, both sides of every phase boundary included) without the optimizer's "
        "approximations: splines by scipy, Appendix A forces and RNEA torques by Pinocchio, distances by "
        "python-fcl.",
        "",
        "A constraint is violated where its margin is below -tolerance; time in violation = violating samples "
        "/ rate.",
        "",
        "| family | result | worst margin | tolerance | where | constraint | time in violation | violated |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, f in report["families"].items():
        res = "pass" if f["pass"] else "**FAIL**" if f.get("gating", True) else "**FAIL** (not gating)"
        wm = _fmt(f["worst_margin"], f["unit"])
        if f["worst_margin"] is not None and not f["worst_margin_exact"]:
            wm = "≥ " + wm
        lines.append(f"| {name} | {res} | {wm} | {f['tolerance']:.3g} {f['unit']} | {_where(f)} | "
                     f"{f['worst_constraint'] or '-'} | {f['time_in_violation_s']:.3f} s | "
                     f"{f['n_violated']} / {f['n_constraints']} |")
    return lines


def _closest_lines(report: dict) -> list[str]:
    """Section "Closest constraints": per family, its five constraints of smallest worst margin and when [s]."""
    lines = ["", "## Closest constraints", ""]
    for name, f in report["families"].items():
        cons = [(c, v) for c, v in f["constraints"].items() if v["worst_margin"] is not None]
        cons.sort(key=lambda cv: cv[1]["worst_margin"])
        if not cons:
            lines.append(f"- {name}: none applies")
            continue
        shown = ", ".join(f"{c} {'≥ ' if not v['exact'] else ''}{_fmt(v['worst_margin'])} "
                          f"(t = {v['t_worst']:.3f} s)" for c, v in cons[:5])
        lines.append(f"- {name}: {shown}")
    return lines


def _violation_lines(report: dict) -> list[str]:
    """Section "Violations": the first 60 violation stretches of ``audit.json`` as a table (times [s], the spline
    interval and normalized time of the worst sample, its distance to the nearest grid point [s])."""
    viols = report["violations"]
    lines = ["", f"## Violations ({report['n_violations']} stretches"
             + (f", {len(viols)} listed" if len(viols) < report["n_violations"] else "") + ")", ""]
    if not viols:
        lines.append("None.")
    else:
        lines += ["| family | constraint | from [s] | to [s] | duration [s] | worst margin | at [s] | phase | "
                  "interval (tau) | off grid by [s] |", "|---|---|---|---|---|---|---|---|---|---|"]
        for v in viols[:60]:
            lines.append(f"| {v['family']} | {v['constraint']} | {v['t_start']:.3f} | {v['t_end']:.3f} | "
                         f"{v['duration_s']:.3f} | {_fmt(v['worst_margin'])} | {v['t_worst']:.3f} | "
                         f"{v['phase_worst']} | {v['interval']} ({v['tau_interval']:.2f}) | "
                         f"{v['grid_gap_s']:.3f} |")
        if len(viols) > 60:
            lines.append(f"| ... {len(viols) - 60} more in audit.json | | | | | | | | | |")
    return lines


def _note_lines(report: dict) -> list[str]:
    """Section "Notes": the base wrench residual [N, N.m], how the distances were evaluated (prefilter or
    python-fcl everywhere), the skipped contact pairs and the wall time [s]."""
    d = report["diagnostics"]
    dist = d.get("distance", {})
    lines = ["", "## Notes", "",
             f"- Base wrench residual (centroidal wrench vs RNEA base rows): {d.get('base_wrench_residual', 0):.2e}.",
             ]
    if dist.get("prefilter"):
        lines.append(
            f"- Distances: a conservative lower bound (capsules cut in {dist['bound_pieces']} pieces) skips the "
            f"samples where a pair is farther than its margin + {dist['slack_m']:g} m; python-fcl evaluated "
            f"{dist['fcl_evaluations']} of {dist['checked_entries']} checked (sample, pair) entries. Pass/fail "
            "and times in violation are exact; a worst margin marked ≥ is the bound's (the pair never came "
            "within the slack).")
    else:
        lines.append(f"- Distances: python-fcl on every checked (sample, pair) entry ({dist.get('checked_entries')}).")
    lines.append("- Robot-environment pairs are not checked while that body touches that body; within one spline "
                 "interval of a touch-down or lift-off of such a pair the required margin is 0 (no penetration).")
    wt = d.get("wall_time_s", {})
    if isinstance(wt, dict) and "total" in wt:
        lines.append(f"- Wall time {wt['total']:.2f} s (dynamics {wt['dynamics']:.2f} s, "
                     f"distances {wt['distances']:.2f} s).")
    return lines


def _task_lines(report: dict) -> list[str]:
    """The per-task table of ``task_pose``: the worst error [mm] of each pose task, its axis and instant [s]."""
    tp = (report["families"].get("task_pose") or {}).get("details")
    if not tp or not tp.get("tasks"):
        return []
    out = ["", "## Pose tasks", "", "| task | frame | at [s] | phase | target [m] | position [m] | worst error [mm] | "
           "axis | tolerance [mm] | result |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, d in tp["tasks"].items():
        xyz = ", ".join(f"{x:.4f}" for x in d["position"])
        out.append(f"| {name} | {d['frame']} | {d['t']:.3f} | {d['phase']} | {', '.join(f'{x:g}' for x in d['target'])}"
                   f" | {xyz} | {1e3 * d['worst_error_m']:.4g} | {d['axis']} | {1e3 * d['tolerance_m']:.4g} | "
                   f"{'pass' if d['pass'] else 'FAIL'} |")
    return out


def _detail_lines(report: dict) -> list[str]:
    """The per-contact tables of ``contact_velocity`` (worst rate) and ``force_jump`` (largest jump), the per-task
    table of ``task_pose``."""
    fams = report["families"]
    out = []
    cv = (fams.get("contact_velocity") or {}).get("details")
    if cv and cv.get("contacts"):
        lim = cv["limit"]
        out += ["", f"## Contact velocity per contact (limit {lim['linear_m_s'] * 1e3:.3g} mm/s, "
                f"{lim['angular_rad_s'] * 1e3:.3g} mrad/s)", "",
                "| contact | created at [s] | worst linear [mm/s] | component | at [s] | phase | at creation [mm/s] | "
                "worst angular [mrad/s] | component | at [s] | at creation [mrad/s] | result |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for name, d in cv["contacts"].items():
            lin, ang = d.get("linear"), d.get("angular")
            cells = [name, f"{d['t_start']:.3f}"]
            cells += ([f"{1e3 * lin['worst_m_s']:.4g}", lin["component"], f"{lin['t']:.3f}", str(lin["phase"]),
                       f"{1e3 * lin['at_creation_m_s']:.4g}"] if lin else ["-"] * 5)
            cells += ([f"{1e3 * ang['worst_rad_s']:.4g}", ang["component"], f"{ang['t']:.3f}",
                       f"{1e3 * ang['at_creation_rad_s']:.4g}"] if ang else ["-"] * 4)
            ok = all(p["pass"] for p in (lin, ang) if p)
            cells.append("pass" if ok else "FAIL")
            out.append("| " + " | ".join(cells) + " |")
    fj = (fams.get("force_jump") or {}).get("details")
    if fj and fj.get("contacts"):
        out += ["", f"## Largest planned force jump per contact at a phase boundary (limit {fj['limit_N']:.4g} N = "
                f"{100 * fj['limit_fraction_of_weight']:.3g} % m g)", "",
                "| contact | jump [N] | jump [% m g] | boundary | t [s] | event | normal before [N] | "
                "normal after [N] | result |", "|---|---|---|---|---|---|---|---|---|"]
        for name, d in fj["contacts"].items():
            out.append(f"| {name} | {d['jump_N']:.4g} | {100 * d['jump_fraction_of_weight']:.3g} | {d['boundary']} | "
                       f"{d['t']:.3f} | {d['kind']} | {d['normal_before_N']:.4g} | {d['normal_after_N']:.4g} | "
                       f"{'pass' if d['pass'] else 'FAIL'} |")
    return out + _task_lines(report)


def junit_xml(report: dict) -> str:
    """``junit.xml``: one test suite, one test case per family; a failing gating family carries a ``failure``
    element whose message gives its worst margin, and the margin itself as the ``worst_margin`` property; a
    failing non-gating family a ``skipped`` element with the same figures (property ``gating`` = false)."""
    plan = report["plan"]
    fams = report["families"]
    failures = sum(not f["pass"] and f.get("gating", True) for f in fams.values())
    skipped = sum(not f["pass"] and not f.get("gating", True) for f in fams.values())
    wall = report["diagnostics"].get("wall_time_s", {})
    total = wall.get("total", 0.0) if isinstance(wall, dict) else 0.0
    suites = ET.Element("testsuites", name="mcsip audit", tests=str(len(fams)), failures=str(failures))
    suite = ET.SubElement(suites, "testsuite", name=f"audit.{report['scenario']}.{plan['kind']}",
                          tests=str(len(fams)), failures=str(failures), errors="0", skipped=str(skipped),
                          time=f"{total:.3f}")
    props = ET.SubElement(suite, "properties")
    for k, v in (("plan", plan["path"]), ("plan_hash", plan["hash"]), ("rate_hz", f"{report['rate_hz']:g}")):
        ET.SubElement(props, "property", name=k, value=str(v))
    for name, f in fams.items():
        case = ET.SubElement(suite, "testcase", classname=f"audit.{report['scenario']}.{plan['kind']}", name=name,
                             time="0")
        cprops = ET.SubElement(case, "properties")
        for k in ("worst_margin", "tolerance", "t_worst", "phase_worst", "worst_constraint", "time_in_violation_s"):
            ET.SubElement(cprops, "property", name=k, value="" if f[k] is None else str(f[k]))
        ET.SubElement(cprops, "property", name="gating", value=str(f.get("gating", True)).lower())
        if not f["pass"] and not f.get("gating", True):
            # a failing non-gating family: reported as skipped (visible, not a CI failure) with its figures
            ET.SubElement(case, "skipped", type="NonGatingViolation",
                          message=f"FAILS but does not gate yet: worst margin {f['worst_margin']:.6g} {f['unit']} "
                                  f"< -{f['tolerance']:.3g} at {_where(f)} [{f['worst_constraint']}]; "
                                  f"{f['n_violated']} of {f['n_constraints']} constraints violated")
        elif not f["pass"]:
            msg = (f"worst margin {f['worst_margin']:.6g} {f['unit']} < -{f['tolerance']:.3g} at {_where(f)} "
                   f"[{f['worst_constraint']}]; {f['n_violated']} of {f['n_constraints']} constraints violated "
                   f"for {f['time_in_violation_s']:.3f} s")
            fail = ET.SubElement(case, "failure", message=msg, type="ConstraintViolation")
            bad = sorted(((c, v) for c, v in f["constraints"].items() if v["time_in_violation_s"] > 0
                          or (v["worst_margin"] is not None and v["worst_margin"] < -f["tolerance"])),
                         key=lambda cv: cv[1]["worst_margin"])
            fail.text = "\n".join(f"{c}: worst margin {v['worst_margin']:.6g} at t = {v['t_worst']:.4f} s "
                                  f"(phase {v['phase_worst']}), {v['time_in_violation_s']:.3f} s in violation"
                                  for c, v in bad)
        else:
            out = ET.SubElement(case, "system-out")
            out.text = f"worst margin {_fmt(f['worst_margin'], f['unit'])} at {_where(f)} [{f['worst_constraint']}]"
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, encoding="unicode") + "\n"
