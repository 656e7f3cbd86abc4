"""Tests of pipeline.trajectory.bspline: the clamped cubic B-spline on phase-duration knots."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

from fd import assert_jacobian_close, central_difference
from pipeline.trajectory.bspline import (
    SplineLayout,
    gauss_legendre,
    hold_constant,
    interpolate_waypoints,
)
from pipeline.errors import InfeasibleError


@pytest.fixture
def rng():
    return np.random.default_rng(20130412)


def random_layout(rng, n_phases=4, m=6):
    return SplineLayout(rng.uniform(0.2, 2.5, n_phases), m)


def scipy_basis(layout, t, r):
    """All n_ctrl basis functions' r-th derivative at t by scipy, shape (ns, n_ctrl)."""
    return BSpline(layout.knots, np.eye(layout.n_ctrl), 3, extrapolate=False)(t, nu=r)


def test_layout_sizes_and_knots():
    """Sizes, knots, interval starts and phase starts follow the durations."""
    L = SplineLayout([1.0, 2.0, 0.5], 6)
    assert (L.n_phases, L.n_intervals, L.n_ctrl, L.knots.size) == (3, 18, 21, 25)
    np.testing.assert_allclose(L.phase_start, [0.0, 1.0, 3.0, 3.5])
    np.testing.assert_allclose(L.interval_length, np.repeat([1 / 6, 2 / 6, 0.5 / 6], 6))
    assert np.all(L.knots[:4] == 0.0) and np.all(L.knots[-4:] == 3.5)
    assert L.interval_start[6] == 1.0 and L.interval_start[12] == 3.0
    assert [L.phase_of_interval(j) for j in (0, 5, 6, 17)] == [0, 0, 1, 2]


def test_locate_boundaries_go_to_later_interval_except_the_end():
    """locate sends a boundary time to the later interval and T_total to the last one with tau = 1."""
    L = SplineLayout([1.0, 2.0], 4)
    assert L.locate(0.0) == (0, 0.0)
    assert L.locate(1.0) == (4, 0.0)
    assert L.locate(0.25) == (1, 0.0)
    assert L.locate(3.0) == (7, 1.0)
    j, tau = L.locate(np.array([0.125, 2.0]))
    np.testing.assert_array_equal(j, [0, 6])
    np.testing.assert_allclose(tau, [0.5, 0.0], atol=1e-15)
    with pytest.raises(ValueError):
        L.locate(3.1)


def test_basis_matches_scipy_on_every_interval(rng):
    """Basis values and 1st-3rd derivatives equal scipy's BSpline at random tau (non-uniform durations)."""
    for m in (1, 2, 6):
        L = random_layout(rng, 5, m)
        tau = rng.uniform(0.0, 1.0, 7)
        for j in range(L.n_intervals):
            b = L.basis(j, tau, 3)
            assert b.N.shape == (4, 7, 4) and b.dN_dT.shape == (4, 7, 4, 5)
            np.testing.assert_array_equal(b.ctrl, np.arange(j, j + 4))
            t = L.interval_start[j] + tau * L.interval_length[j]
            for r in range(4):
                ref = scipy_basis(L, t, r)
                scale = max(1.0, np.abs(ref).max())
                assert np.abs(b.N[r] - ref[:, b.ctrl]).max() <= 1e-12 * scale
                others = np.delete(ref, b.ctrl, axis=1)
                assert np.abs(others).max(initial=0.0) <= 1e-12 * scale


def test_basis_all_and_time_evaluation_agree_with_basis(rng):
    """basis_all and evaluation at times t give the same numbers as basis(j, tau)."""
    L = random_layout(rng, 3)
    tau = rng.uniform(0.0, 1.0, 5)
    ba = L.basis_all(tau, 3)
    P = rng.normal(size=(L.n_ctrl, 2))
    for j in range(L.n_intervals):
        b = L.basis(j, tau, 3)
        np.testing.assert_allclose(ba.N[:, j], b.N, rtol=0, atol=1e-12 * np.abs(b.N).max())
        np.testing.assert_allclose(ba.dN_dT[:, j], b.dN_dT, rtol=0, atol=1e-12 * np.abs(b.dN_dT).max())
        np.testing.assert_array_equal(ba.ctrl[j], b.ctrl)
        t = L.interval_start[j] + tau * L.interval_length[j]
        qt = L.evaluate(P, t, 3)
        qj = L.evaluate(P, (j, tau), 3)
        np.testing.assert_allclose(qt, qj, rtol=1e-10, atol=1e-10 * np.abs(qj).max())


def test_partition_of_unity(rng):
    """The active basis functions sum to one and their derivatives sum to zero on every interval."""
    L = random_layout(rng, 4)
    tau = np.linspace(0.0, 1.0, 11)
    ba = L.basis_all(tau, 3)
    np.testing.assert_allclose(ba.N[0].sum(-1), 1.0, rtol=0, atol=1e-14)
    for r in (1, 2, 3):
        assert np.abs(ba.N[r].sum(-1)).max() <= 1e-11 * np.abs(ba.N[r]).max()
    np.testing.assert_allclose(ba.dN_dT[0].sum(-2), 0.0, atol=1e-12)


def test_c2_continuity_across_interval_and_phase_boundaries(rng):
    """Value, velocity and acceleration agree from both sides of every boundary; jerk may jump."""
    L = random_layout(rng, 4)
    P = rng.normal(size=(L.n_ctrl, 3))
    jumps = []
    for j in range(L.n_intervals - 1):
        left = L.evaluate(P, (j, np.array([1.0])), 3)[:, 0]
        right = L.evaluate(P, (j + 1, np.array([0.0])), 3)[:, 0]
        for r in range(3):
            scale = max(1.0, np.abs(left[r]).max())
            assert np.abs(left[r] - right[r]).max() <= 1e-11 * scale, (j, r)
        jumps.append(np.abs(left[3] - right[3]).max())
    assert max(jumps) > 1e-3  # the jerk is genuinely discontinuous for random control points


def test_dN_dT_matches_finite_differences(rng):
    """The duration derivative of the basis at fixed (j, tau) matches central differences."""
    T = rng.uniform(0.3, 2.0, 5)
    L = SplineLayout(T, 3)
    tau = rng.uniform(0.0, 1.0, 4)
    for j in range(L.n_intervals):
        fd = central_difference(lambda T_: L.with_durations(T_).basis(j, tau, 3).N, T)
        assert_jacobian_close(L.basis(j, tau, 3).dN_dT, fd, rtol=1e-6, name=f"dN_dT interval {j}")


def test_evaluate_duration_jacobian_matches_finite_differences(rng):
    """The duration Jacobian of evaluate at fixed (j, tau) matches central differences."""
    T = rng.uniform(0.3, 2.0, 4)
    L = SplineLayout(T, 6)
    P = rng.normal(size=(L.n_ctrl, 3))
    tau = rng.uniform(0.0, 1.0, 6)
    for j in (0, 1, 5, 6, 11, 12, L.n_intervals - 1):
        ev = L.evaluate_jacobians(P, (j, tau), 3)
        fd = central_difference(lambda T_: L.with_durations(T_).evaluate(P, (j, tau), 3), T)
        assert ev.dq_dT.shape == (4, 6, 3, 4)
        assert_jacobian_close(ev.dq_dT, fd, rtol=1e-6, name=f"dq_dT interval {j}")


def test_evaluate_control_point_jacobian_is_the_basis(rng):
    """dq/dP returned as the basis reproduces the dense Jacobian of the (linear) evaluation."""
    L = random_layout(rng, 2)
    P = rng.normal(size=L.n_ctrl)
    t = rng.uniform(0.0, L.total_time, 9)
    ev = L.evaluate_jacobians(P, t, 3)
    dense = np.zeros((4, 9, L.n_ctrl))
    np.put_along_axis(dense, np.broadcast_to(ev.ctrl, (4, 9, 4)), ev.N, axis=2)
    fd = central_difference(lambda P_: L.evaluate(P_, t, 3), P)
    assert_jacobian_close(dense, fd, rtol=1e-7)
    np.testing.assert_allclose(ev.q, np.einsum("rsn,n->rs", dense, P), rtol=1e-12, atol=1e-12)


def test_derivative_ctrl_jacobians_match_finite_differences(rng):
    """The P and duration Jacobians of derivative_ctrl match central differences for orders 0-3."""
    T = rng.uniform(0.3, 2.0, 3)
    L = SplineLayout(T, 4)
    P = rng.normal(size=(L.n_ctrl, 2))
    for r in range(4):
        d = L.derivative_ctrl(P, r)
        assert d.R.shape == (L.n_ctrl - r, 2) and d.dR_dP.shape == (L.n_ctrl - r, L.n_ctrl)
        fd_T = central_difference(lambda T_: L.with_durations(T_).derivative_ctrl(P, r).R, T)
        assert_jacobian_close(d.dR_dT, fd_T, rtol=1e-6, name=f"dR_dT order {r}")
        np.testing.assert_allclose(d.dR_dP @ P, d.R, rtol=1e-12, atol=1e-12 * np.abs(d.R).max())
        fd_P = central_difference(lambda p: L.derivative_ctrl(p, r).R, P[:, 0])
        assert_jacobian_close(d.dR_dP.toarray(), fd_P, rtol=1e-7, name=f"dR_dP order {r}")


def test_derivative_ctrl_defines_the_derivative_spline(rng):
    """The derivative control points with their knots reproduce scipy's derivative spline."""
    L = random_layout(rng, 3)
    P = rng.normal(size=(L.n_ctrl, 2))
    t = rng.uniform(0.0, L.total_time, 50)
    q = L.evaluate(P, t, 3)
    for r in range(4):
        d = L.derivative_ctrl(P, r)
        ref = BSpline(d.knots, d.R, 3 - r)(t)
        np.testing.assert_allclose(ref, q[r], rtol=1e-10, atol=1e-10 * np.abs(q[r]).max())


def test_derivative_control_points_bound_the_derivative(rng):
    """Dense sampling of q' and q'' never leaves the [min, max] of their control points (convex hull)."""
    L = random_layout(rng, 4)
    P = rng.normal(size=(L.n_ctrl, 3))
    tau = np.linspace(0.0, 1.0, 200)
    ba = L.basis_all(tau, 2)
    q = np.einsum("rjsc,jci->rjsi", ba.N, P[ba.ctrl])  # (3, J, 200, ndof)
    for r in (0, 1, 2):
        R = L.derivative_ctrl(P, r).R
        slack = 1e-12 * np.abs(R).max()
        assert np.all(q[r].max(axis=(0, 1)) <= R.max(axis=0) + slack), r
        assert np.all(q[r].min(axis=(0, 1)) >= R.min(axis=0) - slack), r


def test_interpolate_waypoints_passes_through_at_rest(rng):
    """interpolate_waypoints passes through the waypoints with zero velocity and acceleration at both ends."""
    L = random_layout(rng, 5)
    Q = rng.normal(size=(6, 4))
    P = interpolate_waypoints(L, Q)
    assert P.shape == (L.n_ctrl, 4)
    q = L.evaluate(P, L.phase_start, 2)
    np.testing.assert_allclose(q[0], Q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(q[1:, [0, -1]], 0.0, rtol=0, atol=1e-10)
    # a single DoF given as a 1-D column gives the same trajectory
    np.testing.assert_allclose(interpolate_waypoints(L, Q[:, 1]), P[:, 1], rtol=1e-9, atol=1e-9)


def test_interpolate_waypoints_minimizes_curvature(rng):
    """Feasible perturbations (null space of the constraints) never decrease the integral of q''^2."""
    L = random_layout(rng, 2, 6)
    Q = rng.normal(size=3)
    P = interpolate_waypoints(L, Q)
    x, w = gauss_legendre(2)

    def curvature(P_):
        N2 = L.basis_all(x, 2)
        q2 = np.einsum("jsc,jc->js", N2.N[2], P_[N2.ctrl])
        return float(np.sum(L.interval_length * (q2**2 @ w)))

    # constraints: waypoint values, and rest ends (p0 = p1 = p2, last three equal: q' = q'' = 0)
    A = np.zeros((L.n_phases + 5, L.n_ctrl))
    for i, t in enumerate(L.phase_start):
        b = L.basis(*L.locate(t), 0)
        A[i, b.ctrl] = b.N[0, 0]
    A[-4, [0, 1]] = A[-3, [1, 2]] = A[-2, [-1, -2]] = A[-1, [-2, -3]] = [1.0, -1.0]
    _, s, Vt = np.linalg.svd(A)
    Z = Vt[np.sum(s > 1e-10) :]
    c0 = curvature(P)
    for z in Z:
        assert curvature(P + 1e-3 * z) >= c0 - 1e-12 * c0


def test_interpolate_waypoints_at_rest_at_every_waypoint_fits_data(rng):
    """rest_at_waypoints stops at every waypoint; with data the spline follows it (a smooth curve through the same
    waypoints is reproduced far better than by the curvature-minimizing interpolation)."""
    L = SplineLayout([1.0, 0.7, 1.3], 6)
    f = lambda t: np.sin(2.0 * t) + 0.3 * t**2                                   # noqa: E731
    # a curve at rest at the phase boundaries: f composed with a smooth-step time map per phase
    def curve(t):
        k = np.clip(np.searchsorted(L.phase_start, t, side="right") - 1, 0, 2)
        s = (t - L.phase_start[k]) / L.durations[k]
        s = s**3 * (10 - 15 * s + 6 * s**2)
        return f(L.phase_start[k] + s * L.durations[k])
    Q = curve(L.phase_start)
    P0 = interpolate_waypoints(L, Q, rest_at_waypoints=True)
    q = L.evaluate(P0, L.phase_start, 2)
    np.testing.assert_allclose(q[0], Q, atol=1e-10)
    np.testing.assert_allclose(q[1:], 0.0, atol=1e-9)
    t = np.linspace(0, L.total_time, 200)[1:-1]
    P = interpolate_waypoints(L, Q, rest_at_waypoints=True, data=(t, curve(t)))
    q = L.evaluate(P, L.phase_start, 2)
    np.testing.assert_allclose(q[0], Q, atol=1e-10)
    np.testing.assert_allclose(q[1:], 0.0, atol=1e-9)
    err = np.abs(L.evaluate(P, t, 0)[0] - curve(t)).max()
    err0 = np.abs(L.evaluate(P0, t, 0)[0] - curve(t)).max()
    assert err < 0.03 * err0, (err, err0)          # 0.017 vs 0.86 (3 free control points per phase)


def test_interpolate_waypoints_with_too_few_intervals_raises():
    """Rest conditions at both ends cannot be met with fewer than 3 intervals in a single phase."""
    with pytest.raises(ValueError, match="too few"):
        interpolate_waypoints(SplineLayout([1.0], 2), [0.0, 1.0])


def test_hold_constant_is_constant(rng):
    """hold_constant gives control points of a constant trajectory (scalar and per-DoF values)."""
    L = random_layout(rng, 2)
    t = rng.uniform(0.0, L.total_time, 5)
    q = L.evaluate(hold_constant(L, 0.7), t, 3)
    np.testing.assert_allclose(q[0], 0.7, rtol=1e-14)
    np.testing.assert_allclose(q[1:], 0.0, atol=1e-10)
    assert hold_constant(L, [1.0, 2.0]).shape == (L.n_ctrl, 2)


def test_gauss_legendre_integrates_on_unit_interval():
    """gauss_legendre(n) integrates tau^k exactly on [0, 1] for k <= 2n - 1."""
    for n in (1, 2, 3, 5):
        x, w = gauss_legendre(n)
        assert x.shape == w.shape == (n,) and np.all((x > 0) & (x < 1))
        for k in range(2 * n):
            assert abs(w @ x**k - 1.0 / (k + 1)) < 1e-14


def test_jerk_squared_integral_is_exact_with_gauss(rng):
    """The integral of jerk^2 from 1-point Gauss per interval equals the exact piecewise-constant sum."""
    L = random_layout(rng, 3)
    P = rng.normal(size=L.n_ctrl)
    x, w = gauss_legendre(1)
    ba = L.basis_all(x, 3)
    jerk = np.einsum("jsc,jc->js", ba.N[3], P[ba.ctrl])
    gauss = np.sum(L.interval_length * (jerk**2 @ w))
    R3 = L.derivative_ctrl(P, 3).R  # degree-0 spline: the jerk on each interval
    np.testing.assert_allclose(gauss, np.sum(L.interval_length * R3**2), rtol=1e-12)


@pytest.mark.parametrize("bad", [0.0, -0.5, np.nan, np.inf])
def test_invalid_duration_raises_infeasible_naming_the_phase(bad):
    """A non-positive or non-finite duration raises InfeasibleError naming the phase and the value."""
    expected = r"phase 2 has duration " + str(bad).replace(".", r"\.").replace("-", r"\-")
    with pytest.raises(InfeasibleError, match=expected):
        SplineLayout([1.0, 0.4, bad, 2.0])


def test_programmer_errors_raise_value_error():
    """Bad intervals_per_phase, control-point shapes and derivative orders raise ValueError."""
    with pytest.raises(ValueError):
        SplineLayout([1.0], 0)
    with pytest.raises(ValueError):
        SplineLayout([])
    L = SplineLayout([1.0, 1.0], 3)
    with pytest.raises(ValueError):
        L.evaluate(np.zeros(L.n_ctrl + 1), np.array([0.5]))
    with pytest.raises(ValueError):
        L.derivative_ctrl(np.zeros(L.n_ctrl), 4)
    with pytest.raises(ValueError):
        L.basis(L.n_intervals, np.array([0.5]))
