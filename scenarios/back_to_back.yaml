# Billets back to back: three billets 0.5 m apart.
base: nominal.yaml
name: back_to_back
billet:
  count: 3
  gap_m: 0.5
flaws:
  per_billet: 2
expect:
  detected_min: 0.6
  marked_min: 0.6
  p95_dev_mm_max: 1.0
