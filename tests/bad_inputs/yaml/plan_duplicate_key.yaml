# expect: plan_duplicate_key.yaml:5:3: | duplicate mapping key 'effcnt_rf'
# The same effector twice.
contact_plan:
  effcnt_rf: [[0.0, 1.0, 0.0245, -0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]]
  effcnt_rf: [[0.0, 1.0, 0.0245, 0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]]
