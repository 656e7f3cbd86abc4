# expect: plan_billion_laughs.yaml:6:17: | alias *a refused
# runner: subprocess
# Billion laughs in effvia_* entries (not contacts, but parsed): 10**8 rows if aliases were expanded.
contact_plan:
  effvia_a: &a [[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]]
  effvia_b: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a]
  effvia_c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b, *b]
  effvia_d: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c, *c]
  effvia_e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d, *d]
  effvia_f: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e, *e]
  effvia_g: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f, *f]
  effvia_h: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g, *g]
  effvia_i: &i [*h, *h, *h, *h, *h, *h, *h, *h, *h, *h]
  effcnt_rf: [[0.0, 1.0, 0.0245, -0.105, 0.0, 1.0, 0.0, 0.0, 0.0, 1, -1]]
