"""Robot facts come from the robot: no name of ``robots/<name>/params.yaml`` in the generic code.

Every joint, link, collision body, contact surface and frame name of each robot parameter file (the left limbs
mirrored) must not appear as a string constant in the code of ``pipeline/`` (benchmarks included) or ``stages/``;
docstrings may name them as examples, and so may comments (which the parser drops). Generic code reaches these
names through :func:`robots.robot_info` / :class:`robots.params.RobotSpec` (``knee_joints``, ``feet``,
``seat_surfaces``, ``root_link``, ``bushes``) instead. Nor may a string constant hold an upper-case part of
such a name (``RLEG``, ``_SOLE``, ``JOINT``...) from which code could build one.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from robots import robot_info, robot_names, robot_spec

ROOT = Path(__file__).resolve().parents[1]
GENERIC = ("pipeline", "stages")


def robot_names_of(name: str) -> set[str]:
    """Every name the parameter file of robot ``name`` defines (mirrored limbs included)."""
    spec, info = robot_spec(name), robot_info(name)
    names = set(spec.joint_names) | set(spec.link_names) | {b.child for b in spec.bushes}
    names |= {c.body for c in spec.capsules} | {c.link for c in spec.capsules}
    names |= set(info.surfaces) | set(info.frames) | {s.link for s in spec.surfaces} | {f.name for f in spec.frames}
    return names


def name_parts(names: set[str]) -> set[str]:
    """The upper-case parts of the names, digits dropped: "RLEG_JOINT3" -> {"RLEG", "JOINT"}."""
    return {re.sub(r"\d+$", "", t) for n in names for t in n.split("_") if t.isupper() and len(t) > 1}


def _docstrings(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) \
                    and isinstance(first.value.value, str):
                out.add(id(first.value))
    return out


def string_constants(source: str) -> list[tuple[int, str]]:
    """(line, value) of every string constant of ``source`` that is not a docstring (f-string parts included)."""
    tree = ast.parse(source)
    docs = _docstrings(tree)
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs]


def robot_literals(source: str, names: set[str]) -> list[tuple[int, str]]:
    """The string constants of ``source`` that are a robot name or hold an upper-case part of one."""
    parts = re.compile(r"(?<![A-Za-z])(" + "|".join(sorted(name_parts(names))) + r")(?![a-z])")
    return [(line, v) for line, v in string_constants(source) if v in names or parts.search(v)]


def _generic_files() -> list[Path]:
    return sorted(p for d in GENERIC for p in (ROOT / d).rglob("*.py"))


@pytest.mark.parametrize("robot", robot_names())
def test_no_robot_name_in_the_generic_code(robot):
    names = robot_names_of(robot)
    found = [f"{p.relative_to(ROOT)}:{line}: {v!r}" for p in _generic_files()
             for line, v in robot_literals(p.read_text(), names)]
    assert not found, f"names of robots/{robot}/params.yaml in generic code (use robots.robot_info):\n" + \
        "\n".join(found)


def test_the_scan_catches_a_planted_name_and_spares_docstrings_and_comments():
    """A planted knee name, a sole plate built from parts, a surface name: caught; the same names in a
    docstring or a comment, and ordinary words ("seated", "waist max error"): not."""
    names = robot_names_of("hrp2")
    assert {"RLEG_JOINT3", "LLEG_SOLE", "BODY", "l_sole", "r_wrist", "seat", "waist", "r_foot", "gaze"} <= names
    planted = '''
def f(side):
    """Example: the knee RLEG_JOINT3 and the surface r_sole."""
    # the seat under the BODY
    knees = ("RLEG_JOINT3", "LLEG_JOINT3")
    plate = f"{'RLEG' if side == 'r' else 'LLEG'}_SOLE"
    return knees, plate, {"l_sole": 1}, "seated", "waist max error [m]"
'''
    hits = sorted(v for _, v in robot_literals(planted, names))
    assert hits == ["LLEG", "LLEG_JOINT3", "RLEG", "RLEG_JOINT3", "_SOLE", "l_sole"]
    assert robot_literals('"""Docstring: r_sole, BODY."""\nX = 1  # BODY\n', names) == []


def test_roles_name_real_parts_of_the_robot():
    """The knees, feet and seats the generic code uses exist in the model, right then left."""
    for robot in robot_names():
        spec, info = robot_spec(robot), robot_info(robot)
        assert [f.side for f in info.feet] == ["r", "l"]
        assert info.knee_joints == spec.knee_joints and set(info.knee_joints) <= set(spec.joint_names)
        assert {f.sole for f in info.feet} | set(info.seat_surfaces) <= set(info.surfaces)
        assert {f.ankle for f in info.feet} <= set(info.frames)
        assert info.root_link == spec.root_link == spec.link_names[0]
        assert set(spec.leg_joints) >= set(info.knee_joints)
        for f in info.feet:               # each knee and ankle sits on its own sole's leg
            chain = [j.name for j in spec.joints_to(info.surfaces[f.sole].link)]
            assert f.knee in chain and spec.foot(f.side) == spec.foot(f.sole) == f
