"""The fidelity verdict of a simulated replay: does the robot execute the plan *as planned* (issue 17)?

Staying up is not enough: a plan whose touchdowns are impacts, whose loads jump, or whose contacts the simulated
robot does not actually lean on, "works" in a replay without being the motion that was planned. Four criteria,
each pass / fail with the measured figures next to it (W = m g, the simulated robot's weight; loads are normal
forces: simulated = the sum of MuJoCo's contact normal forces on a pad or capsule, planned = the planned surface
force along the contact's environment normal, the target frame's z axis):

=======================  ===========================================================================================
criterion                passes when
=======================  ===========================================================================================
``foot_force_rms``       for each foot, the RMS of simulated - planned *vertical* force over the plan's span [0, T]
                         (the hold excluded) is <= 10 % W
``no_unplanned_load``    (a) the time during which any body not in a planned contact carries > 5 % W, in all (the
                         union over bodies), is <= 20 ms; (b) every planned contact's simulated peak load over its
                         span is <= 1.5 x its planned peak + 10 % W (no impacts)
``contacts_carry_load``  every planned contact carries > 1 % W during >= 90 % of the time its planned load is > 5 % W
``no_foot_hop``          a foot planned with > 15 % W does not drop below 5 % W for more than 10 ms at a time
=======================  ===========================================================================================

The thresholds are :class:`Criteria` (the issue's values). ``foot_force_rms`` is measured over the plan's span as
the issue asks; the three others over the whole recording, the plan and its hold (the plan holds its final state
and loads).

Names. Feet are the robot's surfaces on a sole plate behind an ankle bush (``spec.bushes``, from the robot's
parameter file); "bodies" are the robot contact surfaces (outside their planned contacts) and the collision
bodies (capsules; not while a surface they carry, ``scenario.surface_bodies``, is in a planned contact). Which
contact a surface is planned in at each sample comes from the scenario's phases and the trajectory's
``phase_start`` (the last phase during the hold).

A run that stopped before the plan's end (a fall) fails the verdict (``covered``), whatever the criteria say on
the part it recorded. The simulate stage gates on the flexible-ankle replay (:data:`GATE`), reports the rigid one.
Pure computation on arrays: the inputs can be fabricated (tests).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

#: Whether ``mcsip simulate`` (and so ``mcsip run``) fails when the flexible-ankle replay's verdict fails: the ONE
#: switch (``mcsip simulate --no-fidelity-gate`` turns it off for one run).
GATE = True

#: The criteria, in report order.
CRITERIA = ("foot_force_rms", "no_unplanned_load", "contacts_carry_load", "no_foot_hop")


@dataclass(frozen=True, kw_only=True)
class Criteria:
    """Thresholds of the four criteria (issue 17); loads as fractions of the robot's weight m g [-]."""

    # Foot vertical force RMS error, planned vs simulated over the plan's span.
    foot_force_rms: float = 0.10
    # A body not in a planned contact is loaded above this ...
    unplanned_load: float = 0.05
    # ... for at most this long in all [s].
    unplanned_time: float = 0.020
    # A contact's simulated peak load <= peak_factor x its planned peak + peak_margin.
    peak_factor: float = 1.5
    peak_margin: float = 0.10
    # A planned contact carries load (above carry_load) ...
    carry_load: float = 0.01
    # ... during at least this fraction ...
    carry_fraction: float = 0.90
    # ... of the time its planned load exceeds this.
    carry_planned: float = 0.05
    # A foot planned above hop_planned ...
    hop_planned: float = 0.15
    # ... does not drop below hop_floor ...
    hop_floor: float = 0.05
    # ... for longer than this at a time [s].
    hop_time: float = 0.010


def _r(x, digits: int = 3) -> float:
    """A JSON figure, rounded once here (the report prints it as is): N to 1 mN, s to 0.1 ms by default."""
    return round(float(x), digits)


def feet_of(spec) -> tuple[str, ...]:
    """The robot's feet: its contact surfaces carried by a sole plate behind an ankle bush (spec order)."""
    plates = {b.child for b in spec.bushes}
    return tuple(s.name for s in spec.surfaces if s.link in plates)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def planned_contacts(scenario, phase_start: np.ndarray, t: np.ndarray, surfaces) -> np.ndarray:
    """The contact each surface is planned in at each time: (n, ns) indices into ``list(scenario.contacts)``, -1
    where none. Phase of t: the last phase starting at or before t (the last phase during the hold)."""
    K = scenario.num_phases
    names = list(scenario.contacts)
    phase = np.clip(np.searchsorted(np.asarray(phase_start, dtype=float), t, side="right") - 1, 0, K - 1)
    table = np.full((K, len(surfaces)), -1, dtype=int)
    for k, p in enumerate(scenario.phases):
        for name in p.contacts:
            table[k, list(surfaces).index(scenario.contacts[name].surface)] = names.index(name)
    return table[phase]


class _Series(NamedTuple):
    """What the criteria of :func:`fidelity_verdict` read, on the recording's n samples."""

    c: Criteria                  # the thresholds
    W: float                     # m g [N]
    dt: float                    # [s]
    n: int
    t: np.ndarray                # (n,) [s]
    surfaces: tuple              # (ns,) the robot's contact surfaces
    contact: np.ndarray          # (n, ns) index of the planned contact on each surface (scenario order), -1: none
    f_plan: np.ndarray           # (n, ns, 3) planned surface forces [N], world
    load_plan: np.ndarray        # (n, ns) planned normal loads [N]
    load_sim: np.ndarray         # (n, ns) simulated normal loads [N]
    feet: list                   # the foot surfaces
    in_plan: np.ndarray          # (n,) the samples of the plan's span
    held: list                   # per planned contact: (name, its scenario entry, its surface's column, (n,) span)


def fidelity_verdict(ref, rec, scenario, spec, *, weight: float, criteria: Criteria = Criteria(),
                     controller: str = "joint PD") -> dict:
    """The verdict of one replay (see the module docstring); JSON-able.

    ``ref``: :class:`pipeline.sim.simulation.Reference` (``t``, ``dt``, ``duration``, ``surfaces``, ``force`` (n, ns, 3)
    planned surface forces [N] world, ``phase_start``); ``rec``: :class:`pipeline.sim.simulation.Recording` (``n``,
    ``surfaces``, ``wrench`` (n, ns, 6), ``normal_force`` (n, ns), ``bodies``, ``body_normal_force`` (n, nb));
    ``weight`` = m g [N]; ``controller`` names the replay's controller in the verdict.

    Returns ``pass``, ``failing`` (criterion names), ``covered`` (the recording reaches the plan's end),
    ``criteria`` (name -> ``pass``, ``limit`` in words and the measured figures per foot, body or contact),
    ``controller``, ``weight_N`` and the ``thresholds``.
    """
    c, W, dt = criteria, float(weight), float(ref.dt)
    n = int(rec.n)
    surfaces = tuple(rec.surfaces)
    t = np.asarray(ref.t[:n], dtype=float)
    n_plan = int(np.searchsorted(np.asarray(ref.t), ref.duration + 0.5 * dt, side="right"))
    covered = n >= n_plan
    in_plan = t <= ref.duration + 0.5 * dt
    contact = planned_contacts(scenario, ref.phase_start, t, surfaces)               # (n, ns), -1: none
    cid = {name: j for j, name in enumerate(scenario.contacts)}
    f_plan = np.asarray(ref.force[:n], dtype=float)                                  # (n, ns, 3)
    load_plan = np.zeros((n, len(surfaces)))                                         # planned normal loads [N]
    for name, ct in scenario.contacts.items():
        sel = contact == cid[name]                                                   # (n, ns)
        load_plan[sel] = f_plan[sel] @ ct.target.rotation()[:, 2]
    load_sim = np.asarray(rec.normal_force, dtype=float)[:n]                         # (n, ns)
    feet = [f for f in feet_of(spec) if f in surfaces]
    # (contact, its scenario entry, its surface's column, the samples where it is planned) of every planned contact
    held = [(name, ct, surfaces.index(ct.surface), contact[:, surfaces.index(ct.surface)] == cid[name])
            for name, ct in scenario.contacts.items()]
    held = [h for h in held if h[3].any()]
    s = _Series(c, W, dt, n, t, surfaces, contact, f_plan, load_plan, load_sim, feet, in_plan, held)
    crit = {"foot_force_rms": _foot_force_rms(s, rec), "no_unplanned_load": _no_unplanned_load(s, rec, scenario),
            "contacts_carry_load": _contacts_carry_load(s), "no_foot_hop": _no_foot_hop(s)}

    failing = [k for k in CRITERIA if not crit[k]["pass"]]
    return {"pass": covered and not failing, "failing": failing, "controller": controller,
            "covered": {"pass": covered, "plan_s": _r(ref.duration, 4), "recorded_s": _r(n * dt, 4)},
            "weight_N": _r(W), "criteria": crit, "thresholds": asdict(c)}


def _foot_force_rms(s: _Series, rec) -> dict:
    """Criterion 1: each foot's vertical force RMS error, planned vs simulated, over the plan's span."""
    c, W, n, surfaces, f_plan, feet, in_plan = s.c, s.W, s.n, s.surfaces, s.f_plan, s.feet, s.in_plan
    rms = {}
    for f in feet:
        i = surfaces.index(f)
        err = np.asarray(rec.wrench, dtype=float)[:n][in_plan, i, 2] - f_plan[in_plan, i, 2]
        e = float(np.sqrt(np.mean(err ** 2))) if err.size else 0.0
        rms[f] = {"rms_error_N": _r(e), "rms_error_weight_pct": _r(100 * e / W), "pass": e <= c.foot_force_rms * W}
    return {"pass": all(r["pass"] for r in rms.values()),
            "limit": f"vertical force RMS error of each foot over the plan <= {100 * c.foot_force_rms:g} % m g",
            "limit_N": _r(c.foot_force_rms * W), "feet": rms}


def _no_unplanned_load(s: _Series, rec, scenario) -> dict:
    """Criterion 2: (a) the time bodies not in a planned contact carry load, (b) each contact's peak against its
    planned peak."""
    c, W, dt, n, t = s.c, s.W, s.dt, s.n, s.t
    surfaces, contact, load_plan, load_sim, held = s.surfaces, s.contact, s.load_plan, s.load_sim, s.held
    thr = c.unplanned_load * W
    loaded_any = np.zeros(n, dtype=bool)
    bodies = {}
    for i, s in enumerate(surfaces):
        on = (contact[:, i] < 0) & (load_sim[:, i] > thr)
        if on.any():
            bodies[s] = {"kind": "surface", "time_s": _r(on.sum() * dt, 4), "peak_N": _r(load_sim[on, i].max()),
                         "t_first": _r(t[np.argmax(on)], 4)}
            loaded_any |= on
    in_contact = contact >= 0
    body_load = np.asarray(rec.body_normal_force, dtype=float)[:n]
    for b, name in enumerate(rec.bodies):
        carried = [i for i, s in enumerate(surfaces) if name in scenario.surface_bodies.get(s, ())]
        planned = in_contact[:, carried].any(axis=1) if carried else np.zeros(n, dtype=bool)
        on = ~planned & (body_load[:, b] > thr)
        if on.any():
            bodies[name] = {"kind": "collision body", "time_s": _r(on.sum() * dt, 4),
                            "peak_N": _r(body_load[on, b].max()), "t_first": _r(t[np.argmax(on)], 4)}
            loaded_any |= on
    unplanned_s = _r(loaded_any.sum() * dt, 4)
    peaks = {}
    for name, ct, i, span in held:
        planned_peak = float(load_plan[span, i].max())
        k = int(np.flatnonzero(span)[np.argmax(load_sim[span, i])])
        limit = c.peak_factor * planned_peak + c.peak_margin * W
        peaks[name] = {"surface": ct.surface, "planned_peak_N": _r(planned_peak),
                       "simulated_peak_N": _r(load_sim[k, i]),
                       "t_peak": _r(t[k], 4), "limit_N": _r(limit), "pass": bool(load_sim[k, i] <= limit)}
    unplanned_pass = unplanned_s <= c.unplanned_time + 1e-12
    peaks_pass = all(p["pass"] for p in peaks.values())
    return {
        "pass": unplanned_pass and peaks_pass,
        "limit": (f"bodies not in a planned contact loaded > {100 * c.unplanned_load:g} % m g for <= "
                  f"{1e3 * c.unplanned_time:g} ms in all; each contact's peak <= {c.peak_factor:g} x planned peak "
                  f"+ {100 * c.peak_margin:g} % m g"),
        "unplanned_time_s": unplanned_s, "unplanned_time_pass": unplanned_pass,
        "threshold_N": _r(thr), "limit_s": c.unplanned_time, "bodies": bodies, "peaks": peaks,
        "peaks_pass": peaks_pass}


def _contacts_carry_load(s: _Series) -> dict:
    """Criterion 3: every planned contact carries load while its planned load is significant."""
    c, W, dt, load_plan, load_sim, held = s.c, s.W, s.dt, s.load_plan, s.load_sim, s.held
    carry = {}
    for name, ct, i, span in held:
        need = span & (load_plan[:, i] > c.carry_planned * W)
        got = need & (load_sim[:, i] > c.carry_load * W)
        frac = float(got.sum() / need.sum()) if need.any() else None
        lost = _runs(need & ~got)
        carry[name] = {"surface": ct.surface, "planned_loaded_s": _r(need.sum() * dt, 4),
                       "carried_fraction": None if frac is None else _r(frac, 4),
                       "unloaded_s": _r((need & ~got).sum() * dt, 4), "unloaded_stretches": len(lost),
                       "pass": frac is None or frac >= c.carry_fraction}
    return {
        "pass": all(x["pass"] for x in carry.values()),
        "limit": (f"each contact carries > {100 * c.carry_load:g} % m g during >= {100 * c.carry_fraction:g} % of the "
                  f"time its planned load exceeds {100 * c.carry_planned:g} % m g"),
        "contacts": carry}


def _no_foot_hop(s: _Series) -> dict:
    """Criterion 4: a loaded foot does not drop its load for long."""
    c, W, dt, t, surfaces, load_plan, load_sim, feet = s.c, s.W, s.dt, s.t, s.surfaces, s.load_plan, s.load_sim, s.feet
    hops = {}
    for f in feet:
        i = surfaces.index(f)
        drop = (load_plan[:, i] > c.hop_planned * W) & (load_sim[:, i] < c.hop_floor * W)
        stretches = _runs(drop)
        longest = max(stretches, key=lambda ab: ab[1] - ab[0], default=None)
        long_s = 0.0 if longest is None else (longest[1] - longest[0]) * dt
        hops[f] = {"longest_drop_s": _r(long_s, 4), "t_longest": None if longest is None else _r(t[longest[0]], 4),
                   "drops_over_limit": sum((b - a) * dt > c.hop_time + 1e-12 for a, b in stretches),
                   "dropped_s": _r(drop.sum() * dt, 4), "pass": long_s <= c.hop_time + 1e-12}
    return {
        "pass": all(h["pass"] for h in hops.values()),
        "limit": (f"a foot planned with > {100 * c.hop_planned:g} % m g does not drop below {100 * c.hop_floor:g} % "
                  f"m g for more than {1e3 * c.hop_time:g} ms"),
        "feet": hops}


def failure_summary(verdict: dict) -> str:
    """The failing criteria with their worst figures, one line (for :class:`pipeline.errors.FidelityError`)."""
    crit = verdict["criteria"]
    parts = []
    if not verdict["covered"]["pass"]:
        parts.append(f"the run stopped at {verdict['covered']['recorded_s']:.3f} s of the plan's "
                     f"{verdict['covered']['plan_s']:.3f} s")
    for name in verdict["failing"]:
        x = crit[name]
        if name == "foot_force_rms":
            bad = [f"{f} {r['rms_error_weight_pct']:.1f} %" for f, r in x["feet"].items() if not r["pass"]]
            parts.append(f"foot_force_rms ({', '.join(bad)} of m g > {100 * verdict['thresholds']['foot_force_rms']:g} %)")
        elif name == "no_unplanned_load":
            bits = []
            if not x["unplanned_time_pass"]:
                top = max(x["bodies"].items(), key=lambda kv: kv[1]["peak_N"])
                bits.append(f"{1e3 * x['unplanned_time_s']:.0f} ms unplanned load > {1e3 * x['limit_s']:g} ms, "
                            f"worst {top[0]} {top[1]['peak_N']:.0f} N at {top[1]['t_first']:.3f} s")
            for cn, p in x["peaks"].items():
                if not p["pass"]:
                    bits.append(f"{cn} peak {p['simulated_peak_N']:.0f} N > {p['limit_N']:.0f} N")
            parts.append(f"no_unplanned_load ({'; '.join(bits[:4])}{'; ...' if len(bits) > 4 else ''})")
        elif name == "contacts_carry_load":
            bad = [f"{cn} {100 * r['carried_fraction']:.0f} %" for cn, r in x["contacts"].items() if not r["pass"]]
            parts.append(f"contacts_carry_load ({', '.join(bad)} of their loaded time "
                         f"< {100 * verdict['thresholds']['carry_fraction']:g} %)")
        elif name == "no_foot_hop":
            bad = [f"{f} {1e3 * h['longest_drop_s']:.0f} ms at {h['t_longest']:.3f} s" for f, h in x["feet"].items()
                   if not h["pass"]]
            parts.append(f"no_foot_hop ({', '.join(bad)} > {1e3 * verdict['thresholds']['hop_time']:g} ms)")
    return "; ".join(parts)
