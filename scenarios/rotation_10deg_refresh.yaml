# rotation_10deg with the pose refresh (beyond the paper, opt-in): the billet's rocking between
# the 3D frame and the chalk measured by a second 3D frame and followed.
base: rotation_10deg.yaml
name: rotation_10deg_refresh
line:
  pose_refresh: true
expect:
  mean_dev_mm_max: 1.5
  p95_dev_mm_max: 2.0
  fully_covered_min: 0.6
