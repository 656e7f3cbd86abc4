# expect: contact_plan.file | got ['a.yaml', 'b.yaml']
# One file, not a list.
name: plan_file_list
robot: hrp2
environment:
  floor: {shape: box, size: [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
contact_plan:
  file: [a.yaml, b.yaml]
  effectors: {effcnt_rf: r_sole, effcnt_lf: l_sole}
  env: floor
