# Lateral drift: rollers misaligned across the line by 3 mm RMS.
base: nominal.yaml
name: lateral_drift
perturbations:
  roller_lateral_sigma_mm: 3.0
