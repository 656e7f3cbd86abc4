"""The robot's model: what the trajectory implies for torques and contact forces at one instant.

- :mod:`pipeline.model.robot`: the Pinocchio model of a robot (free-flyer with a ZYX root, frames, capsules);
- :mod:`pipeline.model.contact`: contacts and their points, the contact residuals (eq. 3.1-3.2), the friction
  cone or pyramid (eq. 3.4-3.5), the force shares beta;
- :mod:`pipeline.model.dynamics`: the evaluation kernel: inverse dynamics (eq. 3.3), the contact forces of
  the force distribution (eq. 3.7-3.9, Appendix A) and their exact Jacobians.

Subpackages of ``pipeline`` have no re-exports: import every name from its module's full path.
"""
