"""Pipeline stages, one module each: import, optimize, audit, simulate, compare.

A stage module defines ``NAME`` (str), ``DEPENDS`` (names of the stages whose artifacts it reads) and
``run(ctx: pipeline.runner.StageContext) -> dict`` (a summary, also saved in its manifest). Stages read the
artifacts of the stages before them, never their Python objects, so any stage can be rerun alone.
"""

from __future__ import annotations

import importlib

#: The pipeline, in order; a stage whose module does not exist yet is reported as not implemented.
ORDER = ("import", "optimize", "audit", "simulate", "compare")

_MODULES = {"import": "stages.import_stage", "optimize": "stages.optimize", "audit": "stages.audit",
            "simulate": "stages.simulate", "compare": "stages.compare"}


def stage_module(name: str):
    """The module of stage ``name``, or None if it is not implemented yet."""
    try:
        return importlib.import_module(_MODULES[name])
    except ModuleNotFoundError as exc:
        if exc.name == _MODULES[name]:
            return None
        raise
