"""Where on its environment surface a partially defined contact may land.

A contact whose in-plane position is not fixed (the wrists' ``fixed: [z]``, ``constant: [x, y]``: "anywhere on
the table top") is still only physical on the surface: the contact equations alone let the optimizer put a wrist
"on the table" 18 cm beside it, leaning on air (found by the simulation of such a plan). A
:class:`ContactRegion` is the face of the environment box the contact touches (the face whose outward normal is
the target's z axis), and the planner keeps the contact surface frame's origin inside it, ``margin`` [m] from
its edges, where the contact is created (:mod:`pipeline.stance`, :mod:`pipeline.sip`); the audit checks it at
every sample of the contact's span with margin 0 (:mod:`pipeline.audit`).

Only box bodies have regions; contacts with x and y both fixed (their target is the region) have none. The
frame origin stands for the contact (for a point contact it is the point; a planar contact with a free in-plane
position would need its corners, none exists yet).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pipeline.errors import ScenarioError

#: Distance [m] the planner keeps a contact from the edges of its region.
REGION_MARGIN = 0.03

#: Minimum cosine between a target's z axis and the face normal for the face to be the contact's.
_FACE_ALIGNMENT = 0.99


class ContactRegion(NamedTuple):
    """A rectangle in the world: ``center`` (3,) [m], in-plane unit ``axes`` (2, 3), ``half`` extents (2,) [m]."""

    contact: str
    env: str
    center: np.ndarray
    axes: np.ndarray
    half: np.ndarray

    def coordinates(self, p: np.ndarray) -> np.ndarray:
        """In-plane coordinates (..., 2) [m] of world points p (..., 3) about the centre."""
        return (np.asarray(p, dtype=float) - self.center) @ self.axes.T

    def margins(self, p: np.ndarray) -> np.ndarray:
        """half - |coordinates| (..., 2) [m]: >= 0 inside the rectangle."""
        return self.half - np.abs(self.coordinates(p))


def contact_regions(scenario) -> dict[str, ContactRegion]:
    """Contact name -> its :class:`ContactRegion`, for the contacts of ``scenario`` whose target-frame x or y is
    not fixed and whose environment body is a box. Raises :class:`ScenarioError` if no face of the box faces the
    target's z axis."""
    out = {}
    for name, c in scenario.contacts.items():
        if "x" in c.fixed and "y" in c.fixed:
            continue
        body = scenario.body(c.env)
        if body.shape != "box":
            continue
        n = c.target.rotation()[:, 2]
        Rb, pb, h = body.pose.rotation(), body.pose.translation(), body.half_extents()
        cos = Rb.T @ n                                                     # (3,) alignment with each box axis
        i = int(np.argmax(np.abs(cos)))
        if abs(cos[i]) < _FACE_ALIGNMENT:
            raise ScenarioError(f"contact {name!r}: no face of {c.env!r} is normal to the target's z axis "
                                f"(best alignment {abs(cos[i]):.3f}); rotate the target so z is a face normal")
        sign = np.sign(cos[i])
        others = [a for a in range(3) if a != i]
        out[name] = ContactRegion(contact=name, env=c.env, center=pb + sign * h[i] * Rb[:, i],
                                  axes=Rb[:, others].T.copy(), half=h[others].copy())
    return out
