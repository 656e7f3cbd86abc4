# expect: plan_rows_not_a_list.yaml:4: contact_plan.effcnt_rf | expected a list of rows | got 'abc'
# A string instead of rows.
contact_plan:
  effcnt_rf: abc
