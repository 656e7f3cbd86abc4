# expect: contact_plan.file | got 'plan\x00.yaml'
# A NUL character cannot be in a path.
name: plan_file_nul
robot: hrp2
environment:
  floor: {shape: box, size: [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
contact_plan:
  file: "plan\0.yaml"
  effectors: {effcnt_rf: r_sole, effcnt_lf: l_sole}
  env: floor
