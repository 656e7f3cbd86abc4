"""The contact-velocity rows (rate rows of the fixed contact components) and the continuous load transfer of the
SIP (issue 17, items 1-2): their meaning (the surface's velocity; forces continuous at every boundary), their exact
Jacobians against finite differences, their bounds and the scenario settings that switch them."""

import numpy as np
import pytest
import scipy.sparse as sp


@pytest.fixture(scope="module")
def shift():
    from pipeline.initial.guess import initial_plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import SipOptions, SipProblem

    sc = load_scenario("shift_weight")            # the defaults: continuous load transfer, 1 mm/s and 1 mrad/s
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
    (in cm/s, the rows' scale), the scenario's ``contact_velocity_limit``; the paper's equality form has none."""
    import dataclasses

    from pipeline.sip.dynamics_rows import CONTACT_SCALE
    from pipeline.sip.problem import SipOptions, SipProblem

    sc, robot, plan, prob = shift
    fixed_rate, _ = _rate_rows(prob)
    n_pos = sum(1 for i in range(prob.m) if prob.describe_row(i)["family"] == "contact") - fixed_rate.size
    assert fixed_rate.size == n_pos > 0                    # shift_weight: feet with all six components fixed
    np.testing.assert_allclose(prob.g_ub[fixed_rate], 1e-3 * CONTACT_SCALE)
    np.testing.assert_allclose(prob.g_lb[fixed_rate], -1e-3 * CONTACT_SCALE)
    off = SipProblem(sc, robot, plan, SipOptions(contact_form="equality"))
    assert not any(off.describe_row(i)["name"].rsplit(".", 1)[1].startswith("d") for i in range(off.m)
                   if off.describe_row(i)["family"] == "contact")
    tight = SipProblem(dataclasses.replace(sc, contact_velocity_limit=(2e-4, 3e-4)), robot, plan)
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
    shift_weight, the support foot's weight on both sides) and of the friction rows on the forces per unit weight
    equals central differences of the rows, durations included, and no true nonzero lies outside the declared
    pattern."""
    sc, robot, plan, prob = shift
    rng = np.random.default_rng(3)
    x = prob.pack(plan) + 1e-3 * rng.normal(size=prob.n) * (prob.x_lb < prob.x_ub)
    fixed_rate, _ = _rate_rows(prob)
    lt = prob.lt_first + np.arange(prob.family_sizes()["load_transfer"])
    assert _fd_check(prob, x, fixed_rate, rng) < 1e-6
    assert _fd_check(prob, x, lt, rng) < 1e-6
    fric = np.array([i for i in range(prob.m) if prob.describe_row(i)["family"] == "friction"])
    assert _fd_check(prob, x, fric, rng) < 1e-6


def test_continuous_load_transfer_makes_the_forces_continuous_at_the_boundaries(shift):
    """With ``sip.load_transfer: continuous`` the share coefficients are weights gamma: fixed at 0 where a contact
    is created or released, one gauge (= 1) for the motion, and a load_transfer row per contact held across a
    boundary (gamma on both sides, = 0). Wherever those hold (any x with them, here the guess moved at random and
    projected), every contact's force is the same on both sides of every boundary (kernels evaluated at phase
    b - 1's end and phase b's start, each with its own contacts) and a created (released) contact has exactly no
    load at its start (end); a planted jump (one continuing contact's gamma at the start of phase 2 doubled) is
    reported by its row at that boundary and makes that boundary's forces jump."""
    sc, robot, plan, prob = shift
    rng = np.random.default_rng(5)
    fixed = prob.x_lb == prob.x_ub
    x = prob.pack(plan)
    y = x.copy()
    for k in range(prob.K):
        b = prob.vars.beta[k]
        y[b] = np.clip(y[b] * rng.uniform(0.5, 2.0, b.shape), prob.x_lb[b], prob.x_ub[b])
    for _, _, i, j in prob.load_transfer:                           # project onto the rows: the later node wins
        y[i] = y[j]
    y[fixed] = prob.x_lb[fixed]
    names = [(b, c) for b, c, _, _ in prob.load_transfer]
    assert names == [(1, "LF0"), (2, "LF0")]                      # shift_weight: RF0 released at 1, RF1 created at 2
    assert prob.x_lb[prob.vars.beta[0][0, 0]] == prob.x_ub[prob.vars.beta[0][0, 0]] == 1.0
    g = prob.constraints(y)
    rows = prob.lt_first + np.arange(len(names))
    np.testing.assert_array_equal(g[rows], 0.0)
    np.testing.assert_allclose(prob.constraints(x)[rows], 0.0)     # the import guess holds them too
    Y = prob.unpack(y)
    layout = Y.layout()
    m = prob.intervals_per_phase

    def boundary_forces(P, beta):
        out = []
        for b in (1, 2):
            kp, kn = prob.kernels[b - 1], prob.kernels[b]
            ep = kp.evaluate_interval(layout, P, beta[b - 1], b * m - 1, [1.0], families=())
            en = kn.evaluate_interval(layout, P, beta[b], b * m, [0.0], families=())
            fp = {c.name: ep.sample.forces[0][kp.contacts.point_contact == i] for i, c in enumerate(kp.contacts.contacts)}
            fn = {c.name: en.sample.forces[0][kn.contacts.point_contact == i] for i, c in enumerate(kn.contacts.contacts)}
            out.append((fp, fn))
        return out

    for fp, fn in boundary_forces(Y.ctrl, Y.beta):
        for name in set(fp) | set(fn):
            a = fp.get(name, np.zeros_like(fn.get(name, 0.0)))
            c = fn.get(name, np.zeros_like(a))
            np.testing.assert_allclose(a, c, rtol=0, atol=1e-9 * prob.mg)
        assert max(np.abs(f).max() for f in fp.values()) > 0.05 * prob.mg
    # planted faults: a broken row (LF0's gamma at the start of phase 2 doubled: its row reports it; LF0 alone is
    # loaded there, so the forces do not move) and a created contact with a weight (RF1's gamma at the start of
    # phase 2 = 0.5 instead of its fixed 0: the forces jump)
    z = y.copy()
    z[prob.vars.beta[2][0, 0]] *= 2.0
    gz = prob.constraints(z)
    assert gz[rows[1]] != 0.0 and gz[rows[0]] == 0.0
    worst = max(prob.violations(z, top=len(gz)), key=lambda v: v["violation_scaled"] if v["family"] ==
                "load_transfer" else -1)
    assert worst["boundary"] == 2 and worst["name"] == "load_transfer/LF0@2"
    i = prob.vars.beta[2][1, 0]
    assert prob.x_lb[i] == prob.x_ub[i] == 0.0
    z = y.copy()
    z[i] = 0.5
    Z = prob.unpack(z)
    fp, fn = boundary_forces(Z.ctrl, Z.beta)[1]
    assert np.abs(fn["RF1"]).sum(axis=0)[2] > 0.1 * prob.mg
    assert np.abs(fp["LF0"] - fn["LF0"]).max() > 0.01 * prob.mg


def test_linear_load_transfer_keeps_the_total_weight_and_the_shares_linear(shift):
    """``sip.load_transfer: linear``: one more row per phase (its gammas' sum at the start minus at the end, = 0,
    exact Jacobian), which the import guess holds; with them the total weight is the same all along the motion, so
    every contact's share gamma_c / Gamma is linear in time over each phase; a planted break (one end weight
    doubled) is reported by its phase's row."""
    from pipeline.initial.guess import initial_plan
    from pipeline.sip.problem import SipProblem

    sc, robot, _, base = shift
    lin = _with_sip(sc, load_transfer="linear")
    plan = initial_plan(robot, lin, progress=lambda s: None).plan
    prob = SipProblem(lin, robot, plan)
    n_links = len(base.load_transfer)
    assert prob.family_sizes()["load_transfer"] == n_links + prob.K
    rows = prob.lt_first + n_links + np.arange(prob.K)
    x = prob.pack(plan)
    g = prob.constraints(x)
    np.testing.assert_allclose(g[rows], 0.0, atol=1e-12)
    rng = np.random.default_rng(9)
    assert _fd_check(prob, x + 1e-3 * rng.normal(size=prob.n) * (prob.x_lb < prob.x_ub), rows, rng) < 1e-9
    totals = [b.sum(axis=0) for b in plan.beta]                       # (start, end) per phase
    np.testing.assert_allclose(np.ravel(totals), totals[0][0])
    tau = np.linspace(0.0, 1.0, 7)
    for k in range(prob.K):
        w = plan.beta_at(k, tau)                                      # (7, nc) gamma over the phase
        share = w / w.sum(axis=1, keepdims=True)
        np.testing.assert_allclose(np.diff(share, 2, axis=0), 0.0, atol=1e-12)   # linear in time
    y = x.copy()
    y[prob.vars.beta[1][0, 1]] *= 2.0
    gy = prob.constraints(y)
    assert gy[rows[1]] != 0.0 and prob.describe_row(int(rows[1]))["name"] == "load_transfer/total@phase1"


def test_free_load_transfer_has_no_rows(shift):
    """``sip.load_transfer: free`` (the paper's free beta per phase): no load_transfer rows; the forces may jump at
    a boundary, so the torque and friction rows there are both phases' (continuous: once), the others the same."""
    from pipeline.sip.problem import SipProblem

    sc, robot, plan, prob = shift
    assert prob.family_sizes()["load_transfer"] > 0
    free = SipProblem(_with_sip(sc, load_transfer="free"), robot, plan)
    f, c = free.family_sizes(), prob.family_sizes()
    assert "load_transfer" not in f
    assert f["torque"] > c["torque"] and f["friction"] > c["friction"]
    assert {k: v for k, v in f.items() if k not in ("torque", "friction")} == {
        k: v for k, v in c.items() if k not in ("torque", "friction", "load_transfer")}


@pytest.mark.parametrize("text, names", [
    ("contact_velocity_limit: [0.001, 0.001]", ["sip.contact_velocity_limit", "unknown key", "load_transfer"]),
    ("load_transfer: smooth", ["sip.load_transfer", "continuous", "linear", "free"]),
    ("load_transfer: 3", ["sip.load_transfer", "string"]),
])
def test_bad_sip_settings_are_one_line_errors(tmp_path, text, names):
    """A bad ``sip.load_transfer`` (or the old ``sip.contact_velocity_limit``, now top level) is one ScenarioError
    naming the field and what is valid."""
    from pipeline import REPO_ROOT
    from pipeline.errors import ScenarioError
    from pipeline.scenario.schema import load_scenario

    src = (REPO_ROOT / "scenarios" / "shift_weight.yaml").read_text()
    path = tmp_path / "shift_weight.yaml"
    path.write_text(src.replace("sip:\n", f"sip:\n  {text}\n", 1))
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert "\n" not in msg and all(n in msg for n in names), msg


def test_sip_settings_read_from_the_scenario(tmp_path):
    """Defaults (continuous), ``free`` as written; with continuous, two consecutive phases without a contact in
    common are refused in one line."""
    from pipeline import REPO_ROOT
    from pipeline.errors import ScenarioError
    from pipeline.scenario.schema import load_scenario

    assert load_scenario("shift_weight").sip.load_transfer == "continuous"
    src = (REPO_ROOT / "scenarios" / "shift_weight.yaml").read_text()
    path = tmp_path / "shift_weight.yaml"
    path.write_text(src.replace("sip:\n", "sip:\n  load_transfer: free\n", 1))
    assert load_scenario(path).sip.load_transfer == "free"
    jump = src.replace("[LF0, RF1]", "[RF1]", 1)
    assert jump != src
    path.write_text(jump)
    with pytest.raises(ScenarioError, match="phases 2 and 3 hold no contact in common.*load_transfer: free"):
        load_scenario(path)
    path.write_text(jump.replace("sip:\n", "sip:\n  load_transfer: free\n", 1))
    load_scenario(path)
