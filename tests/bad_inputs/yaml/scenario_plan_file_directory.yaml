# expect: scenario_plan_file_directory.yaml:8: contact_plan.file | cannot read the momentumopt contact plan | is a directory
# '.' is the scenario's own directory.
name: plan_file_directory
robot: hrp2
environment:
  floor: {shape: box, size: [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
contact_plan:
  file: .
  effectors: {effcnt_rf: r_sole, effcnt_lf: l_sole}
  env: floor
