# expect: contact_plan.file | got 3
# A number is not a path.
name: plan_file_number
robot: hrp2
environment:
  floor: {shape: box, size: [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
contact_plan:
  file: 3
  effectors: {effcnt_rf: r_sole, effcnt_lf: l_sole}
  env: floor
