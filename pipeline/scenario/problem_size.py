"""The size of a scenario's semi-infinite program, from the scenario and the robot's counts alone.

:func:`estimate_problem_size` counts the variables, constraint rows and Jacobian nonzeros of the NLP that
:class:`pipeline.sip.problem.SipProblem` would build, and bounds the memory the optimize stage would need, without
allocating anything of that size (no Pinocchio model, no kernel, no collision geometry: the robot's parameter file
gives every count). :func:`check_problem_size` refuses a problem above :func:`memory_limit`; ``mcsip check``, the
import stage and the optimize stage (before building the SipProblem) run it, so that a scenario asking for
terabytes stops with one line instead of dying in the allocator.

Counts (the formulas follow ``SipProblem.__init__`` and ``_build_structure``). K phases, m intervals per phase,
J = K m intervals, n = ``sip.poly_order`` (n + 1 Lobatto nodes), Ne = ``sip.equality_order``; the robot has nj
actuated joints and nv = nj + 6 DoFs (ZYX root), nf = nv - (constant joints) of them free, nvel = nf - 6 of them
actuated. Phase k has nc_k contacts, np_k contact points, r_k contact residual rows (one per fixed or constant
component; in the tolerance form two, its position and its rate, bounded by ``contact_tol`` and
``contact_velocity_limit``, a constant component held about a variable of its own) and
t_k = |{k-1, k, k+1} ∩ [0, K)| local durations. ``kept(L, q)`` is the number of rows of a family
with L labels and q coefficients per interval: L (q + (m - 1)(q - 1)) if q > 1 (the first coefficient of every
interval but a phase's first is the previous one's last and is left out), L m if q = 1. For phase k > 0 the rows
shared with phase k - 1's end are left out too (``DynamicsRows._shared_at_start``): with q > 1, the nj torque
rows and kf per point of the contacts held across the boundary (``sip.load_transfer`` continuous or linear; with
``free`` only the torques of the joints that move no contact point of either phase), and r_c per held contact c
(the tolerance form and the grid).

- variables N = (J + 3) nf + sum_k 2 nc_k + K + H_c (control points, beta at both ends of each phase, durations,
  and in the tolerance form H_c hold variables: one per constant component of each contact life);
- ``torque``: sum_k kept(nj, q) rows, q = n + 1 (``grid``: 2, both ends of each interval), each with
  C_k = 4 nf + 2 nc_k + t_k nonzeros;
- ``friction``: sum_k kept(f np_k, q) rows (f = 2 for the cone, 4 for the pyramid), C_k nonzeros each;
- ``contact``: per contact c of phase k, kept(r_c, q_c) rows, q_c = n + 1 (tolerance form), Ne + 1 (equality
  form) or 2 (grid), each with 4 s_c + t_k nonzeros, s_c = the free DoFs that move its surface frame, one more
  for a held constant component's position row (its variable);
- ``velocity``: (J + 2) nvel rows of 2 + K nonzeros;
- ``collision`` (``sip``): sum_k m P_k rows, P_k = the pairs checked in phase k, a robot-environment pair against a ground
  (:meth:`pipeline.scenario.schema.EnvironmentBody.is_ground`) counting once per end sphere of the robot body's
  capsules; 4 s_p + K nonzeros each, s_p = the free DoFs that move either body of the pair;
- ``collision_knot``: per pair, one row per non-transition entry plus one per run of consecutive such entries (the
  run's last end), 4 s_p + K nonzeros each; the grid has no interval minima, and these knot rows are its
  ``collision`` rows;
- ``region``: 2 rows of 4 nf + K nonzeros per partially defined contact on a box (:mod:`pipeline.scenario.region`);
- ``task``: 3 rows of 4 nf + K nonzeros per pose task (``tasks``, :mod:`pipeline.sip.tasks`);
- ``load_transfer`` (``sip.load_transfer: continuous`` or ``linear``): per phase boundary b (1..K-1), one row per
  contact held across it (its weight on both sides), 2 nonzeros each; ``linear`` adds one row per phase (its
  weights' sum at both ends), 2 nc_k nonzeros;
- ``rest``: 2 nf rows of 2 nonzeros.

These counts are exact (``tests/test_bad_sizes_geometry.py`` compares them with the SipProblem), and so is the
Hessian pattern's (the union over the intervals of the upper triangles of their torque-block columns):
H = sum_{d=0..3} (J + 3 - d) h_d + sum_k [(m + 3) nf 2 nc_k + nc_k (2 nc_k + 1) + 2 nc_k t_k]
+ sum_l rows_l nf + sum_{d=0..2} max(K - d, 0), with h_0 = nf (nf + 1) / 2, h_d = nf^2 (control-point rows d
apart), rows_l the control-point rows of the phases next to duration l.

Memory (bytes, :data:`MEMORY_ITEMS`), a coarse upper bound of the peak of ``mcsip optimize``; B_k = m (n + 1)
kernel samples of phase k, a_k = nj + (3 + f) np_k + r_k sample-level rows of 3 nv + nc_k columns and
c_k = 2 nj + f np_k + r_k + 2 chained rows of 4 nv + 2 nc_k + K columns:

- ``jacobian``: 56 per nonzero (int64 rows and columns, their construction copies, the values, their
  concatenation and the copy reordered for CasADi);
- ``blocks``: 25 per entry of the dense per-interval blocks (m x rows x C_k per phase and family: the pattern
  masks, 1 byte, and the dense Jacobian blocks of one evaluation, three float64 arrays);
- ``kernel``: 8 sum_k B_k (3 a_k (3 nv + nc_k) + 2 c_k (4 nv + 2 nc_k + K) + 32 nv): the kernel outputs of every
  phase, kept for the Hessian, twice (the previous evaluation's live until the next is complete), plus the
  sample-level temporaries;
- ``collision``: per entry and knot 8 (3 (4 nv + K) + nv + 16) (gradients, their masked copies, witnesses),
  41 per coarse sample and primitive pair (J (s - 1) + 1 samples, s = ``sip.collision_samples``: a Python float
  per distance, its array and mask), and 16 J s per pair after the ground split (the samples' per-pair minima);
- ``hessian``: 48 per block entry (sum_k m C_k (C_k + 1) / 2: the pattern's construction) and 24 per pattern
  nonzero; with the exact Hessian also 24 per block entry (values), 16 B_k (3 nv + nc_k)^2 per phase (node
  Hessians) and the collision curvature, 48 L (L + 1) / 2 per row (L = 4 s_p + 3) for
  :data:`COLLISION_CURVATURE_FRACTION` of the collision rows (an assumption: the rows within the activation
  distance, not a bound);
- ``second_order`` (exact Hessian): :data:`SECOND_ORDER_BYTES_PER_Z2` (3 nv + nc)^2 per distinct contact set (the
  CasADi expression graphs and functions of :class:`pipeline.sip.second_order.SampleHessian`, an allowance);
- ``ipopt``: 64 MiB plus 384 per nonzero of the KKT matrix (Jacobian, Hessian pattern unless L-BFGS, N + M
  diagonal): IPOPT's copies and MUMPS' factor with its workspace (IPOPT's default ``mumps_mem_percent`` adds
  1000 % to MUMPS' own estimate); an allowance, the fill-in depends on the ordering;
- ``trajectory``: the 1 kHz export of the import and optimize stages
  (:func:`pipeline.trajectory.plan.export_trajectory`), every phase at its longest (``duration_bounds`` max): the
  kernel's sample-level rows, 8 (3 a_k (3 nv + nc_k) + 32 nv) per sample of one chunk
  (:data:`pipeline.trajectory.plan.EXPORT_CHUNK` samples), and 8 (6 nv + nj + 4 P + 96) per sample of the whole motion
  (P contact points: the exported arrays and the base conversion's temporaries);
- ``guess``: 32 (J + 3)^2 for the import stage's dense least-squares fit of the control points
  (:func:`pipeline.trajectory.bspline.interpolate_waypoints`: its normal matrix and factors);
- ``base``: 512 MiB for the interpreter and the libraries (NumPy, Pinocchio, coal, CasADi, IPOPT).

The peak is ``base`` + the problem's arrays (every item but ``ipopt``, ``trajectory`` and ``guess``) + the largest
of ``ipopt`` (during the solve), ``trajectory`` (after it) and ``guess`` (the import stage, before the problem
exists: counted on top, an upper bound). The estimate is for the options of ``mcsip optimize`` (its defaults for
``mcsip check`` and the import stage).
"""

from __future__ import annotations

import math
import os
import resource
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

from pipeline.errors import ScenarioError

#: Memory items of :class:`ProblemSize` (see the module docstring), in order.
MEMORY_ITEMS = ("base", "jacobian", "blocks", "kernel", "collision", "hessian", "second_order", "ipopt", "trajectory",
                "guess")

#: The items that do not coexist: the peak counts the largest of them (see the module docstring).
_SEQUENTIAL = ("ipopt", "trajectory", "guess")

#: Fraction of the memory this process may use (:func:`memory_limit`) a problem may need.
MEMORY_FRACTION = 0.75

#: IPOPT indexes its nonzeros with 32-bit integers: at most this many in the Jacobian or the KKT matrix.
MAX_NONZEROS = 2**31 - 1

#: Allowance [bytes] per squared sample variable (3 nv + nc)^2 of one CasADi second-order kernel (a phase's
#: distinct contact set): its SX graph of the Hessian and the compiled function.
SECOND_ORDER_BYTES_PER_Z2 = 8 * 1024

#: Fraction of the collision rows assumed to carry curvature in the exact Hessian (the entries within the
#: activation distance; an assumption, see the module docstring).
COLLISION_CURVATURE_FRACTION = 0.1

#: Sampling rate [Hz] of the exported trajectory (the import and optimize stages').
TRAJECTORY_RATE = 1000.0

#: Samples per kernel evaluation of the export: :data:`pipeline.trajectory.plan.EXPORT_CHUNK` (not imported:
#: pipeline.trajectory.plan imports SciPy, and ``mcsip check`` stays light; a test keeps them equal).
EXPORT_CHUNK = 1000

_MiB = 1 << 20
_BASE_BYTES = 512 * _MiB
_IPOPT_BASE_BYTES = 64 * _MiB
_ROOT_DOFS = 6


@dataclass(frozen=True)
class ProblemSize:
    """Sizes of one scenario's SIP (see the module docstring): counts per constraint family and memory in bytes."""

    # Options the estimate is for: discretization, contact form, friction form, Hessian.
    options: dict
    # Number of variables N.
    variables: int
    # Constraint rows per family (FAMILIES of pipeline.sip.problem, those present).
    rows: dict
    # Jacobian nonzeros per family.
    nonzeros: dict
    # Nonzeros of the Hessian pattern (upper triangle).
    hessian_nonzeros: int
    # Bytes per memory item (MEMORY_ITEMS).
    memory: dict

    @property
    def n_rows(self) -> int:
        """Number of constraint rows M."""
        return sum(self.rows.values())

    @property
    def n_nonzeros(self) -> int:
        """Number of Jacobian nonzeros."""
        return sum(self.nonzeros.values())

    @property
    def kkt_nonzeros(self) -> int:
        """Nonzeros of IPOPT's KKT matrix: the Jacobian, the Hessian pattern (unless L-BFGS), the diagonal."""
        h = self.hessian_nonzeros if self.options["hessian"] != "lbfgs" else 0
        return self.n_nonzeros + h + self.variables + self.n_rows

    @property
    def memory_bytes(self) -> int:
        """Estimated peak memory [bytes]: base + the problem's arrays + max(ipopt, trajectory, guess)."""
        mem = self.memory
        arrays = sum(v for k, v in mem.items() if k != "base" and k not in _SEQUENTIAL)
        return mem["base"] + arrays + max(mem[k] for k in _SEQUENTIAL)

    def describe(self) -> str:
        """One line: variables, rows, nonzeros, memory."""
        return (f"{self.variables:,} variables, {self.n_rows:,} constraint rows, {self.n_nonzeros:,} Jacobian "
                f"nonzeros, about {_gib(self.memory_bytes)} of memory")


def _gib(nbytes: float) -> str:
    return f"{nbytes / 2**30:.1f} GiB" if nbytes >= 2**30 / 10 else f"{nbytes / 2**20:.0f} MiB"


class _RobotCounts(NamedTuple):
    """What the estimate needs from a robot's parameter file."""

    joints: tuple[str, ...]                      # actuated joints
    link_support: dict                           # link -> frozenset of the actuated joints that move it
    body_links: dict                             # collision body -> links of its capsules
    body_capsules: dict                          # collision body -> number of capsules

    @property
    def nv(self) -> int:
        return len(self.joints) + _ROOT_DOFS


@lru_cache(maxsize=None)
def _robot_counts(name: str) -> _RobotCounts:
    from robots import robot_spec

    spec = robot_spec(name)
    parent = {j.child: (j.parent, j.name) for j in spec.joints}
    parent.update({b.child: (b.parent, None) for b in spec.bushes})
    links = {spec.root_link, *parent}
    support = {}
    for link in links:
        moving, at = set(), link
        while at in parent:
            at, joint = parent[at]
            if joint is not None:
                moving.add(joint)
        support[link] = frozenset(moving)
    body_links: dict[str, tuple[str, ...]] = {}
    body_caps: dict[str, int] = {}
    for cap in spec.capsules:
        if cap.link not in body_links.get(cap.body, ()):
            body_links[cap.body] = body_links.get(cap.body, ()) + (cap.link,)
        body_caps[cap.body] = body_caps.get(cap.body, 0) + 1
    return _RobotCounts(tuple(spec.joint_names), support, body_links, body_caps)


def _kept(labels: int, ncoef: int, m: int) -> int:
    """Rows of a family with ``labels`` rows and ``ncoef`` coefficients per interval over a phase's m intervals."""
    return labels * (ncoef + (m - 1) * (ncoef - 1)) if ncoef > 1 else labels * m


def _knots(checked: list[bool], K: int, m: int) -> int:
    """collision_knot rows of one pair checked in the phases ``checked`` (K,): one per non-transition entry and one
    per run of consecutive non-transition entries (see SipProblem.__init__)."""
    segments: list[tuple[int, bool]] = []             # (length, non-transition entry) in interval order
    for k in range(K):
        if not checked[k]:
            segments.append((m, False))
            continue
        first = k > 0 and not checked[k - 1]          # lift-off / touch-down at the phase's ends
        last = k < K - 1 and not checked[k + 1]
        if m == 1:
            segments.append((1, not (first or last)))
        else:
            segments += [(1, not first), (m - 2, True), (1, not last)]
    have = runs = 0
    previous = False
    for length, ok in segments:
        if length == 0:
            continue
        if ok:
            have += length
            runs += not previous
        previous = ok
    return have + runs


def _collision_rows(scenario, rc, rows: dict, nnz: dict, free_support, is_sip: bool):
    """The collision and collision_knot rows and nonzeros (added to ``rows`` and ``nnz``), with the pairs as
    SipProblem's CollisionModel(split_ground=True) expands them. Returns (interval-minimum entries, knot rows,
    primitive pairs after the ground split, primitive pairs)."""
    K, m = scenario.num_phases, scenario.sip.intervals_per_phase
    # (body pair, count, support, robot-environment)
    col = scenario.collision
    pairs = []
    primitive_pairs = 0
    for a, b in col.robot_environment:
        split = scenario.body(b).is_ground()
        count = 2 * rc.body_capsules[a] if split else 1
        sup = free_support(set().union(*(rc.link_support[lk] for lk in rc.body_links[a])))
        pairs.append(((a, b), count, sup, True))
        primitive_pairs += count if split else rc.body_capsules[a]
    for a, b in col.self_pairs:
        joints = set().union(*(rc.link_support[lk] for lk in rc.body_links[a] + rc.body_links[b]))
        pairs.append(((a, b), 1, free_support(joints), False))
        primitive_pairs += rc.body_capsules[a] * rc.body_capsules[b]
    checked_env = [set(scenario.robot_environment_pairs(k)) for k in range(K)]
    entries = knots = 0
    n_split = 0
    for pair, count, sup, env in pairs:
        checked = [(pair in checked_env[k]) if env else True for k in range(K)]
        e = m * sum(checked) * count if is_sip else 0     # the grid: no interval minima
        entries += e
        rows["collision"] += e
        nnz["collision"] += e * (4 * sup + K)
        n_split += count
        kn = _knots(checked, K, m) * count
        knots += kn
        family = "collision_knot" if is_sip else "collision"   # the grid's collision rows are the knots'
        rows[family] += kn
        nnz[family] += kn * (4 * sup + K)
    return entries, knots, n_split, primitive_pairs


def _hessian_nonzeros(scenario, J: int, nf: int, holds: int) -> int:
    """The exact count of the Hessian pattern's upper triangle (see the module docstring): the control points'
    bands, the shares' blocks, the durations' and the hold variables' diagonal."""
    K, m = scenario.num_phases, scenario.sip.intervals_per_phase
    n_ctrl = J + 3
    h = sum((n_ctrl - d) * (nf * (nf + 1) // 2 if d == 0 else nf * nf) for d in range(4) if n_ctrl > d)
    for k in range(K):
        nc = len(scenario.phases[k].contacts)
        t = len([p for p in (k - 1, k, k + 1) if 0 <= p < K])
        h += (m + 3) * nf * 2 * nc + nc * (2 * nc + 1) + 2 * nc * t
    for lk in range(K):
        lo, hi = max(lk - 1, 0), min(lk + 1, K - 1)
        h += ((hi + 1) * m + 3 - lo * m) * nf
    h += sum(max(K - d, 0) for d in range(3))
    h += holds                                          # the diagonal of the hold variables (linear rows: zero)
    return h


class _Dims(NamedTuple):
    """The counts of the module docstring for one scenario and one set of options."""

    K: int                       # phases
    m: int                       # intervals per phase
    J: int                       # intervals, K m
    nq: int                      # Lobatto nodes per interval, n + 1
    nj: int                      # actuated joints
    nv: int                      # DoFs, nj + 6 (ZYX root)
    nvel: int                    # free actuated joints (the velocity rows' DoFs)
    nf: int                      # free DoFs, nvel + 6
    q_ineq: int                  # coefficients per interval of the torque and friction rows (n + 1; grid: 2)
    q_contact: int               # of the contact rows (n + 1 tolerance, Ne + 1 equality; grid: 2)
    kf: int                      # friction rows per contact point: 2 (cone) or 4 (pyramid)
    rates: bool                  # the tolerance form: position and rate rows, hold variables
    is_sip: bool                 # discretization "sip" (else the grid)
    constant: frozenset          # the scenario's constant joints

    def free_support(self, joints) -> int:
        """s: the free DoFs that move a link moved by the actuated ``joints`` (the root's and the non-constant
        joints among them)."""
        return _ROOT_DOFS + sum(1 for j in joints if j not in self.constant)

    def residuals(self, contact) -> int:
        """r_c: the contact rows per interval coefficient of ``contact``, one per fixed or constant component (two
        in the tolerance form: its position and its rate)."""
        return (len(contact.fixed) + len(contact.constant)) * (2 if self.rates else 1)


def _dims(scenario, rc: _RobotCounts, discretization: str, contact_form: str, friction_form: str) -> _Dims:
    """The :class:`_Dims` of ``scenario`` on the robot counted in ``rc``, for these options."""
    sip = scenario.sip
    K, m, n, Ne = scenario.num_phases, sip.intervals_per_phase, sip.poly_order, sip.equality_order
    nq = n + 1
    constant = frozenset(scenario.constant_joints)
    nvel = sum(1 for j in rc.joints if j not in constant)
    is_sip = discretization == "sip"
    return _Dims(K=K, m=m, J=K * m, nq=nq, nj=len(rc.joints), nv=rc.nv, nvel=nvel, nf=_ROOT_DOFS + nvel,
                 q_ineq=nq if is_sip else 2,                  # the grid: the values at both ends of each interval
                 q_contact=(nq if contact_form == "tolerance" else Ne + 1) if is_sip else 2,
                 kf=2 if friction_form == "cone" else 4, rates=contact_form == "tolerance", is_sip=is_sip,
                 constant=constant)


class _KernelSizes(NamedTuple):
    """What the phases of the dynamics kernel add to the estimate besides their rows and nonzeros (the symbols of
    the module docstring)."""

    share_variables: int         # sum_k 2 nc_k: the share coefficients at both ends of each phase
    blocks: int                  # entries of the dense per-interval Jacobian blocks (m x rows x C_k per phase)
    block_entries: int           # entries of the Hessian blocks, sum_k m C_k (C_k + 1) / 2
    kernel: int                  # float64 values of the kernel outputs, sum_k B_k (3 a_k (3 nv + nc_k) + ...)
    node_hessians: int           # entries of the node Hessians, sum_k B_k (3 nv + nc_k)^2
    largest_phase_rows: int      # max_k a_k (3 nv + nc_k), for the trajectory export
    contact_sets: set            # the phases' distinct contact sets (one second-order kernel each)


def _kernel_rows(scenario, rc: _RobotCounts, d: _Dims, rows: dict, nnz: dict) -> _KernelSizes:
    """The torque, friction and contact rows and nonzeros of every phase (added to ``rows`` and ``nnz``; C_k =
    4 nf + 2 nc_k + t_k nonzeros per torque and friction row, 4 s_c + t_k per contact row) and the sizes of the
    kernel that evaluates them (:class:`_KernelSizes`)."""
    from robots import robot_info

    K, m, nq, nj, nv, nf, kf = d.K, d.m, d.nq, d.nj, d.nv, d.nf, d.kf
    share_variables = blocks = block_entries = kernel = node_hessians = largest_phase_rows = 0
    sets = set()
    gamma = scenario.sip.load_transfer != "free"          # share "gamma": the forces are continuous in time
    for k in range(K):
        contacts = scenario.phase_contacts(k)
        before = {c.name for c in scenario.phase_contacts(k - 1)} if k > 0 else set()
        nc = len(contacts)
        npt = sum(len(c.points) for c in contacts)
        res = sum(d.residuals(c) for c in contacts)
        t = len([p for p in (k - 1, k, k + 1) if 0 <= p < K])
        C = 4 * nf + 2 * nc + t
        share_variables += 2 * nc
        held_points = sum(len(c.points) for c in contacts if c.name in before)
        # share "beta": only the torques of the joints that move no contact point of either phase are shared
        moved = {j for c in contacts + (scenario.phase_contacts(k - 1) if k > 0 else ())
                 for j in rc.link_support[robot_info(scenario.robot).surfaces[c.surface].link]}
        for fam, labels, q, shared in (("torque", nj, d.q_ineq, (nj if gamma else nj - len(moved)) if k > 0 else 0),
                                       ("friction", kf * npt, d.q_ineq, kf * held_points if gamma else 0)):
            r = _kept(labels, q, m) - (shared if q > 1 else 0)
            rows[fam] += r
            nnz[fam] += r * C
            blocks += m * labels * q * C
        for c in contacts:
            shared = c.name in before and d.q_contact > 1 and (d.rates or not d.is_sip)     # the Bernstein map's
            r = _kept(d.residuals(c), d.q_contact, m) - (d.residuals(c) if shared else 0)    # first coefficient
            rows["contact"] += r
            link = robot_info(scenario.robot).surfaces[c.surface].link
            nnz["contact"] += r * (4 * d.free_support(rc.link_support[link]) + t)
            if d.rates:                                 # the held rows' hold variable
                nnz["contact"] += _kept(len(c.constant), d.q_contact, m) - (len(c.constant) if shared else 0)
        blocks += m * res * d.q_contact * C
        block_entries += m * C * (C + 1) // 2
        samples = m * nq
        ncol = 3 * nv + nc
        a_k = nj + (3 + kf) * npt + res
        c_k = 2 * nj + kf * npt + res + 2
        kernel += samples * (3 * a_k * ncol + 2 * c_k * (4 * nv + 2 * nc + K) + 32 * nv)
        node_hessians += samples * ncol * ncol
        largest_phase_rows = max(largest_phase_rows, a_k * ncol)
        sets.add(tuple((c.surface, c.points, c.target, c.friction, c.alpha, c.fixed, c.constant) for c in contacts))
    return _KernelSizes(share_variables, blocks, block_entries, kernel, node_hessians, largest_phase_rows, sets)


def _other_family_rows(scenario, d: _Dims, rows: dict, nnz: dict) -> None:
    """The rows and nonzeros of the families outside the kernel and the collision checks (added to ``rows`` and
    ``nnz``): velocity, region, task, load_transfer and rest."""
    K, nf = d.K, d.nf
    rows["velocity"] = (d.J + 2) * d.nvel
    nnz["velocity"] = rows["velocity"] * (2 + K)
    for c in scenario.contacts.values():
        if not ("x" in c.fixed and "y" in c.fixed) and scenario.body(c.env).shape == "box":
            rows["region"] += 2
            nnz["region"] += 2 * (4 * nf + K)
    rows["task"] = 3 * len(scenario.tasks)
    nnz["task"] = rows["task"] * (4 * nf + K)
    if scenario.sip.load_transfer != "free":
        for b in range(1, K):
            held = set(scenario.phases[b - 1].contacts) & set(scenario.phases[b].contacts)
            rows["load_transfer"] += len(held)
            nnz["load_transfer"] += 2 * len(held)
    if scenario.sip.load_transfer == "linear":
        rows["load_transfer"] += K
        nnz["load_transfer"] += sum(2 * len(p.contacts) for p in scenario.phases)
    rows["rest"] = 2 * nf
    nnz["rest"] = 4 * nf


def _memory(scenario, d: _Dims, kern: _KernelSizes, collision: tuple[int, int, int, int], *, n_nz: int,
            n_rows: int, variables: int, h: int, hessian: str) -> dict:
    """Bytes per memory item (:data:`MEMORY_ITEMS`, the formulas of the module docstring): ``kern`` the kernel's
    sizes, ``collision`` (entries, knot rows, primitive pairs after the ground split, primitive pairs) from
    :func:`_collision_rows`, ``n_nz`` the Jacobian nonzeros, ``n_rows`` the constraint rows, ``h`` the Hessian
    pattern's nonzeros."""
    sip = scenario.sip
    K, J, nj, nv, nf = d.K, d.J, d.nj, d.nv, d.nf
    entries, knots, n_split, primitive_pairs = collision
    memory = dict.fromkeys(MEMORY_ITEMS, 0)
    memory["base"] = _BASE_BYTES
    memory["jacobian"] = 56 * n_nz
    memory["blocks"] = 25 * kern.blocks
    memory["kernel"] = 8 * kern.kernel
    samples = J * (sip.collision_samples - 1) + 1
    memory["collision"] = (8 * (entries + knots) * (3 * (4 * nv + K) + nv + 16) + 41 * samples * primitive_pairs
                           + 16 * J * sip.collision_samples * n_split)
    memory["hessian"] = 48 * kern.block_entries + 24 * h
    if hessian == "exact":
        L = 4 * nf + 3
        memory["hessian"] += (24 * kern.block_entries + 16 * kern.node_hessians
                              + int(COLLISION_CURVATURE_FRACTION * (entries + knots) * 48 * L * (L + 1) // 2))
        memory["second_order"] = sum(SECOND_ORDER_BYTES_PER_Z2 * (3 * nv + len(s)) ** 2 for s in kern.contact_sets)
    kkt = n_nz + (h if hessian != "lbfgs" else 0) + variables + n_rows
    memory["ipopt"] = _IPOPT_BASE_BYTES + 384 * kkt
    chunk = min(math.ceil(scenario.duration_bounds[1] * TRAJECTORY_RATE) + 1, EXPORT_CHUNK)
    motion = math.ceil(K * scenario.duration_bounds[1] * TRAJECTORY_RATE) + 1
    points = sum(len(c.points) for c in scenario.contacts.values())
    memory["trajectory"] = 8 * (chunk * (3 * kern.largest_phase_rows + 32 * nv)
                                + motion * (6 * nv + nj + 4 * points + 96))
    memory["guess"] = 32 * (J + 3) ** 2                  # n_ctrl^2
    return memory


def estimate_problem_size(scenario, *, discretization: str = "sip", contact_form: str = "tolerance",
                          friction_form: str = "cone", hessian: str = "exact") -> ProblemSize:
    """Sizes of the SIP of ``scenario`` for these options (the defaults of ``mcsip optimize``); see the module
    docstring for the formulas. Touches no array of the problem's size."""
    from pipeline.trajectory.plan import share_boundaries

    rc = _robot_counts(scenario.robot)
    d = _dims(scenario, rc, discretization, contact_form, friction_form)
    rows = dict.fromkeys(("torque", "friction", "contact", "velocity", "collision", "collision_knot", "region",
                          "task", "load_transfer", "rest"), 0)
    nnz = dict(rows)
    holds = (sum(len(scenario.contacts[name].constant) for name, _, _ in share_boundaries(scenario))
             if d.rates else 0)
    kern = _kernel_rows(scenario, rc, d, rows, nnz)
    variables = (d.J + 3) * d.nf + d.K + holds + kern.share_variables
    collision = _collision_rows(scenario, rc, rows, nnz, d.free_support, d.is_sip)
    _other_family_rows(scenario, d, rows, nnz)
    rows = {f: v for f, v in rows.items() if v or f in ("velocity", "collision", "rest")}
    nnz = {f: nnz[f] for f in rows}
    h = _hessian_nonzeros(scenario, d.J, d.nf, holds)
    memory = _memory(scenario, d, kern, collision, n_nz=sum(nnz.values()), n_rows=sum(rows.values()),
                     variables=variables, h=h, hessian=hessian)
    options = {"discretization": discretization, "contact_form": contact_form, "friction_form": friction_form,
               "hessian": hessian}
    return ProblemSize(options=options, variables=variables, rows=rows, nonzeros=nnz, hessian_nonzeros=h,
                       memory=memory)


def memory_limit() -> tuple[int, str]:
    """The largest estimate :func:`check_problem_size` accepts [bytes] and how it was found:
    :data:`MEMORY_FRACTION` of the least of the machine's physical memory, this process's cgroup limit
    (``/sys/fs/cgroup/memory.max``) and its address-space limit (``RLIMIT_AS``)."""
    candidates = []
    try:
        candidates.append((os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"), "this machine's memory"))
    except (ValueError, OSError, AttributeError):
        pass
    try:
        text = open("/sys/fs/cgroup/memory.max", encoding="ascii").read().strip()
        if text.isdigit():
            candidates.append((int(text), "the cgroup memory limit"))
    except OSError:
        pass
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY and soft > 0:
        candidates.append((soft, "the address-space limit"))
    if not candidates:
        candidates.append((16 << 30, "an assumed 16 GiB"))
    total, what = min(candidates)
    return int(MEMORY_FRACTION * total), f"{MEMORY_FRACTION:.0%} of {what}, {_gib(total)}"


def check_problem_size(scenario, **options) -> ProblemSize:
    """:func:`estimate_problem_size` (``options``: its keywords), refused with a one-line
    :class:`~pipeline.errors.ScenarioError` above :func:`memory_limit` or :data:`MAX_NONZEROS`."""
    size = estimate_problem_size(scenario, **options)
    limit, how = memory_limit()
    sip = scenario.sip
    cause = None
    if size.memory_bytes > limit:
        cause = f"about {_gib(size.memory_bytes)} of memory, above the limit {_gib(limit)} ({how})"
    elif max(size.n_nonzeros, size.kkt_nonzeros) > MAX_NONZEROS:
        cause = f"{size.kkt_nonzeros:,} KKT nonzeros, above IPOPT's 32-bit index limit {MAX_NONZEROS:,}"
    if cause is not None:
        raise ScenarioError(
            f"scenario {scenario.name!r}: sip: the optimizer's problem ({size.variables:,} variables, "
            f"{size.n_rows:,} constraint rows, {size.n_nonzeros:,} Jacobian nonzeros) would need {cause}; reduce "
            f"sip.intervals_per_phase ({sip.intervals_per_phase}), sip.poly_order ({sip.poly_order}), the "
            f"phases ({scenario.num_phases}) or the collision pairs ({scenario.collision.num_pairs})")
    return size
