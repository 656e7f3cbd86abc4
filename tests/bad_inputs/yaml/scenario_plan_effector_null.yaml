# expect: scenario_plan_effector_null.yaml:9: contact_plan.effectors | got 'effcnt_lf': null
# An effector mapped to nothing (null).
name: plan_effector_null
robot: hrp2
environment:
  floor: {shape: box, size: [4.0, 4.0, 0.1], pose: {xyz: [0.0, 0.0, -0.05]}}
contact_plan:
  file: ../../../scenarios/contact_plans/hrp2_walk_four_steps.yaml
  effectors: {effcnt_rf: r_sole, effcnt_lf: }
  env: floor
