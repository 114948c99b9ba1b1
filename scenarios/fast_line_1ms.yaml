# Fast line: 1 m/s. The 1.8 m gap still leaves the pipeline its time.
base: nominal.yaml
name: fast_line_1ms
line:
  speed_m_s: 1.0
expect:
  p95_dev_mm_max: 1.5
  fully_covered_min: 0.5
