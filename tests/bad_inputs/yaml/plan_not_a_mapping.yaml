# expect: plan_not_a_mapping.yaml | no 'contact_plan' mapping
# A bare list of rows, without contact_plan:.
- [0.0, 1.0, 0.0245, -0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]
