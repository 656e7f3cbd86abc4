"""The semi-infinite program (pipeline.sip.problem): exact derivatives against finite differences, and IPOPT solves it.

Most tests use ``shift_weight`` (3 phases, feet only) with the import stage's initial plan
(:func:`pipeline.initial.guess.initial_plan`).
"""

import numpy as np
import pytest
import scipy.sparse as sp

from fd import assert_jacobian_close, central_difference


@pytest.fixture(scope="module")
def shift_weight():
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario

    sc = load_scenario("shift_weight")
    robot = load_robot(sc.robot)
    from pipeline.initial.guess import initial_plan

    return sc, robot, initial_plan(robot, sc, progress=lambda s: None).plan


@pytest.mark.parametrize("contact_form", ["tolerance", "equality"])
def test_jacobian_and_gradient_match_finite_differences(shift_weight, contact_form):
    """At a perturbed point, every row of the sparse Jacobian (collision: the active entries, the others report a
    zero gradient by design) and the cost gradient match central differences; FD finds nothing outside the
    declared pattern."""
    from pipeline.sip.problem import SipOptions, SipProblem

    sc, robot, plan = shift_weight
    prob = SipProblem(sc, robot, plan, SipOptions(contact_form=contact_form))
    rng = np.random.default_rng(0)
    x = prob.pack(plan) + 1e-2 * rng.normal(size=prob.n) * (prob.x_lb < prob.x_ub)
    x[prob.vars.durations] = np.clip(x[prob.vars.durations], 0.5, 2.0)
    r, c = prob.jacobian_structure()
    # columns: every duration and free beta, and 30 random free control points (a full FD takes minutes)
    V = prob.vars
    free = prob.x_lb < prob.x_ub
    ctrl_free = V.ctrl.ravel()[free[V.ctrl.ravel()]]
    cols = np.unique(np.concatenate([V.durations, np.concatenate([b.ravel() for b in V.beta]),
                                     rng.choice(ctrl_free, 30, replace=False)]))
    cols = cols[free[cols]]

    def g_of(sub):
        y = x.copy()
        y[cols] = sub
        return prob.constraints(y).copy()

    J = sp.coo_matrix((prob.jacobian_values(x), (r, c)), shape=(prob.m, prob.n)).toarray()[:, cols]
    # step 1e-5: the equality form's monomial coefficients are large, so a 1e-6 step's round-off (~1e-16 |g| / eps)
    # can reach the tolerance on a row (docs/decisions.md, 2026-12-25 session 15), and the durations' columns mix them
    Jfd = central_difference(g_of, x[cols], eps=1e-5)
    p = prob.unpack(x)
    mins = prob.collision.interval_minima(p.ctrl, p.layout(), gradients=True)
    ncol = prob.col_interval.size
    keep = np.ones(prob.m, dtype=bool)
    keep[prob.col_first + np.flatnonzero(~mins.active)] = False
    assert np.any(mins.active)
    mask = np.zeros((prob.m, prob.n), dtype=bool)
    mask[r, c] = True
    mask = mask[:, cols]
    assert np.abs(Jfd[keep][~mask[keep]]).max(initial=0.0) < 1e-6, "finite differences outside the pattern"
    for fam, first, nxt in _family_ranges(prob):
        rows = np.flatnonzero(keep[first:nxt]) + first
        for i in rows:                      # row by row: each row relative to its own largest entry
            assert_jacobian_close(J[i], Jfd[i], rtol=1e-5, atol=5e-7, name=f"{fam} row {prob.describe_row(int(i))}")
    assert ncol == mins.value.size
    def f_of(sub):
        y = x.copy()
        y[cols] = sub
        return np.array([prob.objective(y)])

    gfd = central_difference(f_of, x[cols])[0]
    assert_jacobian_close(prob.gradient(x)[cols], gfd, rtol=1e-6, atol=1e-8, name="cost gradient")


@pytest.mark.parametrize("load_transfer", ["continuous", "free"])
def test_no_two_kernel_rows_are_the_same_function_at_a_phase_boundary(shift_weight, load_transfer):
    """The torque, friction and contact rows at a phase boundary exist once: no two of them have the same value
    and the same Jacobian in the free variables at a perturbed plan (identical rows make the Jacobian
    rank-deficient). With ``load_transfer: free`` the forces jump at a boundary, so both phases' torque rows of the
    legs are kept there, and differ; a held contact's residual rows are shared either way."""
    import dataclasses

    from pipeline.sip.problem import SipOptions, SipProblem

    from pipeline.initial.guess import initial_plan

    sc, robot, plan = shift_weight
    if load_transfer != sc.sip.load_transfer:
        sc = dataclasses.replace(sc, sip=dataclasses.replace(sc.sip, load_transfer=load_transfer))
        plan = initial_plan(robot, sc, progress=lambda s: None).plan
    prob = SipProblem(sc, robot, plan, SipOptions(hessian="lbfgs"))
    free = prob.x_lb < prob.x_ub
    x = prob.pack(plan) + 1e-3 * np.random.default_rng(1).normal(size=prob.n) * free
    g = prob.constraints(x)
    r, c = prob.jacobian_structure()
    J = sp.csr_matrix((prob.jacobian_values(x), (r, c)), shape=(prob.m, prob.n)).toarray()[:, free]
    kernel_rows = np.concatenate([np.arange(a, b) for f, a, b in _family_ranges(prob)
                                  if f in ("torque", "friction", "contact")])
    seen = {}
    scale = np.abs(J).max(axis=1)
    for i in kernel_rows[scale[kernel_rows] > 1e-9]:                    # (not the constants: the start is fixed)
        key = (round(float(g[i]), 10), float(f"{scale[i]:.8e}"), tuple(np.round(J[i] / scale[i], 8)))
        assert key not in seen, (prob.describe_row(seen.get(key, i)), prob.describe_row(i))
        seen[key] = i
    nq = prob.dynamics.map_ineq.shape[0]
    leg = list(prob.kernels[1].torque_rows).index("LLEG_JOINT3") * nq     # the stance knee: the forces act on it
    first, last = prob.dynamics.blocks[("torque", 1)].rows[0, leg], prob.dynamics.blocks[("torque", 0)].rows[-1, leg]
    assert (first >= 0) == (load_transfer == "free")
    if load_transfer == "free":
        assert abs(g[first] - g[last]) > 1e-6                  # the force jump shows in its torque


def _family_ranges(prob):
    bounds = [(info[0], info[4]) for info in prob._row_info] + [("end", prob.m)]
    return [(f, a, b) for (f, a), (_, b) in zip(bounds[:-1], bounds[1:])]


def test_shift_weight_solves(shift_weight):
    """IPOPT, with the optimize stage's settings (exact Hessian after the L-BFGS warm-up), solves ``shift_weight``
    (2 intervals per phase to keep the test short) to success from the import plan (``Solve_Succeeded``, or the
    exact-Hessian stage's acceptable level, see ``pipeline.sip.solve.ipopt_options``): a feasible point (every row
    within 1e-5, scaled) with a lower cost than the initial plan's."""
    import yaml

    from pipeline import REPO_ROOT
    from pipeline.initial.guess import initial_plan
    from pipeline.sip.ipopt import SUCCESS_STATUSES
    from pipeline.scenario.schema import scenario_from_data
    from pipeline.sip.problem import SipOptions, SipProblem
    from pipeline.sip.solve import solve_sip

    _, robot, _ = shift_weight
    path = REPO_ROOT / "scenarios" / "shift_weight.yaml"
    data = yaml.safe_load(path.read_text())
    data["sip"]["intervals_per_phase"] = 2
    sc = scenario_from_data(data, where="shift_weight (2 intervals per phase)", source=path)
    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    prob = SipProblem(sc, robot, plan, SipOptions(hessian="exact"))
    x0 = prob.pack(plan)
    res = solve_sip(prob, x0, max_iter=500, constr_viol_tol=1e-5)
    assert res.status in SUCCESS_STATUSES and res.success, (res.status, res.iterations, prob.violations(res.x))
    assert res.max_violation <= 1e-5
    assert max(prob.family_violations(res.x).values()) <= 1e-5
    assert res.f < prob.objective(x0)
    # between the nodes the constraints stay close to their polynomials (scaled units). The friction rows are on
    # Gamma F / gamma_c (continuous load transfer): near a contact's creation that is the direction its load will
    # be taken up along, which varies faster than a loaded contact's force, hence their looser bound; the real
    # force's cone margin, which is gamma_c / Gamma times smaller there, is the audit's to check
    rem = prob.approximation_remainder(res.x)
    assert set(rem) == {"torque", "friction", "contact"}
    assert all(0.0 < rem[f]["max"] < 1e-2 for f in ("torque", "contact")), rem
    assert 0.0 < rem["friction"]["max"] < 1e-1, rem


@pytest.fixture(scope="module")
def sit_on_chair():
    from pipeline.initial.guess import initial_plan
    from pipeline.model.robot import load_robot
    from pipeline.scenario.schema import load_scenario
    from pipeline.sip.problem import SipProblem

    sc = load_scenario("sit_on_chair")
    robot = load_robot(sc.robot)
    plan = initial_plan(robot, sc, progress=lambda s: None).plan
    return sc, robot, plan, SipProblem(sc, robot, plan)


def test_held_constant_components_rows_and_their_variables(sit_on_chair):
    """sit_on_chair's wrists have constant x, y (kappa = 0): in the tolerance form each is held, a position row
    ``e(t) - h`` with one variable h per contact life and component. The import plan's holds are the values at the
    touchdown (first coefficient of the life's first interval = 0); the rows' Jacobian in h (-1, scaled) and in
    the control points and durations matches central differences; a hold moved by 1 mm violates its rows (a
    planted drift is caught); the holds survive unpack/pack and a plan file."""
    from pipeline.trajectory.plan import held_components
    from pipeline.sip.dynamics_rows import CONTACT_SCALE

    sc, robot, plan, prob = sit_on_chair
    held = held_components(sc)
    assert [(n, comps) for n, _, _, comps in held] == [("LW", (0, 1)), ("RW", (0, 1))]
    assert prob.vars.holds.size == 4 and plan.holds is None
    x = prob.pack(plan)
    g = prob.constraints(x)
    rows = {}                                        # hold variable -> its rows
    for i in range(prob.m):
        d = prob.describe_row(i)
        if d["family"] == "contact" and d["name"].rsplit(".", 1)[1] in ("x", "y") and "W." in d["name"]:
            comp = "xy".index(d["name"][-1])
            name = d["name"].split("/")[1].split(".")[0]
            rows.setdefault(prob.hold_of[(d["phase"], name, comp)], []).append((i, d))
    assert sorted(rows) == sorted(prob.vars.holds.tolist())
    for h, rs in rows.items():
        first = min(rs, key=lambda r: (r[1]["interval"], r[1]["coefficient"]))
        assert first[1]["coefficient"] == 0 and abs(g[first[0]]) < 1e-9       # the value at touchdown
    r, c = prob.jacobian_structure()
    J = sp.coo_matrix((prob.jacobian_values(x), (r, c)), shape=(prob.m, prob.n)).tocsc()
    hold_rows = np.array(sorted(i for rs in rows.values() for i, _ in rs))
    for h in prob.vars.holds:
        col = J[:, h].toarray().ravel()
        expect = np.zeros(prob.m)
        expect[[i for i, _ in rows[h]]] = -CONTACT_SCALE
        assert np.allclose(col, expect, rtol=1e-12, atol=0.0)
    rng = np.random.default_rng(3)
    y = x + 1e-3 * rng.normal(size=prob.n) * (prob.x_lb < prob.x_ub)
    V = prob.vars
    arm_v = {int(robot.v_index[j]) for j, n in enumerate(robot.joint_names) if "ARM" in n}
    arm = [i for i, dof in enumerate(V.free_dofs) if int(dof) in arm_v]
    cols = np.unique(np.concatenate([V.holds, V.durations, rng.choice(V.ctrl[:, arm].ravel(), 20, replace=False)]))
    cols = cols[(prob.x_lb < prob.x_ub)[cols]]

    def g_of(sub):
        z = y.copy()
        z[cols] = sub
        return prob.constraints(z)[hold_rows].copy()

    Jy = sp.coo_matrix((prob.jacobian_values(y), (r, c)), shape=(prob.m, prob.n)).tocsr()[hold_rows][:, cols]
    eps = np.where(np.isin(cols, V.durations), 1e-5, 1e-6)
    Jfd = central_difference(g_of, y[cols], eps=eps)
    for i in range(hold_rows.size):
        assert_jacobian_close(Jy[i].toarray().ravel(), Jfd[i], rtol=1e-5, atol=5e-7,
                              name=f"held row {prob.describe_row(int(hold_rows[i]))}")
    # a planted drift: the wrist held 1 mm away from where it is
    z = x.copy()
    z[V.holds[0]] += 1e-3
    gz = prob.constraints(z)
    own = [i for i, _ in rows[int(V.holds[0])]]
    assert np.max(np.maximum(gz[own] - prob.g_ub[own], prob.g_lb[own] - gz[own])) > 0.4e-3 * CONTACT_SCALE
    back = prob.unpack(z)
    assert np.array_equal(prob.pack(back)[V.holds], z[V.holds])


def test_plan_files_keep_their_holds(sit_on_chair, tmp_path):
    """``Plan.holds`` is saved and read back; a plan without it reads as None (the import guess)."""
    from pipeline.trajectory.plan import Plan

    sc, robot, plan, prob = sit_on_chair
    p = prob.unpack(prob.pack(plan))
    p.holds[0] += 0.01
    back = Plan.load(p.save(tmp_path / "plan.npz"))
    assert np.array_equal(back.holds, p.holds)
    assert Plan.load(plan.save(tmp_path / "guess.npz")).holds is None


def test_region_rows_match_finite_differences_and_hold_the_wrists_on_the_table(sit_on_chair):
    """sit_on_chair's wrists are only "somewhere on the table top": the region rows (pipeline.scenario.region) are the
    in-plane coordinates of the wrist pads where they touch down; their Jacobian (control points, durations)
    matches central differences, and the initial plan satisfies them (the stances put the pads on the table)."""
    from pipeline.scenario.region import REGION_MARGIN
    from pipeline.sip.problem import COLLISION_SCALE

    sc, robot, plan, prob = sit_on_chair
    assert [r.contact for r, _, _ in prob.regions] == ["LW", "RW"]
    x = prob.pack(plan)
    g = prob.constraints(x)
    rows = slice(prob.region_first, prob.region_first + 4)
    assert np.all(g[rows] >= prob.g_lb[rows] - 1e-6) and np.all(g[rows] <= prob.g_ub[rows] + 1e-6)   # 0.1 um
    assert np.allclose(prob.g_ub[rows], (np.array([0.3, 0.6, 0.3, 0.6]) - REGION_MARGIN) * COLLISION_SCALE)
    rng = np.random.default_rng(1)
    P = plan.ctrl + 1e-2 * rng.normal(size=plan.ctrl.shape)
    T = plan.durations * (1 + 0.1 * rng.uniform(-1, 1, plan.durations.size))
    free = prob.vars.free_dofs
    _, jac = prob.region.rows(P, plan.layout().with_durations(T))
    for i, (_, j0, _) in enumerate(prob.regions):
        def f(z, j0=j0, i=i):
            Pz = P.copy()
            Pz[j0:j0 + 4, free] = z[: 4 * free.size].reshape(4, -1)
            return prob.region.rows(Pz, plan.layout().with_durations(z[4 * free.size:]))[0][2 * i: 2 * i + 2]

        z0 = np.concatenate([P[j0:j0 + 4, free].ravel(), T])
        assert_jacobian_close(jac[2 * i: 2 * i + 2], central_difference(f, z0, eps=1e-6), rtol=1e-6, atol=1e-8,
                              name=f"region rows of {prob.regions[i][0].contact}")
