# expect: scenario_tab_indent.yaml:6:1: | YAML syntax error
# A tab indentation.
name: tab
robot: hrp2
environment:
	floor: {shape: box}
