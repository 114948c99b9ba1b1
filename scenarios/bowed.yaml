# A bowed billet: 10 mm of sag at mid-length, across the groove (0.7 mm per metre, well inside
# mill straightness tolerances). The head, moved across by each groove it rides up into, moves
# the face across the 2D cameras and the flaws between the 3D camera and the chalk: the paper's
# method covers most flaws but not to its nominal 1 mm (docs/figures.md, "Bowed billets").
base: nominal.yaml
name: bowed
billet:
  bow_mm: 10
# expect: this file's 4 flaws gave 4 fully covered, mean 1.30 mm and p95 2.43 mm; 48 flaws on
# 3 billets, 42 covered, 1.27 / 3.45 mm.
expect:
  mean_dev_mm_max: 2.0
  p95_dev_mm_max: 4.0
  fully_covered_min: 0.5
