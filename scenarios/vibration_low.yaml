# Vibration f(v), low: half the nominal roller tolerances and cleaning pushes.
base: nominal.yaml
name: vibration_low
perturbations:
  roller_height_sigma_mm: 0.25
  roller_lateral_sigma_mm: 0.25
  roller_eccentricity_sigma_mm: 0.1
  groove_asymmetry_sigma_deg: 0.1
  push_force_sigma_n: [75, 0, 40]
  push_torque_sigma_nm: [0, 20, 5]
expect:
  mean_dev_mm_max: 0.6
  p95_dev_mm_max: 1.0
