# Lighting change: the 3D camera's own light at half its gain, the 2D cameras' gain up 4 dB.
base: nominal.yaml
name: lighting_change
sensors:
  intensity_gain: 0.8
  mt_gain_db: 4.0
expect:
  p95_dev_mm_max: 1.2
