# The paper's initial method on the nominal line: no 3D relocalization, the static 2D-camera ->
# manipulator calibration plus the encoder (Fig. 9a).
base: nominal.yaml
name: nominal_none
mode: none
expect:
  fully_covered_max: 0.25
  mean_dev_mm_max: 2.5
  p95_dev_mm_max: 3.0
  fully_covered_min: 0.0
