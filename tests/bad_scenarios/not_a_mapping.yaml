# Malformed on purpose (tests/test_scenario.py): a list at the top level instead of a mapping.
- name: not_a_mapping
- robot: hrp2
