"""Interval polynomial bounds: a continuous constraint over a whole time interval as finitely many rows.

Lengagne et al. (2013, §5.2) approximate a constraint g(t) on each interval by a polynomial of order n whose
coefficients depend on the parameters P, convert it to its B-spline (Bernstein) control points through a
fixed matrix B^-1, and bound the control points: by the convex hull property the polynomial then stays
within the bounds on the whole interval (eq. 5.3-5.4). They build the polynomial by Taylor expansion; here it
*interpolates* g at the n + 1 Chebyshev-Lobatto nodes of the interval, which

- needs only values of g and of its Jacobian at the nodes (the evaluation kernel gives both), so every
  Bernstein coefficient and its Jacobian is a fixed linear combination of node values:
  ``b = B @ g(nodes)``, ``db/dP = B @ dg/dP(nodes)``;
- spreads the approximation error over the interval (near-minimax), instead of concentrating it at the
  far end as a Taylor expansion about one point does;
- includes both interval ends, so b_0 = g(t_start) and b_n = g(t_end) exactly and adjacent intervals share
  their boundary evaluations.

The remainder g - p is not bounded by the solver (as in the paper); :func:`remainder` measures it on dense
samples, and the audit stage checks g itself on a dense grid.

Equalities (§5.2.3): a constraint that must hold over the interval (a contact) has its polynomial
coefficients of order 0..Ne set to zero: ``c[:Ne+1] = V^-1[:Ne+1] @ g(nodes)`` (monomials of the
normalized time tau in [0, 1]).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from math import comb

import numpy as np


def lobatto_nodes(order: int) -> np.ndarray:
    """The order + 1 Chebyshev-Lobatto nodes on [0, 1], increasing, ends included. Shape (order+1,)."""
    k = np.arange(order + 1)
    return 0.5 * (1.0 - np.cos(np.pi * k / order))


def monomial_to_bernstein(order: int) -> np.ndarray:
    """Matrix M with b = M @ c: Bernstein coefficients on [0, 1] of sum_k c_k tau^k. Shape (n+1, n+1)."""
    n = order
    M = np.zeros((n + 1, n + 1))
    for i in range(n + 1):
        for k in range(i + 1):
            M[i, k] = comb(i, k) / comb(n, k)
    return M


@dataclass(frozen=True)
class IntervalPolynomial:
    """Fixed linear maps from the node values of g on an interval to its polynomial's coefficients.

    Attributes:
        order: polynomial order n.
        tau: normalized node times in [0, 1], shape (n+1,).
        to_bernstein: B, shape (n+1, n+1): Bernstein coefficients b = B @ g(tau).
        to_monomial: V^-1, shape (n+1, n+1): monomial coefficients c = V^-1 @ g(tau) in powers of tau.
    """

    order: int
    tau: np.ndarray
    to_bernstein: np.ndarray
    to_monomial: np.ndarray

    def bernstein(self, g_nodes: np.ndarray) -> np.ndarray:
        """Bernstein coefficients of the interpolant. g_nodes: shape (n+1, ...) -> (n+1, ...)."""
        return np.tensordot(self.to_bernstein, g_nodes, axes=(1, 0))

    def monomial(self, g_nodes: np.ndarray, upto: int | None = None) -> np.ndarray:
        """Monomial coefficients c_0..c_upto (all if None) of the interpolant. Shape (upto+1, ...)."""
        rows = self.to_monomial if upto is None else self.to_monomial[: upto + 1]
        return np.tensordot(rows, g_nodes, axes=(1, 0))

    def evaluate(self, g_nodes: np.ndarray, tau) -> np.ndarray:
        """The interpolant at normalized times tau (m,). Returns shape (m, ...)."""
        c = self.monomial(g_nodes)
        V = np.vander(np.asarray(tau, dtype=float), self.order + 1, increasing=True)  # (m, n+1)
        return np.tensordot(V, c, axes=(1, 0))


@lru_cache(maxsize=None)
def interval_polynomial(order: int = 5) -> IntervalPolynomial:
    """The (cached) :class:`IntervalPolynomial` of the given order (>= 1)."""
    if order < 1:
        raise ValueError(f"polynomial order must be >= 1, got {order}")
    tau = lobatto_nodes(order)
    V = np.vander(tau, order + 1, increasing=True)            # (n+1, n+1): V @ c = g(tau)
    V_inv = np.linalg.solve(V, np.eye(order + 1))
    B = monomial_to_bernstein(order) @ V_inv
    for a in (tau, B, V_inv):
        a.setflags(write=False)
    return IntervalPolynomial(order=order, tau=tau, to_bernstein=B, to_monomial=V_inv)


def remainder(poly: IntervalPolynomial, g_nodes: np.ndarray, g_dense: np.ndarray, tau_dense) -> np.ndarray:
    """Max |g - p| over dense samples of each interval.

    g_nodes: (n+1, ...) node values; g_dense: (m, ...) values of g at tau_dense (m,). Returns shape (...).
    """
    return np.max(np.abs(g_dense - poly.evaluate(g_nodes, tau_dense)), axis=0)
