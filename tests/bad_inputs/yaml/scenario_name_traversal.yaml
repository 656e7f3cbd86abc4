# expect: scenario_name_traversal.yaml:3: name | invalid scenario name '../../x' | --runs-dir | letters, digits
# The name is the run directory under --runs-dir: '../../x' would write two levels above it.
name: ../../x
robot: hrp2
environment:
  floor: {shape: box, size: [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
contacts:
  LF0: {surface: l_sole, env: floor, target: {xyz: [0.0245, 0.105, 0.0]}}
phases:
  - {contacts: [LF0], duration: 1.0}
