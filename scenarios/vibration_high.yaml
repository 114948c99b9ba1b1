# Vibration f(v), high: four times the nominal roller tolerances and pushes.
base: nominal.yaml
name: vibration_high
perturbations:
  roller_height_sigma_mm: 2.0
  roller_lateral_sigma_mm: 2.0
  roller_eccentricity_sigma_mm: 0.8
  groove_asymmetry_sigma_deg: 0.8
  push_force_sigma_n: [600, 0, 320]
  push_torque_sigma_nm: [0, 160, 40]
expect:
  detected_min: 0.5
  marked_min: 0.25
  mean_dev_mm_max: 3.0
  p95_dev_mm_max: 5.0
  false_detections_max: 8
  fully_covered_min: 0.5
