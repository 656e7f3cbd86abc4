"""The packages' layering: ``robots`` below ``pipeline``'s library below ``stages`` below the entry points, and
no import cycle between the subpackages of ``pipeline``.

Every import statement of every module is read with :mod:`ast`, those inside functions included (a
function-level import is still a dependency, only a later one); imports under ``if TYPE_CHECKING:`` are left
out (annotations only, never executed). A module belongs to a *node*: ``robots`` and ``stages`` are one node
each; a module of ``pipeline`` belongs to its subpackage (``pipeline.sip`` for ``pipeline/sip/problem.py``) or,
at the top of ``pipeline/``, is a node of its own (``pipeline.cli``, ``pipeline.errors``; ``pipeline`` for
``pipeline/__init__.py``). An import from one node into another is an edge; the edges must form no cycle, so
that the subpackages can be read (and tested) in the order of the data flow.

Layers, checked explicitly: ``robots`` imports nothing of ``pipeline``; the library (every module of
``pipeline`` but the entry points) never imports ``stages``; the entry points (:data:`ENTRY_POINTS`: the CLI
and the stage runner, which dispatch to the stages by name) are imported by no stage. The layout's conventions
too: the top of ``pipeline/`` holds only :data:`TOP_MODULES`, every other module is in a subpackage, and a
subpackage's ``__init__.py`` holds only its docstring (no re-exports: every name is imported from its module's
full path).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The modules at the top of ``pipeline/``: the CLI, the stage runner, artifacts, errors, process settings.
TOP_MODULES = {"__init__", "artifacts", "cli", "errors", "perf", "runner"}

#: The modules of ``pipeline`` above the stages: the commands, which load the stage modules to run them.
ENTRY_POINTS = ("pipeline.cli", "pipeline.runner")

#: The packages whose imports make the graph.
PACKAGES = ("pipeline", "robots", "stages")


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _import_nodes(node: ast.AST):
    """Every Import / ImportFrom below ``node``, at any depth, except under ``if TYPE_CHECKING:``."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, (ast.Import, ast.ImportFrom)):
            yield child
        elif isinstance(child, ast.If) and _is_type_checking(child.test):
            for other in child.orelse:
                yield from _import_nodes(ast.Module(body=[other], type_ignores=[]))
        else:
            yield from _import_nodes(child)


def imports_of(path: Path, module: str) -> list[tuple[str, int]]:
    """(imported module, line) of every import in the file ``path`` of module ``module``, at any depth.

    ``from a.b import c`` gives ``a.b.c`` (``c`` may be a module or a name of ``a.b``: :func:`node_of` maps
    both to the same node); relative imports are resolved against ``module``'s package."""
    out = []
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in _import_nodes(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parent = ".".join(parts[:len(parts) - node.level + 1])
                base = f"{parent}.{base}" if base else parent
            out += [(f"{base}.{a.name}", node.lineno) for a in node.names]
    return out


def modules_of(root: Path, package: str) -> list[tuple[Path, str]]:
    """(path, dotted name) of every module of the package directory ``root / package``."""
    out = []
    for path in sorted((root / package).rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        out.append((path, ".".join(parts[:-1] if parts[-1] == "__init__" else parts)))
    return out


def node_of(root: Path, module: str) -> str | None:
    """The node of the graph that module ``module`` (or a name in it) belongs to, None outside the packages."""
    parts = module.split(".")
    if parts[0] in ("robots", "stages"):
        return parts[0]
    if parts[0] != "pipeline":
        return None
    if len(parts) == 1:
        return "pipeline"
    if (root / "pipeline" / parts[1]).is_dir():
        return f"pipeline.{parts[1]}"
    if (root / "pipeline" / f"{parts[1]}.py").is_file():
        return f"pipeline.{parts[1]}"
    return "pipeline"                     # a name of pipeline/__init__.py (GRAVITY, REPO_ROOT)


def forbidden_imports(root: Path, package: str, banned: str, *, exempt=()) -> list[str]:
    """"file:line imports name" for every import of ``banned`` (or a submodule of it) in the modules of
    ``package`` but those in ``exempt``."""
    return [f"{path.relative_to(root)}:{line} imports {name}"
            for path, module in modules_of(root, package) if module not in exempt
            for name, line in imports_of(path, module)
            if name == banned or name.startswith(banned + ".")]


def import_graph(root: Path) -> dict[tuple[str, str], list[str]]:
    """Edges (importing node, imported node) between the nodes of :data:`PACKAGES`, each with its witnesses
    ("file:line imports name")."""
    edges: dict[tuple[str, str], list[str]] = {}
    for path, module in (m for package in PACKAGES if (root / package).is_dir() for m in modules_of(root, package)):
        src = node_of(root, module)
        for name, line in imports_of(path, module):
            dst = node_of(root, name)
            if dst is not None and dst != src:
                edges.setdefault((src, dst), []).append(f"{path.relative_to(root)}:{line} imports {name}")
    return edges


def find_cycle(edges) -> list[str] | None:
    """A cycle of the directed graph ``edges`` as its node list (first node repeated at the end), or None."""
    succ: dict[str, list[str]] = {}
    for a, b in sorted(edges):
        succ.setdefault(a, []).append(b)
    state: dict[str, int] = {}           # 1: on the current path, 2: done
    path: list[str] = []

    def visit(u: str) -> list[str] | None:
        state[u] = 1
        path.append(u)
        for v in succ.get(u, []):
            if state.get(v) == 1:
                return path[path.index(v):] + [v]
            if v not in state and (found := visit(v)):
                return found
        state[u] = 2
        path.pop()
        return None

    for u in sorted(succ):
        if u not in state and (found := visit(u)):
            return found
    return None


def cycle_report(root: Path) -> str:
    """"" if the import graph has no cycle, else the cycle and, per edge, the imports that make it."""
    edges = import_graph(root)
    cycle = find_cycle(edges)
    if cycle is None:
        return ""
    lines = [" -> ".join(cycle)]
    for a, b in zip(cycle, cycle[1:]):
        lines += [f"  {a} -> {b}: " + "; ".join(edges[a, b][:3])]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------------------------
# The repository


def test_robots_does_not_import_pipeline():
    found = forbidden_imports(ROOT, "robots", "pipeline")
    assert not found, "robots imports pipeline (robots is below it):\n" + "\n".join(found)


def test_the_library_never_imports_stages():
    """Only the entry points load stages; no module of pipeline's library does."""
    found = forbidden_imports(ROOT, "pipeline", "stages", exempt=ENTRY_POINTS)
    assert not found, "pipeline's library imports stages (the stages call the library):\n" + "\n".join(found)


@pytest.mark.parametrize("entry", ENTRY_POINTS)
def test_no_stage_imports_the_entry_points(entry):
    found = forbidden_imports(ROOT, "stages", entry)
    assert not found, f"a stage imports {entry}, which runs the stages:\n" + "\n".join(found)


def test_no_import_cycle_between_the_packages_and_the_subpackages_of_pipeline():
    report = cycle_report(ROOT)
    assert not report, "import cycle:\n" + report


def test_the_top_of_pipeline_holds_only_the_orchestration_modules():
    extra = sorted(p.stem for p in (ROOT / "pipeline").glob("*.py") if p.stem not in TOP_MODULES)
    assert not extra, f"modules at the top of pipeline/ (move them into a subpackage): {extra}"


def test_subpackage_inits_hold_only_their_docstring():
    """No re-exports: every name is imported from its module's full path."""
    bad = []
    for init in sorted((ROOT / "pipeline").glob("*/__init__.py")):
        body = ast.parse(init.read_text()).body
        if not body or not (isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)) \
                or len(body) > 1:
            bad.append(str(init.relative_to(ROOT)))
    assert not bad, f"subpackage __init__.py with code or without a docstring: {bad}"


# ----------------------------------------------------------------------------------------------------------------
# The checks on planted trees


def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return root


LAYERED = {
    "robots/__init__.py": "GRAVITY = 9.81\n",
    "pipeline/__init__.py": "from robots import GRAVITY\n",
    "pipeline/errors.py": "",
    "pipeline/cli.py": "def main():\n    import stages.s\n    from pipeline.b.y import g\n",
    "pipeline/a/__init__.py": '"""a."""\n',
    "pipeline/a/x.py": "from typing import TYPE_CHECKING\nfrom pipeline import GRAVITY\nfrom pipeline.errors import E\n"
                       "if TYPE_CHECKING:\n    from pipeline.b.y import Y\n",
    "pipeline/b/__init__.py": '"""b."""\n',
    "pipeline/b/y.py": "from pipeline.a.x import f\nfrom . import z\n",
    "pipeline/b/z.py": "",
    "stages/__init__.py": "",
    "stages/s.py": "from pipeline.b.y import g\n",
}


def test_a_layered_tree_passes(tmp_path):
    """The checks pass on a tree that keeps the layers (a type-only import back from a to b is no edge)."""
    root = _tree(tmp_path, LAYERED)
    assert not forbidden_imports(root, "pipeline", "stages", exempt=ENTRY_POINTS)
    assert not forbidden_imports(root, "robots", "pipeline")
    assert not forbidden_imports(root, "stages", "pipeline.cli")
    assert cycle_report(root) == ""
    assert set(import_graph(root)) == {("pipeline", "robots"), ("pipeline.cli", "stages"),
                                       ("pipeline.cli", "pipeline.b"), ("stages", "pipeline.b"),
                                       ("pipeline.b", "pipeline.a"), ("pipeline.a", "pipeline"),
                                       ("pipeline.a", "pipeline.errors")}


@pytest.mark.parametrize("rel, text, cycle", [
    ("pipeline/a/x.py", "def f():\n    from pipeline.b.y import g\n", "pipeline.a -> pipeline.b -> pipeline.a"),
    ("pipeline/a/x.py", "from ..b import y\n", "pipeline.a -> pipeline.b -> pipeline.a"),
    ("pipeline/errors.py", "import pipeline.b.y\n", "pipeline.a -> pipeline.errors -> pipeline.b -> pipeline.a"),
    ("pipeline/a/x.py", "def f():\n    import stages.s\n", "pipeline.a -> stages -> pipeline.b -> pipeline.a"),
    ("robots/__init__.py", "def g():\n    from pipeline import GRAVITY\n", "pipeline -> robots -> pipeline"),
])
def test_a_planted_cycle_is_reported_with_its_imports(tmp_path, rel, text, cycle):
    """A function-level import, a relative import, a cycle through a top-level module, through the stages,
    through robots: each is found, with the import that closes it."""
    root = _tree(tmp_path, {**LAYERED, rel: LAYERED[rel] + text})
    report = cycle_report(root)
    assert report.splitlines()[0] == cycle
    assert f"{rel}:" in report


def test_a_planted_stages_import_and_robots_import_are_reported(tmp_path):
    root = _tree(tmp_path, {**LAYERED, "pipeline/b/z.py": "def f():\n    import stages.s\n",
                            "robots/__init__.py": "from pipeline.errors import ModelError\n",
                            "stages/s.py": "from pipeline.runner import StageContext\n"})
    assert forbidden_imports(root, "pipeline", "stages", exempt=ENTRY_POINTS) == ["pipeline/b/z.py:2 imports stages.s"]
    assert forbidden_imports(root, "robots", "pipeline") == ["robots/__init__.py:1 imports pipeline.errors.ModelError"]
    assert forbidden_imports(root, "stages", "pipeline.runner") == \
        ["stages/s.py:1 imports pipeline.runner.StageContext"]


# ------------------------------------------------------------------------------------------------ function size
#: The most code lines a function of the library, the stages or the robot files may have (issue 18: longer ones are
#: split into named helpers). Code lines: lines holding a token other than a comment, a string (docstrings), an
#: indent or a line break.
MAX_FUNCTION_LINES = 60


def _function_code_lines(source: str) -> list[tuple[int, str, int]]:
    """(code lines, name, first line) of every function and method of ``source``."""
    import io
    import tokenize

    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.STRING,
            tokenize.ENDMARKER}
    code = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type not in skip:
            code.update(range(tok.start[0], tok.end[0] + 1))
    return [(sum(1 for line in code if node.lineno <= line <= node.end_lineno), node.name, node.lineno)
            for node in ast.walk(ast.parse(source))
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))]


def test_no_function_is_longer_than_sixty_code_lines():
    long = [f"{path.relative_to(ROOT)}:{line} {name} ({n} code lines)"
            for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))
            for n, name, line in _function_code_lines(path.read_text()) if n > MAX_FUNCTION_LINES]
    assert not long, f"functions over {MAX_FUNCTION_LINES} code lines: " + "; ".join(long)


def test_the_function_size_count_skips_docstrings_and_comments_and_catches_a_long_function():
    body = "".join(f"    x{i} = {i}\n" for i in range(61))
    long = 'def f():\n    """A docstring\n    of three\n    lines."""\n    # a comment\n\n' + body
    assert _function_code_lines(long) == [(62, "f", 1)]
    assert _function_code_lines("def g():\n    '''doc'''\n    return 1\n") == [(2, "g", 1)]
