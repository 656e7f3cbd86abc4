# expect: scenario_list_key.yaml:3:3: | invalid mapping key (a list or mapping) ['a', 'b']
# A list as a mapping key.
? [a, b]
: 1
name: list_key
