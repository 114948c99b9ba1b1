# Lighting change: the 3D camera's own light at half its gain, the 2D cameras' gain up 4 dB.
base: nominal.yaml
name: lighting_change
sensors:
  intensity_gain: 0.8
  mt_gain_db: 4.0
expect:
  p95_dev_mm_max: 1.2
  # The 3D camera's light at half its gain and the MT cameras' at +4 dB: the descriptor matched
  # 2 of the 4 starts on this build (36 of 64 with 16 flaws a billet and 4 trials).
  descriptor_matched_min: 0.25
