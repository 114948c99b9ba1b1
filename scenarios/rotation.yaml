# Roll rotation: a billet twisted by 0.3 deg/m, so that its faces under the 3D camera are turned
# by up to about 4 degrees from where the 2D cameras saw them. About 10 degrees: rotation_10deg.
# Measured (docs/figures.md, "The whole line in the twin"): 4 flaws, 3 fully covered, mean 1.57 mm,
# p95 3.27 mm.
base: nominal.yaml
name: rotation
billet:
  twist_deg_per_m: 0.3
expect:
  mean_dev_mm_max: 2.5
  p95_dev_mm_max: 4.0
  false_detections_max: 2
  fully_covered_min: 0.5
