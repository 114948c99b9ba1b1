# The default line of shared/DESIGN.md: 0.2 m/s, 14 m billets, a V-roller every 2 m, 8 m of
# cleaning, the 3D camera at 10 m and the chalk 1.8 m after it. Nominal perturbations f(v):
# installation tolerances of the roller table and the cleaning section's pushes.
name: nominal
seed: 1
trials: 1
mode: fused
line:
  speed_m_s: 0.2
billet:
  length_m: 14.0
  count: 1
flaws:
  per_billet: 4
  faces: random
perturbations:
  roller_height_sigma_mm: 0.5
  roller_lateral_sigma_mm: 0.5
  roller_eccentricity_sigma_mm: 0.2
  groove_asymmetry_sigma_deg: 0.2
  push_force_sigma_n: [150, 0, 80]
  push_torque_sigma_nm: [0, 40, 10]
calibration:
  points: 8
  picking_error_mm: 0.0
  # Each static 2D calibration mark's x_2d read off the MT image by hand (Gaussian sd, mm); the
  # twin finds them in the image (0).
  static_picking_error_mm: 0.0
# expect: the issue's targets for the nominal line (p95 of the per-flaw mean |d| <= 1.0 mm, every
# flaw fully covered), met on this build; the scenarios based on this file set their own.
expect:
  detected_min: 0.75
  marked_min: 0.75
  mean_dev_mm_max: 0.8
  p95_dev_mm_max: 1.0
  false_detections_max: 0
  fully_covered_min: 1.0
  # Eq. 3 on the twin's frames: the descriptor matched 3 of these 4 starts (158 of 203 on 13
  # billets of 16 flaws).
  descriptor_matched_min: 0.5
