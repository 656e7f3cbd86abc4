# expect: scenario_plan_file_null.yaml:8: contact_plan.file | got null
# `file:` left empty (null) was read as a file called 'None'.
name: plan_file_null
robot: hrp2
environment:
  floor: {shape: box, size: [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
contact_plan:
  file:
  effectors: {effcnt_rf: r_sole, effcnt_lf: l_sole}
  env: floor
