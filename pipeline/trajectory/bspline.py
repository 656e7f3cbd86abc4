"""Clamped cubic B-spline joint trajectories whose knots follow the phase durations.

The motion has ``n_phases`` phases of durations ``T_k`` [s] (optimization variables), each split into
``m = intervals_per_phase`` uniform intervals. Every DoF is ONE clamped cubic spline on the concatenated
knots (Lengagne et al. 2013, Section 4.2 and 6.1: "nine control points per phase, the first three computed
from the last three of the previous phase" is exactly this single spline):

* ``n_intervals = n_phases * m`` intervals, interval ``j`` belongs to phase ``j // m`` and has length
  ``h_j = T_{j // m} / m`` [s];
* ``n_ctrl = n_intervals + 3`` control points, knots ``[0, 0, 0, b_0 = 0, b_1, ..., b_N = T, T, T, T]``
  (4-fold end knots, simple interior knots: the trajectory is C2 everywhere, jerk jumps at boundaries);
* on interval ``j`` only the control points ``j .. j+3`` are active (Appendix B.1).

Local evaluation uses the normalized time ``tau`` in [0, 1], ``t = interval_start[j] + tau * h_j``. On each
interval the 4 active basis functions are cubic polynomials in ``tau`` whose coefficients depend only on
the knot spacings ``h_{j-2} .. h_{j+2}``; :class:`SplineLayout` computes those coefficients, and their
exact derivatives with respect to the durations (forward-mode differentiation of the Cox--de Boor
recursion), once for all intervals when it is built. :meth:`SplineLayout.basis` is then two small matrix
products, vectorized over the samples.

Duration derivatives are taken at fixed ``(j, tau)``: the sample point moves with its interval when the
durations change (the convention of the optimizer).

Also here: control points of the derivative splines for the convex-hull limits (Appendix B.2--B.3,
eq. .12--.13), the minimum-curvature interpolation of waypoints used for initial guesses, and the
Gauss--Legendre rule on [0, 1] used by the cost integrals.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from pipeline.errors import InfeasibleError

DEGREE = 3
_NB = DEGREE + 1  # active basis functions per interval
_MAX_ORDER = DEGREE  # derivatives above the degree vanish identically

# d^r/dtau^r tau^p = _DCOEF[r, p] * tau^_DPOW[r, p]  (zero coefficient where p < r).
_DCOEF = np.array([[1.0, 1.0, 1.0, 1.0], [0.0, 1.0, 2.0, 3.0], [0.0, 0.0, 2.0, 6.0], [0.0, 0.0, 0.0, 6.0]])
_DPOW = np.maximum(np.arange(_NB)[None, :] - np.arange(_NB)[:, None], 0)

# Local knot offsets d = _DLOC @ (h_{j-2}, h_{j-1}, h_j, h_{j+1}, h_{j+2}) of u_{j+1} .. u_{j+6}
# relative to the interval start u_{j+3} = b_j.
_DLOC = np.array(
    [
        [-1.0, -1.0, 0.0, 0.0, 0.0],
        [0.0, -1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 1.0, 0.0],
        [0.0, 0.0, 1.0, 1.0, 1.0],
    ]
)


class IntervalBasis(NamedTuple):
    """Active basis functions on one interval (or on all of them, see :meth:`SplineLayout.basis_all`).

    ``ctrl``: indices of the 4 active control points, shape (4,) [or (n_intervals, 4)].
    ``N``: r-th time derivatives [s^-r] of the active basis functions, shape (order+1, ns, 4)
    [or (order+1, n_intervals, ns, 4)].
    ``dN_dT``: derivative of ``N`` with respect to each phase duration at fixed (j, tau) [s^-r-1],
    shape (order+1, ns, 4, n_phases) [or (order+1, n_intervals, ns, 4, n_phases)].
    """

    ctrl: np.ndarray
    N: np.ndarray
    dN_dT: np.ndarray


class SplineEval(NamedTuple):
    """Trajectory values at samples with the Jacobians the optimizer needs.

    ``q``: value and time derivatives, shape (order+1, ns, ndof) [rad s^-r].
    ``ctrl``: active control points of each sample, shape (ns, 4).
    ``N``: Jacobian with respect to the control points, same for every DoF:
    ``dq[r, s, i] / dP[ctrl[s, c], i] = N[r, s, c]``, shape (order+1, ns, 4) [s^-r].
    ``dq_dT``: Jacobian with respect to the phase durations at fixed (j, tau), shape
    (order+1, ns, ndof, n_phases).
    A 1-D ``P`` (one DoF) drops the ndof axis of ``q`` and ``dq_dT``.
    """

    q: np.ndarray
    ctrl: np.ndarray
    N: np.ndarray
    dq_dT: np.ndarray


class DerivativeCtrl(NamedTuple):
    """Control points of the r-th derivative spline (degree 3-r) and their Jacobians.

    ``R``: control points, shape (n_ctrl-r, ndof) [rad s^-r] (``(n_ctrl-r,)`` for a 1-D ``P``).
    ``dR_dP``: sparse Jacobian acting on each DoF column (``R = dR_dP @ P``), shape (n_ctrl-r, n_ctrl).
    ``dR_dT``: Jacobian with respect to the phase durations, shape (n_ctrl-r, ndof, n_phases)
    (``(n_ctrl-r, n_phases)`` for a 1-D ``P``).
    ``knots``: knot vector of the derivative spline, shape (n_ctrl+4-2r,) [s].
    """

    R: np.ndarray
    dR_dP: sp.csr_matrix
    dR_dT: np.ndarray
    knots: np.ndarray


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _check_order(order: int) -> int:
    if not isinstance(order, (int, np.integer)) or not 0 <= order <= _MAX_ORDER:
        raise ValueError(f"order must be an integer in 0..{_MAX_ORDER}, got {order!r}")
    return int(order)


class SplineLayout:
    """Knots and local basis of the clamped cubic spline for given phase durations (immutable).

    ``durations``: phase durations, shape (n_phases,) [s], each finite and > 0 (else
    :class:`~pipeline.errors.InfeasibleError` naming the phase, 0-based). ``intervals_per_phase``: ``m``.
    """

    degree = DEGREE

    def __init__(self, durations, intervals_per_phase: int = 6):
        if np.ndim(durations) > 1:
            raise ValueError(f"durations must be 1-D, got shape {np.shape(durations)}")
        T = np.array(durations, dtype=float).reshape(-1)
        if T.size == 0:
            raise ValueError("durations must hold at least one phase")
        for k, Tk in enumerate(T):
            if not np.isfinite(Tk) or Tk <= 0.0:
                raise InfeasibleError(
                    f"phase {k} has duration {float(Tk)!r} s; every phase duration must be finite and > 0"
                )
        m = intervals_per_phase
        if not isinstance(m, (int, np.integer)) or isinstance(m, bool) or m < 1:
            raise ValueError(f"intervals_per_phase must be an integer >= 1, got {m!r}")
        m = int(m)

        self.durations = _readonly(T)
        self.n_phases = T.size
        self.intervals_per_phase = m
        self.n_intervals = self.n_phases * m
        self.n_ctrl = self.n_intervals + DEGREE
        J, K = self.n_intervals, self.n_phases

        self.phase_start = _readonly(np.concatenate(([0.0], np.cumsum(T))))
        self.total_time = float(self.phase_start[-1])
        phase = np.arange(J) // m
        self._phase = phase
        self.interval_length = _readonly(T[phase] / m)
        # Boundaries from the phase starts so that phase boundaries are exact knots.
        self.interval_start = _readonly(self.phase_start[phase] + (np.arange(J) % m) * self.interval_length)
        self.knots = _readonly(
            np.concatenate((np.zeros(DEGREE), self.interval_start, np.full(DEGREE + 1, self.total_time)))
        )
        # d knots / d T, shape (n_ctrl+4, n_phases).
        dstart = (np.arange(K)[None, :] < phase[:, None]).astype(float)
        dstart[np.arange(J), phase] = (np.arange(J) % m) / m
        self.dknots_dT = _readonly(np.vstack((np.zeros((DEGREE, K)), dstart, np.ones((DEGREE + 1, K)))))

        self._M, self._dM = self._local_polynomials()
        self._dR_dP: dict[int, sp.csr_matrix] = {}

    # ------------------------------------------------------------------ layout
    def with_durations(self, durations) -> "SplineLayout":
        """Return a layout with the same ``intervals_per_phase`` and new ``durations`` [s]."""
        return SplineLayout(durations, self.intervals_per_phase)

    def phase_of_interval(self, j):
        """Return the phase index of interval ``j`` (int or integer array)."""
        jj = np.asarray(j)
        if np.any(jj < 0) or np.any(jj >= self.n_intervals):
            raise ValueError(f"interval index {j!r} out of range 0..{self.n_intervals - 1}")
        return jj // self.intervals_per_phase if jj.ndim else int(jj) // self.intervals_per_phase

    def locate(self, t):
        """Return ``(interval, tau)`` of time(s) ``t`` [s], tau in [0, 1].

        A time on a boundary goes to the later interval, except ``t = T_total`` (last interval, tau = 1).
        Scalar ``t`` gives ``(int, float)``; an array gives two arrays of its shape.
        """
        tt = np.asarray(t, dtype=float)
        tol = 1e-9 * self.total_time
        if np.any(~np.isfinite(tt)) or np.any(tt < -tol) or np.any(tt > self.total_time + tol):
            raise ValueError(f"time outside [0, {self.total_time}] s: {t!r}")
        j = np.clip(np.searchsorted(self.interval_start, tt, side="right") - 1, 0, self.n_intervals - 1)
        tau = np.clip((tt - self.interval_start[j]) / self.interval_length[j], 0.0, 1.0)
        if tt.ndim == 0:
            return int(j), float(tau)
        return j, tau

    # ------------------------------------------------------- local polynomials
    def _local_polynomials(self):
        """Polynomial coefficients in tau of the active basis on every interval, with d/dT.

        Returns ``M`` shape (n_intervals, 4 orders, 4 powers, 4 ctrl) with
        ``N^(r)(tau)[c] = sum_p (d^r/dtau^r tau^p) M[j, r, p, c]`` [s^-r], and ``dM`` shape
        (n_intervals, 4, 4, 4, n_phases) its derivative with respect to the durations at fixed tau.
        """
        J, K, m = self.n_intervals, self.n_phases, self.intervals_per_phase
        h = self.interval_length
        idx = np.arange(J)[:, None] + np.arange(-2, 3)[None, :]  # (J, 5) spacing indices h_{j-2}..h_{j+2}
        valid = (idx >= 0) & (idx < J)
        hloc = np.where(valid, h[np.clip(idx, 0, J - 1)], 0.0)
        hj = h[:, None]
        # Knot offsets in tau units e_k = d_k / h_j and their gradients w.r.t. the 5 local spacings.
        d = hloc @ _DLOC.T  # (J, 6)
        e = d / hj
        de = _DLOC[None, :, :] / hj[:, :, None]  # (J, 6, 5)
        de[:, :, 2] -= d / hj**2
        E = np.concatenate((e[:, :, None], de), axis=2)  # dual numbers: [..., 0] value, [..., 1:] gradient

        # Cox--de Boor (triangular form) in tau on the span [e_2, e_3] = [0, 1], dual-polynomial arithmetic.
        # A dual polynomial has shape (J, 6 dual, 4 coefficients in ascending powers).
        def shift(P):  # multiply by tau
            return np.concatenate((np.zeros_like(P[..., :1]), P[..., :-1]), axis=-1)

        def times_linear(P, c0, c1):  # P * (c0 + c1 tau), c0 dual scalar (J, 6), c1 in {+1, -1}
            out = P * c0[:, :1, None] + c1 * shift(P)
            out[:, 1:] += P[:, :1] * c0[:, 1:, None]
            return out

        def divide(P, D):  # P / D, D dual scalar (J, 6)
            out = P / D[:, :1, None]
            out[:, 1:] -= P[:, :1] * (D[:, 1:, None] / D[:, :1, None] ** 2)
            return out

        one = np.zeros((J, 6, _NB))
        one[:, 0, 0] = 1.0
        Nb = [one]
        for r in range(1, DEGREE + 1):
            saved = np.zeros((J, 6, _NB))
            new = []
            for s in range(r):
                # denominator right[s+1] + left[r-s] = e[3+s] - e[3-r+s] (> 0: spans the current interval)
                temp = divide(Nb[s], E[:, 3 + s] - E[:, 3 - r + s])
                # right[s+1] = e[3+s] - tau, left[r-s] = tau - e[3-r+s]
                new.append(saved + times_linear(temp, E[:, 3 + s], -1.0))
                saved = times_linear(temp, -E[:, 3 - r + s], 1.0)
            new.append(saved)
            Nb = new
        A = np.stack(Nb, axis=1)  # (J, 4 ctrl, 6 dual, 4 powers)

        # Chain rule to the phase durations: h_i = T_{i // m} / m.
        S = np.zeros((J, 5, K))
        jj, ss = np.nonzero(valid)
        S[jj, ss, idx[jj, ss] // m] = 1.0 / m
        A0 = A[:, :, 0, :].transpose(0, 2, 1)  # (J, powers, ctrl)
        dA = np.einsum("jcsp,jsk->jpck", A[:, :, 1:, :], S)  # (J, powers, ctrl, K)
        dh = np.zeros((J, K))
        dh[np.arange(J), self._phase] = 1.0 / m

        r = np.arange(_NB)
        scale = h[:, None] ** (-r[None, :])  # (J, orders) h_j^-r
        dscale = (-r[None, :] * h[:, None] ** (-r[None, :] - 1.0))[:, :, None] * dh[:, None, :]  # (J, orders, K)
        M = scale[:, :, None, None] * A0[:, None]
        dM = (
            scale[:, :, None, None, None] * dA[:, None]
            + dscale[:, :, None, None, :] * A0[:, None, :, :, None]
        )
        return _readonly(np.ascontiguousarray(M)), _readonly(np.ascontiguousarray(dM))

    @staticmethod
    def _vander(tau: np.ndarray, order: int) -> np.ndarray:
        """Derivative Vandermonde rows d^r/dtau^r tau^p, shape (order+1, ns, 4)."""
        pw = tau[:, None] ** np.arange(_NB)
        return pw[:, _DPOW[: order + 1]].transpose(1, 0, 2) * _DCOEF[: order + 1, None, :]

    @staticmethod
    def _as_tau(tau) -> np.ndarray:
        tau = np.asarray(tau, dtype=float)
        if tau.ndim == 0:
            tau = tau.reshape(1)
        elif tau.ndim != 1:
            raise ValueError(f"tau must be a scalar or 1-D, got shape {tau.shape}")
        return tau

    # ------------------------------------------------------------------ basis
    def basis(self, j: int, tau, order: int = 3) -> IntervalBasis:
        """Active basis functions on interval ``j`` at normalized times ``tau`` (ns,) in [0, 1] (scalar: ns = 1).

        ``N`` shape (order+1, ns, 4) [s^-r]; ``dN_dT`` shape (order+1, ns, 4, n_phases), derivative at
        fixed (j, tau); ``ctrl`` = ``j .. j+3``.
        """
        if not 0 <= j < self.n_intervals:
            raise ValueError(f"interval index {j!r} out of range 0..{self.n_intervals - 1}")
        R = order + 1
        if not 0 <= order <= _MAX_ORDER:
            _check_order(order)
        V = self._vander(self._as_tau(tau), order)
        N = V @ self._M[j, :R]
        dN = (V @ self._dM[j, :R].reshape(R, _NB, _NB * self.n_phases)).reshape(R, -1, _NB, self.n_phases)
        return IntervalBasis(np.arange(j, j + _NB), N, dN)

    def basis_all(self, tau, order: int = 3) -> IntervalBasis:
        """Active basis on every interval at the same normalized times ``tau`` (ns,).

        ``ctrl`` shape (n_intervals, 4); ``N`` shape (order+1, n_intervals, ns, 4) [s^-r];
        ``dN_dT`` shape (order+1, n_intervals, ns, 4, n_phases).
        """
        order = _check_order(order)
        R, J, K = order + 1, self.n_intervals, self.n_phases
        V = self._vander(self._as_tau(tau), order)  # (R, ns, 4)
        M = self._M[:, :R].transpose(1, 0, 2, 3)  # (R, J, 4, 4)
        N = V[:, None] @ M
        dM = self._dM[:, :R].transpose(1, 0, 2, 3, 4).reshape(R, J, _NB, _NB * K)
        dN = (V[:, None] @ dM).reshape(R, J, -1, _NB, K)
        ctrl = np.arange(J)[:, None] + np.arange(_NB)[None, :]
        return IntervalBasis(ctrl, N, dN)

    def _sample_basis(self, at, order: int, *, durations: bool = True):
        """(ctrl (ns, 4), N (R, ns, 4), dN_dT (R, ns, 4, K)) at times t (ns,) or at (j, tau); dN_dT is None unless
        ``durations`` (it is K times the size of N)."""
        order = _check_order(order)
        if isinstance(at, tuple):
            j, tau = at
            b = self.basis(int(j), tau, order)
            return np.broadcast_to(b.ctrl, (b.N.shape[1], _NB)), b.N, b.dN_dT
        t = np.asarray(at, dtype=float)
        if t.ndim != 1:
            raise ValueError(f"times must be 1-D, got shape {t.shape}")
        j, tau = self.locate(t)
        R = order + 1
        V = self._vander(tau, order)
        N = np.einsum("rsp,srpc->rsc", V, self._M[j, :R])
        dN = np.einsum("rsp,srpck->rsck", V, self._dM[j, :R]) if durations else None
        return j[:, None] + np.arange(_NB)[None, :], N, dN

    def _check_P(self, P) -> np.ndarray:
        P = np.asarray(P, dtype=float)
        if P.ndim not in (1, 2) or P.shape[0] != self.n_ctrl:
            raise ValueError(f"control points must have shape ({self.n_ctrl}, ndof), got {P.shape}")
        return P

    def evaluate(self, P, at, order: int = 3) -> np.ndarray:
        """Trajectory and its time derivatives [rad s^-r], shape (order+1, ns, ndof).

        ``P``: control points (n_ctrl, ndof) (or (n_ctrl,): the ndof axis is dropped). ``at``: times t
        (ns,) [s], or a tuple ``(j, tau)`` with tau (ns,) normalized times on interval j.
        """
        P = self._check_P(P)
        ctrl, N, _ = self._sample_basis(at, order, durations=False)   # no duration Jacobians: K times q's size
        P2 = P[:, None] if P.ndim == 1 else P
        q = np.einsum("rsc,sci->rsi", N, P2[ctrl])
        return q[..., 0] if P.ndim == 1 else q

    def evaluate_jacobians(self, P, at, order: int = 3) -> SplineEval:
        """Trajectory with its Jacobians w.r.t. control points and durations, see :class:`SplineEval`.

        For times ``t`` the duration Jacobian is taken at fixed (j, tau) of the located samples.
        """
        P = self._check_P(P)
        ctrl, N, dN = self._sample_basis(at, order)
        P2 = P[:, None] if P.ndim == 1 else P
        Pa = P2[ctrl]  # (ns, 4, ndof)
        q = np.einsum("rsc,sci->rsi", N, Pa)
        dq = np.einsum("rsck,sci->rsik", dN, Pa)
        if P.ndim == 1:
            q, dq = q[..., 0], dq[..., 0, :]
        return SplineEval(q, np.asarray(ctrl), N, dq)

    # ------------------------------------------------- derivative control points
    def derivative_ctrl(self, P, order: int = 1) -> DerivativeCtrl:
        """Control points of the ``order``-th derivative spline, Appendix B.3 eq. (.12), with Jacobians.

        Applied ``order`` times: ``r_i = k / (u_{i+k+1} - u_{i+1}) (p_{i+1} - p_i)`` with k the current
        degree. By the convex hull property, bounds on ``R`` bound the derivative over the whole motion.
        See :class:`DerivativeCtrl` for shapes.
        """
        order = _check_order(order)
        P = self._check_P(P)
        P2 = P[:, None] if P.ndim == 1 else P
        u, du = self.knots, self.dknots_dT
        n, K = self.n_ctrl, self.n_phases
        c = P2
        dc = np.zeros(P2.shape + (K,))
        for level in range(1, order + 1):
            k = DEGREE - level + 1
            i = np.arange(n - level)
            # knots of the current spline are u[level-1 : ...]; denominator t_{i+k+1} - t_{i+1}
            den = u[i + 4] - u[i + level]
            w = k / den
            dw = -(w / den)[:, None] * (du[i + 4] - du[i + level])  # (n-level, K)
            diff = c[1:] - c[:-1]
            dc = dw[:, None, :] * diff[:, :, None] + w[:, None, None] * (dc[1:] - dc[:-1])
            c = w[:, None] * diff
        if P.ndim == 1:
            c, dc = c[:, 0], dc[:, 0, :]
        return DerivativeCtrl(c, self.derivative_matrix(order).copy(), dc, u[order : u.size - order].copy())

    def derivative_matrix(self, order: int = 1) -> sp.csr_matrix:
        """Sparse linear map from control points to those of the ``order``-th derivative, shape (n_ctrl-r, n_ctrl).

        Cached on the layout: the returned matrix is shared, do not modify it.
        """
        order = _check_order(order)
        if order not in self._dR_dP:
            n, u = self.n_ctrl, self.knots
            Jp = sp.identity(n, format="csr")
            for level in range(1, order + 1):
                i = np.arange(n - level)
                w = (DEGREE - level + 1) / (u[i + 4] - u[i + level])
                Jp = sp.diags([-w, w], [0, 1], shape=(n - level, n - level + 1), format="csr") @ Jp
            self._dR_dP[order] = sp.csr_matrix(Jp)
        return self._dR_dP[order]


# ------------------------------------------------------------------ helpers
@lru_cache(maxsize=32)
def _gauss_legendre(n: int):
    x, w = np.polynomial.legendre.leggauss(n)
    return _readonly(0.5 * (x + 1.0)), _readonly(0.5 * w)


def gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss--Legendre nodes and weights on [0, 1], each shape (n,); exact for degree <= 2n-1.

    ``integral_j f dt = h_j * sum_g w_g f(tau_g)`` on interval j. Weights sum to 1. Read-only arrays.
    """
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"number of Gauss points must be an integer >= 1, got {n!r}")
    return _gauss_legendre(int(n))


def hold_constant(layout: SplineLayout, value) -> np.ndarray:
    """Control points of a constant trajectory: shape (n_ctrl,) for a scalar, (n_ctrl, ndof) for (ndof,)."""
    v = np.asarray(value, dtype=float)
    if v.ndim > 1:
        raise ValueError(f"value must be a scalar or 1-D, got shape {v.shape}")
    return np.broadcast_to(v, (layout.n_ctrl,) + v.shape).copy()


def interpolate_waypoints(layout: SplineLayout, Q, *, rest_ends: bool = True, rest_at_waypoints: bool = False,
                          data=None, smoothing: float = 1e-4) -> np.ndarray:
    """Control points through waypoints at the phase boundaries, minimizing the integral of q''^2.

    ``Q``: values at ``layout.phase_start``, shape (n_phases+1, ndof) (or (n_phases+1,)). With
    ``rest_ends`` the velocity and acceleration are zero at t = 0 and t = T; with ``rest_at_waypoints``, at
    every waypoint. ``data = (t, values)``, times (ns,) [s] and values (ns, ndof): then the cost is the
    least-squares misfit to the data plus ``smoothing`` times the (normalized) integral of q''^2. Solves the
    equality-constrained least squares by a KKT system; the integral is exact (2-point Gauss per
    interval). Returns P with shape (n_ctrl, ndof) (or (n_ctrl,)).
    """
    Q = np.asarray(Q, dtype=float)
    K, n = layout.n_phases, layout.n_ctrl
    if Q.ndim not in (1, 2) or Q.shape[0] != K + 1:
        raise ValueError(f"waypoints must have shape ({K + 1}, ndof), got {Q.shape}")
    Q2 = Q[:, None] if Q.ndim == 1 else Q
    ndof = Q2.shape[1]

    rows, rhs = [], []
    for t, qk in zip(layout.phase_start, Q2):
        j, tau = layout.locate(float(t))
        b = layout.basis(j, np.array([tau]), 0)
        row = np.zeros(n)
        row[b.ctrl] = b.N[0, 0]
        rows.append(row)
        rhs.append(qk)
    if rest_at_waypoints:
        at_rest = [(layout.locate(float(t))) for t in layout.phase_start]
    elif rest_ends:
        at_rest = [(0, 0.0), (layout.n_intervals - 1, 1.0)]
    else:
        at_rest = []
    if at_rest:
        for j, tau in at_rest:
            b = layout.basis(j, np.array([tau]), 2)
            for r in (1, 2):
                row = np.zeros(n)
                row[b.ctrl] = b.N[r, 0]
                rows.append(row / np.abs(row).max())
                rhs.append(np.zeros(ndof))
    A, B = np.array(rows), np.array(rhs)
    if np.linalg.matrix_rank(A) < A.shape[0]:
        raise ValueError(
            f"{layout.intervals_per_phase} intervals per phase are too few to interpolate {K + 1} waypoints"
            + (" at rest at both ends" if rest_ends else "")
        )

    x, w = gauss_legendre(2)
    N2 = layout.basis_all(x, 2).N[2]  # (J, 2, 4) [s^-2]
    local = np.einsum("g,jgc,jgd->jcd", w, N2, N2) * layout.interval_length[:, None, None]
    H = np.zeros((n, n))
    ctrl = np.arange(layout.n_intervals)[:, None] + np.arange(_NB)[None, :]
    np.add.at(H, (ctrl[:, :, None], ctrl[:, None, :]), local)
    H /= np.abs(H).max()
    c = np.zeros((n, ndof))
    if data is not None:
        td, yd = np.asarray(data[0], dtype=float), np.asarray(data[1], dtype=float).reshape(len(data[0]), ndof)
        ctrl_d, Nd, _ = layout._sample_basis(td, 0, durations=False)
        Bd = np.zeros((td.size, n))
        np.add.at(Bd, (np.arange(td.size)[:, None], ctrl_d), Nd[0])
        H = smoothing * H + Bd.T @ Bd
        c = Bd.T @ yd

    m = A.shape[0]
    kkt = np.block([[H, A.T], [A, np.zeros((m, m))]])
    sol = np.linalg.solve(kkt, np.vstack((c, B)))
    P = sol[:n]
    return P[:, 0] if Q.ndim == 1 else P
