"""Contact plans in the momentumopt YAML format (machines-in-motion/kino_dynamic_opt), as native phases.

A momentumopt file lists, under ``contact_plan:``, one ``effcnt_<name>`` entry per end effector, each a list of
rows ``[t_ini, t_end, px, py, pz, qw, qx, qy, qz, type, terrain_id]``: a contact of that effector from t_ini to
t_end [s] at position p [m] and orientation q (unit quaternion, w first), ``type`` 1 (flat contact) or 2
(full contact), ``terrain_id`` ignored. A scenario uses it with

    contact_plan:
      file: contact_plans/hrp2_walk_four_steps.yaml   # relative to the scenario file
      format: momentumopt
      effectors: {effcnt_rf: r_sole, effcnt_lf: l_sole}   # momentumopt effector -> robot contact surface
      env: floor                                          # environment body the contacts touch
      friction: 0.7                                       # optional (default: the body's)

instead of ``contacts`` and ``phases``. Each row becomes one contact named after its effector and rank
(``rf0``, ``rf1``, ...; fully defined: the row's pose is the target of the surface frame); every time at which
some contact starts or ends is a phase boundary, and each phase holds the rows covering it, with the
plan's timing as given durations. Momentumopt's other sections (``eef_pose``, ``effvia_*``, planner
settings) are not used.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from pipeline.errors import ScenarioError

KEYS = ("file", "format", "effectors", "env", "friction")
FORMATS = ("momentumopt",)
CONTACT_TYPES = {1: "flat", 2: "full"}
QUAT_TOL = 1e-6
TIME_TOL = 1e-9


def _rpy_from_quaternion(w: float, x: float, y: float, z: float) -> list[float]:
    """Roll, pitch, yaw [rad] of a unit quaternion (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return [float(roll), float(pitch), float(yaw)]


def read_contact_plan(path: Path) -> dict[str, list[list[float]]]:
    """The ``contact_plan`` rows of a momentumopt file: effector -> rows (11 numbers each)."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the momentumopt contact plan: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: YAML syntax error in the momentumopt contact plan: {exc}".replace("\n", " "))
    plan = data.get("contact_plan") if isinstance(data, dict) else None
    if not isinstance(plan, dict):
        raise ScenarioError(f"{path}: no 'contact_plan' mapping (momentumopt format: contact_plan: effcnt_<name>: "
                            f"[[t_ini, t_end, px, py, pz, qw, qx, qy, qz, type, terrain_id], ...])")
    out = {}
    for eff, rows in plan.items():
        if not str(eff).startswith("effcnt_"):
            continue                      # effvia_* (via points) and others are not contacts
        if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
            raise ScenarioError(f"{path}: contact_plan.{eff}: expected a list of rows, got {rows!r}")
        for i, r in enumerate(rows):
            if len(r) != 11 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in r):
                raise ScenarioError(f"{path}: contact_plan.{eff}[{i}]: expected 11 numbers [t_ini, t_end, px, py, pz, "
                                    f"qw, qx, qy, qz, type, terrain_id], got {r!r}")
        out[str(eff)] = [[float(v) for v in r] for r in rows]
    if not out:
        raise ScenarioError(f"{path}: contact_plan has no effcnt_<name> entry")
    return out


def phases_from_contact_plan(rows: dict[str, list[list[float]]], effectors: dict[str, str], env: str,
                             friction: float | None, where: str) -> tuple[dict, list]:
    """Native ``contacts`` (name -> definition) and ``phases`` (list) of a momentumopt contact plan."""
    for eff in rows:
        if eff not in effectors:
            raise ScenarioError(f"{where}: effector {eff!r} of the contact plan has no robot surface in "
                                f"contact_plan.effectors; mapped: {', '.join(sorted(effectors)) or 'none'}")
    contacts: dict[str, dict] = {}
    spans: dict[str, tuple[float, float]] = {}
    for eff, eff_rows in rows.items():
        short = eff.removeprefix("effcnt_")
        for i, r in enumerate(eff_rows):
            t0, t1, px, py, pz, qw, qx, qy, qz, ctype, _terrain = r
            at = f"{where}: contact_plan.{eff}[{i}]"
            if not t1 > t0:
                raise ScenarioError(f"{at}: t_end {t1:g} s must be after t_ini {t0:g} s")
            if i > 0:
                prev = eff_rows[i - 1]
                if t0 < prev[0] - TIME_TOL:
                    raise ScenarioError(f"{at}: rows out of order: t_ini {t0:g} s comes before the previous row's "
                                        f"{prev[0]:g} s; sort each effector's rows by time")
                if t0 < prev[1] - TIME_TOL:
                    raise ScenarioError(f"{at}: overlaps the previous contact of {eff} ({prev[0]:g}-{prev[1]:g} s): "
                                        f"one effector holds one contact at a time")
            norm = float(np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz))
            if abs(norm - 1.0) > QUAT_TOL:
                raise ScenarioError(f"{at}: quaternion (qw, qx, qy, qz) = ({qw:g}, {qx:g}, {qy:g}, {qz:g}) is not "
                                    f"normalized (norm {norm:.6g})")
            if int(ctype) not in CONTACT_TYPES or ctype != int(ctype):
                raise ScenarioError(f"{at}: contact type {ctype:g} is not supported; valid: "
                                    + ", ".join(f"{k} ({v})" for k, v in CONTACT_TYPES.items()))
            name = f"{short}{i}"
            c = {"surface": effectors[eff], "env": env,
                 "target": {"xyz": [px, py, pz], "rpy": _rpy_from_quaternion(qw, qx, qy, qz)}}
            if friction is not None:
                c["friction"] = friction
            contacts[name] = c
            spans[name] = (t0, t1)
    times = np.unique(np.round([t for s in spans.values() for t in s], 9))
    phases = []
    for a, b in zip(times[:-1], times[1:]):
        active = [n for n, (t0, t1) in spans.items() if t0 <= a + TIME_TOL and t1 >= b - TIME_TOL]
        if not active:
            raise ScenarioError(f"{where}: no contact between {a:g} s and {b:g} s: flight phases are not supported")
        phases.append({"contacts": active, "duration": float(b - a)})
    return contacts, phases


def expand_contact_plan(data: dict, scenario_path: Path, where: str) -> dict:
    """A scenario document with its ``contact_plan`` entry replaced by native ``contacts`` and ``phases``."""
    spec = data["contact_plan"]
    if not isinstance(spec, dict):
        raise ScenarioError(f"{where}: contact_plan: expected a mapping with keys {', '.join(KEYS)}")
    for key in ("contacts", "phases"):
        if key in data:
            raise ScenarioError(f"{where}: '{key}' and 'contact_plan' are exclusive: the contact plan defines the "
                                f"contacts and phases")
    unknown = [k for k in spec if k not in KEYS]
    if unknown:
        raise ScenarioError(f"{where}: contact_plan.{unknown[0]}: unknown key; valid: {', '.join(KEYS)}")
    for k in ("file", "effectors", "env"):
        if k not in spec:
            raise ScenarioError(f"{where}: contact_plan.{k}: missing; contact_plan needs file, effectors and env")
    fmt = spec.get("format", "momentumopt")
    if fmt not in FORMATS:
        raise ScenarioError(f"{where}: contact_plan.format: unknown format {fmt!r}; valid: {', '.join(FORMATS)}")
    effectors = spec["effectors"]
    if not isinstance(effectors, dict) or not effectors:
        raise ScenarioError(f"{where}: contact_plan.effectors: expected a mapping effcnt_<name> -> robot surface")
    plan_path = (Path(scenario_path).parent / str(spec["file"])).resolve()
    rows = read_contact_plan(plan_path)
    contacts, phases = phases_from_contact_plan(rows, {str(k): str(v) for k, v in effectors.items()}, str(spec["env"]),
                                                spec.get("friction"), f"{where} (plan {plan_path.name})")
    out = {k: v for k, v in data.items() if k != "contact_plan"}
    out["contacts"] = contacts
    out["phases"] = phases
    return out
