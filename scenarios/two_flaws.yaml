# Two flaws at once: one on each face at nearly the same position. One chalk: the flaw that
# reaches it first is marked, the other is reported unmarked with its reason.
base: nominal.yaml
name: two_flaws
flaws:
  per_billet: 2
  faces: pairs
expect:
  marked_min: 0.5
  unmarked_max: 1
  p95_dev_mm_max: 1.0
  fully_covered_min: 0.5
