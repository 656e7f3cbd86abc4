# expect: plan_tab_indent.yaml:4: | YAML syntax error
# A tab indentation.
contact_plan:
	effcnt_rf: [[0.0, 1.0, 0.0245, -0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]]
