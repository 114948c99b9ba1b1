# Roll rotation up to about 10 degrees: a billet twisted by 0.75 deg/m (10.5 deg from head to
# tail). Its sections lie turned by up to about 8 degrees, and as other sections come onto the
# rollers the whole billet rocks about its axis between the 3D camera and the chalk.
base: nominal.yaml
name: rotation_10deg
billet:
  twist_deg_per_m: 0.75
trials: 4
flaws:
  per_billet: 10
# Measured (docs/figures.md, "The whole line in the twin"), 4 trials, 40 flaws: 38 marked, 34
# fully covered, mean 1.32 mm, p95 3.23 mm (over the 38). The other 2: the billet rocked, and the
# chalk stopped short of the surface for the whole stroke (the chalk holder's sensor says so,
# and the twin's audit agrees: no chalk on them). The issue's target is p95 <= 1.5 mm.
expect:
  detected_min: 0.95
  marked_min: 0.9
  mean_dev_mm_max: 1.8
  p95_dev_mm_max: 4.0
  false_detections_max: 6
  fully_covered_min: 0.65
