# Sensor dropout: half the 3D acquisitions fail; those flaws fall back on the static 2D-camera
# calibration (marked_fallback), none disappears.
base: nominal.yaml
name: sensor_dropout
sensors:
  camera3d_fail_probability: 0.5
expect:
  marked_min: 0.75
  p95_dev_mm_max: 2.5
  mean_dev_mm_max: 2.5
  fully_covered_min: 0.5
  # The dropout must have happened: at least one flaw marked from the static calibration.
  fallback_min: 0.25
  # One or two flaws reach Eq. 6: whether their descriptor matched is not this scenario's.
  descriptor_matched_min: 0
