# expect: scenario_deep_nesting.yaml:3: | nested more than 20 deep
# runner: subprocess
description: [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]
name: deep
