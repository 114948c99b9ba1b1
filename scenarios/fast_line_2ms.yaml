# Fast line: 2 m/s. 0.7 s of acquisition plus the pipeline take most of the 0.9 s the gap gives.
base: nominal.yaml
name: fast_line_2ms
line:
  speed_m_s: 2.0
