"""Distances between the robot's bodies and the environment (Section 3.5, eq. 3.10-3.12f, Section 5.3).

- :mod:`pipeline.collision.distance`: :class:`~pipeline.collision.distance.CollisionModel` (coal through
  Pinocchio): signed capsule / box / cylinder / sphere distances, their minimum over each time interval by coarse
  sampling and golden-section search with an a-posteriori check (Section 5.3), gradients and curvature for the
  optimizer;
- :mod:`pipeline.collision.fcl_distance`: the audit's independent distances (python-fcl), sharing no code
  with the optimizer's.

Subpackages of ``pipeline`` have no re-exports: import every name from its module's full path.
"""
