"""An independent check of an exported plan (``optimize/trajectory.npz``): contact surface speeds and force jumps.

Issue 17's acceptance check, written against the exported trajectory alone: the free-flyer model of the URDF
(Pinocchio, ``pin.buildModelFromUrdf`` with a free-flyer root, not the optimizer's ZYX-root model), the 1 kHz
``q`` (xyz, quaternion xyzw, joints) and ``v`` (base twist in the base frame, joints) of the file, and its planned
``contact_forces``. No code of the SIP, the kernel or the audit is used.

- Speed of every contact point while its contact is active (``contact_active``), touchdown samples included:
  ``|v_p|`` [m/s] from the LOCAL_WORLD_ALIGNED frame velocity of the point's frame (the environment is static).
- Force jumps: per contact (its points summed) the change of the planned world force between the last sample of
  a phase and the first of the next, ``|F(t_b+) - F(t_b-)|`` [N] (zero where the contact is inactive), and the
  largest change between consecutive samples anywhere (the jump a step in the plan would show) as a fraction of
  m g.

Run: ``python -m pipeline.bench.trajectory_check runs/sit_on_chair/optimize/trajectory.npz``; prints one line per
contact and the verdict against the acceptance bounds (1 cm/s, 5 % m g).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import pinocchio as pin

SPEED_BOUND = 0.01      # [m/s] issue 17: every active contact's surface speed
JUMP_BOUND = 0.05       # [fraction of m g] issue 17: the largest planned force jump at a boundary


def check(path: str, urdf: str) -> dict:
    z = np.load(path, allow_pickle=False)
    model = pin.buildModelFromUrdf(urdf, pin.JointModelFreeFlyer())
    data = model.createData()
    mg = float(sum(i.mass for i in model.inertias)) * float(np.linalg.norm(model.gravity.linear))
    q, v = z["q"], z["v"]
    if q.shape[1] != model.nq or v.shape[1] != model.nv:
        raise SystemExit(f"{path}: q, v of widths {q.shape[1]}, {v.shape[1]}; the URDF's free-flyer model has "
                         f"nq = {model.nq}, nv = {model.nv}")
    names = [str(n) for n in z["contact_points"]]
    frames = [model.getFrameId(n.split(".", 1)[1]) for n in names]
    active, forces = z["contact_active"], z["contact_forces"]
    speed = np.zeros(active.shape)
    for s in range(q.shape[0]):
        pin.forwardKinematics(model, data, q[s], v[s])
        for i, f in enumerate(frames):
            if active[s, i]:
                speed[s, i] = np.linalg.norm(pin.getFrameVelocity(model, data, f, pin.LOCAL_WORLD_ALIGNED).linear)
    contact_of = [n.split(".", 1)[0] for n in names]
    out = {"mg_N": mg, "contacts": {}}
    phase = z["phase"]
    bounds = np.flatnonzero(np.diff(phase) != 0)              # last sample of each phase before a boundary
    for c in dict.fromkeys(contact_of):
        cols = [i for i, n in enumerate(contact_of) if n == c]
        Fc = forces[:, cols].sum(axis=1)                       # (N, 3)
        at_b = np.linalg.norm(Fc[bounds + 1] - Fc[bounds], axis=1) if bounds.size else np.zeros(0)
        step = np.linalg.norm(np.diff(Fc, axis=0), axis=1)
        out["contacts"][c] = {"max_speed_m_s": float(speed[:, cols].max()),
                              "max_jump_at_boundary_N": float(at_b.max(initial=0.0)),
                              "max_step_between_samples_N": float(step.max(initial=0.0))}
    worst_speed = max(r["max_speed_m_s"] for r in out["contacts"].values())
    worst_jump = max(r["max_jump_at_boundary_N"] for r in out["contacts"].values())
    out["pass"] = bool(worst_speed <= SPEED_BOUND and worst_jump <= JUMP_BOUND * mg)
    out["worst_speed_m_s"], out["worst_jump_fraction_of_weight"] = worst_speed, worst_jump / mg
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("trajectory", help="an optimize stage's trajectory.npz")
    ap.add_argument("--urdf", default=None, help="the robot's URDF (default: runs/<scenario>/model/hrp2.urdf next "
                                                 "to the trajectory's stage folder)")
    args = ap.parse_args(argv)
    from pathlib import Path

    urdf = args.urdf or str(Path(args.trajectory).resolve().parent.parent / "model" / "hrp2.urdf")
    res = check(args.trajectory, urdf)
    for c, r in res["contacts"].items():
        print(f"{c:6s} max speed {1000 * r['max_speed_m_s']:7.3f} mm/s   jump at a boundary "
              f"{r['max_jump_at_boundary_N']:7.2f} N   largest 1 ms step {r['max_step_between_samples_N']:6.2f} N")
    print(f"worst speed {1000 * res['worst_speed_m_s']:.3f} mm/s (bound {1000 * SPEED_BOUND:g}), worst jump "
          f"{100 * res['worst_jump_fraction_of_weight']:.3f} % m g (bound {100 * JUMP_BOUND:g} %): "
          f"{'PASS' if res['pass'] else 'FAIL'}")
    print(json.dumps({k: res[k] for k in ("pass", "worst_speed_m_s", "worst_jump_fraction_of_weight")}))
    return 0 if res["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
