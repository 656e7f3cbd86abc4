"""Second derivatives (pipeline.sip.second_order and SipProblem's exact Hessian) against the Pinocchio kernel and finite
differences of its exact first derivatives."""

import numpy as np
import pytest
import scipy.sparse as sp

from fd import assert_rows_curvature_matches


@pytest.fixture(scope="module")
def sitting():
    from pipeline.trajectory.plan import phase_kernels
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario

    sc = load_scenario("sit_on_chair")
    robot = load_robot(sc.robot)
    return sc, robot, phase_kernels(sc, robot, fixed_rates=True, hold_constants=True)   # the SIP's rows


def _sample(robot, kernel, rng):
    nv = robot.nv
    q = np.zeros(nv)
    q[2] = 0.6
    q[3:6] = rng.uniform(-0.3, 0.3, 3)
    q[6:] = rng.uniform(-0.4, 0.4, nv - 6)
    return np.concatenate([q, rng.normal(size=nv), rng.normal(size=nv), rng.uniform(0.5, 2.0, kernel.nc)])


@pytest.mark.parametrize("phase, share", [(0, "beta"), (5, "beta"), (9, "beta"), (5, "gamma")])
def test_mirror_matches_the_kernel_and_its_hessian_its_jacobians(sitting, phase, share):
    """The CasADi mirror gives the kernel's torques, forces, friction (on the friction forces of the share
    parametrization) and residuals to round-off at a random sample (feet, seat and wrist contacts, with constant
    components), and its Hessian of a random linear functional equals central differences of the kernel's exact
    Jacobians contracted with the same weights."""
    from pipeline.model.dynamics import DynamicsKernel
    from pipeline.sip.second_order import SampleHessian

    sc, robot, kernels = sitting
    kern = kernels[phase] if share == "beta" else DynamicsKernel(robot, kernels[phase].contacts, share=share)
    sh = SampleHessian(kern)
    rng = np.random.default_rng(phase)
    z = _sample(robot, kern, rng)
    nv = robot.nv

    def kernel_at(zz):
        return kern.evaluate(zz[None, :nv], zz[None, nv:2 * nv], zz[None, 2 * nv:3 * nv], zz[None, 3 * nv:])

    se = kernel_at(z)
    tau, F, fric, res, Ff = (np.asarray(o).ravel() for o in sh.values(z))
    np.testing.assert_allclose(Ff, se.friction_force.value[0], rtol=0, atol=1e-9 * max(1.0, np.abs(Ff).max()))
    np.testing.assert_allclose(tau, se.torque.value[0], rtol=0, atol=1e-9 * max(1.0, np.abs(tau).max()))
    np.testing.assert_allclose(F, se.force.value[0], rtol=0, atol=1e-9 * max(1.0, np.abs(F).max()))
    np.testing.assert_allclose(fric, se.friction.value[0], rtol=0, atol=1e-9 * max(1.0, np.abs(fric).max()))
    # the orientation residual is log3's third-order series, off at these large angles (theta ~ 0.5 rad): the
    # other rows here, the orientation rows near the identity in the next test
    rot = [r for r, name in enumerate(kern.contact_rows) if name.split(".")[-1] in ("roll", "pitch", "yaw")]
    other = np.setdiff1d(np.arange(res.size), rot)
    np.testing.assert_allclose(res[other], se.contact.value[0][other], rtol=0, atol=1e-12)
    mt, nu, mr = rng.normal(size=30), rng.normal(size=sh.n_force), rng.normal(size=sh.n_res)

    def grad(zz):
        s = kernel_at(zz)
        return s.torque.jac[0].T @ mt + s.friction_force.jac[0].T @ nu + s.contact.jac[0].T @ mr

    H = sh.hessian(z[None], mt[None], nu[None], mr[None])[0]
    Hfd = np.empty_like(H)
    for i in range(z.size):
        e = np.zeros(z.size)
        e[i] = 1e-6
        Hfd[:, i] = (grad(z + e) - grad(z - e)) / 2e-6
    if rot:                     # the series' curvature differs from log3's at this large angle: compare without it
        mr_rot = np.zeros_like(mr)
        mr_rot[rot] = mr[rot]
        H -= sh.hessian(z[None], 0 * mt[None], 0 * nu[None], mr_rot[None])[0]

        def grad_rot(zz):
            return kernel_at(zz).contact.jac[0].T @ mr_rot

        for i in range(z.size):
            e = np.zeros(z.size)
            e[i] = 1e-6
            Hfd[:, i] -= (grad_rot(z + e) - grad_rot(z - e)) / 2e-6
    scale = np.abs(Hfd).max()
    assert np.abs(H - H.T).max() <= 1e-12 * scale
    assert np.abs(H - Hfd).max() <= 1e-6 * scale, np.abs(H - Hfd).max() / scale


def test_point_hessian_closed_form_matches_casadi_on_every_joint(sitting):
    """PointHessian's closed form (n x z_i) . u_k against CasADi's second derivatives of n . p(q) on the mirror's
    kinematics, for a point on every joint (the waist's prismatic and revolute root included), at random
    postures; a planted error in one entry is seen."""
    import casadi as ca

    from pipeline.sip.second_order import PointHessian, _kinematics

    _, _, kernels = sitting
    model = kernels[0].model
    ph = PointHessian(model)
    q, r, n = ca.SX.sym("q", model.nv), ca.SX.sym("r", 3), ca.SX.sym("n", 3)
    oR, op, _ = _kinematics(model, q)
    rng = np.random.default_rng(3)
    worst = 0.0
    for j in range(1, model.njoints):
        ref = ca.Function("ref", [q, r, n], [ca.hessian(ca.dot(n, op[j] + oR[j] @ r), q)[0]])
        qq, rr, nn = rng.uniform(-0.5, 0.5, model.nv), rng.normal(size=3) * 0.1, rng.normal(size=3)
        H, H_ref = ph(j, qq, rr, nn), np.asarray(ref(qq, rr, nn))
        worst = max(worst, float(np.max(np.abs(H - H_ref))))
    assert worst < 1e-12
    H[-1, -2] += 1e-6
    assert np.max(np.abs(H - H_ref)) > 1e-7
    assert not ph(0, qq, rr, nn).any()


def test_orientation_series_matches_log3_near_the_identity(sitting):
    """Within the contact tolerance of the held orientation (5e-4 rad) the mirror's residual is log3's to 1e-12."""
    from pipeline.sip.second_order import SampleHessian

    sc, robot, kernels = sitting
    kern = kernels[0]
    sh = SampleHessian(kern)
    from pipeline.initial.guess import initial_plan

    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    layout = plan.layout()
    b = layout.basis(0, np.array([0.5]), 2)
    X = np.einsum("rsc,sci->rsi", b.N, plan.ctrl[b.ctrl][None])
    z = np.concatenate([X[0, 0], X[1, 0], X[2, 0], plan.beta[0][:, 0]])
    se = kern.evaluate(X[0], X[1], X[2], plan.beta[0][:, 0][None])
    res = np.asarray(sh.values(z)[3]).ravel()
    assert np.abs(se.contact.value[0]).max() < 1e-3
    np.testing.assert_allclose(res, se.contact.value[0], rtol=0, atol=1e-12)


def test_sip_exact_hessian_matches_finite_differences_of_the_lagrangian_gradient():
    """SipProblem's "exact" Hessian of sigma f + lam . g (torque, friction, contact with the fixed components' rates,
    load_transfer, velocity and collision_knot rows; shift_weight has no region rows, and the interval minima, whose
    argmin term comes from differences in tau, have their own tests below) equals central differences of the exact Lagrangian gradient, durations included, on shift_weight; nothing lies
    outside the declared pattern."""
    from pipeline.initial.guess import initial_plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import SipOptions, SipProblem


    sc = load_scenario("shift_weight")           # the defaults: continuous load transfer, contact velocity rows
    robot = load_robot(sc.robot)
    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    prob = SipProblem(sc, robot, plan, SipOptions(hessian="exact"))
    assert prob.family_sizes()["load_transfer"] > 0
    rng = np.random.default_rng(0)
    free = np.flatnonzero(prob.x_lb < prob.x_ub)
    x = prob.pack(plan) + 1e-3 * rng.normal(size=prob.n) * (prob.x_lb < prob.x_ub)
    lam = rng.normal(size=prob.m)
    lam[prob.col_first:prob.knot_first] = 0.0       # interval minima: see test_interval_minimum_curvature_...
    sigma = 0.7
    hr, hc = prob.hessian_structure()
    H = sp.coo_matrix((prob.hessian_values(x, sigma, lam), (hr, hc)), shape=(prob.n, prob.n)).toarray()
    H = H + np.triu(H, 1).T
    r, c = prob.jacobian_structure()

    def grad_lagrangian(y):
        J = sp.csr_matrix((prob.jacobian_values(y), (r, c)), shape=(prob.m, prob.n))
        return sigma * prob.gradient(y) + J.T @ lam

    cols = np.concatenate([rng.choice(free, 60, replace=False), prob.vars.durations])
    cols = np.unique(cols[np.isin(cols, free)])
    step = 1e-5    # the gradient's entries reach ~6e3: its round-off over 2 h is ~1e-6 at h = 1e-6, 1e-7 at 1e-5
    for i in cols:
        e = np.zeros(prob.n)
        e[i] = step
        col = (grad_lagrangian(x + e) - grad_lagrangian(x - e)) / (2 * step)
        scale = max(1.0, np.abs(col).max())
        np.testing.assert_allclose(H[free, i], col[free], rtol=0, atol=1e-6 * scale,
                                   err_msg=f"Hessian column {i}")


def test_saturation_is_smooth_and_conservative():
    """The collision rows' saturation: continuous with a continuous slope at both joins, never above d, equal to d
    below A - e and constant beyond A."""
    from pipeline.sip.collision_rows import saturate

    d = np.linspace(0.0, 0.08, 80001)
    val, d1, d2 = saturate(d, 0.05, 0.01)
    assert np.all(val <= d + 1e-15)
    np.testing.assert_array_equal(val[d <= 0.04], d[d <= 0.04])
    assert np.allclose(val[d >= 0.05], 0.045, rtol=0, atol=1e-15) and np.all(d1[d >= 0.05] == 0.0)
    assert np.abs(np.diff(val)).max() <= 1.0001 * (d[1] - d[0])            # no jump
    assert np.abs(np.diff(d1)).max() <= 1.0001 * (d[1] - d[0]) / 0.01     # slope Lipschitz: 1 / e
    np.testing.assert_allclose(np.gradient(val, d)[1:-1], d1[1:-1], atol=2e-3)


def test_knot_row_curvature_matches_finite_differences_for_a_foot_over_the_floor():
    """A sphere against the floor is the exact case of the collision rows' curvature model (fixed witness points,
    constant normal): the Hessian of lam . g over the floor knot rows of shift_weight's swing foot equals central
    differences of the exact Lagrangian gradient."""
    from pipeline.initial.guess import initial_plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import SipOptions, SipProblem

    sc = load_scenario("shift_weight")
    robot = load_robot(sc.robot)
    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    prob = SipProblem(sc, robot, plan, SipOptions(hessian="exact"))
    rng = np.random.default_rng(1)
    x = prob.pack(plan) + 1e-3 * rng.normal(size=prob.n) * (prob.x_lb < prob.x_ub)
    prob.constraints(x)
    d = prob.collision_knots.state(prob.evaluation(x).at).value      # the knot distances [m]
    floor = np.array(["floor" in prob.collision.names[p] for p in prob.knot_pair]) & (d < 0.03)
    assert floor.sum() >= 2, d
    lam = np.zeros(prob.m)
    lam[prob.knot_first + np.flatnonzero(floor)] = rng.uniform(-2.0, -0.5, floor.sum())
    hr, hc = prob.hessian_structure()
    H = sp.coo_matrix((prob.hessian_values(x, 0.0, lam), (hr, hc)), shape=(prob.n, prob.n)).toarray()
    H = H + np.triu(H, 1).T
    r, c = prob.jacobian_structure()

    def grad(y):
        J = sp.csr_matrix((prob.jacobian_values(y), (r, c)), shape=(prob.m, prob.n))
        return J.T @ lam

    free = np.flatnonzero(prob.x_lb < prob.x_ub)
    touched = np.flatnonzero(np.abs(H).sum(axis=0) > 0)
    assert touched.size > 0
    cols = np.unique(np.concatenate([rng.choice(touched, min(40, touched.size), replace=False),
                                     prob.vars.durations]))
    for i in cols[np.isin(cols, free)]:
        e = np.zeros(prob.n)
        e[i] = 1e-6
        col = (grad(x + e) - grad(x - e)) / 2e-6
        np.testing.assert_allclose(H[free, i], col[free], rtol=0, atol=1e-6 * max(1.0, np.abs(col).max()),
                                   err_msg=f"Hessian column {i}")


@pytest.fixture(scope="module")
def sitting_problem():
    """sit_on_chair's SIP at its import plan, exact Hessian, golden section to 1e-10 (smooth refined minima)."""
    from pipeline.initial.guess import initial_plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import SipOptions, SipProblem

    sc = load_scenario("sit_on_chair")
    robot = load_robot(sc.robot)
    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    prob = SipProblem(sc, robot, plan, SipOptions(hessian="exact"))
    prob.collision.tau_tolerance = 1e-10
    return sc, plan, prob


def test_region_row_curvature_matches_finite_differences(sitting_problem):
    """The region rows (sit_on_chair's wrists: in-plane coordinates of the pads where they land on the table): the
    Hessian of lam . g along random directions equals central differences of the exact Jacobian's J^T lam."""
    _, plan, prob = sitting_problem
    assert len(prob.regions) >= 1
    rng = np.random.default_rng(6)
    x = prob.pack(plan)
    lam = np.zeros(prob.m)
    lam[prob.region_first: prob.region_first + 2 * len(prob.regions)] = rng.uniform(-2.0, 2.0, 2 * len(prob.regions))
    assert_rows_curvature_matches(prob, x, lam, rng)


def test_interval_minimum_curvature_includes_the_argmin_motion(sitting_problem):
    """The collision rows of interior interval minima (sit_on_chair's import plan: hands and forearms over the
    table, a thigh over the seat): d' H d of lam . g equals the second differences of the refined minima
    themselves (golden section to 1e-10), the argmin's motion included, where the minimum is smooth: those
    differences converged (the same at two steps) and no kink in tau at tau* (a witness changing features there,
    where the model leaves the argmin at the kink). Fixed at tau* (no argmin term), the curvature is far off."""
    from pipeline.trajectory.bspline import SplineLayout
    from pipeline.sip.problem import COLLISION_SCALE, SATURATION_BLEND

    sc, plan, prob = sitting_problem
    cm = prob.collision
    x = prob.pack(plan)
    prob.constraints(x)
    m = prob.collision_minima.state(prob.evaluation(x).at)            # the interval minima
    A = sc.sip.activation_distance
    entries = np.flatnonzero(m.active & (m.tau > 0.05) & (m.tau < 0.95) & (m.value < A - SATURATION_BLEND))
    assert entries.size >= 5, entries.size
    rng = np.random.default_rng(5)
    free = np.flatnonzero(prob.x_lb < prob.x_ub)
    d = np.zeros(prob.n)
    d[free] = rng.normal(size=free.size)
    d /= np.linalg.norm(d)

    def minimum(y, e):
        pl = prob.unpack(y)
        r = cm.interval_minima(pl.ctrl, SplineLayout(pl.durations, prob.intervals_per_phase),
                               intervals=[m.interval[e]], pairs=[m.pair[e]], gradients=False)
        return r.value[0]

    def at_tau(y, e):
        pl = prob.unpack(y)
        lay = SplineLayout(pl.durations, prob.intervals_per_phase)
        q = lay.evaluate(pl.ctrl, (int(m.interval[e]), np.array([m.tau[e]])), 0)[0][0]
        return cm.pair_distances(q).value[m.pair[e]]

    def kink_in_tau(e):
        # a witness changing features at tau*: the second differences in tau at h and 2 h differ (x2 for a V)
        lay = SplineLayout(plan.durations, prob.intervals_per_phase)
        taus = m.tau[e] + np.array([-2e-3, -1e-3, 1e-3, 2e-3])
        qs = lay.evaluate(plan.ctrl, (int(m.interval[e]), taus), 0)[0]
        v = [cm.pair_distances(q).value[m.pair[e]] for q in qs]
        c1, c2 = (v[1] - 2 * m.value[e] + v[2]) / 1e-6, (v[0] - 2 * m.value[e] + v[3]) / 4e-6
        return abs(c1 - c2) > 0.2 * max(abs(c2), 1e-6)

    smooth, fd_min, fd_fixed = [], [], []
    for e in entries:
        v0 = m.value[e]
        if kink_in_tau(e):
            continue
        s1, s2 = ((minimum(x + h * d, e) - 2 * v0 + minimum(x - h * d, e)) / h**2 for h in (1e-3, 5e-4))
        if abs(s1 - s2) <= 1e-3 * max(abs(s2), 1e-3):
            smooth.append(e)
            fd_min.append(s2)
            fd_fixed.append((at_tau(x + 5e-4 * d, e) - 2 * v0 + at_tau(x - 5e-4 * d, e)) / 2.5e-7)
    assert len(smooth) >= 3, len(smooth)
    w = rng.uniform(-2.0, -0.5, len(smooth))
    lam = np.zeros(prob.m)
    lam[prob.col_first + np.array(smooth)] = w
    hr, hc = prob.hessian_values(x, 0.0, lam), prob.hessian_structure()
    H = sp.coo_matrix((hr, hc), shape=(prob.n, prob.n)).tocsr()
    dHd = d @ (H @ d + H.T @ d - H.diagonal() * d)
    expected = COLLISION_SCALE * float(w @ np.array(fd_min))
    fixed = COLLISION_SCALE * float(w @ np.array(fd_fixed))
    assert abs(dHd - expected) <= 2e-3 * abs(expected), (dHd, expected, fixed)
    assert abs(fixed - expected) >= 0.1 * abs(expected), (fixed, expected)


def test_unknown_hessian_option_is_a_clear_error():
    """An unknown ``SipOptions.hessian`` is refused with a one-line McsipError naming the valid ones."""
    from pipeline.errors import McsipError
    from pipeline.initial.guess import initial_plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import HESSIANS, SipOptions, SipProblem

    sc = load_scenario("shift_weight")
    robot = load_robot(sc.robot)
    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    with pytest.raises(McsipError) as err:
        SipProblem(sc, robot, plan, SipOptions(hessian="newton"))
    msg = str(err.value)
    assert "newton" in msg and all(h in msg for h in HESSIANS) and "\n" not in msg


def test_gauss_newton_cost_curvature_drops_only_the_torque_term():
    """SipOptions(cost_curvature="gauss-newton"): the exact Hessian minus the torque cost's tau . Hess tau term.
    With the multipliers zero, its control-point block is positive semi-definite where the exact one is not (the
    term the option drops is indefinite); the difference from the exact Hessian does not depend on the rows'
    multipliers (the constraint curvature is untouched); an unknown value is a clear error."""
    from pipeline.errors import McsipError
    from pipeline.initial.guess import initial_plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import SipOptions, SipProblem

    sc = load_scenario("shift_weight")
    robot = load_robot(sc.robot)
    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    exact = SipProblem(sc, robot, plan, SipOptions(hessian="exact"))
    gn = SipProblem(sc, robot, plan, SipOptions(hessian="exact", cost_curvature="gauss-newton"))
    x = exact.pack(plan)
    hr, hc = exact.hessian_structure()
    assert all(np.array_equal(a, b) for a, b in zip((hr, hc), gn.hessian_structure()))

    def dense(prob, sigma, lam):
        H = sp.coo_matrix((prob.hessian_values(x, sigma, lam), (hr, hc)), shape=(prob.n, prob.n)).toarray()
        return H + np.triu(H, 1).T

    ctrl = np.setdiff1d(np.flatnonzero(exact.x_lb < exact.x_ub), np.concatenate(
        [exact.vars.durations, np.concatenate(exact.vars.beta).ravel()]))
    zero = np.zeros(exact.m)
    He, Hg = dense(exact, 1.0, zero)[np.ix_(ctrl, ctrl)], dense(gn, 1.0, zero)[np.ix_(ctrl, ctrl)]
    ev_e, ev_g = np.linalg.eigvalsh(He), np.linalg.eigvalsh(Hg)
    assert ev_g[0] >= -1e-9 * ev_g[-1], ev_g[:3]
    assert ev_e[0] < -1e-6 * ev_e[-1], ev_e[:3]
    rng = np.random.default_rng(3)
    lam1, lam2 = rng.normal(size=exact.m), rng.normal(size=exact.m)
    d1 = dense(exact, 0.7, lam1) - dense(gn, 0.7, lam1)
    d2 = dense(exact, 0.7, lam2) - dense(gn, 0.7, lam2)
    np.testing.assert_allclose(d1, d2, rtol=0, atol=1e-9 * np.abs(d1).max())
    assert np.abs(d1).max() > 0
    with pytest.raises(McsipError, match="cost curvature"):
        SipProblem(sc, robot, plan, SipOptions(hessian="exact", cost_curvature="newton"))
