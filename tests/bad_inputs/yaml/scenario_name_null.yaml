# expect: scenario_name_null.yaml:3: name | expected a string | null
# `name:` left empty is null.
name: 
robot: hrp2
environment:
  floor: {shape: box, size: [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
contacts:
  LF0: {surface: l_sole, env: floor, target: {xyz: [0.0245, 0.105, 0.0]}}
phases:
  - {contacts: [LF0], duration: 1.0}
