# Vibration f(v), medium: twice the nominal roller tolerances and pushes.
base: nominal.yaml
name: vibration_medium
perturbations:
  roller_height_sigma_mm: 1.0
  roller_lateral_sigma_mm: 1.0
  roller_eccentricity_sigma_mm: 0.4
  groove_asymmetry_sigma_deg: 0.4
  push_force_sigma_n: [300, 0, 160]
  push_torque_sigma_nm: [0, 80, 20]
expect:
  mean_dev_mm_max: 1.5
  p95_dev_mm_max: 3.0
  false_detections_max: 2
