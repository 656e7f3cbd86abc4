"""Constraint families as objects: the protocol by which a family of rows joins the SIP.

A family declares its rows and their bounds, the sparsity of its Jacobian, its values and Jacobian at an
iterate and, if it is not linear, its curvature; :class:`pipeline.sip.problem.SipProblem` assembles its own and
the caller's (``families=``, placed after its own rows and before the ``rest`` rows, in the order given):

- rows: ``labels()`` names them (one str per row, the row is ``"<name>/<label>"`` in the reports);
- bounds: ``bounds()`` -> (lower, upper), each (r,), scaled as the family likes (IPOPT's ``constr_viol_tol``
  applies to them as they are: choose a scale in which 1e-5 is negligible);
- Jacobian: ``jacobian_structure(variables)`` -> (rows, cols), each (nnz,): rows local to the family (0..r-1),
  columns indices of x (``variables``: the problem's :class:`pipeline.sip.problem.VariableLayout`), no duplicate
  pair; ``evaluate(at)`` -> (values (r,), Jacobian values (nnz,) in that order) at ``at``
  (:class:`FamilyInput`);
- optionally ``describe(offset)`` -> dict: what the reports say of the family's row ``offset`` (0..r-1) (``phase``,
  ``interval``, ``boundary``: the keys of :meth:`pipeline.sip.problem.SipProblem.describe_row`; a ``name`` replaces
  the default ``"<name>/<label>"``);
- curvature (the exact Hessian of the Lagrangian): ``hessian_structure(variables)`` -> (rows, cols) of x, each
  (nh,), either triangle (empty for a linear family); either ``hessian(at, lam)`` -> (nh,) values of
  sum_i lam_i d2 g_i / dx2 at those entries, or, for a family whose curvature at an iterate touches few of them
  (the collision rows near activity), ``hessian_entries(at, lam)`` -> (rows, cols, values) inside that envelope;
  ``lam`` (r,) the rows' multipliers, an off-diagonal entry counted once, repeated entries summed. The
  Gauss-Newton Hessian mode neglects constraint curvature, this one's too.

The problem's rows are families of this kind, except the kernel-based ones (torque, friction, contact and the cost,
which share one evaluation of the dynamics per sample and one Hessian block per interval:
:class:`pipeline.sip.dynamics_rows.DynamicsRows`): :class:`pipeline.sip.velocity.JointVelocity`, the collision rows
(:mod:`pipeline.sip.collision_rows`), :class:`pipeline.sip.region.ContactRegions` and, here, the linear
:class:`LoadTransfer` and :class:`EndAtRest`. New families are written against this protocol
(:class:`TotalDuration` is the smallest example, and the tests' toy family).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from pipeline.trajectory.plan import Plan


@dataclass(frozen=True)
class FamilyInput:
    """What a family sees of one iterate: ``x`` (n,) the NLP variables and ``plan`` the same point as a
    :class:`~pipeline.trajectory.plan.Plan` (control points, durations, shares). ``scratch`` holds the families'
    per-iterate buffers, by family name (what ``evaluate`` computed that ``hessian`` needs again, e.g. the
    collision rows' witnesses): the problem creates one input per iterate and passes it to every call at that
    iterate, so a family keeps no state of its own between calls."""

    x: np.ndarray
    plan: Plan
    scratch: dict = field(default_factory=dict, compare=False, repr=False)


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


class _Linear:
    """A family of linear rows: no curvature."""

    def hessian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)

    def hessian(self, at: FamilyInput, lam: np.ndarray) -> np.ndarray:
        return np.zeros(0)


class LoadTransfer(_Linear):
    """The ``load_transfer`` rows (:mod:`pipeline.sip.problem`, ``sip.load_transfer``), all = 0:

    - ``links``, with the contact weights gamma (``continuous`` and ``linear``): per phase boundary b and contact
      held across it, (b, contact name, x index of its gamma at phase b - 1's end, x index of its gamma at phase
      b's start); the row is their difference (the planned forces do not jump at b);
    - ``share_sums`` (``linear``): per phase, the x indices (nc, 2) of its contacts' gamma at the phase's start and
      end; the row is sum(start) - sum(end) (the phase's total weight the same at both ends, so each share moves
      linearly in time).

    ``intervals_per_phase`` places the rows in time for :meth:`describe`."""

    name = "load_transfer"

    def __init__(self, links: list[tuple[int, str, int, int]], share_sums: list[np.ndarray],
                 intervals_per_phase: int):
        self.links = list(links)
        self.share_sums = [np.asarray(b, dtype=int) for b in share_sums]
        self._m = int(intervals_per_phase)
        self._ij = np.array([(i, j) for _, _, i, j in self.links], dtype=int).reshape(-1, 2)

    def labels(self) -> tuple[str, ...]:
        return (tuple(f"{c}@{b}" for b, c, _, _ in self.links)
                + tuple(f"total@phase{k}" for k in range(len(self.share_sums))))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.links) + len(self.share_sums)
        return np.zeros(n), np.zeros(n)

    def jacobian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        rows = [np.repeat(np.arange(len(self.links)), 2)]
        cols = [self._ij.ravel()]
        for k, b in enumerate(self.share_sums):
            rows.append(np.full(b.size, len(self.links) + k))
            cols.append(np.concatenate([b[:, 0], b[:, 1]]))
        return np.concatenate(rows), np.concatenate(cols)

    def evaluate(self, at: FamilyInput) -> tuple[np.ndarray, np.ndarray]:
        x = at.x
        vals = [x[self._ij[:, 0]] - x[self._ij[:, 1]]]
        jac = [np.tile([1.0, -1.0], len(self.links))]
        for b in self.share_sums:
            vals.append(np.array([x[b[:, 0]].sum() - x[b[:, 1]].sum()]))
            jac.append(np.concatenate([np.ones(len(b)), -np.ones(len(b))]))
        return np.concatenate(vals), np.concatenate(jac)

    def describe(self, offset: int) -> dict:
        if offset >= len(self.links):
            k = offset - len(self.links)
            return {"phase": k, "interval": k * self._m}
        b = self.links[offset][0]
        return {"phase": b, "boundary": b, "interval": b * self._m}


class EndAtRest(_Linear):
    """The ``rest`` rows: the motion ends at rest, P[-1] = P[-2] = P[-3] for every free DoF (the clamped cubic
    spline's end velocity is proportional to P[-1] - P[-2], its end acceleration to P[-1] - 2 P[-2] + P[-3]).
    ``free_dofs`` (nf,) the DoFs (Pinocchio v order) that are variables, named ``dof_names`` (nf,); rows
    P[-1] - P[-2] then P[-2] - P[-3], each over the free DoFs, = 0."""

    name = "rest"

    def __init__(self, free_dofs: np.ndarray, dof_names):
        self.free = np.asarray(free_dofs, dtype=int)
        self.dof_names = tuple(dof_names)

    def labels(self) -> tuple[str, ...]:
        return (tuple(f"{d}.end_velocity" for d in self.dof_names)
                + tuple(f"{d}.end_acceleration" for d in self.dof_names))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(2 * self.free.size), np.zeros(2 * self.free.size)

    def jacobian_structure(self, variables) -> tuple[np.ndarray, np.ndarray]:
        V = variables
        a = np.concatenate([V.ctrl[-1], V.ctrl[-2]])
        b = np.concatenate([V.ctrl[-2], V.ctrl[-3]])
        return np.repeat(np.arange(2 * self.free.size), 2), np.stack([a, b], axis=1).ravel()

    def evaluate(self, at: FamilyInput) -> tuple[np.ndarray, np.ndarray]:
        P, f = at.plan.ctrl, self.free
        return np.concatenate([P[-1, f] - P[-2, f], P[-2, f] - P[-3, f]]), np.tile([1.0, -1.0], 2 * f.size)
