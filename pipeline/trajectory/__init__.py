"""The motion's parameterization: joint trajectories as B-splines, the plan that holds them, the timing.

- :mod:`pipeline.trajectory.bspline`: one clamped cubic B-spline per DoF over the phases (eq. 4.3-4.4, the
  knots of Section 6.1), its derivatives in time and in the phase durations, the control points of the
  derivative splines for the convex-hull limits (Appendix B);
- :mod:`pipeline.trajectory.plan`: the :class:`~pipeline.trajectory.plan.Plan` (control points, force shares
  beta, durations; Section 6.1's parameter vector P), its artifact and its 1 kHz export;
- :mod:`pipeline.trajectory.timing`: initial phase durations from a time-optimal parameterization.

Subpackages of ``pipeline`` have no re-exports: import every name from its module's full path.
"""
