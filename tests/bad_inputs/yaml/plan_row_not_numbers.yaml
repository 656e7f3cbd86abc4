# expect: plan_row_not_numbers.yaml:6: contact_plan.effcnt_rf[1] | expected 11 numbers | got [
# A letter in a row (line 6).
contact_plan:
  effcnt_rf:
    - [0.0, 1.0, 0.0245, -0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]
    - [1.0, 2.0, x, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]
