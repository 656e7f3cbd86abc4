"""The independent audit of a plan on a dense time grid (the paper's claim checked: Sections 5 and 6.3).

- :mod:`pipeline.audit.checks`: :func:`~pipeline.audit.checks.audit_plan`: every constraint family (joint
  limits, torque, friction, contacts, collision, regions, contact velocity, force jumps) evaluated at ``rate``
  Hz without any of the optimizer's code or approximations;
- :mod:`pipeline.audit.reports`: ``audit.json``, ``audit.md`` and ``junit.xml`` from an audit's result.

Subpackages of ``pipeline`` have no re-exports: import every name from its module's full path.
"""
