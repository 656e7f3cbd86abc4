"""The initial plan the import stage hands to the optimizer.

- :mod:`pipeline.initial.stance`: one quasi-static posture per phase boundary (contacts on target, static
  balance with the force distribution, joint limits, collision margins);
- :mod:`pipeline.initial.guess`: the initial :class:`~pipeline.trajectory.plan.Plan`: the postures
  interpolated by the B-splines, the durations from :mod:`pipeline.trajectory.timing`, beta = 1.

Subpackages of ``pipeline`` have no re-exports: import every name from its module's full path.
"""
