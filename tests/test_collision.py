"""Collision constraints: interval minima (golden section + a-posteriori check), Danskin gradients, coal vs fcl."""

import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from pipeline.bench.common import smooth_motion
from fd import assert_jacobian_close, central_difference
from pipeline.trajectory.bspline import SplineLayout
from pipeline.collision.distance import CollisionModel, a_posteriori, golden_section
from pipeline.collision.fcl_distance import FclDistance
from pipeline.model.robot import load_robot
from pipeline.scenario.schema import Pose, load_scenario

#: shift_weight with a ball (a `sphere` body, centre (0.45, -0.25, 0.15), radius 0.15 m) on the floor in front of the
#: right foot, paired with the right foot, shank and hand.
BALL = Path(__file__).resolve().parent / "scenarios" / "shift_weight_ball.yaml"
BALL_BODIES = ("r_foot", "r_shank", "r_hand")


@pytest.fixture(scope="module")
def robot():
    return load_robot("hrp2")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("sit_on_chair")


@pytest.fixture(scope="module")
def layout(scenario):
    return SplineLayout(scenario.duration_guesses(), scenario.sip.intervals_per_phase)




@pytest.fixture(scope="module")
def motion(robot, scenario, layout):
    return smooth_motion(robot, scenario, layout, seed=3, scale=0.25)


def dense_minima(cm, P, layout, j, n=200):
    """Dense sampling of every pair on interval j through the spline's own evaluation: (min, argmin tau)."""
    taus = np.linspace(0.0, 1.0, n)
    qs = layout.evaluate(P, (j, taus), 0)[0]  # (n, nv)
    D = np.array([cm.pair_distances(q).value for q in qs])  # (n, n_pairs)
    return D.min(axis=0), taus[D.argmin(axis=0)]


def test_interval_minimum_is_below_dense_sampling(robot, scenario, layout, motion):
    """Every refined interval minimum is <= all 200 dense samples of its interval and is attained at tau*."""
    cm = CollisionModel(robot, scenario, activation_distance=np.inf)  # refine every entry
    sel = np.arange(0, layout.n_intervals, 7)
    res = cm.interval_minima(motion, layout, intervals=sel)
    assert res.active.all() and res.stats.n_refined == res.value.size
    worst = -np.inf
    for j in sel:
        dmin, _ = dense_minima(cm, motion, layout, j)
        rows = np.nonzero(res.interval == j)[0]
        excess = res.value[rows] - dmin[res.pair[rows]]
        worst = max(worst, excess.max())
        bad = rows[np.argmax(excess)]
        assert excess.max() <= 1e-7, f"{res.entry_name(bad)}: minimum {res.value[bad]:.9f} > dense {excess.max():+.2e}"
        # the value is the distance at the reported argmin (not an arbitrary lower number)
        q_star = layout.evaluate(motion, (int(j), res.tau[rows[0]]), 0)[0, 0]
        assert res.value[rows[0]] == pytest.approx(cm.pair_distances(q_star).value[res.pair[rows[0]]], abs=1e-9)
    assert worst > -1e-3  # the refinement found the dense minima, not just something lower than the samples


def test_inactive_entries_keep_coarse_minimum_without_gradient(robot, scenario, layout, motion):
    """Entries whose coarse minimum is >= activation distance are flagged inactive with zero gradients."""
    cm = CollisionModel(robot, scenario)
    res = cm.interval_minima(motion, layout)
    act = res.active
    assert act.any() and (~act).any()
    assert np.all(res.value[~act] >= cm.activation_distance)
    assert np.all(res.value[act] < cm.activation_distance)
    assert not res.grad_ctrl[~act].any() and not res.grad_durations[~act].any()
    assert np.isnan(res.normal[~act]).all() and np.isfinite(res.normal[act]).all()
    # inactive: the argmin is one of the coarse samples
    samples = np.linspace(0.0, 1.0, cm.samples)
    assert np.all(np.min(np.abs(res.tau[~act, None] - samples[None]), axis=1) < 1e-15)
    np.testing.assert_array_equal(res.ctrl, res.interval[:, None] + np.arange(4))


def test_transition_entries_are_the_lift_off_and_touch_down_intervals(robot, scenario, layout, motion):
    """Swing-foot/floor entries at the ends of a swing phase are flagged as contact transitions."""
    cm = CollisionModel(robot, scenario)
    res = cm.interval_minima(motion, layout, gradients=False)
    p = cm.names.index("collision/r_foot-floor")
    m = layout.intervals_per_phase
    rows = res.pair == p
    # phase 2 is the first right-foot swing: r_foot-floor is checked in its 6 intervals only at first
    assert set(res.interval[rows & res.transition]) >= {2 * m, 3 * m - 1}
    assert not res.transition[rows & (res.interval == 2 * m + 2)].any()


def _interior_entries(cm, res, P, layout, per_kind=2):
    """Entries whose argmin is interior and unique, on a single primitive pair: ``per_kind`` robot-environment
    and self pairs, the most central argmins first."""
    n_env = len(cm.scenario.collision.robot_environment)
    chosen = {"env": [], "self": []}
    for e in np.argsort(np.abs(res.tau - 0.5)):
        kind = chosen["env" if res.pair[e] < n_env else "self"]
        if len(kind) == per_kind:
            continue
        if not (0.1 < res.tau[e] < 0.9) or res.fallback[e]:
            continue  # boundary argmin skipped: the argmin may leave the end under perturbation
        if len(cm._prims[res.pair[e]]) != 1:
            continue  # a min over two primitives can switch primitive under perturbation
        if "chair_leg" in cm.names[res.pair[e]]:
            continue  # GJK on a cylinder: ~1e-11 m noise, too much for 1e-6 steps (dd/dq covers them)
        j, p = int(res.interval[e]), int(res.pair[e])
        side = layout.evaluate(P, (j, res.tau[e] + np.array([-0.02, 0.02])), 0)[0]
        if not all(cm.pair_distances(q).value[p] > res.value[e] + 1e-8 for q in side):
            continue  # flat minimum (parallel faces): the argmin is not unique
        kind.append(int(e))
    return chosen["env"] + chosen["self"]


def test_gradients_match_finite_differences_at_interior_argmins(robot, scenario, layout, motion):
    """d min / d P (4 active control points) and d min / d T by Danskin equal central differences."""
    cm = CollisionModel(robot, scenario, activation_distance=np.inf, tau_tolerance=1e-9)
    sel = np.arange(1, layout.n_intervals, 5)
    res = cm.interval_minima(motion, layout, intervals=sel)
    entries = _interior_entries(cm, res, motion, layout)
    assert len(entries) == 4, [res.entry_name(e) for e in entries]
    T0 = np.array(layout.durations)
    for e in entries:
        j, p = int(res.interval[e]), int(res.pair[e])

        def f_ctrl(x, j=j, p=p):
            P2 = motion.copy()
            P2[j:j + 4] = x.reshape(4, -1)
            return cm.interval_minima(P2, layout, intervals=[j], pairs=[p], gradients=False).value[0]

        def f_dur(T, j=j, p=p):
            lay = SplineLayout(T, layout.intervals_per_phase)
            return cm.interval_minima(motion, lay, intervals=[j], pairs=[p], gradients=False).value[0]

        name = res.entry_name(e)
        J_fd = central_difference(f_ctrl, motion[j:j + 4].ravel(), eps=1e-6)
        assert_jacobian_close(res.grad_ctrl[e].ravel(), J_fd, rtol=1e-4, atol=1e-8, name=f"{name} d/dP")
        J_fd = central_difference(f_dur, T0, eps=1e-6)
        assert_jacobian_close(res.grad_durations[e], J_fd, rtol=1e-4, atol=1e-8, name=f"{name} d/dT")
        assert np.abs(res.grad_ctrl[e]).max() > 1e-3  # not a trivially vanishing gradient


def test_configuration_gradient_matches_finite_differences(robot, scenario):
    """n^T (J_b(p_b) - J_a(p_a)) at a configuration equals central differences of the pair distances."""
    cm = CollisionModel(robot, scenario)
    rng = np.random.default_rng(1)
    q = robot.half_sitting()
    q[robot.q_index] += rng.normal(scale=0.2, size=robot.q_index.size)
    out = cm.pair_distances(q, gradients=True)
    J_fd = central_difference(lambda x: cm.pair_distances(x).value, q, eps=1e-5)
    assert_jacobian_close(out.gradient, J_fd, rtol=1e-5, atol=1e-8, name="dd/dq")


def random_configurations(robot, n, seed):
    """Random in-limit joint angles, the waist between the table and the chair at varied heights."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = robot.half_sitting()
        q[robot.q_index] = rng.uniform(robot.lower, robot.upper)
        q[0], q[1] = rng.uniform(-0.5, 0.3), rng.uniform(-0.2, 0.2)
        q[2] += rng.uniform(-0.3, 0.05)
        q[3] = rng.uniform(-np.pi, np.pi)  # yaw
        q[4:6] = rng.uniform(-0.3, 0.3, 2)  # pitch, roll
        out.append(q)
    return out


def fcl_distances(fd, robot, q):
    pin.framesForwardKinematics(robot.model, robot.data, q)
    return fd.distances(fd.placements_from_pinocchio(robot.model, robot.data))


def test_coal_and_fcl_agree_on_every_pair(robot, scenario):
    """At 20 random configurations the coal and python-fcl distances of all 72 pairs agree to 1e-6 m."""
    cm, fd = CollisionModel(robot, scenario), FclDistance(robot.spec, scenario)
    assert fd.names == cm.names and len(cm.names) == 72
    D_coal, D_fcl = [], []
    for q in random_configurations(robot, 20, seed=11):
        D_coal.append(cm.pair_distances(q).value)
        D_fcl.append(fcl_distances(fd, robot, q))
    D_coal, D_fcl = np.array(D_coal), np.array(D_fcl)
    err = np.abs(D_coal - D_fcl)
    i, k = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= 1e-6, f"{cm.names[k]} at configuration {i}: coal {D_coal[i, k]:.9f}, fcl {D_fcl[i, k]:.9f}"
    # the sample covers contact-relevant distances of both signs on every kind of environment primitive
    assert (D_coal < 0).sum() > 20 and ((D_coal > 0) & (D_coal < 0.05)).sum() > 20
    legs = [k for k, n in enumerate(cm.names) if "chair_leg" in n]
    assert (D_coal[:, legs] < 0.1).any()


def test_penetration_gives_negative_distance_on_both_paths(robot, scenario, layout):
    """Feet sunk 5 cm into the floor: -0.05 m from coal, fcl, and the interval minimum of a swing phase."""
    cm, fd = CollisionModel(robot, scenario), FclDistance(robot.spec, scenario)
    q = robot.half_sitting()
    q[2] -= 0.05
    feet = [cm.names.index("collision/r_foot-floor"), cm.names.index("collision/l_foot-floor")]
    np.testing.assert_allclose(cm.pair_distances(q).value[feet], -0.05, atol=1e-9)
    np.testing.assert_allclose(fcl_distances(fd, robot, q)[feet], -0.05, atol=1e-9)
    P = np.tile(q, (layout.n_ctrl, 1))  # standing still, sunk
    res = cm.interval_minima(P, layout, pairs=feet)
    assert res.value.size > 0 and np.allclose(res.value, -0.05, atol=1e-9) and res.active.all()
    # a gradient pointing up: raising the waist by dz raises the distance by dz
    assert np.allclose(res.grad_ctrl[:, :, 2].sum(axis=1), 1.0, atol=1e-9)


def test_golden_section_finds_minimum_of_unimodal_function():
    """Lock-step golden section converges to each problem's minimizer within the tolerance."""
    centres = np.array([0.3, 0.55, 0.74])
    x, fx, it = golden_section(lambda idx, t: (t - centres[idx]) ** 2, np.full(3, 0.25), np.full(3, 0.75), 1e-8)
    np.testing.assert_allclose(x, centres, atol=1e-8)
    assert it == int(np.ceil(np.log(1e-8 / 0.5) / np.log((np.sqrt(5) - 1) / 2)))


def test_a_posteriori_check_catches_non_unimodal_bracket():
    """A narrow well at the coarse argmin, a broad one elsewhere: golden section misses the well, the check
    keeps the sample and flags it; on a unimodal function the refined value is kept."""

    def two_wells(t):
        return np.where(np.abs(t - 0.5) < 0.005, -0.01, 0.1 + (t - 0.7) ** 2)

    samples = np.linspace(0.0, 1.0, 5)
    f_s = two_wells(samples)
    i = int(np.argmin(f_s))
    assert samples[i] == 0.5
    x, fx, _ = golden_section(lambda idx, t: two_wells(t), [samples[i - 1]], [samples[i + 1]], 1e-6)
    assert fx[0] > f_s[i]  # golden section alone returns the broad well: wrong
    xf, ff, fallback = a_posteriori(x, fx, samples[[i]], f_s[[i]], np.array([True]))
    assert fallback[0] and xf[0] == 0.5 and ff[0] == -0.01

    def one_well(t):
        return (t - 0.45) ** 2

    f_s = one_well(samples)
    x, fx, _ = golden_section(lambda idx, t: one_well(t), [0.25], [0.75], 1e-6)
    xf, ff, fallback = a_posteriori(x, fx, samples[[2]], f_s[[2]], np.array([True]))
    assert not fallback[0] and ff[0] < f_s[2] and abs(xf[0] - 0.45) < 1e-6


def test_a_posteriori_check_catches_non_unimodal_distance_of_a_spinning_motion(robot, scenario, layout):
    """The waist spinning ~1.6 turns per interval past a chair leg gives two distance minima in a bracket: the
    model flags it, returns no more than the best coarse sample and, searching both half brackets, the
    dense minimum."""
    cm = CollisionModel(robot, scenario, activation_distance=np.inf)
    u = layout.knots
    greville = (u[1:-3] + u[2:-2] + u[3:-1]) / 3.0  # control points of the spline t -> t
    P = np.tile(robot.half_sitting(), (layout.n_ctrl, 1))
    P[:, 3] = 60.0 * greville  # yaw = 60 t [rad]
    P[:, 0] = -0.02 * greville  # x drifts slowly away from the table [m]
    p = cm.names.index("collision/r_foot-chair_leg_fr")
    res = cm.interval_minima(P, layout, pairs=[p])
    flagged = np.nonzero(res.fallback)[0]
    assert flagged.size >= 2
    samples = np.linspace(0.0, 1.0, cm.samples)
    improved = 0
    for e in flagged:
        j, name = int(res.interval[e]), res.entry_name(e)
        d_samples = [cm.pair_distances(q).value[p] for q in layout.evaluate(P, (j, samples), 0)[0]]
        i = int(np.argmin(d_samples))
        taus = np.linspace(samples[i - 1], samples[i + 1], 401)  # the bracket
        d = np.array([cm.pair_distances(q).value[p] for q in layout.evaluate(P, (j, taus), 0)[0]])
        assert np.count_nonzero((d[1:-1] < d[:-2]) & (d[1:-1] < d[2:])) >= 2, f"{name}: bracket is unimodal"
        assert res.value[e] <= min(d_samples), name
        assert res.value[e] <= d.min() + 1e-7, f"{name}: {res.value[e]:.6f} above the dense minimum {d.min():.6f}"
        improved += res.value[e] < min(d_samples) - 1e-6
    assert improved >= 1  # the half-bracket searches found minima the samples missed


def test_shift_weight_scenario_runs_on_both_paths(robot):
    """The small scenario: standing still, only the swing foot-floor entries are active, the phase-1 ends are
    transitions, and coal and fcl agree at half-sitting."""
    scen = load_scenario("shift_weight")
    cm, fd = CollisionModel(robot, scen), FclDistance(robot.spec, scen)
    lay = SplineLayout(scen.duration_guesses(), scen.sip.intervals_per_phase)
    q = robot.half_sitting()
    res = cm.interval_minima(np.tile(q, (lay.n_ctrl, 1)), lay)
    m = lay.intervals_per_phase
    assert res.grad_ctrl.shape == (res.value.size, 4, robot.nv) and res.grad_durations.shape == (res.value.size, 3)
    active = {(int(j), cm.names[p]) for j, p in zip(res.interval[res.active], res.pair[res.active])}
    assert active == {(j, "collision/r_foot-floor") for j in range(m, 2 * m)}
    assert set(res.interval[res.transition]) == {m, 2 * m - 1}
    np.testing.assert_allclose(fcl_distances(fd, robot, q), cm.pair_distances(q).value, atol=1e-9)


def near_ball_configurations(robot, n, seed):
    """Random joint angles (half-sitting +- 0.6 rad, clipped to the limits), the waist moved over the ball of
    :data:`BALL` and lowered by up to 0.45 m: the right foot, shank and hand apart from it, touching it or in it."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = robot.half_sitting()
        q[robot.q_index] = np.clip(q[robot.q_index] + rng.uniform(-0.6, 0.6, robot.q_index.size), robot.lower,
                                   robot.upper)
        q[0], q[1] = rng.uniform(0.0, 0.45), rng.uniform(-0.15, 0.25)
        q[2] += rng.uniform(-0.45, 0.0)
        out.append(q)
    return out


def analytic_sphere_distance(robot, q, body, centre, radius):
    """(signed distance, core distance) [m] of robot ``body`` to a sphere (``centre`` (3,), ``radius``) at ``q``: over
    the body's capsules, min of |centre - segment| - r_capsule - radius, and min of |centre - segment|."""
    pin.framesForwardKinematics(robot.model, robot.data, q)
    d, core = np.inf, np.inf
    for cap in (c for c in robot.spec.capsules if c.body == body):
        M = robot.data.oMf[robot.model.getFrameId(cap.link)]
        a, b = M.act(np.array(cap.p_from, dtype=float)), M.act(np.array(cap.p_to, dtype=float))
        s = np.clip((centre - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        dist = float(np.linalg.norm(centre - a - s * (b - a)))      # centre to the capsule's segment
        d, core = min(d, dist - cap.radius - radius), min(core, dist)
    return d, core


def test_capsule_sphere_distances_of_coal_and_fcl_are_the_analytic_distance(robot):
    """At 30 configurations around a ball on the floor, the optimizer's (coal) and the audit's (python-fcl) distances
    of the right foot, shank and hand to it both equal |centre - segment| - r_capsule - r_sphere to 1e-9 m: apart,
    within the activation distance, penetrating, with a capsule's segment inside the ball, and the ball's centre on
    the segment."""
    sc = load_scenario(BALL)
    cm, fd = CollisionModel(robot, sc), FclDistance(robot.spec, sc)
    ball = sc.body("ball")
    centre, radius = ball.pose.translation(), float(ball.radius)
    idx = [cm.names.index(f"collision/{b}-ball") for b in BALL_BODIES]
    assert [fd.names[k] for k in idx] == [cm.names[k] for k in idx]
    D_coal, D_fcl, D_ref, core = [], [], [], []
    for q in near_ball_configurations(robot, 30, seed=5):
        D_coal.append(cm.pair_distances(q).value[idx])
        D_fcl.append(fcl_distances(fd, robot, q)[idx])   # every pair in turn: a far one may follow a penetrating one
        ref = [analytic_sphere_distance(robot, q, b, centre, radius) for b in BALL_BODIES]
        D_ref.append([r[0] for r in ref])
        core.append([r[1] for r in ref])
    D_coal, D_fcl, D_ref, core = (np.array(x) for x in (D_coal, D_fcl, D_ref, core))
    for name, D in (("coal", D_coal), ("fcl", D_fcl)):
        i, k = np.unravel_index(np.argmax(np.abs(D - D_ref)), D.shape)
        assert abs(D[i, k] - D_ref[i, k]) <= 1e-9, \
            f"{name}, {BALL_BODIES[k]}-ball at configuration {i}: {D[i, k]:.12f}, analytic {D_ref[i, k]:.12f}"
    assert (D_ref > 0.05).sum() >= 10 and ((D_ref > 0) & (D_ref < 0.05)).sum() >= 5
    assert (D_ref < 0).sum() >= 10 and (core < radius).sum() >= 3   # a segment inside the ball: no EPA needed
    # the ball's centre on the hand capsule's segment (fcl: "in collision", no distance): -(r_capsule + r_sphere)
    q = robot.half_sitting()
    pin.framesForwardKinematics(robot.model, robot.data, q)
    cap = next(c for c in robot.spec.capsules if c.body == "r_hand")
    mid = robot.data.oMf[robot.model.getFrameId(cap.link)].act(0.5 * (np.add(cap.p_from, cap.p_to)))
    on_axis = dataclasses.replace(ball, pose=Pose(xyz=tuple(mid)))
    sc = dataclasses.replace(sc, environment={**sc.environment, "ball": on_axis})
    cm, fd = CollisionModel(robot, sc), FclDistance(robot.spec, sc)
    k = cm.names.index("collision/r_hand-ball")
    assert cm.pair_distances(q).value[k] == pytest.approx(-(cap.radius + radius), abs=1e-9)
    assert fcl_distances(fd, robot, q)[k] == pytest.approx(-(cap.radius + radius), abs=1e-9)


def test_capsule_sphere_gradients_and_curvature_match_finite_differences(robot):
    """For the capsule-ball pairs, the Danskin gradient (coal's witnesses and normal) equals central differences of
    the distance, and the core Hessian (the ball a point core, nothing sliding on it) central differences of the
    gradient along a random direction."""
    from pipeline.sip.second_order import PointHessian

    sc = load_scenario(BALL)
    cm, ph = CollisionModel(robot, sc), PointHessian(robot.model)
    idx = [cm.names.index(f"collision/{b}-ball") for b in BALL_BODIES]
    rng = np.random.default_rng(2)
    checked, curvatures = 0, 0
    for q in near_ball_configurations(robot, 6, seed=8):
        out = cm.pair_distances(q, gradients=True)
        J_fd = central_difference(lambda x: cm.pair_distances(x).value[idx], q, eps=1e-6)
        assert_jacobian_close(out.gradient[idx], J_fd, rtol=1e-5, atol=1e-8, name="d(capsule-ball)/dq")
        checked += int((np.abs(out.gradient[idx]).max(axis=1) > 1e-3).sum())
        dq, h = rng.normal(size=robot.nv), 1e-6
        dq /= np.linalg.norm(dq)
        dg = (cm.pair_distances(q + h * dq, gradients=True).gradient
              - cm.pair_distances(q - h * dq, gradients=True).gradient)[idx] / (2 * h)    # (3, nv)
        for row, p in enumerate(idx):
            if out.value[p] + out.radius_a[p] + out.radius_b[p] <= 1e-3:
                continue            # the ball's centre on the segment: no normal (penetrations otherwise included)
            H = cm.core_hessian(q, int(out.prim[p]), out.witness_a[p], out.witness_b[p], out.normal[p], ph)
            err = np.linalg.norm(H @ dq - dg[row]) / max(np.linalg.norm(dg[row]), 1e-3)
            assert err < 1e-6, f"{cm.names[p]}: core Hessian off by {err:.2e} (relative)"
            curvatures += 1
    assert checked >= 12 and curvatures >= 15


def test_split_ground_rows_are_the_capsule_distance_and_smooth(robot, scenario):
    """With split_ground, a foot against the floor is one row per capsule end sphere: their minimum is the
    capsule's distance (the floor is a plane for it), every other pair is unchanged, and the rows' gradients
    match finite differences; at a level foot the sphere rows are smooth where the capsule row has a kink."""
    plain = CollisionModel(robot, scenario)
    split = CollisionModel(robot, scenario, split_ground=True)
    assert split.n_pairs > plain.n_pairs
    assert [n for n in split.names if "#" not in n] == [n for n in plain.names if n.split("#")[0] not in
                                                         {m.split("#")[0] for m in split.names if "#" in m}]
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = robot.half_sitting()
        q[2] += 0.05                                                      # feet 5 cm above the floor
        q[robot.q_index] += rng.normal(scale=0.1, size=robot.q_index.size)
        dp, ds = plain.pair_distances(q).value, split.pair_distances(q).value
        for p, name in enumerate(plain.names):
            kids = np.flatnonzero(split.parent == p)
            assert split.checked.shape[1] == split.n_pairs
            np.testing.assert_allclose(ds[kids].min(), dp[p], atol=1e-9, err_msg=name)
        out = split.pair_distances(q, gradients=True)
        J_fd = central_difference(lambda x: split.pair_distances(x).value, q, eps=1e-5)
        assert_jacobian_close(out.gradient, J_fd, rtol=1e-5, atol=1e-8, name="dd/dq split")
    # level foot: the capsule row's derivative in base pitch jumps at pitch 0, the sphere rows' does not
    p = plain.names.index("collision/r_foot-floor")
    kids = np.flatnonzero(split.parent == p)
    q = robot.half_sitting()
    q[2] += 0.05

    def slope(model, rows, pitch, h=1e-6):
        qa, qb = q.copy(), q.copy()
        qa[4], qb[4] = pitch - h, pitch + h
        return (model.pair_distances(qb).value[rows] - model.pair_distances(qa).value[rows]) / (2 * h)

    jump_capsule = abs(slope(plain, [p], q[4] + 1e-4) - slope(plain, [p], q[4] - 1e-4))[0]
    jump_spheres = np.abs(slope(split, kids, q[4] + 1e-4) - slope(split, kids, q[4] - 1e-4)).max()
    assert jump_capsule > 0.05 and jump_spheres < 1e-3, (jump_capsule, jump_spheres)


def test_core_distance_hessian_matches_finite_differences_of_the_danskin_gradient(robot, scenario, layout, motion):
    """``CollisionModel.core_hessian``: the Hessian in q of every pair's distance closer than 10 cm, at 12
    configurations of a smooth sit_on_chair motion, against central differences of the Danskin gradient
    (capsule-capsule, capsule-box faces and edges, sphere-floor). The fixed-core-point model alone (no normal
    turning, no sliding of the witnesses on their segments, faces and edges) is far off on the same samples."""
    from pipeline.sip.second_order import PointHessian

    cm = CollisionModel(robot, scenario)
    ph = PointHessian(robot.model)
    rng = np.random.default_rng(4)
    errs, fixed_errs = [], []
    for j in np.linspace(0, layout.n_intervals - 1, 12).astype(int):
        q = layout.evaluate(motion, (int(j), np.array([0.37])), 0)[0][0]
        pd = cm.pair_distances(q, gradients=True)
        dq = rng.normal(size=robot.nv)
        dq /= np.linalg.norm(dq)
        h = 1e-6
        fd = (cm.pair_distances(q + h * dq, gradients=True).gradient
              - cm.pair_distances(q - h * dq, gradients=True).gradient) / (2 * h)
        for p in np.flatnonzero((pd.value < 0.1) & (pd.value > 1e-3)):
            prim, n = int(pd.prim[p]), pd.normal[p]
            H = cm.core_hessian(q, prim, pd.witness_a[p], pd.witness_b[p], n, ph)
            scale = max(np.linalg.norm(fd[p]), 1e-3)
            errs.append(np.linalg.norm(H @ dq - fd[p]) / scale)
            cm.pair_distances(q, gradients=True)                 # the joint placements of q
            Hf = np.zeros_like(H)
            for jt, c, sgn in ((pd.joint_a[p], pd.witness_a[p] - pd.radius_a[p] * n, -1.0),
                               (pd.joint_b[p], pd.witness_b[p] + pd.radius_b[p] * n, 1.0)):
                if jt > 0:
                    Hf += sgn * ph(int(jt), q, cm.data.oMi[int(jt)].actInv(c), n)
            fixed_errs.append(np.linalg.norm(Hf @ dq - fd[p]) / scale)
    errs, fixed_errs = np.array(errs), np.array(fixed_errs)
    assert errs.size >= 40, errs.size
    # a witness switching features within +-h (parallel segments, an edge) makes the distance only piecewise C2
    assert np.mean(errs < 1e-5) >= 0.95, np.sort(errs)[-10:]
    assert np.median(errs) < 1e-7
    assert np.mean(fixed_errs > 1e-2) >= 0.3, np.sort(fixed_errs)


def _segment_distance(p1, q1, p2, q2) -> tuple[float, float, float]:
    """Closest distance [m] between segments p1-q1 and p2-q2 and its parameters (s, t) in [0, 1] (Ericson,
    Real-Time Collision Detection, 5.1.9; non-degenerate segments)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f, c, b = d1 @ d1, d2 @ d2, d2 @ r, d1 @ r, d1 @ d2
    den = a * e - b * b
    s = float(np.clip((b * f - c * e) / den, 0.0, 1.0)) if den > 1e-14 else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t, s = 0.0, float(np.clip(-c / a, 0.0, 1.0))
    elif t > 1.0:
        t, s = 1.0, float(np.clip((b - c) / a, 0.0, 1.0))
    return float(np.linalg.norm(p1 + s * d1 - (p2 + t * d2))), s, t


def test_capsule_cylinder_side_curvature_matches_the_closed_form_distance(robot, scenario):
    """``core_hessian`` of the legs' pairs with the chair's round legs, where the witness is on a leg's side (not a
    cap): dq^T H dq against second differences of the closed-form distance |segment - axis| - r_capsule - r_leg
    (the side is its axis inflated by its radius), at perturbed postures with the shanks and feet near the legs.
    The fault it guards against: inflating every cylinder witness by the cylinder's radius (a coal ``Cylinder`` has
    a ``radius`` attribute) and leaving the side's slide along the axis out (docs/decisions.md)."""
    import pinocchio as pin
    from pipeline.sip.second_order import PointHessian

    cm = CollisionModel(robot, scenario)
    ph, gm = PointHessian(robot.model), cm.geometry_model

    def distance(q, prim):
        ends = []
        for g in (int(cm._geom_a[prim]), int(cm._geom_b[prim])):
            go = gm.geometryObjects[g]
            M = go.placement
            if go.parentJoint > 0:
                pin.forwardKinematics(robot.model, cm.data, q)
                M = cm.data.oMi[go.parentJoint] * go.placement
            hl = go.geometry.halfLength
            ends.append((M.act(np.array([0.0, 0.0, -hl])), M.act(np.array([0.0, 0.0, hl])), go.geometry.radius))
        (a0, a1, ra), (b0, b1, rb) = ends
        d, _, t = _segment_distance(a0, a1, b0, b1)
        return d - ra - rb, t

    rng = np.random.default_rng(0)
    q0 = robot.half_sitting()
    errs = []
    for x in np.linspace(-0.30, -0.45, 16):
        q = q0.copy()
        q[0], q[1], q[5] = x, rng.uniform(-0.06, 0.0), rng.uniform(-0.2, 0.2)
        q[6:] += rng.normal(scale=0.05, size=robot.nv - 6)
        pd = cm.pair_distances(q, gradients=True)
        for p, name in enumerate(cm.names):
            if "chair_leg" not in name or not 1e-3 < pd.value[p] < 0.1:
                continue
            prim = int(pd.prim[p])
            d, t = distance(q, prim)
            if not 0.0 < t < 1.0:                       # the leg's witness on a cap: not this model
                continue
            assert abs(d - pd.value[p]) < 1e-9
            for _ in range(3):
                dq = rng.normal(size=robot.nv)
                dq /= np.linalg.norm(dq)
                h = 1e-4
                ref = (distance(q + h * dq, prim)[0] - 2 * d + distance(q - h * dq, prim)[0]) / h ** 2
                cm.pair_distances(q, gradients=True)
                H = cm.core_hessian(q, prim, pd.witness_a[p], pd.witness_b[p], pd.normal[p], ph)
                errs.append(abs(dq @ H @ dq - ref) / max(abs(ref), 1e-2))
    assert len(errs) >= 60, len(errs)
    assert max(errs) < 1e-3, np.sort(errs)[-5:]


def test_default_argmin_tolerance_gives_the_exact_argmins_gradients(robot, scenario, layout, motion):
    """The interval minima's Danskin gradients at the default golden-section tolerance equal those at the exact
    argmins (tolerance 1e-10) to 1e-5 of their size on the active interior entries apart where both found the same
    minimum (the same primitive pair, argmins within 1e-3: a search can settle in another local minimum of the
    interval, whose gradient is another one; at least 90 % of the entries); at the former 1e-3 they did not (first
    order in the argmin's error, a floor under IPOPT's dual infeasibility; docs/decisions.md)."""
    sel = np.arange(0, layout.n_intervals, 3)

    def minima(**kw):
        return CollisionModel(robot, scenario, activation_distance=0.1, **kw).interval_minima(motion, layout,
                                                                                            intervals=sel)

    exact = minima(tau_tolerance=1e-10)
    # apart (d > 0): in a penetration the EPA's witnesses switch features, where the gradient jumps with tau
    candidates = exact.active & (exact.tau > 0.05) & (exact.tau < 0.95) & ~exact.fallback & (exact.value > 0)
    assert candidates.sum() >= 10, candidates.sum()

    def worst(res):
        same = candidates & (res.prim == exact.prim) & (np.abs(res.tau - exact.tau) < 1e-3)
        assert same.sum() >= 0.9 * candidates.sum(), (same.sum(), candidates.sum())
        err = np.linalg.norm((res.grad_ctrl - exact.grad_ctrl)[same].reshape(same.sum(), -1), axis=1)
        size = np.linalg.norm(exact.grad_ctrl[same].reshape(same.sum(), -1), axis=1)
        return float(np.max(err / np.maximum(size, 1e-3)))

    assert worst(minima()) < 1e-5
    assert worst(minima(tau_tolerance=1e-3)) > 3e-5       # the test can fail: the former tolerance is caught
