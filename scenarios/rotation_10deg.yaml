# Roll rotation up to 10 degrees: a billet twisted by 0.75 deg/m turns its faces by up to ~10
# degrees between its head and tail under the 3D camera; the descriptor degrades, projection
# takes over (Eq. 6).
base: nominal.yaml
name: rotation_10deg
billet:
  twist_deg_per_m: 0.75
