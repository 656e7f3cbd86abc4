"""Constraint families as objects: the protocol by which a family of rows joins the SIP.

A family declares its rows and their bounds, the sparsity of its Jacobian, its values and Jacobian at an
iterate and, if it is not linear, its curvature; :class:`pipeline.sip.problem.SipProblem` only assembles the
families it is given (``families=``) after its own rows and before the ``rest`` rows, in the order given:

- rows: ``labels()`` names them (one str per row, the row is ``"<name>/<label>"`` in the reports);
- bounds: ``bounds()`` -> (lower, upper), each (r,), scaled as the family likes (IPOPT's ``constr_viol_tol``
  applies to them as they are: choose a scale in which 1e-5 is negligible);
- Jacobian: ``jacobian_structure(variables)`` -> (rows, cols), each (nnz,): rows local to the family (0..r-1),
  columns indices of x (``variables``: the problem's :class:`pipeline.sip.problem.VariableLayout`), no duplicate
  pair; ``evaluate(at)`` -> (values (r,), Jacobian values (nnz,) in that order) at ``at``
  (:class:`FamilyInput`);
- curvature (the exact Hessian of the Lagrangian): ``hessian_structure(variables)`` -> (rows, cols) of x, each
  (nh,), either triangle, no duplicate pair after symmetrization (empty for a linear family); ``hessian(at,
  lam)`` -> (nh,) values of sum_i lam_i d2 g_i / dx2 at those entries (an off-diagonal entry counted once), with
  ``lam`` (r,) the rows' multipliers. The Gauss-Newton Hessian mode neglects constraint curvature, this one's too.

The problem's own rows (torque, friction, contact, velocity, collision, region, load transfer, rest) are built
into :class:`~pipeline.sip.problem.SipProblem`; new families are written against this protocol
(:class:`TotalDuration` is the smallest example, and the tests' toy family).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from pipeline.trajectory.plan import Plan


@dataclass(frozen=True)
class FamilyInput:
    """What a family sees of one iterate: ``x`` (n,) the NLP variables and ``plan`` the same point as a
    :class:`~pipeline.trajectory.plan.Plan` (control points, durations, shares)."""

    x: np.ndarray
    plan: Plan


@runtime_checkable
class ConstraintFamily(Protocol):
    """A family of constraint rows ``lower <= g(x) <= upper`` (see the module docstring)."""

    name: str

    def labels(self) -> tuple[str, ...]: ...

    def bounds(self) -> tuple[np.ndarray, np.ndarray]: ...

    def jacobian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]: ...

    def evaluate(self, at: FamilyInput) -> tuple[np.ndarray, np.ndarray]: ...

    def hessian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]: ...

    def hessian(self, at: FamilyInput, lam: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class TotalDuration:
    """The motion's total duration T = sum_k T_k [s] within [``lower``, ``upper``]: one linear row."""

    lower: float = 0.0
    upper: float = np.inf
    name: str = "total_duration"

    def labels(self) -> tuple[str, ...]:
        return ("T",)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([self.lower]), np.array([self.upper])

    def jacobian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        cols = np.asarray(variables.durations)
        return np.zeros(cols.size, dtype=int), cols

    def evaluate(self, at: FamilyInput) -> tuple[np.ndarray, np.ndarray]:
        T = np.asarray(at.plan.durations, dtype=float)
        return np.array([T.sum()]), np.ones(T.size)

    def hessian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)

    def hessian(self, at: FamilyInput, lam: np.ndarray) -> np.ndarray:
        return np.zeros(0)
