"""The semi-infinite program (Sections 4-5) and its solution with IPOPT.

- :mod:`pipeline.sip.problem`: :class:`~pipeline.sip.problem.SipProblem`, the NLP: variables P (Section
  6.1), the continuous constraints of eq. 3.12 over every time interval (torque, friction, contact,
  velocity, collision, region, load transfer rows), the cost of eq. 6.1, the sparsity pattern, the Hessian;
- :mod:`pipeline.sip.interval_bounds`: the time-interval discretization by polynomial approximation (Section
  5.1-5.2): a function's polynomial on an interval (eq. 5.2), the B-spline control points of that polynomial
  that bound it (eq. 5.3-5.4), the coefficients of an equality (eq. 5.5);
- :mod:`pipeline.sip.second_order`: the exact second derivatives of the kernel (CasADi), for the Hessian;
- :mod:`pipeline.sip.ipopt`: the IPOPT driver (CasADi's nlpsol on callbacks, time budget, Ctrl-C, the best
  feasible iterate), also used by the stance NLPs;
- :mod:`pipeline.sip.solve`: the solver's settings and :func:`~pipeline.sip.solve.solve_sip`, used by the
  optimize stages, the benchmarks and the tests.

Subpackages of ``pipeline`` have no re-exports: import every name from its module's full path.
"""
