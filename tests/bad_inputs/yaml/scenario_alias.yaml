# expect: scenario_alias.yaml:6:27 | alias *pad refused | aliases are not supported
name: alias
robot: hrp2
environment:
  floor: {shape: box, size: &pad [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
  mat: {shape: box, size: *pad, pose: {xyz: [1.0, 0.0, -0.05]}}
contacts:
  LF0: {surface: l_sole, env: floor, target: {xyz: [0.0245, 0.105, 0.0]}}
phases:
  - {contacts: [LF0], duration: 1.0}
