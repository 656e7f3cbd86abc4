# expect: scenario_plan_env_null.yaml:10: contact_plan.env | got null
# `env:` left empty.
name: plan_env_null
robot: hrp2
environment:
  floor: {shape: box, size: [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
contact_plan:
  file: ../../../scenarios/contact_plans/hrp2_walk_four_steps.yaml
  effectors: {effcnt_rf: r_sole, effcnt_lf: l_sole}
  env:
