# Malformed on purpose (tests/test_scenario.py): nothing but this comment.
