"""The contact-velocity rows (rate rows of the fixed contact components) and the load_transfer rows of the SIP
(issue 17, items 1-2): their meaning (the surface's velocity, the force jump at a boundary), their exact Jacobians
against finite differences, their bounds and the scenario settings that switch them."""

import numpy as np
import pytest
import scipy.sparse as sp


@pytest.fixture(scope="module")
def shift():
    from pipeline.guess import initial_plan
    from pipeline.robot import load_robot
    from pipeline.scenario import load_scenario
    from pipeline.sip import SipOptions, SipProblem

    sc = _with_sip(load_scenario("shift_weight"), load_transfer="continuous", contact_velocity_limit=(1e-3, 1e-3))
    robot = load_robot(sc.robot)
    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    return sc, robot, plan, SipProblem(sc, robot, plan, SipOptions())


def _with_sip(sc, **changes):
    import dataclasses

    return dataclasses.replace(sc, sip=dataclasses.replace(sc.sip, **changes))


def _rate_rows(prob):
    """Indices of the contact rows that are rates of fixed components, and of all rate rows."""
    fixed_rate, rate = [], []
    for i in range(prob.m):
        d = prob.describe_row(i)
        if d["family"] != "contact":
            continue
        comp = d["name"].rsplit(".", 1)[1]
        if comp.startswith("d"):
            rate.append(i)
            contact = d["name"].split("/")[1].split(".")[0]
            if comp[1:] in prob.scenario.contacts[contact].fixed:
                fixed_rate.append(i)
    return np.array(fixed_rate), np.array(rate)


def test_fixed_components_get_rate_rows_bounded_by_the_velocity_limit(shift):
    """Every fixed component of every contact has a rate row per interval coefficient, bounded by 1 mm/s or 1 mrad/s
    (in cm/s, the rows' scale); with ``contact_velocity_limit: null`` they are gone (today's rows)."""
    from pipeline.sip import CONTACT_SCALE, SipProblem

    sc, robot, plan, prob = shift
    fixed_rate, _ = _rate_rows(prob)
    n_pos = sum(1 for i in range(prob.m) if prob.describe_row(i)["family"] == "contact") - fixed_rate.size
    assert fixed_rate.size == n_pos > 0                    # shift_weight: feet with all six components fixed
    np.testing.assert_allclose(prob.g_ub[fixed_rate], 1e-3 * CONTACT_SCALE)
    np.testing.assert_allclose(prob.g_lb[fixed_rate], -1e-3 * CONTACT_SCALE)
    off = SipProblem(_with_sip(sc, contact_velocity_limit=None), robot, plan)
    assert off.family_sizes()["contact"] == n_pos
    tight = SipProblem(_with_sip(sc, contact_velocity_limit=(2e-4, 3e-4)), robot, plan)
    names = [tight.describe_row(i)["name"] for i in fixed_rate]
    expected = [(2e-4 if n.rsplit(".d", 1)[1] in "xyz" else 3e-4) * CONTACT_SCALE for n in names]
    np.testing.assert_allclose(tight.g_ub[fixed_rate], expected)


def test_rate_rows_are_the_time_derivative_of_the_position_rows(shift):
    """At the samples of an interval, a fixed component's rate row equals the time derivative of its position
    residual (central differences in time): it is the surface's velocity in that component."""
    sc, robot, plan, prob = shift
    kern = prob.kernels[1]
    layout = plan.layout()
    j = 4                                                  # phase 1 (left foot only), an inner interval
    tau = np.linspace(0.1, 0.9, 9)
    h = 1e-4
    dt = plan.durations[1] / prob.intervals_per_phase
    ev = kern.evaluate_interval(layout, plan.ctrl, plan.beta[1], j, tau, families=("contact",))
    ep = kern.evaluate_interval(layout, plan.ctrl, plan.beta[1], j, tau + h, families=("contact",))
    em = kern.evaluate_interval(layout, plan.ctrl, plan.beta[1], j, tau - h, families=("contact",))
    rows = list(kern.contact_rows)
    for r, name in enumerate(rows):
        c, comp = name.rsplit(".", 1)
        if comp.startswith("d") or comp in ("roll", "pitch", "yaw"):
            continue
        rate = rows.index(f"{c}.d{comp}")
        fd = (ep.contact.value[:, r] - em.contact.value[:, r]) / (2 * h * dt)
        np.testing.assert_allclose(ev.contact.value[:, rate], fd, rtol=1e-5, atol=1e-8)


def _fd_check(prob, x, rows, rng, n_cols=50):
    """Central differences of g[rows] against the exact Jacobian, on the columns those rows touch (a sample) and
    the durations; returns the largest relative error."""
    r, c = prob.jacobian_structure()
    J = sp.csr_matrix((prob.jacobian_values(x), (r, c)), shape=(prob.m, prob.n))[rows].toarray()
    free = prob.x_lb < prob.x_ub
    touched = np.flatnonzero((np.abs(J).sum(axis=0) > 0) & free)
    cols = np.unique(np.concatenate([rng.choice(touched, min(n_cols, touched.size), replace=False),
                                     prob.vars.durations[free[prob.vars.durations]]]))
    worst = 0.0
    for i in cols:
        e = np.zeros(prob.n)
        e[i] = 1e-6 * max(1.0, abs(x[i]))
        fd = (prob.constraints(x + e)[rows] - prob.constraints(x - e)[rows]) / (2 * e[i])
        worst = max(worst, np.abs(fd - J[:, i]).max() / max(1.0, np.abs(fd).max()))
    # and nothing outside the pattern: a random direction over all free columns
    d = np.zeros(prob.n)
    d[free] = rng.normal(size=free.sum())
    Jfull = sp.csr_matrix((prob.jacobian_values(x), (r, c)), shape=(prob.m, prob.n))[rows]
    fd = (prob.constraints(x + 1e-6 * d)[rows] - prob.constraints(x - 1e-6 * d)[rows]) / 2e-6
    worst = max(worst, np.abs(fd - Jfull @ d).max() / max(1.0, np.abs(fd).max()))
    return worst


def test_contact_velocity_and_load_transfer_jacobians_match_finite_differences(shift):
    """The exact Jacobian of the new rows (fixed components' rates; load_transfer at both boundaries of
    shift_weight: a released foot, a created one, the support foot on both sides) equals central differences of
    the rows, durations included, and no true nonzero lies outside the declared pattern."""
    sc, robot, plan, prob = shift
    rng = np.random.default_rng(3)
    x = prob.pack(plan) + 1e-3 * rng.normal(size=prob.n) * (prob.x_lb < prob.x_ub)
    fixed_rate, _ = _rate_rows(prob)
    lt = prob.lt_first + np.arange(prob.family_sizes()["load_transfer"])
    assert _fd_check(prob, x, fixed_rate, rng) < 1e-6
    assert _fd_check(prob, x, lt, rng) < 1e-6


def _levers(robot, contact):
    """The points' offsets from the surface frame, in the world at the target rotation (from the URDF placements)."""
    import pinocchio as pin

    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    s = data.oMf[robot.frame_id(contact.surface)]
    R = contact.target.rotation()
    return [R @ s.rotation.T @ (data.oMf[robot.frame_id(p)].translation - s.translation) for p in contact.points]


def test_load_transfer_rows_are_the_wrench_jumps_at_the_boundaries(shift):
    """The load_transfer rows are, per contact held across a boundary, the jump of its resultant force / (m g) and
    of its moment about its target / (m g 0.1 m) (phase b - 1's end minus phase b's start), and per released
    (created) contact its total normal force at the end (start) / (m g), from the kernels evaluated at the boundary
    posture with each phase's own beta; a planted jump (the new foot's beta at the start of phase 2 divided by 20:
    a larger share) is reported at that boundary only."""
    from pipeline.sip import SipOptions

    sc, robot, plan, prob = shift
    x = prob.pack(plan)
    g = prob.constraints(x)
    layout = plan.layout()
    m = prob.intervals_per_phase
    row = prob.lt_first
    seen = set()
    for b in (1, 2):
        kp, kn = prob.kernels[b - 1], prob.kernels[b]
        ep = kp.evaluate_interval(layout, plan.ctrl, plan.beta[b - 1], b * m - 1, [1.0], families=("force",))
        en = kn.evaluate_interval(layout, plan.ctrl, plan.beta[b], b * m, [0.0], families=("force",))

        def wrenches(kern, forces):
            out = {}
            for ci, c in enumerate(kern.contacts.contacts):
                F = forces[kern.contacts.point_contact == ci]
                lever = _levers(robot, sc.contacts[c.name])
                out[c.name] = (F.sum(axis=0), sum(np.cross(r, f) for r, f in zip(lever, F)))
            return out

        Wp, Wn = wrenches(kp, ep.sample.forces[0]), wrenches(kn, en.sample.forces[0])
        want, names = [], []
        for name, (f, mo) in Wp.items():
            if name in Wn:
                want += list((f - Wn[name][0]) / prob.mg) + list((mo - Wn[name][1]) / (prob.mg * 0.1))
                names += [f"{name}.{k}" for k in ("fx", "fy", "fz", "mx", "my", "mz")]
            else:
                want.append(f[2] / prob.mg)                 # flat floor: the normal is z
                names.append(f"{name}.released")
        for name, (f, _) in Wn.items():
            if name not in Wp:
                want.append(f[2] / prob.mg)
                names.append(f"{name}.created")
        got = [prob.describe_row(i)["name"] for i in range(row, row + len(want))]
        assert got == [f"load_transfer/{n}" for n in names]
        np.testing.assert_allclose(g[row: row + len(want)], want, rtol=0, atol=1e-12)
        seen |= {n.rsplit(".", 1)[1] for n in names}
        row += len(want)
    assert row == prob.lt_first + prob.family_sizes()["load_transfer"]
    assert seen == {"fx", "fy", "fz", "mx", "my", "mz", "released", "created"}
    # planted fault: the new foot's beta at the start of phase 2 divided by 20 (W^-1 ~ 1 / beta: a larger share)
    y = x.copy()
    y[prob.vars.beta[2][1, 0]] /= 20.0
    gy = prob.constraints(y)
    lt = prob.load_transfer
    b1 = np.arange(lt[0].first, lt[1].first)
    np.testing.assert_array_equal(gy[b1], g[b1])
    created = lt[1].first + list(lt[1].labels).index("RF1.created")
    assert gy[created] > g[created] + 0.05 and gy[created] > prob.g_ub[created]
    worst = max(prob.violations(y, top=len(g)), key=lambda v: v["violation_scaled"] if v["family"] ==
                "load_transfer" and v["name"].endswith("RF1.created") else -1)
    assert worst["boundary"] == 2 and worst["name"] == "load_transfer/RF1.created"
    assert SipOptions().load_transfer_tol <= 0.01


def test_free_load_transfer_has_no_rows(shift):
    """``sip.load_transfer: free`` (the paper's free beta per phase): no load_transfer rows."""
    from pipeline.sip import SipProblem

    sc, robot, plan, prob = shift
    assert prob.family_sizes()["load_transfer"] > 0
    free = SipProblem(_with_sip(sc, load_transfer="free"), robot, plan)
    assert "load_transfer" not in free.family_sizes()
    assert free.m == prob.m - prob.family_sizes()["load_transfer"]


@pytest.mark.parametrize("text, names", [
    ("contact_velocity_limit: [0.001]", ["sip.contact_velocity_limit", "2"]),
    ("contact_velocity_limit: [0.001, -1]", ["sip.contact_velocity_limit", "> 0"]),
    ("contact_velocity_limit: fast", ["sip.contact_velocity_limit", "list"]),
    ("load_transfer: smooth", ["sip.load_transfer", "continuous", "free"]),
    ("load_transfer: 3", ["sip.load_transfer", "string"]),
])
def test_bad_sip_settings_are_one_line_errors(tmp_path, text, names):
    """A bad ``sip.contact_velocity_limit`` or ``sip.load_transfer`` is one ScenarioError naming the field and
    what is valid."""
    from pipeline import REPO_ROOT
    from pipeline.errors import ScenarioError
    from pipeline.scenario import load_scenario

    src = (REPO_ROOT / "scenarios" / "shift_weight.yaml").read_text()
    path = tmp_path / "shift_weight.yaml"
    path.write_text(src.replace("sip:\n", f"sip:\n  {text}\n", 1))
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert "\n" not in msg and all(n in msg for n in names), msg


def test_sip_settings_read_from_the_scenario(tmp_path):
    """Defaults (no velocity bound; free), an explicit limit, ``null`` and ``continuous`` as written."""
    from pipeline import REPO_ROOT
    from pipeline.scenario import load_scenario

    assert load_scenario("shift_weight").sip.contact_velocity_limit is None
    assert load_scenario("shift_weight").sip.load_transfer == "free"
    src = (REPO_ROOT / "scenarios" / "shift_weight.yaml").read_text()
    for text, limit, transfer in (("contact_velocity_limit: [0.002, 0.003]", (0.002, 0.003), "free"),
                                  ("contact_velocity_limit: null\n  load_transfer: continuous", None, "continuous")):
        path = tmp_path / "shift_weight.yaml"
        path.write_text(src.replace("sip:\n", f"sip:\n  {text}\n", 1))
        sc = load_scenario(path)
        assert sc.sip.contact_velocity_limit == limit and sc.sip.load_transfer == transfer
