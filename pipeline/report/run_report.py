"""``runs/<scenario>/report.md``: what a reader wants first, built from the stages' artifacts.

Built by :func:`build_report` from ``optimize/summary.json`` (problem size, solve time), ``audit/audit.json`` (the
SIP plan's verdict), ``optimize-grid/summary.json`` and ``audit-grid/audit.json`` (the grid baseline: the same
problem with its constraints at the knots only; shown side by side with the SIP plan, :func:`_comparison_section`),
``simulate/simulate.json`` (the fidelity verdict, first; fall, force and knee-torque errors, contact events,
flexible vs rigid differences), and lists the plots, videos, the Rerun recording and the JSON artifacts that exist,
as links relative to the report. Every number is printed as it
is in the JSON (its ``json.dumps`` text), never retyped or rounded again; a stage whose artifact is missing is
reported as "not run", an unreadable one as "unreadable", and the report is still written.
"""

from __future__ import annotations

import json
from pathlib import Path

#: Images and videos shown, relative to the scenario's run directory, in this order (those that exist).
PLOTS = (
    ("compare/plan_vs_sim.png", "planned vs simulated contact forces and knee torques"),
    ("simulate/forces.png", "planned vs simulated foot forces and knee torques (Figs. 5, 6)"),
    ("simulate/video_flexible.mp4", "simulation, flexible ankles"),
    ("simulate/video_flexible.gif", "simulation, flexible ankles"),
    ("simulate/video_rigid.mp4", "simulation, rigid ankles"),
    ("simulate/video_rigid.gif", "simulation, rigid ankles"),
    ("audit/contact_forces.png", "audit: forces per contact surface (Fig. 5)"),
    ("audit/knee_torques.png", "audit: knee torques (Fig. 6)"),
    ("audit/distances.png", "audit: collision distances (Fig. 7)"),
    ("audit/torques.png", "audit: torques against their limits"),
    ("audit/friction.png", "audit: friction margins"),
)

#: Machine-readable artifacts linked at the end (those that exist).
ARTIFACTS = ("optimize/summary.json", "optimize/plan.npz", "optimize/trajectory.npz", "audit/audit.json",
             "audit/audit.md", "audit/junit.xml", "optimize-grid/summary.json", "optimize-grid/plan.npz",
             "audit-grid/audit.json", "audit-grid/audit.md", "simulate/simulate.json", "simulate/flexible.npz", "simulate/rigid.npz", "compare/plan_vs_sim.rrd")


def v(x) -> str:
    """A JSON value as the report prints it: numbers exactly as in the JSON, None as "-", booleans yes/no."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)):
        return json.dumps(x)
    if isinstance(x, (list, tuple)):
        return ", ".join(v(y) for y in x) or "-"
    return str(x)


def _read(path: Path) -> tuple[dict | None, str]:
    """(the JSON dict or None, "" or why it is missing)."""
    if not path.exists():
        return None, "not run"
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        return None, f"unreadable ({type(exc).__name__}: {exc})"
    if not isinstance(doc, dict):
        return None, "unreadable (not a JSON object)"
    return doc, ""


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def _titled_table(title: str, header: list[str], rows: list[list[str]]) -> list[str]:
    """A titled table followed by a blank line, or nothing without rows."""
    return [title, ""] + _table(header, rows) + [""] if rows else []


def _optimize_section(base: Path) -> list[str]:
    doc, why = _read(base / "optimize" / "summary.json")
    out = ["## Plan (optimize)", ""]
    if doc is None:
        return out + [f"{why} (no `optimize/summary.json`).", ""]
    obj = doc.get("objective") or {}
    out += [f"- solver status: {v(doc.get('status'))}, success: {v(doc.get('success'))}, "
            f"{v(doc.get('iterations'))} iterations in {v(doc.get('wall_time_s'))} s",
            f"- problem size: {v(doc.get('n_variables'))} variables, {v(doc.get('n_constraints'))} constraints",
            f"- objective: {v(obj.get('total'))}; max violation: {v(doc.get('max_violation'))}", ""]
    sizes = doc.get("constraints_by_family") or {}
    viol = doc.get("max_violation_by_family") or {}
    fams = list(dict.fromkeys(list(sizes) + list(viol)))
    if fams:
        out += _table(["constraint family", "rows", "max violation (scaled)"],
                      [[f, v(sizes.get(f)), v(viol.get(f))] for f in fams]) + [""]
    return out


def _audit_lines(doc: dict) -> list[str]:
    verdict = "PASS" if doc.get("pass") else "FAIL"
    failing = doc.get("failing_families") or []
    ng = doc.get("failing_non_gating") or []
    out = [f"- verdict: **{verdict}** at {v(doc.get('rate_hz'))} Hz over {v(doc.get('duration_s'))} s"
           + (f"; failing: {', '.join(failing)}" if failing else "")
           + (f"; failing but not gating yet: {', '.join(ng)}" if ng else ""), ""]
    rows = []
    for name, f in (doc.get("families") or {}).items():
        res = "pass" if f.get("pass") else "FAIL" if f.get("gating", True) else "FAIL (not gating)"
        rows.append([name, res, v(f.get("worst_margin")), v(f.get("unit")),
                     v(f.get("t_worst")), v(f.get("phase_worst")), v(f.get("time_in_violation_s"))])
    if rows:
        out += _table(["family", "verdict", "worst margin", "unit", "t worst [s]", "phase", "time in violation [s]"],
                      rows) + [""]
    return out


def _audit_section(base: Path) -> list[str]:
    out = ["## Audit (dense time grid)", ""]
    for sub, title in (("audit", "SIP plan"), ("audit-grid", "grid baseline")):
        doc, why = _read(base / sub / "audit.json")
        out += [f"### {title}", ""]
        if doc is None:
            out += [f"{why} (no `{sub}/audit.json`).", ""]
            continue
        out += _audit_lines(doc)
        links = [f"[{sub}/{f}]({sub}/{f})" for f in ("audit.md", "audit.json", "junit.xml")
                 if (base / sub / f).exists()]
        out += [f"Details: {', '.join(links)}.", ""]
    return out


#: The two plans of the comparison: (name, optimize directory, audit directory).
PLANS = (("SIP", "optimize", "audit"), ("grid", "optimize-grid", "audit-grid"))


def _worst_off_grid(doc: dict, family: str) -> dict | None:
    """The family's worst violation stretch that contains no grid point (``on_grid`` false), from an audit.json's
    ``violations`` (which always lists each family's worst stretch; further ones up to its cap), or None."""
    off = [x for x in doc.get("violations") or [] if x.get("family") == family and not x.get("on_grid")
           and x.get("worst_margin") is not None]
    return min(off, key=lambda x: x["worst_margin"]) if off else None


def _comparison_section(base: Path) -> list[str]:
    """The SIP plan and the grid baseline side by side: their solves (optimize*/summary.json) and, per audit
    family, each plan's worst margin, time in violation and worst stretch between grid points (audit*/audit.json;
    margins in the family's unit, negative beyond the tolerance = violated)."""
    out = ["## SIP plan vs grid baseline", "",
           "The grid baseline is the same problem with every continuous constraint imposed only at the spline knots "
           "(`mcsip optimize-grid`); the audit checks both plans on the same dense grid, between the knots too.", ""]
    sums = [_read(base / opt / "summary.json") for _, opt, _ in PLANS]
    audits = [_read(base / aud / "audit.json") for _, _, aud in PLANS]
    if all(d is None for d, _ in sums + audits):
        return out + ["not run (no `optimize-grid/summary.json` nor `audit-grid/audit.json`).", ""]

    def solve(key):
        return [v((d or {}).get(key)) if d is not None else why for d, why in sums]

    obj = [v(((d or {}).get("objective") or {}).get("total")) if d is not None else why for d, why in sums]
    dur = [v(((d or {}).get("objective") or {}).get("total_duration_s")) if d is not None else why for d, why in sums]
    out += _table(["", *[f"{name} plan" for name, _, _ in PLANS]],
                  [["solver status", *solve("status")], ["success", *solve("success")],
                   ["iterations", *solve("iterations")], ["solve time [s]", *solve("wall_time_s")],
                   ["objective", *obj], ["motion duration [s]", *dur], ["constraints", *solve("n_constraints")],
                   ["max violation (scaled, as the solver saw it)", *solve("max_violation")]]) + [""]
    docs = [d or {} for d, _ in audits]
    out += ["- verdicts: " + "; ".join(
        f"{name} plan {why} (no `{aud}/audit.json`)" if d is None else
        f"{name} plan **{'PASS' if d.get('pass') else 'FAIL'}** at {v(d.get('rate_hz'))} Hz"
        for (name, _, aud), (d, why) in zip(PLANS, audits)), ""]
    rows = []
    families = [d.get("families") or {} for d in docs]
    for fam in dict.fromkeys(list(families[0]) + list(families[1])):
        row = [fam, v((families[0].get(fam) or families[1].get(fam) or {}).get("unit"))]
        for d, fs in zip(docs, families):
            f = fs.get(fam)
            if f is None:
                row += ["-", "-", "-", "-"]
                continue
            w = _worst_off_grid(d, fam)
            row += ["pass" if f.get("pass") else "FAIL", v(f.get("worst_margin")), v(f.get("time_in_violation_s")),
                    "-" if w is None else f"{v(w['worst_margin'])} at {v(w.get('t_worst'))} s "
                                          f"({v(w.get('duration_s'))} s)"]
        rows.append(row)
    header = ["family", "unit"]
    for name, _, _ in PLANS:
        header += [f"{name}", f"{name} worst margin", f"{name} time in violation [s]",
                   f"{name} worst between grid points (margin at t, stretch)"]
    out += _table(header, rows) + [""]
    out += ["Margins in the family's unit (negative: violated, beyond the family's tolerance it fails); time in "
            "violation from the audit's dense grid; 'between grid points': a violation stretch containing no knot, "
            "invisible to a check at the knots.", ""]
    return out


def _simulate_section(base: Path) -> list[str]:
    """The replay in MuJoCo (``simulate/simulate.json``): its settings, then per ankle model its balance and
    tracking, its vertical contact force and knee torque errors, its contact events, and the flexible vs rigid
    differences."""
    doc, why = _read(base / "simulate" / "simulate.json")
    out = ["## Simulation (MuJoCo)", ""]
    if doc is None:
        return out + [f"{why} (no `simulate/simulate.json`).", ""]
    ctl = doc.get("controller") or {}
    out += [f"- controller: {v(ctl.get('description', 'joint PD'))}"]
    runs = doc.get("runs") or {}
    out += [f"- plan {v(doc.get('plan_duration_s'))} s + hold {v(doc.get('hold_s'))} s, step "
            f"{v(doc.get('timestep_s'))} s, torque feedforward: {v(doc.get('feedforward'))}, robot mass "
            f"{v(doc.get('robot_mass_kg'))} kg", ""]
    out += _balance_table(runs) + _contact_force_table(runs) + _knee_torque_table(runs) + _contact_event_table(runs)
    diffs = doc.get("differences") or []
    if diffs:
        out += ["Flexible vs rigid ankles:", ""] + [f"- {d}" for d in diffs] + [""]
    elif len(runs) < 2:
        out += ["Flexible vs rigid ankles: not run (only the "
                + (", ".join(runs) or "no") + " run).", ""]
    return out


def _balance_table(runs: dict) -> list[str]:
    """One row per simulated run (``runs``: ankles -> figures of ``simulate.json``): fall, tracking errors [rad,
    m], tilt [deg], contact events matched, missing, extra, hops, contacts released while planned."""
    rows = []
    for name, m in runs.items():
        ev = m.get("events") or {}
        tr = m.get("tracking") or {}
        rows.append([name, f"FELL at {v(m.get('fall_time_s'))} s" if m.get("fell") else "stayed up",
                     v(m.get("simulated_s")), v(tr.get("joint_rms_rad")), v(tr.get("base_position_max_m")),
                     v(m.get("max_tilt_deg")), str(len(ev.get("matched", []))), str(len(ev.get("missing", []))),
                     str(len(ev.get("extra", []))), str(sum(h.get("hops", 0) for h in ev.get("hops", []))),
                     ", ".join(f"{r.get('surface')} at {v(r.get('t_release'))} s"
                               for r in ev.get("released_while_planned", [])) or "none"])
    if not rows:
        return []
    return _table(["ankles", "balance", "simulated [s]", "joint RMS error [rad]", "waist max error [m]",
                   "max tilt [deg]", "events matched", "missing", "extra", "hops", "released while planned"],
                  rows) + [""]


def _contact_force_table(runs: dict) -> list[str]:
    """Vertical contact force errors, simulated - planned [N]: per surface and run, and their total."""
    frows = []
    for name, m in runs.items():
        for s, f in (m.get("contact_forces") or {}).items():
            frows.append([s, name, v(f.get("fz_rms_error_N")), v(f.get("fz_max_error_N")),
                          v(f.get("planned_fz_max_N")), v(f.get("simulated_fz_max_N"))])
        tot = m.get("total_vertical_force") or {}
        if tot:
            frows.append(["total", name, v(tot.get("fz_rms_error_N")), v(tot.get("fz_max_error_N")), "-", "-"])
    return _titled_table("Vertical contact force, simulated - planned:",
                         ["surface", "ankles", "RMS error [N]", "max error [N]", "planned peak [N]",
                          "simulated peak [N]"], frows)


def _knee_torque_table(runs: dict) -> list[str]:
    """Knee torque errors, simulated - planned [N.m], per knee and run."""
    krows = []
    for name, m in runs.items():
        for j, k in (m.get("knee_torque") or {}).items():
            krows.append([j, name, v(k.get("rms_error_Nm")), v(k.get("max_error_Nm")),
                          v(k.get("planned_max_abs_Nm")), v(k.get("simulated_max_abs_Nm"))])
    return _titled_table("Knee torques, simulated - planned:",
                         ["knee", "ankles", "RMS error [N.m]", "max error [N.m]", "planned max abs [N.m]",
                          "simulated max abs [N.m]"], krows)


def _contact_event_table(runs: dict) -> list[str]:
    """The contact events of every run: matched ones with their planned and simulated times and delay [s], then
    the missing (planned only) and the extra (simulated only) ones."""
    erows = []
    for name, m in runs.items():
        for e in (m.get("events") or {}).get("matched", []):
            erows.append([name, v(e.get("surface")), v(e.get("kind")), v(e.get("t_planned")),
                          v(e.get("t_simulated")), v(e.get("delay_s"))])
        for key in ("missing", "extra"):
            for e in (m.get("events") or {}).get(key, []):
                erows.append([name, v(e.get("surface")), f"{v(e.get('kind'))} ({key})",
                              v(e.get("t")) if key == "missing" else "-", v(e.get("t")) if key == "extra" else "-",
                              "-"])
    return _titled_table("Contact events:", ["ankles", "surface", "event", "planned t [s]", "simulated t [s]",
                                             "delay [s]"], erows)


def _plots_section(base: Path) -> list[str]:
    out = ["## Plots", ""]
    shown = [(rel, cap) for rel, cap in PLOTS if (base / rel).exists()]
    if not shown:
        out += ["none yet.", ""]
    for rel, cap in shown:
        out += [f"![{cap}]({rel})" if rel.endswith((".png", ".gif")) else f"[{cap}]({rel})", ""]
    rrd = base / "compare" / "plan_vs_sim.rrd"
    if rrd.exists():
        out += [f"3-D replay, planned vs simulated: [compare/plan_vs_sim.rrd](compare/plan_vs_sim.rrd) "
                f"(`rerun {rrd}`).", ""]
    return out


def _artifacts_section(base: Path) -> list[str]:
    out = ["## Artifacts", ""]
    for rel in ARTIFACTS:
        out.append(f"- [{rel}]({rel})" if (base / rel).exists() else f"- {rel}: not run")
    return out + [""]


def _verdicts(base: Path) -> list[str]:
    """One line per stage: the verdict a reader wants first."""
    out = ["## Verdict", ""] + _fidelity_verdict_lines(base)
    doc, why = _read(base / "optimize" / "summary.json")
    if doc is None:
        out.append(f"- plan: {why}")
    else:
        status = doc.get("status")
        state = {"Solve_Succeeded": "solver converged (first-order optimal to tolerance)",
                 "Solved_To_Acceptable_Level": "solver stopped at IPOPT's acceptable level (a feasible point whose "
                                               "objective stalled; not a first-order optimality proof)"}.get(
            status, "solver converged" if doc.get("success") else "solver did not converge")
        out.append(f"- plan: {state} ({v(status)}, {v(doc.get('iterations'))} iterations, "
                   f"{v(doc.get('wall_time_s'))} s)")
    doc, why = _read(base / "optimize-grid" / "summary.json")
    out.append(f"- grid baseline plan: {why}" if doc is None else
               f"- grid baseline plan: {v(doc.get('status'))}, {v(doc.get('iterations'))} iterations, "
               f"{v(doc.get('wall_time_s'))} s")
    for sub, title in (("audit", "audit of the SIP plan"),
                       ("audit-grid", "audit of the grid baseline (recorded, does not gate the run)")):
        doc, why = _read(base / sub / "audit.json")
        failing = ", ".join((doc or {}).get("failing_families") or [])
        out.append(f"- {title}: {why}" if doc is None else
                   f"- {title}: {'PASS' if doc.get('pass') else 'FAIL'}" + (f" ({failing})" if failing else ""))
    doc, why = _read(base / "simulate" / "simulate.json")
    if doc is None:
        out.append(f"- simulation: {why}")
    else:
        runs = doc.get("runs") or {}
        seated = {True: ", seated", False: ", not seated", None: ""}
        out.append("- simulation: " + ("; ".join(
            f"{name} ankles {'FELL at ' + v(m.get('fall_time_s')) + ' s' if m.get('fell') else 'stayed up'}"
            f"{seated.get(m.get('seated'), '')}" for name, m in runs.items()) or "no run"))
    return out + [""]


def build_report(runs_dir, scenario_name: str) -> str:
    """The Markdown of ``<runs_dir>/<scenario_name>/report.md`` (see the module docstring)."""
    base = Path(runs_dir) / scenario_name
    lines = [f"# {scenario_name}: run report", "",
             f"Built by `mcsip compare` from the artifacts in `{base}`; every number below is read from the "
             "linked JSON files.", ""]
    for section in (_verdicts, _fidelity_section, _optimize_section, _timing_section, _audit_section,
                    _comparison_section, _simulate_section, _plots_section, _artifacts_section):
        lines += section(base)
    return "\n".join(lines).rstrip() + "\n"


# ------------------------------------------------------------------------------ fidelity and timing (issue 17)
#: The fidelity criteria in report order, with the figure shown next to each (pipeline.sim.fidelity).
FIDELITY_CRITERIA = ("foot_force_rms", "no_unplanned_load", "contacts_carry_load", "no_foot_hop")

#: The seed paper's sitting motion (Lengagne et al. 2013, Sections 6.1 and 6.3): 13 phases; its final contact
#: stance begins at t = 12 s (Section 6.3, Fig. 7a). The text gives no other phase time nor the total duration.
PAPER_PHASES = 13
PAPER_FINAL_STANCE_S = 12.0

#: The scenario that reproduces the paper's sitting motion (its timing is compared with the paper's).
PAPER_SCENARIO = "sit_on_chair"


def _fidelity_runs(doc: dict) -> list[tuple[str, dict, bool]]:
    """(ankles, verdict, gated) of every run of ``simulate.json`` that has a fidelity verdict, gated run first."""
    fid = doc.get("fidelity") or {}
    out = []
    for name, m in (doc.get("runs") or {}).items():
        if isinstance(m.get("fidelity"), dict):
            out.append((name, m["fidelity"], name == fid.get("run") and bool(fid.get("gated"))))
    return sorted(out, key=lambda r: r[0] != fid.get("run"))


def _fidelity_verdict_lines(base: Path) -> list[str]:
    """The first line of the report: does the simulated robot execute the plan as planned?"""
    doc, why = _read(base / "simulate" / "simulate.json")
    if doc is None:
        return [f"- **execution fidelity**: {why}"]
    fid = doc.get("fidelity")
    if not isinstance(fid, dict):
        return ["- **execution fidelity**: not evaluated (simulate.json has no fidelity section: rerun "
                "`mcsip simulate`)"]
    if fid.get("run") is None:
        return [f"- **execution fidelity**: {v(fid.get('note'))}"]
    verdict = "PASS" if fid.get("pass") else "FAIL"
    failing = fid.get("failing") or []
    if not (fid.get("covered") or {}).get("pass", True):
        failing = ["run stopped before the plan's end"] + failing
    gate = "gates `mcsip simulate`" if fid.get("gated") else "gate off: reported only"
    line = (f"- **execution fidelity, {fid['run']} ankles ({v(fid.get('controller'))}): {verdict}** ({gate})"
            + (f"; failing: **{', '.join(failing)}**" if failing else "; the plan is executed as planned"))
    return [line]


def _criterion_figures(name: str, c: dict) -> str:
    """The measured figures of one criterion, as in the JSON."""
    if name == "foot_force_rms":
        return "; ".join(f"{f} {v(x.get('rms_error_N'))} N = {v(x.get('rms_error_weight_pct'))} % m g"
                         for f, x in (c.get("feet") or {}).items())
    if name == "no_unplanned_load":
        bodies = ", ".join(f"{b} {v(x.get('time_s'))} s, peak {v(x.get('peak_N'))} N from {v(x.get('t_first'))} s"
                           for b, x in (c.get("bodies") or {}).items()) or "none"
        peaks = ", ".join(f"{k} {v(x.get('simulated_peak_N'))} N (limit {v(x.get('limit_N'))} N) at "
                          f"{v(x.get('t_peak'))} s" for k, x in (c.get("peaks") or {}).items() if not x.get("pass"))
        return (f"unplanned load {v(c.get('unplanned_time_s'))} s in all ({bodies}); peaks over their bound: "
                f"{peaks or 'none'}")
    if name == "contacts_carry_load":
        return "; ".join(f"{k} {v(x.get('carried_fraction'))} of {v(x.get('planned_loaded_s'))} s"
                         + ("" if x.get("pass") else " **FAIL**") for k, x in (c.get("contacts") or {}).items())
    if name == "no_foot_hop":
        return "; ".join(f"{f} longest drop {v(x.get('longest_drop_s'))} s at {v(x.get('t_longest'))} s, "
                         f"{v(x.get('drops_over_limit'))} over the limit" for f, x in (c.get("feet") or {}).items())
    return "-"


def _fidelity_section(base: Path) -> list[str]:
    """Per replay, every criterion with its result, its limit and the measured figures."""
    doc, _ = _read(base / "simulate" / "simulate.json")
    runs = _fidelity_runs(doc) if doc else []
    if not runs:
        return []
    out = ["## Execution fidelity (is the plan executed as planned?)", ""]
    for name, fid, gated in runs:
        cov = fid.get("covered") or {}
        out += [f"### {name} ankles, {v(fid.get('controller'))}: **{'PASS' if fid.get('pass') else 'FAIL'}** "
                f"({'gated' if gated else 'reported, not gated'})", ""]
        if not cov.get("pass", True):
            out += [f"The run stopped at {v(cov.get('recorded_s'))} s of the plan's {v(cov.get('plan_s'))} s.", ""]
        rows = []
        for crit in FIDELITY_CRITERIA:
            c = (fid.get("criteria") or {}).get(crit)
            if c is None:
                continue
            rows.append([crit, "pass" if c.get("pass") else "**FAIL**", v(c.get("limit")),
                         _criterion_figures(crit, c)])
        out += _table(["criterion", "result", "passes when", "measured"], rows) + [""]
    return out


def _timing_section(base: Path) -> list[str]:
    """The motion's total and phase durations (``optimize/summary.json``, phase starts from ``audit/audit.json``);
    for the paper's scenario (:data:`PAPER_SCENARIO`) next to the paper's timing, with what is still different."""
    opt, _ = _read(base / "optimize" / "summary.json")
    audit, _ = _read(base / "audit" / "audit.json")
    durations = (opt or {}).get("durations_s")
    if not durations:
        return []
    starts = (audit or {}).get("phase_start")
    if not starts or len(starts) != len(durations) + 1:
        starts = None
    lo, contacts = _phase_bound_and_contacts(base.name, len(durations))
    paper = base.name == PAPER_SCENARIO and len(durations) == PAPER_PHASES
    at_lo = [lo is not None and abs(float(d) - lo) <= 1e-3 * lo for d in durations]
    total = sum(float(d) for d in durations)
    final = total - float(durations[-1])
    out = ["## Timing", "",
           f"Motion: {v(starts[-1]) if starts else f'{total:.3f}'} s in {len(durations)} phases"
           + (f", {sum(at_lo)} of them at the lower duration bound ({lo:g} s)" if any(at_lo) else "") + "."]
    if paper:
        out[-1] += (f" The paper's sitting motion ({PAPER_PHASES} phases) reaches its final contact stance at "
                    f"t = {PAPER_FINAL_STANCE_S:g} s (Section 6.3, Fig. 7a); this one at {final:.3f} s. The paper's "
                    "text gives no other phase time and no total duration.")
    out.append("")
    header = ["phase", "contacts", "start [s]", "duration [s]"] + (["paper"] if paper else [])
    rows = []
    for k, d in enumerate(durations):
        row = [str(k), contacts[k], v(starts[k]) if starts else "-", v(d) + (" (lower bound)" if at_lo[k] else "")]
        if paper:
            row.append(f"begins at ≈ {PAPER_FINAL_STANCE_S:g} s" if k == len(durations) - 1 else "-")
        rows.append(row)
    out += _table(header, rows) + [""]
    if not paper:
        return out
    return out + ["What is still different from the paper:", ""] + _paper_differences(base, audit, final) + [""]


def _phase_bound_and_contacts(scenario_name: str, num_phases: int) -> tuple[float | None, list[str]]:
    """The scenario's lower phase duration bound [s] and each phase's contacts (space-separated names), if its file
    loads and has ``num_phases`` phases; else (None, "-" per phase)."""
    lo, contacts = None, ["-"] * num_phases
    try:
        from pipeline.scenario.schema import load_scenario

        sc = load_scenario(scenario_name)
        if sc.num_phases == num_phases:
            lo, contacts = sc.duration_bounds[0], [" ".join(p.contacts) for p in sc.phases]
    except Exception:                    # a report without its scenario file: no bound, no contact names
        pass
    return lo, contacts


def _paper_differences(base: Path, audit: dict | None, final: float) -> list[str]:
    """What still differs from the paper's sitting motion, one bullet each: its speed (the final stance begins at
    ``final`` [s]), its impacts and load transfer (the audit's contact_velocity and force_jump families), its
    execution (the gated replay's fidelity verdict, ``simulate/simulate.json``)."""
    diffs = [f"- **Speed.** The final stance begins at {final:.3f} s instead of ≈ {PAPER_FINAL_STANCE_S:g} s "
             f"({PAPER_FINAL_STANCE_S / final:.1f} x faster than the paper). The cost's duration term pushes every "
             "phase as short as the constraints allow; the paper's authors say their first solutions were \"too fast "
             "or result in high impacts\" and were not executed until they added artificial constraints or retuned "
             "the weights (Section 6.3). This plan has no such additions."]
    impacts = _impact_difference(audit)
    if impacts:
        diffs.append(impacts)
    sim, _ = _read(base / "simulate" / "simulate.json")
    fid = (sim or {}).get("fidelity") or {}
    if fid.get("run"):
        diffs.append(f"- **Execution.** The {fid['run']}-ankle replay ({v(fid.get('controller'))}) "
                     + ("executes the plan as planned on every fidelity criterion." if fid.get("pass") else
                        f"does not execute the plan as planned: {', '.join(fid.get('failing') or ['run stopped'])}.")
                     + " The paper's HRP-2 executed its plan with joint PD only, with small foot hops at touchdown "
                       "and the left hand leaving the table at the end (Section 6.3); here the robot is MuJoCo's "
                       "rigid-body model with the ankle bushes of FACTS.md, not the real robot.")
    return diffs


def _impact_difference(audit: dict | None) -> str | None:
    """The bullet on impacts and load transfer: the verdict of the audit's contact_velocity and force_jump
    families, the worst contact surface speed [m/s] and the largest planned force jump at a phase boundary [N and
    fraction of m g]; None if ``audit/audit.json`` lacks either family."""
    fams = (audit or {}).get("families") or {}
    cv, fj = fams.get("contact_velocity"), fams.get("force_jump")
    if not (cv and fj):
        return None
    worst_cv = max(((k, x["linear"]) for k, x in ((cv.get("details") or {}).get("contacts") or {}).items()
                    if x.get("linear")), key=lambda kx: kx[1]["worst_m_s"], default=None)
    worst_fj = max((((fj.get("details") or {}).get("contacts") or {}).items()),
                   key=lambda kx: kx[1]["jump_N"], default=None)
    bits = []
    if worst_cv:
        bits.append(f"worst contact surface speed {v(worst_cv[1]['worst_m_s'])} m/s ({worst_cv[0]}, "
                    f"t = {v(worst_cv[1]['t'])} s)")
    if worst_fj:
        bits.append(f"largest planned force jump at a boundary {v(worst_fj[1]['jump_N'])} N = "
                    f"{v(worst_fj[1]['jump_fraction_of_weight'])} m g ({worst_fj[0]}, {worst_fj[1]['kind']} at "
                    f"t = {v(worst_fj[1]['t'])} s)")
    state = "they pass" if cv.get("pass") and fj.get("pass") else "they fail"
    gate = "" if cv.get("gating", True) and fj.get("gating", True) else ", reported without gating"
    return (f"- **Impacts and load transfer.** The audit's contact_velocity and force_jump families: {state}"
            f"{gate} ({'; '.join(bits)}). Until the SIP bounds a contact's velocity and keeps the planned "
            "forces continuous across phase boundaries, touchdowns are impacts and loads are switched "
            "instantly, which the rigid-contact plan does not model.")
