# expect: scenario_two_documents.yaml:4:1: | expected a single document
# Two YAML documents in one file.
name: one
---
name: two
