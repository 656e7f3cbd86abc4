# expect: plan_alias.yaml:5:15: | alias *row refused
# A row reused through an alias.
contact_plan:
  effcnt_rf: [&row [0.0, 1.0, 0.0245, -0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]]
  effcnt_lf: [*row]
