# Lateral drift: rollers misaligned across the line by 3 mm RMS.
base: nominal.yaml
name: lateral_drift
perturbations:
  roller_lateral_sigma_mm: 3.0
expect:
  detected_min: 0.5
  marked_min: 0.5
  mean_dev_mm_max: 1.2
  p95_dev_mm_max: 2.5
  false_detections_max: 2
  fully_covered_min: 0.5
