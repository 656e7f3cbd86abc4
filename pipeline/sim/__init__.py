"""The simulated replay of a plan in MuJoCo (the counterpart of the paper's experiment on HRP-2, Section 6.3).

- :mod:`pipeline.sim.mjscene`: the scene: the robot's MJCF and the scenario's environment, the contact model;
- :mod:`pipeline.sim.simulation`: open-loop joint PD tracking of the plan, 1 kHz recording, contact events,
  tracking and force metrics;
- :mod:`pipeline.sim.admittance`: the optional contact-force admittance on top of the PD;
- :mod:`pipeline.sim.fidelity`: the fidelity verdict: does the robot execute the plan as planned.

Subpackages of ``pipeline`` have no re-exports: import every name from its module's full path.
"""
