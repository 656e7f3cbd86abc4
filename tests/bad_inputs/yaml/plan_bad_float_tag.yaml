# expect: plan_bad_float_tag.yaml:4:16: | cannot read 'abc' as a YAML float
# An explicit float tag on a word: PyYAML raised a ValueError.
contact_plan:
  effcnt_rf: [[!!float abc, 1.0, 0.0245, -0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]]
