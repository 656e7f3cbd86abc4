"""The project's one finite-difference helper for checking analytic Jacobians in tests.

``central_difference`` differentiates any ``f`` (vector or manifold input through ``retract``) and
``assert_jacobian_close`` compares with a tolerance relative to the largest Jacobian entry and reports
the worst entry.
"""

from __future__ import annotations

import numpy as np


def _vector_retract(x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    return x + dx.reshape(x.shape)


def central_difference(f, x, eps: float = 1e-6, *, retract=None, ndx: int | None = None) -> np.ndarray:
    """Central-difference Jacobian of ``f`` at ``x``: ``J[..., k] = (f(x (+) eps e_k) - f(x (-) eps e_k)) / 2 eps``.

    ``f`` may return any shape S (scalar included); the result has shape ``S + (ndx,)``: the last axis is
    the perturbation direction, so ``J.reshape(-1, ndx)`` is the Jacobian of ``f(x).ravel()`` (row-major,
    the same flattening as ``ravel``). ``retract(x, dx)`` maps a tangent step ``dx`` (ndx,) to a point;
    default ``x + dx`` (x of any shape, flattened in C order, ``ndx = x.size``). For a manifold pass e.g.
    ``lambda q, v: pin.integrate(model, q, v)`` and ``ndx = model.nv``. ``eps``: step, scalar or (ndx,).
    Truncation error O(eps^2 f'''), round-off O(1e-16 |f| / eps).
    """
    x = np.asarray(x, dtype=float)
    if retract is None:
        retract = _vector_retract
    n = x.size if ndx is None else int(ndx)
    steps = np.broadcast_to(np.asarray(eps, dtype=float), (n,))
    if np.any(steps <= 0):
        raise ValueError("finite-difference steps must be > 0")
    cols = []
    for k in range(n):
        dx = np.zeros(n)
        dx[k] = steps[k]
        fp = np.asarray(f(retract(x, dx)), dtype=float)
        fm = np.asarray(f(retract(x, -dx)), dtype=float)
        cols.append((fp - fm) / (2.0 * steps[k]))
    return np.stack(cols, axis=-1)


def assert_jacobian_close(J_analytic, J_fd, rtol: float = 1e-5, atol: float = 1e-9, *, name: str = "Jacobian"):
    """Assert ``|J_analytic - J_fd| <= rtol * max(|J_fd|, |J_analytic|) + atol`` entrywise.

    The relative part scales with the largest entry of the Jacobians (entries far below it are compared at
    the precision of the largest one, which is what a central difference can resolve); ``atol`` is the
    floor for Jacobians that vanish (central-difference noise is ~1e-16 |f| / eps, i.e. 1e-10 |f| at
    eps = 1e-6). On failure the message gives the worst entry: index, both values, error and tolerance.
    """
    Ja = np.asarray(J_analytic, dtype=float)
    Jf = np.asarray(J_fd, dtype=float)
    if Ja.shape != Jf.shape:
        raise AssertionError(f"{name}: shape {Ja.shape} (analytic) != {Jf.shape} (finite differences)")
    if not np.all(np.isfinite(Ja)):
        bad = np.unravel_index(np.argmax(~np.isfinite(Ja)), Ja.shape)
        raise AssertionError(f"{name}: non-finite analytic entry at {bad}: {Ja[bad]!r}")
    if Ja.size == 0:
        return
    scale = max(np.abs(Ja).max(), np.abs(Jf).max())
    tol = rtol * scale + atol
    err = np.abs(Ja - Jf)
    worst = np.unravel_index(np.argmax(err), err.shape)
    if not err[worst] <= tol:
        raise AssertionError(
            f"{name}: worst entry {tuple(int(i) for i in worst)}: analytic {Ja[worst]:.12g}, "
            f"finite differences {Jf[worst]:.12g}, |error| {err[worst]:.3g} > tolerance {tol:.3g} "
            f"(rtol {rtol:g} x max|J| {scale:.3g} + atol {atol:g}); "
            f"{int(np.count_nonzero(err > tol))} of {err.size} entries fail"
        )


def assert_rows_curvature_matches(prob, x, lam, rng, *, directions: int = 2, h: float = 1e-5) -> None:
    """The problem's constraint Hessian ``sum_i lam_i d2 g_i / dx2`` (``prob.hessian_values(x, 0, lam)``, one
    triangle stored) times random directions over the free variables equals central differences (step ``h``) of
    ``J(x)^T lam`` to 1e-6 of their largest entry; the differences must not vanish (> 1 in norm)."""
    import scipy.sparse as sp

    hr, hc = prob.hessian_structure()
    H = sp.coo_matrix((prob.hessian_values(x, 0.0, lam), (hr, hc)), shape=(prob.n, prob.n)).tocsr()
    r, c = prob.jacobian_structure()

    def grad(y):
        return sp.csr_matrix((prob.jacobian_values(y), (r, c)), shape=(prob.m, prob.n)).T @ lam

    free = np.flatnonzero(prob.x_lb < prob.x_ub)
    for _ in range(directions):
        d = np.zeros(prob.n)
        d[free] = rng.normal(size=free.size)
        Hd = H @ d + H.T @ d - H.diagonal() * d
        fd = (grad(x + h * d) - grad(x - h * d)) / (2 * h)
        assert np.linalg.norm(fd[free]) > 1.0
        np.testing.assert_allclose(Hd[free], fd[free], rtol=0, atol=1e-6 * np.abs(fd[free]).max())

