# expect: plan_empty.yaml | no 'contact_plan' mapping
# Nothing but comments.
