"""Contact plans in the momentumopt YAML format (machines-in-motion/kino_dynamic_opt), as native phases.

A momentumopt file lists, under ``contact_plan:``, one ``effcnt_<name>`` entry per end effector, each a list of
rows ``[t_ini, t_end, px, py, pz, qw, qx, qy, qz, type, terrain_id]``: a contact of that effector from t_ini to
t_end [s] at position p [m] and orientation q (unit quaternion, w first), ``type`` 1 (flat contact) or 2
(full contact), ``terrain_id`` ignored. A scenario uses it with

    contact_plan:
      file: contact_plans/hrp2_walk_four_steps.yaml   # relative to the scenario file (a non-empty path)
      format: momentumopt
      effectors: {effcnt_rf: r_sole, effcnt_lf: l_sole}   # momentumopt effector -> robot contact surface
      env: floor                                          # environment body the contacts touch
      friction: 0.7                                       # optional (default: the body's)

instead of ``contacts`` and ``phases``. Each row becomes one contact named after its effector and rank
(``rf0``, ``rf1``, ...; fully defined: the row's pose is the target of the surface frame); every time at which
some contact starts or ends is a phase boundary, and each phase holds the rows covering it, with the
plan's timing as given durations. Momentumopt's other sections (``eef_pose``, ``effvia_*``, planner
settings) are not used. The plan file is read by :func:`pipeline.scenario.yaml_io.read_yaml`, within the limits of a
scenario file (1 MiB, UTF-8 text, no aliases, bounded nesting); its errors name it, with line and column.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.errors import ScenarioError
from pipeline.scenario.yaml_io import display_path, read_yaml, short_repr

KEYS = ("file", "format", "effectors", "env", "friction")
FORMATS = ("momentumopt",)
CONTACT_TYPES = {1: "flat", 2: "full"}
QUAT_TOL = 1e-6
TIME_TOL = 1e-9


def _got(value) -> str:
    """A bad value as a message shows it: ``null`` for None (YAML's word), else its repr cut to 40 characters."""
    return "null" if value is None else short_repr(value, 40)


def _rpy_from_quaternion(w: float, x: float, y: float, z: float) -> list[float]:
    """Roll, pitch, yaw [rad] of a unit quaternion (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return [float(roll), float(pitch), float(yaw)]


def read_contact_plan(path: Path) -> dict[str, list[list[float]]]:
    """The ``contact_plan`` rows of a momentumopt file: effector -> rows (11 numbers each).

    The file is read by :func:`pipeline.scenario.yaml_io.read_yaml`, with the limits of a scenario file.
    """
    where = display_path(path)
    data = read_yaml(path, what="momentumopt contact plan", where=where)
    plan = data.get("contact_plan") if isinstance(data, dict) else None
    if not isinstance(plan, dict):
        raise ScenarioError(f"{where}: no 'contact_plan' mapping (momentumopt format: contact_plan: effcnt_<name>: "
                            f"[[t_ini, t_end, px, py, pz, qw, qx, qy, qz, type, terrain_id], ...])")
    lines = getattr(plan, "key_lines", {})
    out = {}
    for eff, rows in plan.items():
        if not isinstance(eff, str) or not eff.startswith("effcnt_"):
            continue                      # effvia_* (via points) and others are not contacts
        at = f"{where}:{lines[eff]}" if eff in lines else where
        if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
            raise ScenarioError(f"{at}: contact_plan.{short_repr(eff, 40)[1:-1]}: expected a list of rows "
                                f"[t_ini, t_end, px, py, pz, qw, qx, qy, qz, type, terrain_id], got {short_repr(rows)}")
        row_lines = getattr(rows, "item_lines", [])
        for i, r in enumerate(rows):
            if len(r) != 11 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in r):
                at_row = f"{where}:{row_lines[i]}" if i < len(row_lines) else at
                raise ScenarioError(f"{at_row}: contact_plan.{short_repr(eff, 40)[1:-1]}[{i}]: expected 11 numbers "
                                    f"[t_ini, t_end, px, py, pz, qw, qx, qy, qz, type, terrain_id], "
                                    f"got {short_repr(r)}")
        out[eff] = [[float(v) for v in r] for r in rows]
    if not out:
        raise ScenarioError(f"{where}: contact_plan has no effcnt_<name> entry")
    return out


def phases_from_contact_plan(rows: dict[str, list[list[float]]], effectors: dict[str, str], env: str,
                             friction: float | None, where: str) -> tuple[dict, list]:
    """Native ``contacts`` (name -> definition) and ``phases`` (list) of a momentumopt contact plan."""
    for eff in rows:
        if eff not in effectors:
            raise ScenarioError(f"{where}: effector {short_repr(eff, 40)} of the contact plan has no robot surface in "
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
    times = np.unique(np.round([t for s in spans.values() for t in s], 9))   # the phase boundaries [s]
    # Contact n holds over phases first..last-1, the boundaries of its rounded t_ini and t_end (linear in the
    # number of rows, where testing every contact against every phase was quadratic).
    active: list[list[str]] = [[] for _ in range(len(times) - 1)]
    for n, (t0, t1) in spans.items():
        first, last = np.searchsorted(times, np.round([t0, t1], 9))
        for k in range(first, last):
            active[k].append(n)
    phases = []
    for k, (a, b) in enumerate(zip(times[:-1], times[1:])):
        if not active[k]:
            raise ScenarioError(f"{where}: no contact between {a:g} s and {b:g} s: flight phases are not supported")
        phases.append({"contacts": active[k], "duration": float(np.round(b - a, 9))})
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
    lines = getattr(spec, "key_lines", {})

    def fail(key: str, message: str):
        at = f"{where}:{lines[key]}" if key in lines else where
        raise ScenarioError(f"{at}: contact_plan.{key}: {message}")

    unknown = [k for k in spec if k not in KEYS]
    if unknown:
        fail(short_repr(unknown[0], 40).strip("'"), f"unknown key; valid: {', '.join(KEYS)}")
    for k in ("file", "effectors", "env"):
        if k not in spec:
            raise ScenarioError(f"{where}: contact_plan.{k}: missing; contact_plan needs file, effectors and env")
    fmt = spec.get("format", "momentumopt")
    if fmt not in FORMATS:
        fail("format", f"unknown format {short_repr(fmt, 40)}; valid: {', '.join(FORMATS)}")
    file = spec["file"]
    if not isinstance(file, str) or not file.strip() or "\0" in file:
        fail("file", f"expected the path of the momentumopt file (relative to the scenario file); "
                     f"got {_got(file)}")
    effectors = spec["effectors"]
    if not isinstance(effectors, dict) or not effectors:
        fail("effectors", f"expected a mapping effcnt_<name> -> robot surface; got {_got(effectors)}")
    for eff, surface in effectors.items():
        if not isinstance(eff, str) or not isinstance(surface, str):
            fail("effectors", f"expected names effcnt_<name> -> robot surface; got {short_repr(eff, 30)}: "
                              f"{_got(surface)}")
    env = spec["env"]
    if not isinstance(env, str):
        fail("env", f"expected the name of an environment body; got {_got(env)}")
    plan_path = (Path(scenario_path).parent / file).resolve()
    if not plan_path.is_file():
        problem = ("is a directory" if plan_path.is_dir() else
                   "not a regular file" if plan_path.exists() else "not found")
        fail("file", f"cannot read the momentumopt contact plan {display_path(plan_path)}: {problem} "
                     f"(the path is relative to the scenario file)")
    rows = read_contact_plan(plan_path)
    contacts, phases = phases_from_contact_plan(rows, dict(effectors), env, spec.get("friction"),
                                                f"{where} (plan {plan_path.name})")
    out = {k: v for k, v in data.items() if k != "contact_plan"}
    out["contacts"] = contacts
    out["phases"] = phases
    return out
