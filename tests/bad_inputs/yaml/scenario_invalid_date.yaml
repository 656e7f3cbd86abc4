# expect: scenario_invalid_date.yaml:4:14: | cannot read '2001-13-45' as a YAML timestamp | month must be in 1..12
# An implicit date (YAML 1.1 timestamp) that does not exist: PyYAML raised a plain ValueError.
name: invalid_date
description: 2001-13-45
