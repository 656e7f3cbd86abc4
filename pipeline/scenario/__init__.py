"""The scenario: what the user asks for, read and checked before anything is built.

- :mod:`pipeline.scenario.schema`: the typed scenario (phases, contacts with their known components, eq.
  3.1-3.2; environment, collision pairs, the SIP's settings, the cost weights of eq. 6.1) and its loader;
- :mod:`pipeline.scenario.yaml_io`: the one YAML reader (size limits, line numbers, strict keys);
- :mod:`pipeline.scenario.momentumopt`: contact plans in momentumopt's format, expanded into phases;
- :mod:`pipeline.scenario.region`: contact regions of partially defined contacts (a surface on a box);
- :mod:`pipeline.scenario.problem_size`: the size and memory of the SIP a scenario asks for, from the scenario
  and the robot's counts alone (checked before anything of that size is built).

Subpackages of ``pipeline`` have no re-exports: import every name from its module's full path.
"""
