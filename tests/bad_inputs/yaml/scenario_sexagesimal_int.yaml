# expect: scenario_sexagesimal_int.yaml:5:11: | integer 1:59:59 | too long | at most 32 characters
# A YAML 1.1 base-60 integer 1:59:59:... of 37 characters (60**12 > 2**63): longer than MAX_INT_CHARS.
name: sexagesimal
collision:
  margin: 1:59:59:59:59:59:59:59:59:59:59:59:59
robot: hrp2
environment:
  floor: {shape: box, size: [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
contacts:
  LF0: {surface: l_sole, env: floor, target: {xyz: [0.0245, 0.105, 0.0]}}
phases:
  - {contacts: [LF0], duration: 1.0}
