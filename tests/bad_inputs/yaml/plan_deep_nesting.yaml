# expect: plan_deep_nesting.yaml:5:32: | nested more than 20 deep
# runner: subprocess
# 40 nested lists.
contact_plan:
  effcnt_rf: [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]
