# expect: scenario_tag_mismatch.yaml:4:14: | cannot read this sequence as a YAML map
# A mapping tag on a list: PyYAML raised a TypeError.
name: tag_mismatch
description: !!map [1, 2]
