"""Optimize-grid stage: the classical time-grid baseline, the same problem with its constraints at the knots only.

``mcsip optimize-grid SCENARIO`` builds :class:`pipeline.sip.problem.SipProblem` with ``discretization="grid"`` (every
continuous constraint imposed only at the spline knots, see :mod:`pipeline.sip.problem`) from the import stage's plan
and solves it by the optimize stage's path (:func:`pipeline.sip.solve.solve_sip`, same options and defaults). Reads
``runs/<scenario>/import/plan.npz``; writes only ``runs/<scenario>/optimize-grid/``, the files of
:mod:`stages.optimize` (``plan.npz``, ``checkpoint.npz``, ``trajectory.npz``, ``ipopt.log``, ``progress.log``,
``summary.json`` with ``discretization: "grid"`` and an empty ``approximation_remainder``).

A baseline (:data:`GATING` False): run alone, a failed solve exits non-zero like the optimize stage's (its best
iterate kept in ``plan.npz``); in ``mcsip run`` the runner records the failure in the manifest, warns, and goes on
(the SIP's stages are the ones that gate), and a second run skips it while its inputs are unchanged.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pipeline.runner import StageContext

HELP = "plan the motion on a time grid (the baseline: constraints only at the knots), IPOPT"
DEPENDS = ("import",)

#: A failure of this stage does not stop ``mcsip run`` (see :func:`pipeline.runner.run_pipeline`).
GATING = False
#: As the optimize stage's: how to reach the plan, not which plan (left out of the input hash).
UNHASHED_OPTIONS = ("resume", "force")


def add_arguments(parser) -> None:
    from stages.optimize import add_arguments as optimize_arguments

    optimize_arguments(parser)


def run(ctx: StageContext) -> dict:
    from stages.optimize import optimize

    return optimize(ctx, "grid", ctx.out_dir)
