# expect: plan_python_tag.yaml:4: | YAML | python/name:os.system
# Python tags are not constructed (safe loader).
contact_plan:
  effcnt_rf: !!python/name:os.system ''
