"""Why a replay fails its fidelity verdict: the criteria of :mod:`pipeline.sim.fidelity` broken down per phase and
contact.

``python -m pipeline.bench.fidelity_breakdown RUNS_DIR/SCENARIO [--run flexible|rigid|NAME] [--scenario REF]`` reads the
scenario's ``optimize/trajectory.npz`` and ``simulate/<run>.npz`` (the recordings of ``mcsip simulate``) and prints, as
JSON:

- ``feet``: per phase and foot, the RMS of the simulated - planned vertical force [N], split into the part due to
  the *total* vertical force (``total``: the body's dynamics: every foot's share of (sum simulated - sum planned),
  in the planned proportions) and the part due to the *distribution* between the contacts (``distribution``:
  simulated - planned share of the simulated total). Under position tracking the distribution is set by the
  limbs' and the ankle bushes' stiffness, not by the plan; the total by the body's motion;
- ``unplanned``: the stretches where a surface carries > 5 % m g outside its planned contacts (start, length, peak),
  with the surface's height above the height it had at its last planned contact and the bush compression;
- ``unloaded``: the stretches where a planned contact carries <= 1 % m g while its planned load is > 5 % m g, with
  the surface's height error (simulated - planned frame height [mm]) and the waist's height error then;
- ``peaks``: each contact's simulated peak load, its time and the planned load then.

Pure post-processing: it runs no simulation.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import NamedTuple

import numpy as np


def _runs(mask):
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    e = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(e[::2].tolist(), e[1::2].tolist()))


def _planned_surface_xyz(model, index, ref):
    """(n, ns, 3) surface frame origins at the planned states (bushes undeflected, no sag) [m]."""
    import mujoco

    from pipeline.sim.simulation import planned_qpos

    d = mujoco.MjData(model)
    out = np.empty((ref.n, len(index.surfaces), 3))
    for k in range(ref.n):
        d.qpos[:] = planned_qpos(model, index, ref, k)
        mujoco.mj_kinematics(model, d)
        out[k] = d.site_xpos[index.surface_site]
    return out


class _Series(NamedTuple):
    """A replay and its plan on the recording's samples (n of them, ns surfaces)."""
    scenario: object
    ref: object              # pipeline.sim.simulation.Reference
    W: float                 # the robot's weight m g [N]
    t: np.ndarray            # (n,) [s]
    surfaces: tuple          # (ns,) surface names
    feet: list               # the robot's feet among them
    contact: np.ndarray      # (n, ns) index of the planned contact on the surface, -1 if none
    load_plan: np.ndarray    # (n, ns) planned load along the contact normal [N]
    load_sim: np.ndarray     # (n, ns) simulated normal force [N]
    fz_sim: np.ndarray       # (n, ns) simulated vertical force [N]
    fz_plan: np.ndarray      # (n, ns) planned vertical force [N]
    in_plan: np.ndarray      # (n,) bool: t within the plan (not the hold after it)
    phase: np.ndarray        # (n,) the phase of each sample
    xyz_plan: np.ndarray     # (n, ns, 3) surface frames at the planned states [m]
    xyz_sim: np.ndarray      # (n, ns, 3) simulated surface frames [m]
    base_dz: np.ndarray      # (n,) simulated - planned waist height [m]
    bush: np.ndarray         # (n, 6) or (n, 0) ankle bush deflections [m, rad]


def _load(scenario_dir: Path, run: str, scenario_ref: str | None) -> _Series:
    """The recording ``simulate/<run>.npz`` and the plan ``optimize/trajectory.npz`` of ``scenario_dir``."""
    from pipeline import GRAVITY
    from pipeline.sim.fidelity import feet_of, planned_contacts
    from pipeline.sim.mjscene import build_scene
    from pipeline.scenario.schema import load_scenario
    from pipeline.sim.simulation import load_reference
    from robots import robot_spec
    from robots.mjcf import TIMESTEP

    scenario = load_scenario(scenario_ref or scenario_dir.name)
    spec = robot_spec(scenario.robot)
    rec = np.load(scenario_dir / "simulate" / f"{run}.npz")
    meta = json.loads(str(rec["meta"]))
    ref = load_reference(scenario_dir / "optimize" / "trajectory.npz", spec, dt=TIMESTEP, hold=float(rec["t"][-1]),
                         scenario=scenario)
    model, index = build_scene(scenario, rigid_ankles=meta["ankles"] == "rigid")
    W = float(model.body_subtreemass[model.body(spec.root_link).id]) * GRAVITY
    n = rec["t"].size
    t = ref.t[:n]
    surfaces = tuple(str(s) for s in rec["surfaces"])
    contact = planned_contacts(scenario, ref.phase_start, t, surfaces)
    f_plan = ref.force[:n]
    load_plan = np.zeros((n, len(surfaces)))
    for j, name in enumerate(scenario.contacts):
        sel = contact == j
        load_plan[sel] = f_plan[sel] @ scenario.contacts[name].target.rotation()[:, 2]
    K = scenario.num_phases
    return _Series(scenario=scenario, ref=ref, W=W, t=t, surfaces=surfaces,
                   feet=[f for f in feet_of(spec) if f in surfaces], contact=contact, load_plan=load_plan,
                   load_sim=rec["normal_force"][:n], fz_sim=rec["wrench"][:n, :, 2], fz_plan=f_plan[:, :, 2],
                   in_plan=t <= ref.duration + 1e-9,
                   phase=np.clip(np.searchsorted(ref.phase_start, t, side="right") - 1, 0, K - 1),
                   xyz_plan=_planned_surface_xyz(model, index, ref)[:n], xyz_sim=rec["surface_xyz"][:n],
                   base_dz=rec["base_xyz"][:n, 2] - ref.base_xyz[:n, 2], bush=rec["bush"][:n])


def breakdown(scenario_dir: Path, run: str = "flexible", scenario_ref: str | None = None) -> dict:
    """The breakdown of the module docstring, as a JSON-ready dict."""
    s = _load(Path(scenario_dir), run, scenario_ref)
    out: dict = {"scenario": s.scenario.name, "run": run, "weight_N": round(s.W, 1),
                 "plan_s": round(s.ref.duration, 3), "phase_start": [round(float(x), 3) for x in s.ref.phase_start]}
    out["feet"] = _feet(s)
    out["unplanned"] = _unplanned(s)
    out["unloaded"] = _unloaded(s)
    out["peaks"] = _peaks(s)
    out["waist_dz_mm"] = {"mean": round(1e3 * float(s.base_dz.mean()), 2),
                          "min": round(1e3 * float(s.base_dz.min()), 2)}
    return out


def _feet(s: _Series) -> dict:
    """Foot vertical force error per phase and over the plan: the part due to the total vertical force
    (each foot's planned share of sum simulated - sum planned) and the part due to the distribution."""
    fz_sim, fz_plan, in_plan = s.fz_sim, s.fz_plan, s.in_plan
    S_sim, S_plan = fz_sim.sum(axis=1), fz_plan.sum(axis=1)
    rows = []
    for k in range(s.scenario.num_phases):
        sel = (s.phase == k) & in_plan
        if not sel.any():
            continue
        row = {"phase": k, "contacts": list(s.scenario.phases[k].contacts),
               "t": [round(float(s.t[sel][0]), 3), round(float(s.t[sel][-1]), 3)],
               "total_fz_rms_error_N": round(float(np.sqrt(np.mean((S_sim - S_plan)[sel] ** 2))), 1)}
        for f in s.feet:
            i = s.surfaces.index(f)
            share = np.where(S_plan > 1.0, fz_plan[:, i] / np.maximum(S_plan, 1.0), 0.0)
            e = fz_sim[:, i] - fz_plan[:, i]
            e_tot = share * (S_sim - S_plan)
            row[f] = {"rms_N": round(float(np.sqrt(np.mean(e[sel] ** 2))), 1),
                      "mean_N": round(float(np.mean(e[sel])), 1),
                      "total_rms_N": round(float(np.sqrt(np.mean(e_tot[sel] ** 2))), 1),
                      "distribution_rms_N": round(float(np.sqrt(np.mean((e - e_tot)[sel] ** 2))), 1),
                      "planned_mean_N": round(float(np.mean(fz_plan[sel, i])), 1)}
        rows.append(row)
    whole = {}
    for f in s.feet:
        i = s.surfaces.index(f)
        share = np.where(S_plan > 1.0, fz_plan[:, i] / np.maximum(S_plan, 1.0), 0.0)
        e = (fz_sim[:, i] - fz_plan[:, i])[in_plan]
        e_tot = (share * (S_sim - S_plan))[in_plan]
        whole[f] = {"rms_pct": round(float(100 * np.sqrt(np.mean(e ** 2)) / s.W), 1),
                    "total_rms_pct": round(float(100 * np.sqrt(np.mean(e_tot ** 2)) / s.W), 1),
                    "distribution_rms_pct": round(float(100 * np.sqrt(np.mean((e - e_tot) ** 2)) / s.W), 1)}
    return {"whole_plan": whole, "phases": rows}


def _unplanned(s: _Series) -> list[dict]:
    """Stretches of at least 5 samples where a surface carries > 5 % m g outside its planned contacts."""
    un = []
    for i, name in enumerate(s.surfaces):
        for a, b in _runs((s.contact[:, i] < 0) & (s.load_sim[:, i] > 0.05 * s.W)):
            if b - a < 5:
                continue
            before = np.flatnonzero(s.contact[:a, i] >= 0)
            item = {"surface": name, "t": round(float(s.t[a]), 3), "duration_s": round((b - a) * s.ref.dt, 3),
                    "peak_N": round(float(s.load_sim[a:b, i].max()), 1),
                    "planned_lift_mm": round(1e3 * float(s.xyz_plan[a:b, i, 2].max() - s.xyz_plan[before[-1], i, 2]),
                                             2) if before.size else None}
            if name in s.feet and s.bush.shape[1]:
                c = 0 if name.startswith("r") else 3
                item["bush_compression_mm_at_start"] = round(1e3 * float(s.bush[a, c]), 2)
            un.append(item)
    return un


def _unloaded(s: _Series) -> list[dict]:
    """Per planned contact: how long it carries <= 1 % m g while planned with > 5 % m g, and the surface's and
    the waist's height errors [mm] then."""
    lost = []
    dt = s.ref.dt
    for j, name in enumerate(s.scenario.contacts):
        i = s.surfaces.index(s.scenario.contacts[name].surface)
        need = (s.contact[:, i] == j) & (s.load_plan[:, i] > 0.05 * s.W)
        if not need.any():
            continue
        gone = need & (s.load_sim[:, i] <= 0.01 * s.W)
        st = _runs(gone)
        dz = 1e3 * (s.xyz_sim[:, i, 2] - s.xyz_plan[:, i, 2])
        lost.append({"contact": name, "surface": s.scenario.contacts[name].surface,
                     "planned_loaded_s": round(need.sum() * dt, 3), "unloaded_s": round(gone.sum() * dt, 3),
                     "stretches": len(st), "planned_load_mean_N": round(float(s.load_plan[need, i].mean()), 1),
                     "simulated_load_mean_N": round(float(s.load_sim[need, i].mean()), 1),
                     "surface_dz_mm_while_loaded": round(float(np.mean(dz[need & ~gone])), 2) if (need & ~gone).any()
                     else None,
                     "surface_dz_mm_while_unloaded": round(float(np.mean(dz[gone])), 2) if gone.any() else None,
                     "waist_dz_mm_while_unloaded": round(1e3 * float(np.mean(s.base_dz[gone])), 2) if gone.any()
                     else None,
                     "longest": max(([round(float(s.t[a]), 3), round((b - a) * dt, 3)] for a, b in st),
                                    key=lambda x: x[1], default=None)})
    return lost


def _peaks(s: _Series) -> list[dict]:
    """Each surface's simulated peak load (if > 5 % m g), its time, the planned load then and how far its next
    planned contact is."""
    peaks = []
    for i, name in enumerate(s.surfaces):
        if s.load_sim[:, i].max() < 0.05 * s.W:
            continue
        k = int(np.argmax(s.load_sim[:, i]))
        nxt = np.flatnonzero(s.contact[k:, i] >= 0)
        peaks.append({"surface": name, "t": round(float(s.t[k]), 3), "peak_N": round(float(s.load_sim[k, i]), 1),
                      "peak_weight": round(float(s.load_sim[k, i] / s.W), 2),
                      "planned_load_then_N": round(float(s.load_plan[k, i]), 1),
                      "planned_in_contact_then": bool(s.contact[k, i] >= 0),
                      "planned_contact_in_s": None if not nxt.size else round(float(nxt[0] * s.ref.dt), 3),
                      "surface_dz_mm_then": round(1e3 * float(s.xyz_sim[k, i, 2] - s.xyz_plan[k, i, 2]), 2)})
    return peaks


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m pipeline.bench.fidelity_breakdown", description=__doc__.splitlines()[0])
    p.add_argument("scenario_dir", help="RUNS_DIR/SCENARIO of a `mcsip run ... --until simulate`")
    p.add_argument("--run", default="flexible", help="recording simulate/<run>.npz (default: flexible)")
    p.add_argument("--scenario", default=None, help="scenario name or YAML path (default: the directory's name)")
    a = p.parse_args(argv)
    print(json.dumps(breakdown(Path(a.scenario_dir), a.run, a.scenario), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
