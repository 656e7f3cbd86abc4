"""Interval polynomial bounds: interpolation, Bernstein convex hull, equality coefficients."""

import numpy as np
import pytest

from pipeline.sip.interval_bounds import interval_polynomial, lobatto_nodes, monomial_to_bernstein

TAU_DENSE = np.linspace(0.0, 1.0, 2001)


@pytest.mark.parametrize("order", [2, 3, 5, 7])
def test_polynomials_up_to_the_order_are_reproduced_exactly(order):
    """A polynomial of degree <= n is its own interpolant (values and monomial coefficients)."""
    rng = np.random.default_rng(order)
    poly = interval_polynomial(order)
    c = rng.normal(size=(order + 1, 3))
    g = np.vander(poly.tau, order + 1, increasing=True) @ c
    assert np.allclose(poly.monomial(g), c, atol=1e-10)
    dense = np.vander(TAU_DENSE, order + 1, increasing=True) @ c
    assert np.allclose(poly.evaluate(g, TAU_DENSE), dense, atol=1e-10)


@pytest.mark.parametrize("order", [3, 5, 8])
def test_bernstein_coefficients_bound_the_polynomial_on_the_whole_interval(order):
    """Convex hull: min(b) <= p(tau) <= max(b) at 2001 samples, for 200 random polynomials."""
    rng = np.random.default_rng(10 + order)
    poly = interval_polynomial(order)
    g = rng.normal(size=(order + 1, 200)) * 10.0
    b = poly.bernstein(g)
    p = poly.evaluate(g, TAU_DENSE)
    assert np.all(p <= b.max(axis=0) + 1e-9)
    assert np.all(p >= b.min(axis=0) - 1e-9)
    # and the end coefficients are exact: the Lobatto nodes include both ends
    assert np.allclose(b[0], g[0]) and np.allclose(b[-1], g[-1])


def test_bernstein_matrix_matches_the_definition():
    """sum_i b_i C(n,i) tau^i (1-tau)^(n-i) reproduces the monomial polynomial."""
    n = 5
    rng = np.random.default_rng(3)
    c = rng.normal(size=n + 1)
    b = monomial_to_bernstein(n) @ c
    from math import comb

    bern = sum(b[i] * comb(n, i) * TAU_DENSE**i * (1 - TAU_DENSE) ** (n - i) for i in range(n + 1))
    assert np.allclose(bern, np.polynomial.polynomial.polyval(TAU_DENSE, c), atol=1e-12)


def test_remainder_decreases_with_the_order_on_a_smooth_function():
    """Interpolating exp(sin(3 tau)) at Lobatto nodes: the max error drops ~10x per 2 orders (n = 5: 0.038)."""
    f = lambda t: np.exp(np.sin(3 * t))  # noqa: E731
    errors = []
    for n in (3, 5, 7, 9):
        poly = interval_polynomial(n)
        errors.append(np.max(np.abs(poly.evaluate(f(poly.tau), TAU_DENSE) - f(TAU_DENSE))))
    assert all(a > b for a, b in zip(errors, errors[1:]))
    assert errors[1] < 0.05 and errors[3] < 1e-3


def test_equality_coefficients_vanish_only_for_low_order_motion():
    """c_0..c_Ne vanish for g = tau^(Ne+1) and not for g = tau^Ne."""
    poly = interval_polynomial(5)
    Ne = 2
    assert np.allclose(poly.monomial(poly.tau ** (Ne + 1), upto=Ne), 0.0, atol=1e-12)
    assert not np.allclose(poly.monomial(poly.tau**Ne, upto=Ne), 0.0, atol=1e-6)


def test_jacobian_passes_through_the_linear_map():
    """db/dP = B @ dg/dP(nodes): checked on g(tau; P) = P0 sin(P1 tau) by finite differences."""
    from fd import assert_jacobian_close, central_difference

    poly = interval_polynomial(5)

    def g_nodes(P):
        return P[0] * np.sin(P[1] * poly.tau)

    P = np.array([1.3, 2.1])
    dg = np.stack([np.sin(P[1] * poly.tau), P[0] * poly.tau * np.cos(P[1] * poly.tau)], axis=1)  # (6, 2)
    J = poly.to_bernstein @ dg
    assert_jacobian_close(J, central_difference(lambda p: poly.bernstein(g_nodes(p)), P), rtol=1e-7)


def test_lobatto_nodes_include_the_ends():
    """Nodes are increasing from 0 to 1."""
    t = lobatto_nodes(5)
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.0) and np.all(np.diff(t) > 0)
