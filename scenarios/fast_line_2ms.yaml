# Fast line: 2 m/s. 0.7 s of acquisition plus the pipeline take most of the 0.9 s the gap gives:
# the 3D result comes too late and every flaw is chalked from the static calibration
# (marked_fallback), with the manipulator already hovering over it (marking.preposition).
base: nominal.yaml
name: fast_line_2ms
line:
  speed_m_s: 2.0
expect:
  marked_min: 0.5
  mean_dev_mm_max: 2.0
  p95_dev_mm_max: 3.5
  fully_covered_min: 0.5
  # Every 3D result comes too late at 2 m/s (the flaws are marked from the static calibration):
  # no flaw reaches Eq. 6.
  descriptor_matched_min: 0
