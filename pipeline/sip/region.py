"""The ``region`` rows: a contact given only as "somewhere on this surface" lands inside it.

For a contact whose target leaves its in-plane position free (:mod:`pipeline.scenario.region`), the rows are the
in-plane coordinates (u, v) = A^T (p - c) of its surface frame's origin p where the contact is created (the start
of its first phase, tau = 0 of interval j0), within the region's half extents less ``REGION_MARGIN``; scaled by
``scale`` (the collision rows' 1/dm). p = p(q), q = N(T) P: the rows depend on the 4 control points of interval j0
and, through the knots, on the durations; their Jacobian and curvature are those of
:class:`pipeline.sip.frame_rows.FramePointRows` (M = A^T, c = A^T c). A constraint family of
:mod:`pipeline.sip.family`'s protocol.
"""
from __future__ import annotations

import numpy as np

from pipeline.scenario.region import REGION_MARGIN
from pipeline.sip.frame_rows import FramePointRows
from pipeline.sip.posture_chain import PostureChain


class ContactRegions(FramePointRows):
    """The ``region`` rows (module docstring) of ``regions``: (region, j0, frame id) per contact, the region a
    :class:`pipeline.scenario.region.ContactRegion`, j0 the interval where the contact is created, the frame its
    surface's; ``model`` the robot's Pinocchio model, ``chain`` the problem's posture chain (its variables give
    the free DoFs). Rows 2 i, 2 i + 1: region i's (u, v)."""

    name = "region"

    def __init__(self, regions, model, chain: PostureChain, *, scale: float):
        self.regions = list(regions)
        super().__init__([(j0, 0.0, fid, reg.axes, reg.axes @ reg.center) for reg, j0, fid in self.regions], model,
                         chain, scale=scale)

    def labels(self) -> tuple[str, ...]:
        return tuple(f"{r.contact}.{a}" for r, _, _ in self.regions for a in ("u", "v"))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.regions:
            return np.zeros(0), np.zeros(0)
        half = np.concatenate([r.half - REGION_MARGIN for r, _, _ in self.regions]) * self.scale
        return -half, half

    def describe(self, offset: int) -> dict:
        j0 = self.regions[offset // 2][1]
        return {"interval": j0, "phase": j0 // self.chain.m}
