"""Pipeline stages, one module each: import, optimize, audit, simulate, the grid baseline (optimize-grid,
audit-grid), compare.

A stage module defines

- ``HELP``: one line for ``mcsip --help``; its docstring's first line describes the subcommand;
- ``DEPENDS``: names of the stages whose artifacts it reads;
- ``GATING`` (optional, default True): False for a baseline stage, whose failure ``mcsip run`` records and warns
  about without stopping (:func:`pipeline.runner.run_pipeline`);
- ``add_arguments(parser)``: its own options (the scenario and ``--runs-dir`` are added for it);
- ``run(ctx: pipeline.runner.StageContext) -> dict``: do the work, write artifacts in ``ctx.out_dir``, return
  a JSON-able summary (saved in its manifest). ``ctx.options`` holds the parsed options (defaults when run
  by ``mcsip run``). It raises :class:`pipeline.errors.McsipError` for anything the user can fix.

Stages read the artifacts of the stages before them, never their Python objects, so any stage can be rerun
alone (``mcsip <stage> SCENARIO``); the CLI registers every stage module that exists.
"""

from __future__ import annotations

import importlib

#: The pipeline, in order; a stage whose module does not exist yet is reported as not implemented. A stage name
#: is its subcommand and its directory in ``runs/<scenario>/``; the grid baseline runs after the SIP plan's checks.
ORDER = ("import", "optimize", "audit", "simulate", "optimize-grid", "audit-grid", "compare")

_MODULES = {"import": "stages.import_stage", "optimize": "stages.optimize", "audit": "stages.audit",
            "simulate": "stages.simulate", "optimize-grid": "stages.optimize_grid", "audit-grid": "stages.audit_grid",
            "compare": "stages.compare"}


def stage_module(name: str):
    """The module of stage ``name``, or None if it is not implemented yet."""
    try:
        return importlib.import_module(_MODULES[name])
    except ModuleNotFoundError as exc:
        if exc.name == _MODULES[name]:
            return None
        raise
