# The nominal line with the pose refresh (beyond the paper, opt-in): shortly before the chalk a
# second 3D frame measures how the billet has moved since the flaw was relocalized, and the
# chalk's target moves with it.
base: nominal.yaml
name: nominal_refresh
line:
  pose_refresh: true
