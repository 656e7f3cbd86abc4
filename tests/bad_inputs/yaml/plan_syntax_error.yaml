# expect: plan_syntax_error.yaml:5:3: | YAML syntax error
# An unclosed flow sequence (line 4): the parser notices on line 5.
contact_plan:
  effcnt_rf: [[0.0, 1.0, 0.0245, -0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]
  effcnt_lf: [[0.0, 1.0, 0.0245, 0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]]
