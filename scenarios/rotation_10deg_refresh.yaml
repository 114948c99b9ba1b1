# rotation_10deg with the pose refresh (beyond the paper, opt-in), tracking: 3D frames one after
# another from 2.5 s before the press until the stroke ends, each one moving the chalk's target
# (with the pen down too), and every 3D frame of the billet moving all of its flaws on the way to
# the chalk. The billet's rocking between the 3D frame and the chalk is followed to within what
# a frame about a second old can see.
base: rotation_10deg.yaml
name: rotation_10deg_refresh
line:
  pose_refresh: true
refresh:
  track: true
  # The last frame whose result (0.7 s acquisition, the fit) still comes before the lift.
  min_s: 1.0
  # A frame may start while the next flaw is 0.8 s from the camera (its acquisition is 0.7 s).
  guard_s: 0.8
# Measured, 4 trials, 40 flaws: all 40 marked, 39 fully covered, mean 0.63 mm, p95 2.13 mm;
# over 24 trials (240 flaws) p95 1.45 mm, 11 of 240 over 1.5 mm, and over 48 trials (480 flaws)
# 1.34 mm (docs/figures.md, "The targets in detail"). The issue's
# target is p95 <= 1.5 mm; four trials are too few to show it, and this file's bounds are what
# CI checks.
expect:
  mean_dev_mm_max: 1.0
  p95_dev_mm_max: 3.0
  fully_covered_min: 0.9
