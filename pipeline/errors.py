"""One exception root for the project.

Every error a user can cause (bad scenario, unknown body, infeasible contact, solver failure, diverging
simulation) is a :class:`McsipError`. The CLI prints its message on one line and exits non-zero; anything
else is a bug and keeps its traceback.

Exit codes: 2 a user error (the default), 3 a solver or simulation failure (:class:`SolverError`,
:class:`NotConverged`, :class:`SimulationError`), 4 a plan that fails its audit (``pipeline.audit.checks.AuditFailed``),
5 a simulated replay that does not execute the plan as planned (:class:`FidelityError`), 130 a stage stopped by
Ctrl-C (:class:`Interrupted`).
"""

from __future__ import annotations

# The root, ModelError and the message helper live in robots.errors, so that robots (below pipeline) raises
# McsipErrors without importing pipeline; they are part of this module's API.
from robots.errors import McsipError, ModelError, unknown_name_message

__all__ = ["McsipError", "ScenarioError", "ModelError", "ArtifactError", "OutputError", "InfeasibleError",
           "SolverError", "NotConverged", "Interrupted", "SimulationError", "FidelityError", "unknown_name_message"]


class ScenarioError(McsipError):
    """A scenario file is missing, malformed or inconsistent with the robot."""


class ArtifactError(McsipError):
    """A stage's input artifact is missing or stale: run the stage that writes it."""


class OutputError(McsipError):
    """An output path cannot be written: a file where a directory should be, no permission, read-only."""


class InfeasibleError(McsipError):
    """A stance, a contact or a problem has no feasible solution."""


class SolverError(McsipError):
    """A numerical solver failed; the message says how and what was kept."""

    exit_code = 3


class NotConverged(SolverError):
    """The optimizer stopped (time budget, iteration limit) on a *feasible* best iterate, not proven optimal.

    The plan is kept and usable: ``mcsip run`` goes on with it (later stages and the report say so) and ends
    with this error's exit code.
    """


class Interrupted(McsipError):
    """The user stopped a stage (Ctrl-C, SIGINT); the message says what was kept and how to continue.

    Exit code 130, the shell's for a process ended by SIGINT (128 + 2).
    """

    exit_code = 130


class SimulationError(McsipError):
    """A simulation diverged or produced non-finite values."""

    exit_code = 3


class FidelityError(McsipError):
    """The flexible-ankle replay does not execute the plan as planned: its fidelity verdict
    (``simulate.json`` ``fidelity``, :mod:`pipeline.sim.fidelity`) fails. Raised after every artifact of the simulate
    stage is written; ``verdict`` is that section."""

    exit_code = 5

    def __init__(self, message: str, verdict: dict | None = None):
        super().__init__(message)
        self.verdict = verdict or {}

